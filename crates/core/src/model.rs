//! Planner parameters and the prepared object model.
//!
//! [`ObjectModel::build`] runs the deterministic front of Algorithm 1 once:
//! validate `S_I`, filter it to `S_0` and `S_C`, place the candidate grasps,
//! and resolve every relative parameter (gripper width, sigmas) to polygon
//! units. Everything after that is evaluating perturbations against it.

use std::fmt;
use std::str::FromStr;

use crate::candidates::{CandidateSet, approach_angles, generate_candidates};
use crate::filter::filter_polygon;
use crate::geometry::Point;
use crate::mechanics::push::PushParams;
use crate::polygon::{InputReport, MAX_COORDINATE, Polygon, PolygonError};
use crate::quality::Weighting;
use crate::stopping::StopRule;
use crate::uncertainty::{SigmaSpec, Uncertainty};

/// Gripper jaw width: absolute, or a fraction of the part's diameter `D_max`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(tag = "kind", content = "value", rename_all = "snake_case")]
pub enum GripperWidth {
    /// A fraction of `D_max` (the paper uses 0.25).
    FractionOfDiameter(f64),
    /// In polygon units.
    Absolute(f64),
}

impl GripperWidth {
    /// The width in polygon units for a part of diameter `d_max`.
    pub fn resolve(self, d_max: f64) -> f64 {
        match self {
            GripperWidth::FractionOfDiameter(f) => f * d_max,
            GripperWidth::Absolute(w) => w,
        }
    }
}

impl fmt::Display for GripperWidth {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            GripperWidth::FractionOfDiameter(x) => write!(f, "{}%", x * 100.0),
            GripperWidth::Absolute(w) => write!(f, "{w}"),
        }
    }
}

impl FromStr for GripperWidth {
    type Err = String;

    /// `25%` (of `D_max`) or `50` (polygon units).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let s = s.trim();
        let bad = || {
            format!(
                "invalid gripper width `{s}`: expected a length like `50` or a percentage of the part diameter like `25%`"
            )
        };
        let width = match s.strip_suffix('%') {
            Some(pct) => GripperWidth::FractionOfDiameter(
                pct.trim().parse::<f64>().map_err(|_| bad())? / 100.0,
            ),
            None => GripperWidth::Absolute(s.parse().map_err(|_| bad())?),
        };
        Ok(width)
    }
}

/// What to do with perturbed shapes that are not simple polygons.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum InvalidShapes {
    /// Draw perturbation `k` again (attempt 1, 2, ... from its own generator)
    /// until it is a simple polygon, at most [`MAX_DRAW_ATTEMPTS`] draws; a
    /// perturbation still not simple after that counts as a failure for
    /// every grasp. Only physically possible shapes contribute to `Q`.
    #[default]
    Resample,
    /// Evaluate them as they are (counted in the report).
    Evaluate,
    /// Count them as failures for every grasp (keeps `Q` a lower bound).
    Reject,
}

/// Draws of one perturbation under [`InvalidShapes::Resample`] before it is
/// given up (counted as a failure). At a 22% chance of a non-simple draw, one
/// perturbation in 10^6 or so exhausts them.
pub const MAX_DRAW_ATTEMPTS: u32 = 10;

impl fmt::Display for InvalidShapes {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            InvalidShapes::Resample => "resample",
            InvalidShapes::Evaluate => "evaluate",
            InvalidShapes::Reject => "reject",
        })
    }
}

impl FromStr for InvalidShapes {
    type Err = String;

    /// `resample`, `evaluate` or `reject`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim() {
            "resample" => Ok(InvalidShapes::Resample),
            "evaluate" => Ok(InvalidShapes::Evaluate),
            "reject" => Ok(InvalidShapes::Reject),
            _ => Err(format!(
                "expected `resample`, `evaluate` or `reject`, got `{s}`"
            )),
        }
    }
}

/// Every planner parameter. [`PlanParams::default`] is the paper's section V setting.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct PlanParams {
    /// `d_I`: filtering distance `S_I -> S_0`, as a fraction of `R_max`.
    pub input_filter: f64,
    /// `d_C`: filtering distance `S_0 -> S_C`, as a fraction of `R_max`.
    pub coarse_filter: f64,
    /// `rho`: nominal contact points per mean edge of `S_C`.
    pub density: f64,
    /// `|Phi|`: number of approach angles (odd, so 0 is included).
    pub angle_count: usize,
    /// Approach angles span `[-range, +range]` degrees.
    pub angle_range_deg: f64,
    /// `mu`: friction coefficient between jaws and part.
    pub friction: f64,
    /// Jaw width.
    pub gripper_width: GripperWidth,
    /// Vertex noise.
    pub vertex_sigma: SigmaSpec,
    /// Centre-of-mass noise.
    pub com_sigma: SigmaSpec,
    /// `N`: number of perturbations (the maximum when a stop rule is set).
    pub perturbations: usize,
    /// Perturbation weighting in `Q`.
    pub weighting: Weighting,
    /// Run seed.
    pub seed: u64,
    /// Policy for non-simple perturbed shapes.
    pub invalid_shapes: InvalidShapes,
    /// Require the centre-of-mass foot over jaw 1's final contact section (Z4).
    pub require_stable_flush: bool,
    /// Early stopping.
    pub stop_rule: StopRule,
    /// Which grasps each round of perturbations evaluates (`docs/algorithm.md`
    /// section 11). Absent in the serialised form when `fixed`, so that fixed
    /// runs are encoded exactly as before the field existed.
    #[serde(default, skip_serializing_if = "crate::allocation::Policy::is_fixed")]
    pub policy: crate::allocation::Policy,
}

impl Default for PlanParams {
    fn default() -> Self {
        PlanParams {
            input_filter: 0.0,
            coarse_filter: 0.0,
            density: 1.5,
            angle_count: 5,
            angle_range_deg: 15.0,
            friction: 0.7,
            gripper_width: GripperWidth::FractionOfDiameter(0.25),
            vertex_sigma: SigmaSpec::PaperRelative(0.2),
            com_sigma: SigmaSpec::PaperRelative(0.7),
            perturbations: 100,
            weighting: Weighting::Uniform,
            seed: 1,
            invalid_shapes: InvalidShapes::Resample,
            require_stable_flush: true,
            stop_rule: StopRule::Fixed,
            policy: crate::allocation::Policy::Fixed,
        }
    }
}

/// A parameter outside its allowed range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("parameter {name} = {value} is invalid: {expected}")]
pub struct ParamError {
    pub name: &'static str,
    pub value: String,
    pub expected: String,
}

impl PlanParams {
    /// Checks every parameter's range.
    pub fn validate(&self) -> Result<(), ParamError> {
        fn check(
            ok: bool,
            name: &'static str,
            value: impl fmt::Display,
            expected: &str,
        ) -> Result<(), ParamError> {
            if ok {
                Ok(())
            } else {
                Err(ParamError {
                    name,
                    value: value.to_string(),
                    expected: expected.to_string(),
                })
            }
        }
        let fraction = |v: f64| v.is_finite() && (0.0..1.0).contains(&v);
        check(
            fraction(self.input_filter),
            "d_I (--di)",
            self.input_filter,
            "a fraction of R_max in [0, 1)",
        )?;
        check(
            fraction(self.coarse_filter),
            "d_C (--dc)",
            self.coarse_filter,
            "a fraction of R_max in [0, 1)",
        )?;
        check(
            self.density.is_finite() && self.density > 0.0 && self.density <= 1000.0,
            "rho (--rho)",
            self.density,
            "points per mean edge in (0, 1000]",
        )?;
        check(
            self.angle_count % 2 == 1 && self.angle_count <= 181,
            "|Phi| (--angles)",
            self.angle_count,
            "an odd count in 1..=181, so that 0 degrees is included",
        )?;
        check(
            self.angle_range_deg.is_finite() && (0.0..=80.0).contains(&self.angle_range_deg),
            "angle range (--angle-range)",
            self.angle_range_deg,
            "degrees in [0, 80]",
        )?;
        check(
            self.friction.is_finite() && self.friction > 0.0 && self.friction <= 100.0,
            "mu (--mu)",
            self.friction,
            "a friction coefficient in (0, 100]",
        )?;
        let width_ok = match self.gripper_width {
            GripperWidth::FractionOfDiameter(f) => f.is_finite() && f > 0.0 && f <= 10.0,
            GripperWidth::Absolute(w) => w.is_finite() && w > 0.0,
        };
        check(
            width_ok,
            "gripper width (--gripper-width)",
            self.gripper_width,
            "a positive length or percentage of D_max",
        )?;
        for (name, sigma) in [
            ("vertex sigma (--vertex-sigma)", self.vertex_sigma),
            ("centre-of-mass sigma (--com-sigma)", self.com_sigma),
        ] {
            let v = sigma.resolve(1.0);
            check(
                v.is_finite() && v >= 0.0,
                name,
                sigma,
                "a finite value >= 0",
            )?;
        }
        check(
            (1..=10_000_000).contains(&self.perturbations),
            "N (--perturbations)",
            self.perturbations,
            "between 1 and 10,000,000",
        )?;
        self.stop_rule.validate().map_err(|expected| ParamError {
            name: "stop rule (--stop)",
            value: format!("{:?}", self.stop_rule),
            expected,
        })?;
        self.policy.validate().map_err(|expected| ParamError {
            name: "allocation policy (--policy)",
            value: self.policy.to_string(),
            expected,
        })?;
        // Density weights compare grasps on the same perturbations; an
        // adaptive policy gives each grasp its own.
        check(
            self.policy.is_fixed() || self.weighting == Weighting::Uniform,
            "weighting (--weighting) with an adaptive --policy",
            format!("{:?}", self.weighting),
            "uniform (density weighting needs every grasp on every perturbation)",
        )
    }

    /// The approach angles in radians.
    pub fn approach_angles(&self) -> Vec<f64> {
        approach_angles(self.angle_count, self.angle_range_deg.to_radians())
    }
}

/// Why a model could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ModelError {
    #[error("invalid polygon: {0}")]
    Polygon(#[from] PolygonError),
    #[error(transparent)]
    Param(#[from] ParamError),
    #[error("the centre of mass ({x}, {y}) is not finite")]
    CenterOfMass { x: f64, y: f64 },
    #[error(
        "the centre of mass ({x:e}, {y:e}) is out of range: coordinates must lie within \
         ±{limit:e} (larger values overflow the geometry)"
    )]
    CenterOfMassOutOfRange { x: f64, y: f64, limit: f64 },
}

/// Everything the evaluation of perturbations needs, resolved to polygon units.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectModel {
    /// The parameters the model was built with.
    pub params: PlanParams,
    /// `S_I`, the validated input outline.
    pub input: Polygon,
    /// What validation changed in the input.
    pub input_report: InputReport,
    /// `S_0`, the nominal shape (perturbations are drawn around it).
    pub nominal: Polygon,
    /// `S_C`, the coarse shape the contact points are spaced on.
    pub coarse: Polygon,
    /// Nominal centre of mass.
    pub center_of_mass: Point,
    /// The candidate grasps `G`.
    pub candidates: CandidateSet,
    /// Resolved sigmas.
    pub uncertainty: Uncertainty,
    /// Resolved jaw width.
    pub gripper_width: f64,
    /// Mechanics parameters.
    pub push: PushParams,
    /// The nominal outline's edge pairs by distance, which make the
    /// simplicity test of its perturbations short; made on first use (only
    /// the stages that draw perturbations need them).
    pub(crate) near_edge_pairs: NearEdgePairsOnce,
}

/// [`crate::geometry::NearEdgePairs`] of a model's nominal outline, made once
/// on first use. Equal for any two models: it is a function of `nominal`,
/// which the models' comparison compares.
#[derive(Debug, Clone, Default)]
pub(crate) struct NearEdgePairsOnce(std::sync::OnceLock<crate::geometry::NearEdgePairs>);

impl NearEdgePairsOnce {
    pub(crate) fn get(&self, nominal: &Polygon) -> &crate::geometry::NearEdgePairs {
        self.0
            .get_or_init(|| crate::geometry::NearEdgePairs::new(nominal.vertices()))
    }
}

impl PartialEq for NearEdgePairsOnce {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

impl ObjectModel {
    /// Builds the model for `input` (any orientation) with nominal centre of
    /// mass `center_of_mass` (default: the area centroid of `S_0`).
    ///
    /// ```
    /// use pushgrasp_core::{ObjectModel, PlanParams, Point};
    /// let rect = [Point::new(0.0, 0.0), Point::new(200.0, 0.0), Point::new(200.0, 100.0), Point::new(0.0, 100.0)];
    /// let model = ObjectModel::build(&rect, None, PlanParams::default()).unwrap();
    /// assert_eq!(model.center_of_mass, Point::new(100.0, 50.0));
    /// assert!((model.gripper_width - 0.25 * 50_000f64.sqrt()).abs() < 1e-9);
    /// assert!(!model.candidates.is_empty());
    /// ```
    pub fn build(
        input: &[Point],
        center_of_mass: Option<Point>,
        params: PlanParams,
    ) -> Result<ObjectModel, ModelError> {
        params.validate()?;
        let (input, input_report) = Polygon::validate(input)?;
        let nominal = filter_polygon(&input, params.input_filter).polygon;
        let coarse = filter_polygon(&nominal, params.coarse_filter).polygon;
        let center_of_mass = center_of_mass.unwrap_or_else(|| nominal.centroid());
        if !(center_of_mass.x.is_finite() && center_of_mass.y.is_finite()) {
            return Err(ModelError::CenterOfMass {
                x: center_of_mass.x,
                y: center_of_mass.y,
            });
        }
        if center_of_mass.x.abs().max(center_of_mass.y.abs()) > MAX_COORDINATE {
            return Err(ModelError::CenterOfMassOutOfRange {
                x: center_of_mass.x,
                y: center_of_mass.y,
                limit: MAX_COORDINATE,
            });
        }
        let candidates =
            generate_candidates(&nominal, &coarse, params.density, &params.approach_angles());
        let r_max = nominal.max_radius();
        let uncertainty = Uncertainty {
            sigma_vertex: params.vertex_sigma.resolve(r_max),
            sigma_com: params.com_sigma.resolve(r_max),
        };
        let gripper_width = params.gripper_width.resolve(nominal.max_diameter());
        let push = push_params(&params, &nominal, gripper_width);
        Ok(ObjectModel {
            params,
            input,
            input_report,
            nominal,
            coarse,
            center_of_mass,
            candidates,
            uncertainty,
            gripper_width,
            push,
            near_edge_pairs: NearEdgePairsOnce::default(),
        })
    }
}

impl ObjectModel {
    /// Reassembles a model that [`ObjectModel::build`] made elsewhere (for
    /// example, received in an event): the polygons are validated again and
    /// the mechanics parameters derived exactly as `build` derives them.
    #[allow(clippy::too_many_arguments)]
    pub fn from_parts(
        params: PlanParams,
        input: &[Point],
        nominal: &[Point],
        coarse: &[Point],
        center_of_mass: Point,
        candidates: CandidateSet,
        uncertainty: Uncertainty,
        gripper_width: f64,
    ) -> Result<ObjectModel, ModelError> {
        params.validate()?;
        let (input, input_report) = Polygon::validate(input)?;
        let nominal = Polygon::new(nominal)?;
        let coarse = Polygon::new(coarse)?;
        let push = push_params(&params, &nominal, gripper_width);
        Ok(ObjectModel {
            params,
            input,
            input_report,
            nominal,
            coarse,
            center_of_mass,
            candidates,
            uncertainty,
            gripper_width,
            push,
            near_edge_pairs: NearEdgePairsOnce::default(),
        })
    }
}

fn push_params(params: &PlanParams, nominal: &Polygon, gripper_width: f64) -> PushParams {
    PushParams {
        friction: params.friction,
        half_width: 0.5 * gripper_width,
        tolerance: 1e-9 * nominal.max_radius(),
        require_stable_flush: params.require_stable_flush,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_even_angle_counts_are_not() {
        assert!(PlanParams::default().validate().is_ok());
        let err = PlanParams {
            angle_count: 4,
            ..PlanParams::default()
        }
        .validate()
        .unwrap_err();
        assert!(err.to_string().contains("odd"), "{err}");
    }

    #[test]
    fn gripper_width_parses_lengths_and_percentages() {
        assert_eq!("25%".parse(), Ok(GripperWidth::FractionOfDiameter(0.25)));
        assert_eq!("40".parse(), Ok(GripperWidth::Absolute(40.0)));
        assert!("wide".parse::<GripperWidth>().is_err());
    }

    #[test]
    fn a_bad_polygon_is_reported_as_such() {
        let err = ObjectModel::build(
            &[Point::new(0.0, 0.0), Point::new(1.0, 0.0)],
            None,
            PlanParams::default(),
        )
        .unwrap_err();
        assert!(matches!(
            err,
            ModelError::Polygon(PolygonError::TooFewVertices { count: 2 })
        ));
    }
}
