//! Grasp mechanics on one shape: jaw 1's first contact, the zero-slip push,
//! grouping by aligned edge, and jaw 2's force closure.
//!
//! [`evaluate_shape`] is the planner's inner loop: it evaluates every
//! candidate grasp on one (perturbed) shape. [`evaluate_reference`] does the
//! same one configuration at a time, without any sharing, and exists to check
//! the fast path. [`explain`] evaluates one configuration and keeps every
//! intermediate number.

pub mod closure;
pub mod contact;
pub mod explain;
pub mod index;
pub mod part;
pub mod push;

use crate::candidates::CandidateSet;
use closure::{
    ClosureFailure, ClosureScratch, EdgeFrame, close_jaw_two, closure_verdict,
    closure_verdict_frameless, closure_verdict_indexed,
};
use contact::{
    Approach, ContactFailure, FirstContact, first_contact, first_contact_indexed,
    first_contact_ordered, first_contact_scan,
};
use part::Part;
use push::{PushFailure, PushGeometry, PushParams, edge_angle, push_geometry, push_geometry_with};

/// The outcome of one (grasp, shape) evaluation: success or the first reason
/// it failed. The numeric codes are stable (they are logged).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
#[repr(u8)]
pub enum Verdict {
    /// Zero-slip push and force closure.
    ForceClosure = 0,
    /// Jaw 1 misses the part.
    Missed = 1,
    /// Jaw 1 touches several features at once (degenerate).
    AmbiguousContact = 2,
    /// The centre of mass is on the push line (degenerate).
    CenterOfMassOnPushLine = 3,
    /// No edge at the contact vertex turns flush.
    NoAligningEdge = 4,
    /// Z1 failed.
    CenterOfMassBehindEdge = 5,
    /// Z3 failed.
    RotatesAway = 6,
    /// Z2 failed.
    Slips = 7,
    /// Z4 failed.
    UnstableFlush = 8,
    /// Z5 failed.
    Obstructed = 9,
    /// Jaw 2 finds nothing between the jaws (degenerate).
    NothingBetweenJaws = 10,
    /// Neither force-closure condition holds.
    NotClosed = 11,
    /// The shape itself was rejected (invalid perturbation under the reject policy).
    InvalidShape = 12,
}

impl Verdict {
    /// All verdicts, in code order.
    pub const ALL: [Verdict; 13] = [
        Verdict::ForceClosure,
        Verdict::Missed,
        Verdict::AmbiguousContact,
        Verdict::CenterOfMassOnPushLine,
        Verdict::NoAligningEdge,
        Verdict::CenterOfMassBehindEdge,
        Verdict::RotatesAway,
        Verdict::Slips,
        Verdict::UnstableFlush,
        Verdict::Obstructed,
        Verdict::NothingBetweenJaws,
        Verdict::NotClosed,
        Verdict::InvalidShape,
    ];

    /// The stable numeric code.
    pub fn code(self) -> u8 {
        self as u8
    }

    /// The verdict with numeric code `code`, if any.
    pub fn from_code(code: u8) -> Option<Verdict> {
        Verdict::ALL.get(code as usize).copied()
    }

    /// Whether this is a success.
    pub fn is_success(self) -> bool {
        self == Verdict::ForceClosure
    }

    /// A short human-readable reason.
    pub fn describe(self) -> &'static str {
        match self {
            Verdict::ForceClosure => "zero-slip push and force closure",
            Verdict::Missed => "jaw 1 misses the part",
            Verdict::AmbiguousContact => "jaw 1 touches several features at once",
            Verdict::CenterOfMassOnPushLine => "centre of mass on the push line",
            Verdict::NoAligningEdge => "no edge at the contact vertex turns flush",
            Verdict::CenterOfMassBehindEdge => "centre of mass behind the aligning edge (Z1)",
            Verdict::RotatesAway => "the part turns away from alignment (Z3)",
            Verdict::Slips => "contact outside the inverse friction cone: slips (Z2)",
            Verdict::UnstableFlush => "centre of mass not over the final contact section (Z4)",
            Verdict::Obstructed => "the turning jaw is obstructed (Z5)",
            Verdict::NothingBetweenJaws => "nothing between the jaws",
            Verdict::NotClosed => "no force-closure condition holds for jaw 2",
            Verdict::InvalidShape => "invalid (self-intersecting) shape rejected",
        }
    }
}

impl From<ContactFailure> for Verdict {
    fn from(f: ContactFailure) -> Verdict {
        match f {
            ContactFailure::Missed => Verdict::Missed,
            ContactFailure::Ambiguous { .. } => Verdict::AmbiguousContact,
        }
    }
}

impl From<PushFailure> for Verdict {
    fn from(f: PushFailure) -> Verdict {
        match f {
            PushFailure::CenterOfMassOnPushLine => Verdict::CenterOfMassOnPushLine,
            PushFailure::NoAligningEdge => Verdict::NoAligningEdge,
            PushFailure::CenterOfMassBehindEdge { .. } => Verdict::CenterOfMassBehindEdge,
            PushFailure::RotatesAway { .. } => Verdict::RotatesAway,
            PushFailure::Slips { .. } => Verdict::Slips,
            PushFailure::UnstableFlush { .. } => Verdict::UnstableFlush,
            PushFailure::Obstructed { .. } => Verdict::Obstructed,
        }
    }
}

impl From<ClosureFailure> for Verdict {
    fn from(f: ClosureFailure) -> Verdict {
        match f {
            ClosureFailure::NothingBetweenJaws => Verdict::NothingBetweenJaws,
            ClosureFailure::NotClosed => Verdict::NotClosed,
        }
    }
}

/// No aligned edge (the push never reached alignment).
pub const NO_EDGE: u16 = u16::MAX;

/// The [`Outcome::aligned_edge`] code of edge `edge`: the edge itself, with
/// edges from `NO_EDGE - 1` up (outlines of 65,535 vertices or more) all
/// recorded as `NO_EDGE - 1`, so that no edge reads as "none".
#[inline]
pub fn edge_code(edge: usize) -> u16 {
    edge.min(usize::from(NO_EDGE - 1)) as u16
}

/// The result of one (grasp, shape) evaluation, small enough to log for every pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct Outcome {
    pub verdict: Verdict,
    /// The edge jaw 1 ended flush on, or [`NO_EDGE`].
    pub aligned_edge: u16,
}

impl Outcome {
    /// A failure before any edge was aligned.
    pub fn failed(verdict: Verdict) -> Outcome {
        Outcome {
            verdict,
            aligned_edge: NO_EDGE,
        }
    }
}

/// Reusable buffers for [`evaluate_shape`] (one per thread).
#[derive(Debug, Default)]
pub struct Scratch {
    /// The part's vertices projected on the group's direction `u` and lateral axis `l`.
    s: Vec<f64>,
    lat: Vec<f64>,
    /// Edges by ascending `min(s[i], s[i + 1])`. For a part with an edge
    /// index, which needs no order, the edges whose angle was cached for the
    /// current group instead (so only those are reset).
    order: Vec<(f64, u32)>,
    seen: Vec<(f64, contact::Feature)>,
    /// Per edge, its angle to the group's direction and the tangent (NaN: not yet computed).
    angles: Vec<(f64, f64)>,
    /// Zero-slip pushes waiting for jaw 2: (aligned edge, candidate, slot in `geometries`).
    pending: Vec<(u32, u32, u32)>,
    geometries: Vec<PushGeometry>,
    frame: Option<EdgeFrame>,
    closure: ClosureScratch,
    /// The last shape evaluated, whose buffers the next one reuses (boxed:
    /// a stage keeps its scratch inline).
    pub(crate) part: Option<Box<Part>>,
}

/// Evaluates every candidate of `candidates` on `part`, writing one outcome
/// per candidate (in candidate order) into `out`.
///
/// Candidates that share an approach direction share one projection of the
/// part, its edge order along the direction and each edge's angle to it;
/// configurations that align the same edge share one [`EdgeFrame`]. The
/// verdicts are exactly those of [`evaluate_reference`] (property-tested).
pub fn evaluate_shape(
    candidates: &CandidateSet,
    part: &Part,
    params: &PushParams,
    scratch: &mut Scratch,
    out: &mut [Outcome],
) {
    let Scratch {
        s,
        lat,
        order,
        seen,
        angles,
        pending,
        geometries,
        frame,
        closure,
        part: _,
    } = scratch;
    pending.clear();
    geometries.clear();
    let n = part.len();
    if let Some(index) = part.index() {
        // Dense outline: no per-group projection of every vertex; each
        // candidate searches the edge hierarchy instead.
        angles.clear();
        angles.resize(n, (f64::NAN, f64::NAN));
        let touched = order;
        touched.clear();
        let extent = index.extent() * (1.0 + 1e-9);
        for group in candidates.direction_groups() {
            let (u, l) = (group.direction, crate::geometry::perp(group.direction));
            for &index_in_set in &group.members {
                let candidate = &candidates.grasps()[index_in_set];
                let (approach, s0, lat0) = approach_of(candidate, u, l);
                // As below, with a bound of every projection's magnitude.
                let margin = 1e-12 * (extent + s0.abs());
                match first_contact_indexed(
                    part,
                    index,
                    &approach,
                    l,
                    s0,
                    lat0,
                    params.half_width,
                    params.tolerance,
                    margin,
                    seen,
                ) {
                    Ok(contact) => settle_push(
                        part,
                        &contact,
                        u,
                        params,
                        index_in_set,
                        |edge| {
                            let cached = &mut angles[edge];
                            if cached.0.is_nan() {
                                *cached = edge_angle(part, edge, u);
                                touched.push((f64::NAN, edge as u32));
                            }
                            *cached
                        },
                        pending,
                        geometries,
                        out,
                    ),
                    Err(f) => out[index_in_set] = Outcome::failed(f.into()),
                }
            }
            for &(_, edge) in touched.iter() {
                angles[edge as usize] = (f64::NAN, f64::NAN);
            }
            touched.clear();
        }
    } else {
        for group in candidates.direction_groups() {
            let (u, l) = (group.direction, crate::geometry::perp(group.direction));
            if let [index] = group.members[..] {
                // Alone in its direction (the usual case in an adaptive
                // round's subset): nothing to share, so no projections to
                // store and no edge order to sort.
                let candidate = &candidates.grasps()[index];
                let (approach, s0, lat0) = approach_of(candidate, u, l);
                match first_contact_scan(
                    part,
                    &approach,
                    l,
                    s0,
                    lat0,
                    params.half_width,
                    params.tolerance,
                    seen,
                ) {
                    Ok(contact) => settle_push(
                        part,
                        &contact,
                        u,
                        params,
                        index,
                        |edge| edge_angle(part, edge, u),
                        pending,
                        geometries,
                        out,
                    ),
                    Err(f) => out[index] = Outcome::failed(f.into()),
                }
                continue;
            }
            s.clear();
            lat.clear();
            for v in part.vertices() {
                s.push(v.coords.dot(&u));
                lat.push(v.coords.dot(&l));
            }
            // Consecutive groups are neighbouring angles on one edge, so the last
            // group's order is nearly right: refresh the keys and insertion-sort.
            // Ties may come in any order: the search only relies on the keys ascending.
            if order.len() != n {
                order.clear();
                order.extend((0..n as u32).map(|i| (0.0, i)));
            }
            for entry in order.iter_mut() {
                let i = entry.1 as usize;
                let j = if i + 1 == n { 0 } else { i + 1 };
                entry.0 = s[i].min(s[j]);
            }
            insertion_sort_by_key(order);
            let s_scale = s.iter().fold(0.0f64, |m, x| m.max(x.abs()));
            angles.clear();
            angles.resize(n, (f64::NAN, f64::NAN));
            for &index in &group.members {
                let candidate = &candidates.grasps()[index];
                let (approach, s0, lat0) = approach_of(candidate, u, l);
                // A crossing's travel is within a few units in the last place of
                // its end points' travels; this allowance is far larger.
                let margin = 1e-12 * (s_scale + s0.abs());
                let contact = match first_contact_ordered(
                    part,
                    &approach,
                    s,
                    lat,
                    order,
                    s0,
                    lat0,
                    params.half_width,
                    params.tolerance,
                    margin,
                    seen,
                ) {
                    Ok(c) => c,
                    Err(f) => {
                        out[index] = Outcome::failed(f.into());
                        continue;
                    }
                };
                settle_push(
                    part,
                    &contact,
                    u,
                    params,
                    index,
                    |edge| {
                        let cached = &mut angles[edge];
                        if cached.0.is_nan() {
                            *cached = edge_angle(part, edge, u);
                        }
                        *cached
                    },
                    pending,
                    geometries,
                    out,
                );
            }
        }
    }
    // Similar configurations: every zero-slip push that aligns the same edge.
    pending.sort_unstable();
    for same_edge in pending.chunk_by(|a, b| a.0 == b.0) {
        let edge = same_edge[0].0 as usize;
        // Without an edge frame: through the part's edge index, or, for a few
        // verdicts only, by scanning the part's edges directly.
        let index = part.index();
        if index.is_some() || same_edge.len() <= closure::FRAMELESS_UP_TO_VERDICTS {
            for &(edge, candidate, slot) in same_edge {
                let (push, edge_at) = (&geometries[slot as usize], edge as usize);
                let (friction, tolerance) = (params.friction, params.tolerance);
                let verdict = match index {
                    Some(index) => closure_verdict_indexed(
                        index, part, edge_at, push, friction, tolerance, closure,
                    ),
                    None => {
                        closure_verdict_frameless(part, edge_at, push, friction, tolerance, closure)
                    }
                };
                out[candidate as usize] = closed(edge, verdict);
            }
            continue;
        }
        let frame = match frame {
            Some(f) => {
                f.rebuild(part, edge);
                f
            }
            None => frame.insert(EdgeFrame::new(part, edge)),
        };
        closure.prepare(frame);
        for &(edge, index, slot) in same_edge {
            let verdict = closure_verdict(
                frame,
                part,
                &geometries[slot as usize],
                params.friction,
                params.tolerance,
                closure,
            );
            out[index as usize] = closed(edge, verdict);
        }
    }
}

/// The outcome of a zero-slip push that aligned `edge`, given jaw 2's verdict.
#[inline]
fn closed(edge: u32, verdict: Result<(), ClosureFailure>) -> Outcome {
    Outcome {
        verdict: match verdict {
            Ok(()) => Verdict::ForceClosure,
            Err(f) => f.into(),
        },
        aligned_edge: edge_code(edge as usize),
    }
}

/// The approach of `candidate` along `u`, with its offsets along `u` and `l`
/// (the direction's lateral axis), computed as the group projections are.
#[inline(always)]
fn approach_of(
    candidate: &crate::candidates::CandidateGrasp,
    u: crate::geometry::Vector,
    l: crate::geometry::Vector,
) -> (Approach, f64, f64) {
    let approach = Approach {
        origin: candidate.point,
        direction: u,
    };
    (
        approach,
        candidate.point.coords.dot(&u),
        candidate.point.coords.dot(&l),
    )
}

/// The push for a first contact: Z1-Z5, then either a failure in `out` or a
/// zero-slip push waiting in `pending` for jaw 2. `angle` supplies each edge's
/// angle to the direction (exactly [`edge_angle`]).
#[allow(clippy::too_many_arguments)]
#[inline]
fn settle_push(
    part: &Part,
    contact: &FirstContact,
    u: crate::geometry::Vector,
    params: &PushParams,
    index: usize,
    angle: impl FnMut(usize) -> (f64, f64),
    pending: &mut Vec<(u32, u32, u32)>,
    geometries: &mut Vec<PushGeometry>,
    out: &mut [Outcome],
) {
    match push_geometry_with(part, contact, u, params, angle) {
        Ok(geometry) => match geometry.check(part, contact, params) {
            Ok(()) => {
                pending.push((geometry.edge as u32, index as u32, geometries.len() as u32));
                geometries.push(geometry);
            }
            Err(f) => {
                out[index] = Outcome {
                    verdict: f.into(),
                    aligned_edge: edge_code(geometry.edge),
                }
            }
        },
        Err(f) => out[index] = Outcome::failed(f.into()),
    }
}

/// Sorts `(key, edge)` pairs by ascending key (total order); fast on nearly sorted input.
fn insertion_sort_by_key(items: &mut [(f64, u32)]) {
    for i in 1..items.len() {
        let item = items[i];
        let mut j = i;
        while j > 0 && items[j - 1].0.total_cmp(&item.0).is_gt() {
            items[j] = items[j - 1];
            j -= 1;
        }
        items[j] = item;
    }
}

/// The reference evaluation: each candidate on its own, nothing shared.
///
/// Same verdicts as [`evaluate_shape`] (property-tested); slower.
pub fn evaluate_reference(
    candidates: &CandidateSet,
    part: &Part,
    params: &PushParams,
) -> Vec<Outcome> {
    candidates
        .grasps()
        .iter()
        .map(|candidate| {
            evaluate_one(
                part,
                &Approach {
                    origin: candidate.point,
                    direction: candidate.direction,
                },
                params,
            )
        })
        .collect()
}

/// Evaluates one jaw-1 approach on one shape.
pub fn evaluate_one(part: &Part, approach: &Approach, params: &PushParams) -> Outcome {
    let contact = match first_contact(part, approach, params.half_width, params.tolerance) {
        Ok(c) => c,
        Err(f) => return Outcome::failed(f.into()),
    };
    let geometry = match push_geometry(part, &contact, approach.direction, params) {
        Ok(g) => g,
        Err(f) => return Outcome::failed(f.into()),
    };
    let aligned_edge = edge_code(geometry.edge);
    if let Err(f) = geometry.check(part, &contact, params) {
        return Outcome {
            verdict: f.into(),
            aligned_edge,
        };
    }
    let frame = EdgeFrame::new(part, geometry.edge);
    let verdict = match close_jaw_two(&frame, part, &geometry, params.friction, params.tolerance)
        .verdict(params.tolerance)
    {
        Ok(_) => Verdict::ForceClosure,
        Err(f) => f.into(),
    };
    Outcome {
        verdict,
        aligned_edge,
    }
}
