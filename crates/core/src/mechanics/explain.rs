//! One configuration, every step kept: the debugging view of a verdict.

use super::closure::{EdgeFrame, FeatureCheck, close_jaw_two};
use super::contact::{Approach, ContactFailure, ContactKind, first_contact};
use super::part::{Part, ShapeValidity};
use super::push::{PushFailure, PushParams, push_geometry};
use super::{Outcome, Verdict, evaluate_one};
use crate::geometry::Point;

/// One zero-slip condition, evaluated on its own.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ConditionCheck {
    /// Short name (`Z1` .. `Z5`).
    pub id: &'static str,
    pub name: &'static str,
    pub passed: bool,
    /// The numbers behind it. Serialized as words without a length unit
    /// (the part's unit is not known here); [`ConditionDetail::describe`]
    /// gives the words with the unit.
    #[serde(serialize_with = "detail_without_unit")]
    pub detail: ConditionDetail,
}

/// The numbers behind one zero-slip condition (lengths in polygon units).
#[derive(Debug, Clone, PartialEq)]
pub enum ConditionDetail {
    /// Z1: the centre of mass's signed distance `r` from the aligned edge.
    ComSide { r: f64 },
    /// Z3 / Z2 when jaw 1 is flush at first contact (nothing turns).
    FlushAtContact { rotation: bool },
    /// Z3: `d` against `g + r tan(phi)`, `above` when it must exceed it.
    RotationBound { d: f64, bound: f64, above: bool },
    /// Z2: `d` against `b2 = g + mu r` (`upper`) or `b1 = g - mu r`.
    ConeBound { d: f64, bound: f64, upper: bool },
    /// Z4: the foot `g` against the contact section `S1`.
    StableFlush {
        g: f64,
        section: (f64, f64),
        required: bool,
    },
    /// Z5: the edge entering the swept sector, if any.
    Sweep { obstructed_by: Option<usize> },
}

impl ConditionDetail {
    /// The numbers in words, each length followed by `unit` (`px`, `mm`,
    /// ...; empty for none).
    pub fn describe(&self, unit: &str) -> String {
        let suffix = if unit.is_empty() {
            String::new()
        } else {
            format!(" {unit}")
        };
        let l = |x: f64| format!("{x:.3}{suffix}");
        match *self {
            ConditionDetail::ComSide { r } => format!("r = {}", l(r)),
            ConditionDetail::FlushAtContact { rotation: true } => {
                "flush at first contact: no rotation needed".to_string()
            }
            ConditionDetail::FlushAtContact { rotation: false } => {
                "flush at first contact: the push does not turn the part".to_string()
            }
            ConditionDetail::RotationBound { d, bound, above } => format!(
                "d = {} must be {} g + r tan(phi) = {}",
                l(d),
                if above { ">" } else { "<" },
                l(bound)
            ),
            ConditionDetail::ConeBound {
                d,
                bound,
                upper: true,
            } => format!("d = {} must be <= b2 = g + mu r = {}", l(d), l(bound)),
            ConditionDetail::ConeBound {
                d,
                bound,
                upper: false,
            } => format!("d = {} must be >= b1 = g - mu r = {}", l(d), l(bound)),
            ConditionDetail::StableFlush {
                g,
                section,
                required,
            } => format!(
                "g = {} in S1 = [{:.3}, {:.3}]{suffix}{}",
                l(g),
                section.0,
                section.1,
                if required { "" } else { " (not required)" }
            ),
            ConditionDetail::Sweep {
                obstructed_by: Some(by),
            } => format!("edge {by} enters the sector the jaw sweeps"),
            ConditionDetail::Sweep {
                obstructed_by: None,
            } => "the swept sector is clear".to_string(),
        }
    }
}

fn detail_without_unit<S: serde::Serializer>(
    detail: &ConditionDetail,
    serializer: S,
) -> Result<S::Ok, S::Error> {
    serializer.serialize_str(&detail.describe(""))
}

/// Jaw 1's first contact as explained.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ContactExplanation {
    pub kind: ContactKind,
    pub point: Point,
    pub travel: f64,
    pub jaw_offset: f64,
}

/// The push analysis as explained (edge frame numbers of Fig. 3).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PushExplanation {
    pub aligned_edge: usize,
    pub edge_length: f64,
    pub contact_angle_deg: f64,
    pub d: f64,
    pub g: f64,
    pub r: f64,
    pub b1: f64,
    pub b2: f64,
    pub rotation_bound: f64,
    pub jaw_span: (f64, f64),
    pub contact_section: (f64, f64),
    /// Z1 to Z5, each evaluated even after an earlier one failed.
    pub conditions: Vec<ConditionCheck>,
    /// The edge blocking the turning jaw (Z5), if any.
    pub obstructed_by: Option<usize>,
    /// Jaw 1 once flush, in world coordinates.
    pub jaw_one_flush: (Point, Point),
}

/// Jaw 2 as explained.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ClosureExplanation {
    /// Distance between the jaws when jaw 2 touches.
    pub opening: f64,
    /// Jaw 2 at contact, in world coordinates.
    pub jaw_two: (Point, Point),
    pub checks: Vec<FeatureCheck>,
    /// World coordinates of each checked feature's contact (middle for flush edges).
    pub contact_points: Vec<Point>,
}

/// Everything about one (approach, shape) evaluation.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Explanation {
    pub approach_origin: Point,
    pub approach_direction: crate::geometry::Vector,
    pub gripper_width: f64,
    pub friction: f64,
    pub shape: ShapeValidity,
    pub center_of_mass: Point,
    pub first_contact: Result<ContactExplanation, ContactFailure>,
    pub push: Option<PushExplanation>,
    pub push_failure: Option<PushFailure>,
    pub closure: Option<ClosureExplanation>,
    pub outcome: Outcome,
    pub reason: String,
}

/// Evaluates one approach on one shape and keeps every intermediate result.
///
/// The verdict is, by construction and by test, the one the planner's fast
/// path gives for the same configuration.
pub fn explain(part: &Part, approach: &Approach, params: &PushParams) -> Explanation {
    let outcome = evaluate_one(part, approach, params);
    let mut explanation = Explanation {
        approach_origin: approach.origin,
        approach_direction: approach.direction,
        gripper_width: 2.0 * params.half_width,
        friction: params.friction,
        shape: part.validity(),
        center_of_mass: part.center_of_mass(),
        first_contact: Err(ContactFailure::Missed),
        push: None,
        push_failure: None,
        closure: None,
        outcome,
        reason: outcome.verdict.describe().to_string(),
    };
    let contact = match first_contact(part, approach, params.half_width, params.tolerance) {
        Ok(c) => c,
        Err(f) => {
            explanation.first_contact = Err(f);
            return explanation;
        }
    };
    explanation.first_contact = Ok(ContactExplanation {
        kind: contact.kind,
        point: contact.point,
        travel: contact.travel,
        jaw_offset: contact.jaw_offset,
    });
    let geometry = match push_geometry(part, &contact, approach.direction, params) {
        Ok(g) => g,
        Err(f) => {
            explanation.push_failure = Some(f);
            return explanation;
        }
    };
    explanation.push_failure = geometry.check(part, &contact, params).err();
    let phi = geometry.contact_angle;
    let obstructed_by = geometry.obstruction(part, &contact, params.tolerance);
    let e = part.edges()[geometry.edge];
    let to_world = |x: f64| e.start + e.tangent * x;
    let conditions = vec![
        ConditionCheck {
            id: "Z1",
            name: "centre of mass on the interior side of the aligned edge",
            passed: geometry.com_inside(),
            detail: ConditionDetail::ComSide { r: geometry.r },
        },
        ConditionCheck {
            id: "Z3",
            name: "rotates towards alignment",
            passed: geometry.rotates_towards_alignment(),
            detail: if phi == 0.0 {
                ConditionDetail::FlushAtContact { rotation: true }
            } else {
                ConditionDetail::RotationBound {
                    d: geometry.d,
                    bound: geometry.rotation_bound,
                    above: phi > 0.0,
                }
            },
        },
        ConditionCheck {
            id: "Z2",
            name: "no slip (inside the inverse friction cone)",
            passed: geometry.sticks(),
            detail: if phi == 0.0 {
                ConditionDetail::FlushAtContact { rotation: false }
            } else if phi > 0.0 {
                ConditionDetail::ConeBound {
                    d: geometry.d,
                    bound: geometry.b2,
                    upper: true,
                }
            } else {
                ConditionDetail::ConeBound {
                    d: geometry.d,
                    bound: geometry.b1,
                    upper: false,
                }
            },
        },
        ConditionCheck {
            id: "Z4",
            name: "stable flush push (centre of mass over the contact section)",
            passed: geometry.stable_flush() || !params.require_stable_flush,
            detail: ConditionDetail::StableFlush {
                g: geometry.g,
                section: geometry.contact_section,
                required: params.require_stable_flush,
            },
        },
        ConditionCheck {
            id: "Z5",
            name: "jaw unobstructed while turning",
            passed: obstructed_by.is_none(),
            detail: ConditionDetail::Sweep { obstructed_by },
        },
    ];
    explanation.push = Some(PushExplanation {
        aligned_edge: geometry.edge,
        edge_length: geometry.edge_length,
        contact_angle_deg: phi.to_degrees(),
        d: geometry.d,
        g: geometry.g,
        r: geometry.r,
        b1: geometry.b1,
        b2: geometry.b2,
        rotation_bound: geometry.rotation_bound,
        jaw_span: geometry.jaw_span,
        contact_section: geometry.contact_section,
        conditions,
        obstructed_by,
        jaw_one_flush: (to_world(geometry.jaw_span.0), to_world(geometry.jaw_span.1)),
    });
    if explanation.push_failure.is_some() {
        return explanation;
    }
    let frame = EdgeFrame::new(part, geometry.edge);
    let jaw_two = close_jaw_two(&frame, part, &geometry, params.friction, params.tolerance);
    let contact_points = jaw_two
        .checks
        .iter()
        .map(|c| {
            let x = match c.feature {
                super::closure::JawTwoFeature::Vertex { x, .. }
                | super::closure::JawTwoFeature::JawEnd { x, .. } => x,
                super::closure::JawTwoFeature::Flush { lo, hi, .. } => 0.5 * (lo + hi),
            };
            frame.to_world(x, jaw_two.height)
        })
        .collect();
    explanation.closure = Some(ClosureExplanation {
        opening: jaw_two.height,
        jaw_two: (
            frame.to_world(geometry.jaw_span.0, jaw_two.height),
            frame.to_world(geometry.jaw_span.1, jaw_two.height),
        ),
        checks: jaw_two.checks,
        contact_points,
    });
    debug_assert_eq!(
        explanation.outcome.verdict == Verdict::ForceClosure,
        explanation.push_failure.is_none() && jaw_two_ok(&explanation)
    );
    explanation
}

fn jaw_two_ok(e: &Explanation) -> bool {
    e.closure
        .as_ref()
        .is_some_and(|c| c.opening > 0.0 && c.checks.iter().any(FeatureCheck::passes))
}
