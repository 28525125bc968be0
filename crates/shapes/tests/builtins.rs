//! Checks on the embedded part library.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

use pushgrasp_shapes::{
    DEFAULT_SHAPE, ShapeFile, all_builtins, builtin, builtin_json, builtin_names,
};

type P = [f64; 2];

const BRACKETS: [&str; 10] = [
    "angle_plate",
    "forked_bracket",
    "hook_bracket",
    "l_bracket",
    "long_strip",
    "slotted_bracket",
    "t_bracket",
    "tabbed_bracket",
    "u_bracket",
    "z_bracket",
];

fn signed_area(v: &[P]) -> f64 {
    let n = v.len();
    (0..n)
        .map(|i| {
            let (a, b) = (v[i], v[(i + 1) % n]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum::<f64>()
        / 2.0
}

fn centroid(v: &[P]) -> P {
    let n = v.len();
    let a = signed_area(v);
    let (mut cx, mut cy) = (0.0, 0.0);
    for i in 0..n {
        let (p, q) = (v[i], v[(i + 1) % n]);
        let c = p[0] * q[1] - q[0] * p[1];
        cx += (p[0] + q[0]) * c;
        cy += (p[1] + q[1]) * c;
    }
    [cx / (6.0 * a), cy / (6.0 * a)]
}

fn dist(a: P, b: P) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

fn r_max(v: &[P]) -> f64 {
    let c = centroid(v);
    v.iter().map(|&p| dist(p, c)).fold(0.0, f64::max)
}

fn cross(o: P, a: P, b: P) -> f64 {
    (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
}

fn on_segment(p: P, a: P, b: P) -> bool {
    cross(a, b, p) == 0.0
        && p[0] >= a[0].min(b[0])
        && p[0] <= a[0].max(b[0])
        && p[1] >= a[1].min(b[1])
        && p[1] <= a[1].max(b[1])
}

/// Closed segments ab and cd share at least one point.
fn segments_intersect(a: P, b: P, c: P, d: P) -> bool {
    let (d1, d2) = (cross(c, d, a), cross(c, d, b));
    let (d3, d4) = (cross(a, b, c), cross(a, b, d));
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
        && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
    {
        return true;
    }
    on_segment(a, c, d) || on_segment(b, c, d) || on_segment(c, a, b) || on_segment(d, a, b)
}

/// O(n^2): no two non-adjacent edges touch, and adjacent edges only share their vertex.
fn is_simple(v: &[P]) -> bool {
    let n = v.len();
    for i in 0..n {
        for j in (i + 1)..n {
            let adjacent = j == i + 1 || (i == 0 && j == n - 1);
            let (a, b, c, d) = (v[i], v[(i + 1) % n], v[j], v[(j + 1) % n]);
            if adjacent {
                // Folding back onto the neighbour: collinear and overlapping.
                let (far_i, far_j) = if j == i + 1 { (a, d) } else { (b, c) };
                if on_segment(far_j, a, b) || on_segment(far_i, c, d) {
                    return false;
                }
            } else if segments_intersect(a, b, c, d) {
                return false;
            }
        }
    }
    true
}

fn point_in_polygon(p: P, v: &[P]) -> bool {
    let n = v.len();
    let mut inside = false;
    for i in 0..n {
        let (a, b) = (v[i], v[(i + 1) % n]);
        if (a[1] > p[1]) != (b[1] > p[1]) {
            let x = a[0] + (p[1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1]);
            if p[0] < x {
                inside = !inside;
            }
        }
    }
    inside
}

fn is_convex(v: &[P]) -> bool {
    let n = v.len();
    let s = signed_area(v).signum();
    (0..n).all(|i| cross(v[i], v[(i + 1) % n], v[(i + 2) % n]) * s > 0.0)
}

fn point_segment_distance(p: P, a: P, b: P) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let t = (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / (dx * dx + dy * dy)).clamp(0.0, 1.0);
    dist(p, [a[0] + t * dx, a[1] + t * dy])
}

fn segment_distance(a: P, b: P, c: P, d: P) -> f64 {
    if segments_intersect(a, b, c, d) {
        return 0.0;
    }
    point_segment_distance(a, c, d)
        .min(point_segment_distance(b, c, d))
        .min(point_segment_distance(c, a, b))
        .min(point_segment_distance(d, a, b))
}

fn all() -> Vec<ShapeFile> {
    let shapes = all_builtins();
    assert_eq!(shapes.len(), builtin_names().len(), "every built-in parses");
    shapes
}

#[test]
fn helpers_detect_bad_polygons() {
    let bowtie = [[0.0, 0.0], [10.0, 10.0], [10.0, 0.0], [0.0, 10.0]];
    assert!(!is_simple(&bowtie));
    let folded = [[0.0, 0.0], [10.0, 0.0], [5.0, 0.0], [5.0, 8.0]];
    assert!(!is_simple(&folded));
    let touching = [
        [0.0, 0.0],
        [20.0, 0.0],
        [20.0, 20.0],
        [10.0, 0.0],
        [0.0, 20.0],
    ];
    assert!(!is_simple(&touching));
    let square = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]];
    assert!(is_simple(&square) && is_convex(&square));
    assert!(point_in_polygon([5.0, 5.0], &square) && !point_in_polygon([15.0, 5.0], &square));
    let l = [
        [0.0, 0.0],
        [20.0, 0.0],
        [20.0, 5.0],
        [5.0, 5.0],
        [5.0, 20.0],
        [0.0, 20.0],
    ];
    assert!(is_simple(&l) && !is_convex(&l));
    assert!(point_in_polygon([2.0, 2.0], &l) && !point_in_polygon([15.0, 15.0], &l));
    assert!((r_max(&square) - 50f64.sqrt()).abs() < 1e-12);
}

#[test]
fn library_size_and_names() {
    let names = builtin_names();
    assert!(names.len() >= 14);
    assert!(names.is_sorted());
    let mut dedup = names.to_vec();
    dedup.dedup();
    assert_eq!(dedup.len(), names.len(), "names are unique");
    assert!(names.contains(&DEFAULT_SHAPE));
    for b in BRACKETS {
        assert!(names.contains(&b), "{b} is built in");
    }
    for s in ["rectangle", "trapezoid", "l_shape", "plug"] {
        assert!(names.contains(&s), "{s} is built in");
    }
    assert!(builtin("nope").is_none());
    assert!(builtin_json("nope").is_none());
}

#[test]
fn every_builtin_parses_with_metadata() {
    for name in builtin_names() {
        let json = builtin_json(name).expect("listed name has data");
        let shape = ShapeFile::from_json_str(json).expect("built-in parses");
        assert_eq!(&shape.name, name, "file name field matches its key");
        assert_eq!(shape.units, "px");
        assert!(!shape.description.is_empty(), "{name} has a description");
        assert!(
            !shape.description.contains('\n'),
            "{name}: one-line description"
        );
        assert_eq!(builtin(name).as_ref(), Some(&shape));
    }
}

#[test]
fn vertex_counts_by_class() {
    for s in all() {
        let n = s.vertices.len();
        match s.name.as_str() {
            "rectangle" | "trapezoid" => assert_eq!(n, 4, "{}", s.name),
            "l_shape" => assert_eq!(n, 6),
            "plug" => assert!((12..=40).contains(&n), "plug has {n}"),
            b if BRACKETS.contains(&b) => assert!((12..=40).contains(&n), "{b} has {n}"),
            other => panic!("unclassified built-in {other}"),
        }
    }
}

#[test]
fn geometry_is_sound() {
    for s in all() {
        let v = &s.vertices;
        let name = &s.name;
        assert!(v.iter().flatten().all(|c| c.is_finite()), "{name}: finite");
        let area = signed_area(v);
        assert!(
            area > 1000.0,
            "{name}: non-zero area, counter-clockwise ({area})"
        );
        let r = r_max(v);
        assert!((170.0..=230.0).contains(&r), "{name}: R_max {r}");
        assert!(is_simple(v), "{name}: simple");
        let n = v.len();
        for i in 0..n {
            let (a, b, c) = (v[i], v[(i + 1) % n], v[(i + 2) % n]);
            assert!(dist(a, b) >= 8.0, "{name}: edge {i} is {} long", dist(a, b));
            assert!(
                cross(a, b, c) != 0.0,
                "{name}: collinear vertices around {}",
                (i + 1) % n
            );
        }
        // No slivers: edges at least three apart along the outline keep a
        // distance well above the shape noise (sigma ~ 6 px).
        for i in 0..n {
            for j in 0..n {
                let gap = (j + n - i) % n;
                if (3..=n - 3).contains(&gap) {
                    let d = segment_distance(v[i], v[(i + 1) % n], v[j], v[(j + 1) % n]);
                    assert!(d >= 15.0, "{name}: edges {i} and {j} only {d} apart");
                }
            }
        }
    }
}

#[test]
fn brackets_are_non_convex_and_simple_parts_as_designed() {
    for s in all() {
        let convex = is_convex(&s.vertices);
        match s.name.as_str() {
            "rectangle" | "trapezoid" => assert!(convex, "{}", s.name),
            "l_shape" | "plug" => assert!(!convex, "{}", s.name),
            b => assert!(!convex, "{b} must be non-convex"),
        }
    }
}

#[test]
fn centers_of_mass_inside_and_some_off_centroid() {
    let mut off = 0;
    for s in all() {
        if let Some(c) = s.center_of_mass {
            assert!(c.iter().all(|x| x.is_finite()));
            assert!(point_in_polygon(c, &s.vertices), "{}: CoM inside", s.name);
            let shift = dist(c, centroid(&s.vertices));
            assert!(
                shift >= 5.0,
                "{}: given CoM differs from centroid ({shift})",
                s.name
            );
            off += 1;
        }
    }
    assert!(
        off >= 3,
        "at least three parts with an off-centroid CoM, got {off}"
    );
}

#[test]
fn long_strip_long_edges_mostly_outside_friction_cone() {
    // With mu = 0.7 a push on an edge stays in the inverse friction cone of
    // the centre of mass only within mu * r of the perpendicular foot.
    let s = builtin("long_strip").expect("built in");
    let v = &s.vertices;
    let c = centroid(v);
    let n = v.len();
    let mut longest = (0.0, 0.0); // (length, length inside the cone)
    for i in 0..n {
        let (a, b) = (v[i], v[(i + 1) % n]);
        let len = dist(a, b);
        let u = [(b[0] - a[0]) / len, (b[1] - a[1]) / len];
        let t = (c[0] - a[0]) * u[0] + (c[1] - a[1]) * u[1];
        let r = cross(a, b, c).abs() / len;
        let inside = ((t + 0.7 * r).min(len) - (t - 0.7 * r).max(0.0)).max(0.0);
        if len > longest.0 {
            longest = (len, inside);
        }
    }
    assert!(longest.0 > 120.0);
    assert!(longest.1 < 0.1 * longest.0, "longest edge {longest:?}");
}

#[test]
fn library_files_round_trip() {
    for s in all() {
        let text = s.to_json_pretty();
        assert_eq!(ShapeFile::from_json_str(&text).expect("reparse"), s);
    }
}
