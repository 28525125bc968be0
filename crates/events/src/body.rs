//! The event bodies, one type per schema.

use pushgrasp_core::mechanics::part::ShapeValidity;
use pushgrasp_core::mechanics::{NO_EDGE, Outcome, Verdict};
use pushgrasp_core::{
    CandidateGrasp, CandidateSet, ModelError, Perturbation, PlanParams, PlanReport, Point,
    Uncertainty,
};
use serde::{Deserialize, Serialize};

/// Identity of a run, written first by every stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RunInfo {
    pub run_id: String,
    pub pushgrasp_version: String,
    /// Git commit of the build (`unknown` outside a checkout).
    pub git_commit: String,
    pub command_line: Vec<String>,
    /// `in-process` or `multi-process`.
    pub mode: String,
    pub workers: u32,
    pub seed: u64,
    pub params: PlanParams,
    /// Wall clock at start, nanoseconds since the Unix epoch.
    pub started_unix_ns: u64,
    /// Perturbations per work lease (the perturb stage's setting).
    pub batch_size: u64,
    /// Lease timeout of the perturb stage, in milliseconds.
    pub lease_timeout_ms: u64,
    /// The aggregate stage emits progress every this many perturbations (0: about 1%).
    pub progress_every: u64,
    /// Work requests each worker keeps open: with 2 a worker asks for its next lease
    /// while it evaluates one, so it never waits for a round trip to the perturb stage.
    /// Recordings made before the field existed lack it and were made with 1.
    #[serde(default = "RunInfo::one_lease")]
    #[schemars(default = "RunInfo::one_lease")]
    pub leases_per_worker: u32,
    /// Revision of the stages' protocol the run was made with, so that replay runs the
    /// perturb stage as it ran then. 1 (recordings that lack the field): an adaptive round
    /// goes out in leases of at most `batch_size`, and batches carry no validity. 2: one
    /// lease per worker and round, and each batch carries its perturbations' validity.
    /// 3: as 2, and the stages receiving the object model or the plan result log a
    /// reference to the copy its sender logged (`pushgrasp.MessageRef`). 4: as 3, and the
    /// aggregator logs the evaluation results it receives by reference as well.
    #[serde(default = "RunInfo::first_protocol")]
    #[schemars(default = "RunInfo::first_protocol")]
    pub protocol: u32,
    /// Whether each worker draws the perturbations of its leases itself (a perturbation
    /// is a pure function of the seed and `k`): batches then carry only their `k` range
    /// and grasp subset, no perturbations and no validity, and the perturb stage draws
    /// nothing. Recordings made before the field existed lack it: there the perturb stage
    /// drew every perturbation and sent it in its batch.
    #[serde(default)]
    pub workers_draw: bool,
}

impl RunInfo {
    /// What a run recorded before `leases_per_worker` existed did: one request at a time.
    pub const fn one_lease() -> u32 {
        1
    }

    /// The protocol of recordings made before `protocol` existed.
    pub const fn first_protocol() -> u32 {
        1
    }

    /// The protocol new runs use.
    pub const CURRENT_PROTOCOL: u32 = 4;
}

/// The part to plan for, as given by the user.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ShapeInput {
    pub name: String,
    pub units: String,
    pub vertices: Vec<[f64; 2]>,
    pub center_of_mass: Option<[f64; 2]>,
}

/// A planning request: the contour stage's input.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PlanRequest {
    /// The part: its name and units always; its outline unless `image` is given.
    pub shape: ShapeInput,
    /// A photo of the part for the contour stage to trace (then `shape.vertices` is unused).
    pub image: Option<ImageInput>,
    pub params: PlanParams,
}

/// A photo of the part on a plain surface, and how to trace it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ImageInput {
    /// The image file as given (PNG or JPEG). A CBOR byte string; base64 in JSON.
    #[serde(with = "serde_bytes")]
    #[schemars(with = "String", extend("contentEncoding" = "base64"))]
    pub bytes: Vec<u8>,
    /// Fixed grey-level threshold; `None` for Otsu's automatic one.
    pub threshold: Option<u8>,
    /// `auto`, `dark_on_light` or `light_on_dark`.
    pub polarity: String,
    /// `unique` (several similar parts are an error) or `largest`.
    pub pick: String,
    /// Millimetres per pixel, if results are to be in millimetres.
    pub scale: Option<f64>,
    /// `d_I` for the traced outline (fraction of `R_max`).
    pub input_filter: f64,
    /// Blobs smaller than this fraction of the largest are removed.
    pub min_blob_fraction: f64,
}

/// The prepared object model: `S_I`, `S_0`, `S_C`, the candidates and every
/// resolved parameter. Workers evaluate against it without recomputing anything.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ObjectModel {
    /// A digest of the model's content; work items and results refer to it.
    pub model_id: String,
    pub shape_name: String,
    pub units: String,
    pub params: PlanParams,
    pub input: Vec<[f64; 2]>,
    pub nominal: Vec<[f64; 2]>,
    pub coarse: Vec<[f64; 2]>,
    pub center_of_mass: [f64; 2],
    pub candidates: CandidateTable,
    pub contact_points: u64,
    pub occluded: u64,
    pub uncertainty: Uncertainty,
    pub gripper_width: f64,
}

/// The candidate grasps, column by column (index `i` of every array is grasp `i`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CandidateTable {
    /// Nominal contact point on `S_0`.
    pub points: Vec<[f64; 2]>,
    /// The `S_0` edge holding the point.
    pub edges: Vec<u32>,
    /// Index of the nominal contact point.
    pub contact_indices: Vec<u32>,
    /// Index into the approach-angle set.
    pub angle_indices: Vec<u32>,
    /// Approach angle in radians, counter-clockwise from the inward normal.
    pub approach_angles: Vec<f64>,
    /// Unit approach direction.
    pub directions: Vec<[f64; 2]>,
}

impl CandidateTable {
    pub fn from_grasps(grasps: &[CandidateGrasp]) -> CandidateTable {
        CandidateTable {
            points: grasps.iter().map(|g| xy(&g.point)).collect(),
            edges: grasps.iter().map(|g| g.edge as u32).collect(),
            contact_indices: grasps.iter().map(|g| g.contact_index as u32).collect(),
            angle_indices: grasps.iter().map(|g| g.angle_index as u32).collect(),
            approach_angles: grasps.iter().map(|g| g.approach_angle).collect(),
            directions: grasps
                .iter()
                .map(|g| [g.direction.x, g.direction.y])
                .collect(),
        }
    }

    /// Number of candidates (the shortest column, should they disagree).
    pub fn len(&self) -> usize {
        [
            self.points.len(),
            self.edges.len(),
            self.contact_indices.len(),
            self.angle_indices.len(),
            self.approach_angles.len(),
            self.directions.len(),
        ]
        .into_iter()
        .min()
        .unwrap_or(0)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The grasps, in index order.
    pub fn grasps(&self) -> Vec<CandidateGrasp> {
        (0..self.len())
            .map(|i| CandidateGrasp {
                index: i,
                point: Point::new(self.points[i][0], self.points[i][1]),
                edge: self.edges[i] as usize,
                contact_index: self.contact_indices[i] as usize,
                angle_index: self.angle_indices[i] as usize,
                approach_angle: self.approach_angles[i],
                direction: pushgrasp_core::Vector::new(
                    self.directions[i][0],
                    self.directions[i][1],
                ),
            })
            .collect()
    }
}

fn xy(p: &Point) -> [f64; 2] {
    [p.x, p.y]
}

fn points(v: &[[f64; 2]]) -> Vec<Point> {
    v.iter().map(|&[x, y]| Point::new(x, y)).collect()
}

impl ObjectModel {
    /// The event for a model built by the planner.
    pub fn from_model(
        model: &pushgrasp_core::ObjectModel,
        shape_name: &str,
        units: &str,
    ) -> ObjectModel {
        let mut event = ObjectModel {
            model_id: String::new(),
            shape_name: shape_name.to_string(),
            units: units.to_string(),
            params: model.params.clone(),
            input: model.input.vertices().iter().map(xy).collect(),
            nominal: model.nominal.vertices().iter().map(xy).collect(),
            coarse: model.coarse.vertices().iter().map(xy).collect(),
            center_of_mass: xy(&model.center_of_mass),
            candidates: CandidateTable::from_grasps(model.candidates.grasps()),
            contact_points: model.candidates.contact_points() as u64,
            occluded: model.candidates.occluded() as u64,
            uncertainty: model.uncertainty,
            gripper_width: model.gripper_width,
        };
        event.model_id = event.digest();
        event
    }

    /// FNV-1a digest of the content (everything but the id itself): of its
    /// CBOR encoding with an empty `model_id`.
    pub fn digest(&self) -> String {
        // A model made by `from_model` has no id yet: its own bytes are the content's.
        let blanked;
        let content = if self.model_id.is_empty() {
            self
        } else {
            blanked = ObjectModel {
                model_id: String::new(),
                ..self.clone()
            };
            &blanked
        };
        let Some(bytes) = crate::encode_value(content) else {
            return "unhashable".to_string();
        };
        let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
        for b in bytes {
            hash ^= u64::from(b);
            hash = hash.wrapping_mul(0x0100_0000_01b3);
        }
        format!("{hash:016x}")
    }

    /// The planner's model, reassembled and validated.
    pub fn to_model(&self) -> Result<pushgrasp_core::ObjectModel, ModelError> {
        pushgrasp_core::ObjectModel::from_parts(
            self.params.clone(),
            &points(&self.input),
            &points(&self.nominal),
            &points(&self.coarse),
            Point::new(self.center_of_mass[0], self.center_of_mass[1]),
            CandidateSet::from_parts(
                self.candidates.grasps(),
                self.contact_points as usize,
                self.occluded as usize,
            ),
            self.uncertainty,
            self.gripper_width,
        )
    }
}

/// A worker asks the perturb stage for work, reporting the leases it finished.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct WorkRequest {
    pub worker: u32,
    pub finished: Vec<u64>,
}

/// A lease of work: perturbations `k_start..k_end`, sampled by the perturb stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PerturbationBatch {
    pub lease: u64,
    /// 0 for the first issue, incremented on every requeue.
    pub attempt: u32,
    pub worker: u32,
    pub model_id: String,
    pub k_start: u64,
    pub k_end: u64,
    /// Candidate indices to evaluate; `None` means all.
    pub grasps: Option<Vec<u32>>,
    /// Perturbations `k_start..k_end`; empty in a run whose workers draw them
    /// (`RunInfo::workers_draw`).
    pub perturbations: Vec<Perturbation>,
    /// Each perturbation's validity as the perturb stage found it drawing
    /// it, so that the worker does not test it again. Absent (the worker
    /// tests) in logs from before it existed and in resumed runs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub validity: Option<Vec<ShapeValidity>>,
}

/// The perturb stage has no work for a worker now (`done: false`) or ever again (`done: true`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct WorkIdle {
    pub worker: u32,
    pub done: bool,
}

/// Every candidate's verdict on one perturbation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct EvalResult {
    pub model_id: String,
    pub lease: u64,
    pub attempt: u32,
    pub worker: u32,
    pub k: u64,
    pub validity: ShapeValidity,
    pub log_density: f64,
    /// Draws of `k` discarded before the evaluated one (`--invalid-shapes resample`).
    #[serde(default)]
    pub redraws: u32,
    /// Candidate indices evaluated (`None`: all, in order).
    pub grasps: Option<Vec<u32>>,
    /// Verdict code per evaluated candidate, one byte each (0 = force
    /// closure; see `Verdict`). A CBOR byte string; base64 in JSON.
    #[serde(with = "serde_bytes")]
    #[schemars(with = "String", extend("contentEncoding" = "base64"))]
    pub verdicts: Vec<u8>,
    /// Aligned edge per evaluated candidate, one byte each: 255 means none,
    /// 254 means edge 254 or higher. A CBOR byte string; base64 in JSON.
    #[serde(with = "serde_bytes")]
    #[schemars(with = "String", extend("contentEncoding" = "base64"))]
    pub aligned_edges: Vec<u8>,
    /// Evaluation time in nanoseconds, the draw included when the worker drew the
    /// perturbation (a measurement: not replayed).
    pub eval_ns: u64,
}

impl EvalResult {
    /// The aligned edge recorded for the `i`-th evaluated candidate
    /// (`NO_EDGE` for none; edges from 254 up are all recorded as 254).
    pub fn aligned_edge(&self, i: usize) -> Option<u16> {
        self.aligned_edges.get(i).map(|&e| match e {
            Self::NO_EDGE_BYTE => NO_EDGE,
            e => u16::from(e),
        })
    }

    const NO_EDGE_BYTE: u8 = 255;

    /// The outcomes carried, or `None` if a code is unknown or the arrays disagree.
    pub fn outcomes(&self) -> Option<Vec<Outcome>> {
        if self.verdicts.len() != self.aligned_edges.len() {
            return None;
        }
        // A loop into an exact allocation: collecting into `Option<Vec<_>>`
        // knows no length and grows its buffer (the aggregate decodes every
        // result).
        let mut outcomes = Vec::with_capacity(self.verdicts.len());
        for (i, &v) in self.verdicts.iter().enumerate() {
            outcomes.push(Outcome {
                verdict: Verdict::from_code(v)?,
                aligned_edge: self.aligned_edge(i)?,
            });
        }
        Some(outcomes)
    }

    /// Packs outcomes into the two byte strings.
    pub fn encode_outcomes(outcomes: &[Outcome]) -> (Vec<u8>, Vec<u8>) {
        let verdicts = outcomes.iter().map(|o| o.verdict.code()).collect();
        let edges = outcomes
            .iter()
            .map(|o| match o.aligned_edge {
                NO_EDGE => Self::NO_EDGE_BYTE,
                e => e.min(254) as u8,
            })
            .collect();
        (verdicts, edges)
    }
}

/// The aggregator's running view.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Progress {
    /// Perturbations folded so far (in `k` order).
    pub done: u64,
    pub total: u64,
    pub best: Option<u64>,
    pub q_star: f64,
    /// Evaluations per second since the first result (a measurement: not replayed).
    pub evaluations_per_second: f64,
}

/// Why sampling stops.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// All `N` perturbations are folded.
    Completed,
    /// The stop rule fired.
    RuleFired,
    /// An operator or the plan process cancelled the run.
    Cancelled,
    /// The run's deadline passed: the result is what was folded by then.
    Deadline,
}

/// Stop sampling: no perturbation at or after `perturbations` is needed.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Stop {
    pub reason: StopReason,
    pub perturbations: u64,
}

/// The final result of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PlanResult {
    pub model_id: String,
    pub report: PlanReport,
}

/// A clock reading fed to a stage (lease timeouts); logged so replay is exact.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Tick {
    pub now_ms: u64,
}

/// Why a lease was issued again.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum RequeueReason {
    /// The worker holding it disappeared.
    WorkerGone,
    /// The worker held it longer than the lease timeout.
    Timeout,
}

/// A lease returned to the queue.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct LeaseRequeued {
    pub lease: u64,
    pub worker: u32,
    pub k_start: u64,
    pub k_end: u64,
    pub reason: RequeueReason,
}

/// The run's deadline passed (sent by the plan process, which owns the
/// clock): the aggregator ends the run with what it has folded so far.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Deadline {
    /// Milliseconds from the start of the run to the deadline (a measurement: not replayed).
    pub after_ms: u64,
}

/// The process wrapper saw a worker disappear (its node died or its client closed).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct WorkerLost {
    pub worker: u32,
}

/// An allocation policy's decision, made by the aggregate stage when its
/// `k`-order fold reaches `k_start`: perturbations `k_start..k_end` evaluate
/// exactly `grasps`. Only adaptive runs have them; a `fixed` run evaluates
/// every grasp on every perturbation and decides nothing.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Allocation {
    pub model_id: String,
    /// Round number, from 0.
    pub round: u64,
    /// First perturbation of the round.
    pub k_start: u64,
    /// One past the last perturbation of the round.
    pub k_end: u64,
    /// Candidate indices to evaluate, ascending; `None` means all.
    pub grasps: Option<Vec<u32>>,
}

macro_rules! events {
    ($($variant:ident($ty:ty) => $name:literal),* $(,)?) => {
        /// Any event body. The bodies sent once per run (the request, the
        /// model, the result) are boxed: every message is moved several
        /// times on its way between stages, and inline they made each one
        /// four times the size of an evaluation result.
        #[derive(Debug, Clone, PartialEq)]
        pub enum Event {
            $($variant($ty),)*
        }

        /// Every schema name, in a fixed order.
        pub const EVENT_SCHEMAS: &[&str] = &[$($name),*];

        impl Event {
            /// The schema name of this body.
            pub fn schema(&self) -> &'static str {
                match self {
                    $(Event::$variant(_) => $name,)*
                }
            }

            pub(crate) fn with_body<R>(&self, f: impl FnOnce(&dyn erased::Body) -> R) -> R {
                match self {
                    $(Event::$variant(b) => f(<$ty as std::borrow::Borrow<$variant>>::borrow(b)),)*
                }
            }

            /// The body of a message whose header named `schema`, as the next value of
            /// `map`; `None` for a schema this build does not know (nothing is read).
            pub(crate) fn next_body<'de, A: serde::de::MapAccess<'de>>(
                schema: &str,
                map: &mut A,
            ) -> Result<Option<Event>, A::Error> {
                match schema {
                    $($name => map.next_value::<$ty>().map(|b| Some(Event::$variant(b))),)*
                    _ => Ok(None),
                }
            }

            /// Decodes the whole message again, now with the body's concrete type.
            pub(crate) fn from_message_bytes(schema: &str, bytes: &[u8]) -> Result<Event, String> {
                match schema {
                    $($name => crate::decode_typed::<$ty>(bytes).map(Event::$variant),)*
                    other => Err(format!("unknown schema {other}")),
                }
            }

            pub(crate) fn json_schema(schema: &str, mut generator: schemars::SchemaGenerator) -> Option<schemars::Schema> {
                match schema {
                    $($name => Some(generator.root_schema_for::<crate::body::Envelope<$variant>>()),)*
                    _ => None,
                }
            }
        }
    };
}

events!(
    RunInfo(Box<RunInfo>) => "pushgrasp.RunInfo",
    PlanRequest(Box<PlanRequest>) => "pushgrasp.PlanRequest",
    ObjectModel(Box<ObjectModel>) => "pushgrasp.ObjectModel",
    WorkRequest(WorkRequest) => "pushgrasp.WorkRequest",
    PerturbationBatch(PerturbationBatch) => "pushgrasp.PerturbationBatch",
    WorkIdle(WorkIdle) => "pushgrasp.WorkIdle",
    EvalResult(EvalResult) => "pushgrasp.EvalResult",
    Progress(Progress) => "pushgrasp.Progress",
    Stop(Stop) => "pushgrasp.Stop",
    PlanResult(Box<PlanResult>) => "pushgrasp.PlanResult",
    Tick(Tick) => "pushgrasp.Tick",
    LeaseRequeued(LeaseRequeued) => "pushgrasp.LeaseRequeued",
    WorkerLost(WorkerLost) => "pushgrasp.WorkerLost",
    Deadline(Deadline) => "pushgrasp.Deadline",
    Allocation(Allocation) => "pushgrasp.Allocation",
);

/// The message layout, for schema generation.
#[derive(Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct Envelope<T> {
    header: crate::Header,
    body: T,
}

pub(crate) mod erased {
    /// Object-safe serialisation for the encoder.
    pub trait Body {
        fn write_cbor(&self, header: &crate::Header, out: &mut Vec<u8>) -> Result<(), String>;
        fn write_cbor_with_ciborium(
            &self,
            header: &crate::Header,
            out: &mut Vec<u8>,
        ) -> Result<(), String>;
    }

    impl<T: serde::Serialize> Body for T {
        /// The crate's own encoder ([`crate::cbor_encode`]), the same bytes as `ciborium`'s; what
        /// it does not write goes through `ciborium`.
        fn write_cbor(&self, header: &crate::Header, out: &mut Vec<u8>) -> Result<(), String> {
            let start = out.len();
            let wire = super::super::WireRef { header, body: self };
            if crate::cbor_encode::write(&wire, out).is_ok() {
                return Ok(());
            }
            out.truncate(start);
            self.write_cbor_with_ciborium(header, out)
        }

        fn write_cbor_with_ciborium(
            &self,
            header: &crate::Header,
            out: &mut Vec<u8>,
        ) -> Result<(), String> {
            ciborium::into_writer(&super::super::WireRef { header, body: self }, out)
                .map_err(|e| e.to_string())
        }
    }
}
