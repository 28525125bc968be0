//! Named geometric cases for each zero-slip and force-closure condition.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

use pushgrasp_core::mechanics::contact::{ContactKind, FirstContact, JawEnd, first_contact};
use pushgrasp_core::mechanics::push::{PushFailure, push_geometry};
use pushgrasp_core::mechanics::{Verdict, evaluate_one};
use pushgrasp_core::{Approach, Part, Point, PushParams, Vector, explain};

fn pts(c: &[(f64, f64)]) -> Vec<Point> {
    c.iter().map(|&(x, y)| Point::new(x, y)).collect()
}

fn params(width: f64) -> PushParams {
    PushParams {
        friction: 0.7,
        half_width: width / 2.0,
        tolerance: 1e-9,
        require_stable_flush: true,
    }
}

/// A 200 x 100 plate; edge 0 is the bottom edge, along +x with the part above it.
fn plate(com: (f64, f64)) -> Part {
    Part::new(
        pts(&[(0.0, 0.0), (200.0, 0.0), (200.0, 100.0), (0.0, 100.0)]),
        Point::new(com.0, com.1),
    )
}

/// The push direction that meets edge 0 at contact angle `phi` (radians).
fn tilted(phi: f64) -> Vector {
    Vector::new(-phi.sin(), phi.cos())
}

/// A jaw-end contact on the bottom edge at `d` with contact angle `phi`:
/// for `phi > 0` the jaw lies over `[d - w, d]`, for `phi < 0` over `[d, d + w]`.
fn jaw_end_on_bottom(d: f64, phi: f64, half_width: f64) -> FirstContact {
    let (end, jaw_offset) = if phi > 0.0 {
        (JawEnd::Minus, -half_width)
    } else {
        (JawEnd::Plus, half_width)
    };
    FirstContact {
        kind: ContactKind::JawEnd { edge: 0, end },
        travel: 0.0,
        point: Point::new(d, 0.0),
        jaw_offset,
    }
}

#[test]
fn contact_outside_inverse_friction_cone_slips() {
    // CoM at x = 20, 50 above the edge: the inverse friction cone meets the
    // edge on [20 - 35, 20 + 35]. A contact at d = 150, far outside it, with the
    // part turning towards alignment, slips.
    let part = plate((20.0, 50.0));
    let p = params(40.0);
    let phi = 0.1;
    let contact = jaw_end_on_bottom(150.0, phi, p.half_width);
    let geometry = push_geometry(&part, &contact, tilted(phi), &p).unwrap();
    assert!((geometry.b1 - -15.0).abs() < 1e-9 && (geometry.b2 - 55.0).abs() < 1e-9);
    assert!(geometry.rotates_towards_alignment());
    assert!(!geometry.sticks());
    assert!(matches!(
        geometry.check(&part, &contact, &p),
        Err(PushFailure::Slips { edge: 0, .. })
    ));
}

#[test]
fn an_edge_entirely_outside_the_inverse_friction_cone_never_gives_a_zero_slip_push() {
    // The CoM sits far to the right of the plate, so the whole bottom edge lies
    // outside [b1, b2] = [300 - 35, 300 + 35]: every contact angle and position fails.
    let part = plate((300.0, 50.0));
    let p = params(40.0);
    for i in 1..=20 {
        for sign in [-1.0, 1.0] {
            let phi = sign * 0.03 * i as f64;
            for k in 0..=40 {
                let d = 5.0 * k as f64;
                let g = push_geometry(
                    &part,
                    &jaw_end_on_bottom(d, phi, p.half_width),
                    tilted(phi),
                    &p,
                )
                .unwrap();
                assert!(
                    !(g.rotates_towards_alignment() && g.sticks()),
                    "phi {phi} d {d}"
                );
            }
        }
    }
}

/// The set of positions on the bottom edge that satisfy Z2 and Z3 at angle `phi`.
fn zero_slip_positions(part: &Part, phi: f64) -> Vec<f64> {
    let p = params(40.0);
    (0..=2000)
        .map(|k| k as f64 / 10.0)
        .filter(|&d| {
            let g = push_geometry(
                part,
                &jaw_end_on_bottom(d, phi, p.half_width),
                tilted(phi),
                &p,
            )
            .unwrap();
            g.rotates_towards_alignment() && g.sticks()
        })
        .collect()
}

#[test]
fn zero_slip_region_closes_at_the_friction_angle() {
    let part = plate((100.0, 50.0));
    let limit = 0.7f64.atan();
    for sign in [-1.0, 1.0] {
        assert!(!zero_slip_positions(&part, sign * (limit - 0.02)).is_empty());
        assert!(zero_slip_positions(&part, sign * (limit + 1e-6)).is_empty());
    }
    // The region narrows as |phi| grows: g + r tan(phi) moves towards b2.
    let wide = zero_slip_positions(&part, 0.1).len();
    let narrow = zero_slip_positions(&part, 0.5).len();
    assert!(wide > narrow && narrow > 0);
}

#[test]
fn near_zero_contact_angle_allows_the_whole_inverse_friction_cone() {
    // At phi -> 0 from either side the two halves of the region cover [b1, b2] = [65, 135].
    let part = plate((100.0, 50.0));
    let plus = zero_slip_positions(&part, 1e-7);
    let minus = zero_slip_positions(&part, -1e-7);
    assert_eq!(plus.first().copied(), Some(100.1));
    // Boundaries themselves count as failures (measure zero, conservative).
    assert_eq!(plus.last().copied(), Some(134.9));
    assert_eq!(minus.first().copied(), Some(65.1));
    assert_eq!(minus.last().copied(), Some(99.9));
}

#[test]
fn the_zero_slip_region_is_mirror_symmetric() {
    // Mirror about x = 100 (the CoM foot): (d, phi) -> (200 - d, -phi).
    let part = plate((100.0, 40.0));
    for phi in [0.05, 0.2, 0.4] {
        let right: Vec<i64> = zero_slip_positions(&part, phi)
            .iter()
            .map(|d| (d * 10.0).round() as i64)
            .collect();
        let mut left: Vec<i64> = zero_slip_positions(&part, -phi)
            .iter()
            .map(|d| ((200.0 - d) * 10.0).round() as i64)
            .collect();
        left.sort();
        assert_eq!(right, left, "phi {phi}");
    }
}

#[test]
fn every_verdict_is_mirror_symmetric() {
    // Mirror a non-convex part and each approach about the y axis: same verdicts.
    let outline = pts(&[
        (0.0, 0.0),
        (160.0, 0.0),
        (160.0, 30.0),
        (60.0, 30.0),
        (60.0, 120.0),
        (30.0, 140.0),
        (0.0, 120.0),
    ]);
    let com = Point::new(45.0, 45.0);
    let mirrored: Vec<Point> = outline
        .iter()
        .rev()
        .map(|v| Point::new(-v.x, v.y))
        .collect();
    let part = Part::new(outline, com);
    let image = Part::new(mirrored, Point::new(-com.x, com.y));
    let p = params(50.0);
    let mut successes = 0;
    for i in 0..120 {
        let angle = i as f64 * std::f64::consts::TAU / 120.0;
        for origin in [
            Point::new(80.0, 60.0),
            Point::new(30.0, 20.0),
            Point::new(20.0, 100.0),
        ] {
            let direction = Vector::new(angle.cos(), angle.sin());
            let a = Approach {
                origin: origin - direction * 300.0,
                direction,
            };
            let b = Approach {
                origin: Point::new(-a.origin.x, a.origin.y),
                direction: Vector::new(-direction.x, direction.y),
            };
            let va = evaluate_one(&part, &a, &p).verdict;
            let vb = evaluate_one(&image, &b, &p).verdict;
            assert_eq!(va, vb, "angle {angle} origin {origin:?}");
            successes += usize::from(va.is_success());
        }
    }
    assert!(
        successes > 10,
        "the case should include successes, got {successes}"
    );
}

#[test]
fn contact_section_beyond_the_centre_of_mass_is_unstable() {
    // Jaw 1 (width 40) ends flush over [0, 40] of the bottom edge, but the CoM
    // foot is at x = 100: the part keeps turning about the jaw's end (Z4).
    let part = plate((100.0, 50.0));
    let p = params(40.0);
    let a = Approach {
        origin: Point::new(20.0, -10.0),
        direction: Vector::new(0.0, 1.0),
    };
    let c = first_contact(&part, &a, p.half_width, p.tolerance).unwrap();
    assert_eq!(c.kind, ContactKind::Flush { edge: 0 });
    assert_eq!(evaluate_one(&part, &a, &p).verdict, Verdict::UnstableFlush);
    let relaxed = PushParams {
        require_stable_flush: false,
        ..p
    };
    assert_eq!(
        evaluate_one(&part, &a, &relaxed).verdict,
        Verdict::ForceClosure
    );
}

#[test]
fn a_protrusion_obstructs_the_turning_jaw() {
    // The bottom edge runs from (40, 0) to (200, 0); left of it a foot hangs down
    // to y = -10. A jaw touching the edge near its left end at phi > 0 lies
    // over [d - w, d] and swings up through the foot.
    let with_foot = Part::new(
        pts(&[
            (0.0, -10.0),
            (30.0, -10.0),
            (30.0, 0.0),
            (200.0, 0.0),
            (200.0, 100.0),
            (0.0, 100.0),
        ]),
        Point::new(80.0, 50.0),
    );
    let without = plate((80.0, 50.0));
    let p = params(100.0);
    let phi = 0.2;
    // World x = 100; on edge 2 (from x = 30) d = 70 > g + r tan(phi) = 60.1 and < b2 = 85.
    let d = 100.0;
    let contact = |edge: usize| FirstContact {
        kind: ContactKind::JawEnd {
            edge,
            end: JawEnd::Minus,
        },
        travel: 0.0,
        point: Point::new(d, 0.0),
        jaw_offset: -p.half_width,
    };
    let blocked = push_geometry(&with_foot, &contact(2), tilted(phi), &p).unwrap();
    assert!(blocked.rotates_towards_alignment() && blocked.sticks());
    assert_eq!(
        blocked.obstruction(&with_foot, &contact(2), p.tolerance),
        Some(0)
    );
    assert!(matches!(
        blocked.check(&with_foot, &contact(2), &p),
        Err(PushFailure::Obstructed {
            edge: 2,
            by_edge: 0
        })
    ));
    let clear = push_geometry(&without, &contact(0), tilted(phi), &p).unwrap();
    assert_eq!(clear.obstruction(&without, &contact(0), p.tolerance), None);
}

#[test]
fn flush_jaws_on_parallel_edges_close() {
    // Condition 1, flush: jaw 2 lies flush on the top edge, straight opposite.
    let part = plate((100.0, 50.0));
    let p = params(40.0);
    let a = Approach {
        origin: Point::new(100.0, -5.0),
        direction: Vector::new(0.0, 1.0),
    };
    let e = explain(&part, &a, &p);
    assert_eq!(e.outcome.verdict, Verdict::ForceClosure);
    let closure = e.closure.unwrap();
    assert!((closure.opening - 100.0).abs() < 1e-9);
    assert!(
        closure
            .checks
            .iter()
            .any(|c| c.condition == 1 && c.passes())
    );
}

/// A part whose top edge, above the bottom edge `[0, 200]`, slopes by `slope` (rise over run).
fn sloped_top(slope: f64) -> Part {
    Part::new(
        pts(&[
            (0.0, 0.0),
            (200.0, 0.0),
            (200.0, 100.0 + 100.0 * slope),
            (0.0, 100.0 - 100.0 * slope),
        ]),
        Point::new(100.0, 50.0),
    )
}

#[test]
fn a_sloped_opposite_edge_closes_inside_the_friction_cone_only() {
    // Jaw 2 touches the sloped top edge with one end (condition 1). The edge
    // normal is atan(slope) off the closing direction: inside the cone for
    // slope 0.5 (26.6 deg < 35 deg), outside for slope 0.9 (42 deg).
    let p = params(40.0);
    let a = Approach {
        origin: Point::new(100.0, -5.0),
        direction: Vector::new(0.0, 1.0),
    };
    let inside = explain(&sloped_top(0.5), &a, &p);
    assert_eq!(inside.outcome.verdict, Verdict::ForceClosure);
    let check = inside.closure.unwrap().checks[0];
    assert_eq!(check.condition, 1);
    assert!((check.cone_angle - 0.5f64.atan()).abs() < 1e-9);
    assert_eq!(
        evaluate_one(&sloped_top(0.9), &a, &p).verdict,
        Verdict::NotClosed
    );
}

#[test]
fn a_convex_vertex_opposite_the_contact_section_closes() {
    // A roof-shaped top with its apex at x = 100: condition 2 when jaw 1 lies
    // under the apex. With jaw 1 over [150, 190] the roof slope (45 deg) is
    // outside the friction cone, and the apex is outside jaw 2's span anyway.
    let roof = Part::new(
        pts(&[
            (0.0, 0.0),
            (200.0, 0.0),
            (200.0, 60.0),
            (100.0, 160.0),
            (0.0, 60.0),
        ]),
        Point::new(100.0, 60.0),
    );
    let mut p = params(40.0);
    let under_apex = Approach {
        origin: Point::new(100.0, -5.0),
        direction: Vector::new(0.0, 1.0),
    };
    let e = explain(&roof, &under_apex, &p);
    assert_eq!(e.outcome.verdict, Verdict::ForceClosure);
    assert!(
        e.closure
            .unwrap()
            .checks
            .iter()
            .any(|c| c.condition == 2 && c.passes())
    );
    // Off to the side (Z4 relaxed so the push itself is accepted).
    p.require_stable_flush = false;
    let aside = Approach {
        origin: Point::new(170.0, -5.0),
        direction: Vector::new(0.0, 1.0),
    };
    assert_eq!(evaluate_one(&roof, &aside, &p).verdict, Verdict::NotClosed);
}

#[test]
fn a_vertex_outside_the_contact_section_does_not_close() {
    // Jaw 1 (width 60) overhangs the short bottom edge [0, 40] of a part whose
    // top apex lies over x = 50: the apex is inside jaw 2's span but opposite
    // empty space, not opposite the contact section [0, 40].
    let part = Part::new(
        pts(&[
            (0.0, 0.0),
            (40.0, 0.0),
            (80.0, 40.0),
            (50.0, 120.0),
            (-10.0, 40.0),
        ]),
        Point::new(30.0, 40.0),
    );
    let p = params(60.0);
    let a = Approach {
        origin: Point::new(30.0, -5.0),
        direction: Vector::new(0.0, 1.0),
    };
    let e = explain(&part, &a, &p);
    let push = e.push.as_ref().unwrap();
    assert!(push.contact_section.1 <= 40.0 + 1e-9);
    assert_eq!(e.outcome.verdict, Verdict::NotClosed);
}

#[test]
fn the_part_turns_towards_the_edge_on_the_centre_of_mass_side() {
    // A diagonal push on the corner vertex of the plate: the CoM right of the
    // push line turns the part clockwise onto the bottom edge, left of it
    // counter-clockwise onto the left edge.
    let p = params(40.0);
    let d = Vector::new(1.0, 1.0).normalize();
    let a = Approach {
        origin: Point::new(-10.0, -10.0),
        direction: d,
    };
    let right = evaluate_one(&plate((60.0, 30.0)), &a, &p);
    let left = evaluate_one(&plate((30.0, 60.0)), &a, &p);
    assert_eq!(right.aligned_edge, 0);
    assert_eq!(left.aligned_edge, 3);
}
