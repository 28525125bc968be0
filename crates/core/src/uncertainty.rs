//! The shape-uncertainty model and the perturbation sampler.
//!
//! Every vertex of the nominal shape and the nominal centre of mass get
//! independent isotropic Gaussian offsets. Perturbation `k` of a run is a pure
//! function of `(seed, k)`: a ChaCha8 generator keyed by the seed with its
//! stream set to `k`, drawing the vertex offsets in vertex order (x then y)
//! and then the centre-of-mass offset. Results therefore do not depend on how
//! perturbations are spread over threads, processes or replays.
//!
//! When a draw is not a simple polygon and the run resamples such draws,
//! attempt `a` of perturbation `k` comes from its own generator keyed by
//! `(seed, a)` with stream `k` ([`perturbation_attempt_rng`]); attempt 0 is
//! the plain draw, so runs without redraws are unchanged.

use std::fmt;
use std::str::FromStr;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::geometry::{Point, Vector};

/// How a standard deviation is specified.
///
/// The paper gives its defaults as "variance of 0.2 (0.7) times the maximum
/// shape radius". Read literally with variances in the polygon's units
/// (pixels, for traced images), that is [`SigmaSpec::PaperVariance`]; read as
/// a standard deviation relative to the radius it is [`SigmaSpec::RelativeStd`].
/// Both readings depend on the unit of the polygon when taken literally
/// (a variance in mm² is not one in px²), so the default is
/// [`SigmaSpec::PaperRelative`]: the paper's values taken at the paper's
/// radius `R_max = 200` px and scaled with the part, which gives the same `Q`
/// whatever the unit (see `docs/algorithm.md`, A1).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(tag = "kind", content = "value", rename_all = "snake_case")]
pub enum SigmaSpec {
    /// `sigma^2 = f * R_max`, in polygon units squared.
    PaperVariance(f64),
    /// `sigma = f * R_max`.
    RelativeStd(f64),
    /// `sigma` in polygon units.
    Absolute(f64),
    /// `sigma = sqrt(f * 200) * R_max / 200 = sqrt(f / 200) * R_max`: the
    /// paper's variance `f * R_max` read at its reference radius of 200 px,
    /// then scaled with the part. Equals [`SigmaSpec::PaperVariance`] at
    /// `R_max = 200` and does not depend on the polygon's unit.
    PaperRelative(f64),
}

/// The radius at which [`SigmaSpec::PaperRelative`] equals the paper's literal
/// variance: the paper's parts were traced at about this size, in pixels.
pub const PAPER_REFERENCE_RADIUS: f64 = 200.0;

impl SigmaSpec {
    /// The standard deviation in polygon units for a shape of radius `r_max`.
    pub fn resolve(self, r_max: f64) -> f64 {
        match self {
            SigmaSpec::PaperVariance(f) => (f * r_max).sqrt(),
            SigmaSpec::RelativeStd(f) => f * r_max,
            SigmaSpec::Absolute(s) => s,
            SigmaSpec::PaperRelative(f) => (f / PAPER_REFERENCE_RADIUS).sqrt() * r_max,
        }
    }

    /// Whether the resolved sigma scales with the part (so that `Q` does not
    /// depend on the polygon's unit).
    pub fn is_scale_free(self) -> bool {
        matches!(
            self,
            SigmaSpec::RelativeStd(_) | SigmaSpec::PaperRelative(_)
        )
    }

    fn value(self) -> f64 {
        match self {
            SigmaSpec::PaperVariance(v)
            | SigmaSpec::RelativeStd(v)
            | SigmaSpec::Absolute(v)
            | SigmaSpec::PaperRelative(v) => v,
        }
    }
}

impl fmt::Display for SigmaSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SigmaSpec::PaperVariance(v) => write!(f, "paper:{v}"),
            SigmaSpec::RelativeStd(v) => write!(f, "rel:{v}"),
            SigmaSpec::Absolute(v) => write!(f, "abs:{v}"),
            SigmaSpec::PaperRelative(v) => write!(f, "paper-rel:{v}"),
        }
    }
}

/// Why a sigma specification could not be parsed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "invalid sigma `{input}`: expected `paper-rel:F` (std sqrt(F/200)*R_max), `paper:F` \
     (variance F*R_max in polygon units), `rel:F` (std F*R_max), `abs:S` or a plain number S \
     (std in polygon units), with a finite value >= 0"
)]
pub struct SigmaParseError {
    pub input: String,
}

impl FromStr for SigmaSpec {
    type Err = SigmaParseError;

    /// Parses `paper-rel:0.2`, `paper:0.2`, `rel:0.03`, `abs:6.3` or `6.3`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let err = || SigmaParseError {
            input: s.to_string(),
        };
        let (kind, value) = s.trim().split_once(':').unwrap_or(("abs", s.trim()));
        let v: f64 = value.trim().parse().map_err(|_| err())?;
        let spec = match kind.trim() {
            "paper" => SigmaSpec::PaperVariance(v),
            "paper-rel" => SigmaSpec::PaperRelative(v),
            "rel" => SigmaSpec::RelativeStd(v),
            "abs" => SigmaSpec::Absolute(v),
            _ => return Err(err()),
        };
        if spec.value().is_finite() && spec.value() >= 0.0 {
            Ok(spec)
        } else {
            Err(err())
        }
    }
}

/// Resolved standard deviations, in polygon units.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct Uncertainty {
    /// Per-axis standard deviation of each vertex.
    pub sigma_vertex: f64,
    /// Per-axis standard deviation of the centre of mass.
    pub sigma_com: f64,
}

/// One sampled shape `S_k`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct Perturbation {
    /// The perturbation index `k`.
    pub index: u64,
    /// Perturbed vertices, in the nominal vertex order.
    #[cfg_attr(feature = "schema", schemars(with = "Vec<[f64; 2]>"))]
    pub vertices: Vec<Point>,
    /// Perturbed centre of mass.
    #[cfg_attr(feature = "schema", schemars(with = "[f64; 2]"))]
    pub center_of_mass: Point,
    /// Log of the joint Gaussian density of all offsets (for density weighting).
    pub log_density: f64,
    /// How many earlier draws of `k` were discarded because they were not
    /// simple polygons (`--invalid-shapes resample`); 0 for the plain draw.
    #[serde(default)]
    pub redraws: u32,
}

/// The generator for perturbation `k` of a run with seed `seed`.
///
/// The key is the seed's little-endian bytes followed by a fixed tag, so it
/// does not depend on any library's seed-expansion routine.
pub fn perturbation_rng(seed: u64, k: u64) -> ChaCha8Rng {
    perturbation_attempt_rng(seed, k, 0)
}

/// The generator for attempt `attempt` of perturbation `k`: the key of
/// [`perturbation_rng`] with the attempt number in its last four bytes
/// (zero for attempt 0, so the first attempt is the plain draw).
pub fn perturbation_attempt_rng(seed: u64, k: u64, attempt: u32) -> ChaCha8Rng {
    let mut key = [0u8; 32];
    key[..8].copy_from_slice(&seed.to_le_bytes());
    key[8..25].copy_from_slice(b"pushgrasp/perturb");
    key[28..32].copy_from_slice(&attempt.to_le_bytes());
    let mut rng = ChaCha8Rng::from_seed(key);
    rng.set_stream(k);
    rng
}

/// Samples perturbation `k` of the nominal shape `vertices` with centre of
/// mass `com`.
///
/// ```
/// use pushgrasp_core::{perturb, Point, Uncertainty};
/// let tri = [Point::new(0.0, 0.0), Point::new(10.0, 0.0), Point::new(0.0, 10.0)];
/// let u = Uncertainty { sigma_vertex: 0.5, sigma_com: 1.0 };
/// let a = perturb(&tri, Point::new(3.0, 3.0), &u, 7, 42);
/// let b = perturb(&tri, Point::new(3.0, 3.0), &u, 7, 42);
/// assert_eq!(a, b); // a pure function of (seed, k)
/// assert_ne!(a.vertices, perturb(&tri, Point::new(3.0, 3.0), &u, 7, 43).vertices);
/// ```
pub fn perturb(
    vertices: &[Point],
    com: Point,
    uncertainty: &Uncertainty,
    seed: u64,
    k: u64,
) -> Perturbation {
    perturb_attempt(vertices, com, uncertainty, seed, k, 0)
}

/// Attempt `attempt` of perturbation `k` (see [`perturbation_attempt_rng`]);
/// attempt 0 is [`perturb`]. The result records `redraws = attempt`.
pub fn perturb_attempt(
    vertices: &[Point],
    com: Point,
    uncertainty: &Uncertainty,
    seed: u64,
    k: u64,
    attempt: u32,
) -> Perturbation {
    match perturb_attempt_unless(vertices, com, uncertainty, seed, k, attempt, |_| false) {
        Some(p) => p,
        None => unreachable!("a draw that is never abandoned always completes"),
    }
}

/// [`perturb_attempt`], abandoned (`None`) as soon as `abandon` holds for the
/// vertices drawn so far: it is called after each vertex with the prefix
/// drawn up to it. A completed draw is exactly [`perturb_attempt`]'s (same
/// generator, same order of draws, same density sum), so a caller that only
/// abandons draws it would discard anyway changes no result.
pub fn perturb_attempt_unless(
    vertices: &[Point],
    com: Point,
    uncertainty: &Uncertainty,
    seed: u64,
    k: u64,
    attempt: u32,
    mut abandon: impl FnMut(&[Point]) -> bool,
) -> Option<Perturbation> {
    let mut rng = perturbation_attempt_rng(seed, k, attempt);
    let mut draw = |sigma: f64, normalisation: f64| -> (Vector, f64) {
        let z = Vector::new(rng.sample(StandardNormal), rng.sample(StandardNormal));
        (z * sigma, log_density_2d(z, sigma, normalisation))
    };
    let vertex_normalisation = log_normalisation_2d(uncertainty.sigma_vertex);
    let mut log_density = 0.0;
    let mut perturbed = Vec::with_capacity(vertices.len());
    for v in vertices {
        let (offset, ld) = draw(uncertainty.sigma_vertex, vertex_normalisation);
        log_density += ld;
        perturbed.push(v + offset);
        if abandon(&perturbed) {
            return None;
        }
    }
    let (offset, ld) = draw(
        uncertainty.sigma_com,
        log_normalisation_2d(uncertainty.sigma_com),
    );
    log_density += ld;
    Some(Perturbation {
        index: k,
        vertices: perturbed,
        center_of_mass: com + offset,
        log_density,
        redraws: attempt,
    })
}

/// Log density of an isotropic 2D Gaussian offset `z * sigma` (z standard
/// normal), given `normalisation = log_normalisation_2d(sigma)` (the same for
/// every vertex of a draw, so computed once). A zero sigma is a point mass and
/// contributes nothing.
fn log_density_2d(z: Vector, sigma: f64, normalisation: f64) -> f64 {
    if sigma > 0.0 {
        -0.5 * z.norm_squared() - normalisation
    } else {
        0.0
    }
}

/// `ln(2 pi sigma^2)`, the normalising term of [`log_density_2d`].
fn log_normalisation_2d(sigma: f64) -> f64 {
    (2.0 * std::f64::consts::PI * sigma * sigma).ln()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sigma_specs_parse_and_resolve() {
        assert_eq!("paper:0.2".parse(), Ok(SigmaSpec::PaperVariance(0.2)));
        assert_eq!("rel:0.03".parse(), Ok(SigmaSpec::RelativeStd(0.03)));
        assert_eq!("6.5".parse(), Ok(SigmaSpec::Absolute(6.5)));
        assert!("paper:-1".parse::<SigmaSpec>().is_err());
        assert!("std:1".parse::<SigmaSpec>().is_err());
        assert!("paper:nan".parse::<SigmaSpec>().is_err());
        assert!((SigmaSpec::PaperVariance(0.2).resolve(200.0) - 40f64.sqrt()).abs() < 1e-12);
        assert_eq!(SigmaSpec::RelativeStd(0.05).resolve(200.0), 10.0);
        assert_eq!("paper-rel:0.2".parse(), Ok(SigmaSpec::PaperRelative(0.2)));
        let at_200 = SigmaSpec::PaperRelative(0.2).resolve(200.0);
        assert!((at_200 - SigmaSpec::PaperVariance(0.2).resolve(200.0)).abs() < 1e-12);
        // Scales with the part: ten times the radius, ten times the sigma.
        let at_2000 = SigmaSpec::PaperRelative(0.2).resolve(2000.0);
        assert!((at_2000 - 10.0 * at_200).abs() < 1e-9);
        assert!(SigmaSpec::PaperRelative(0.7).is_scale_free());
        assert!(!SigmaSpec::PaperVariance(0.7).is_scale_free());
    }

    #[test]
    fn attempt_zero_is_the_plain_draw_and_later_attempts_differ() {
        let tri = [
            Point::new(0.0, 0.0),
            Point::new(1.0, 0.0),
            Point::new(0.0, 1.0),
        ];
        let u = Uncertainty {
            sigma_vertex: 1.0,
            sigma_com: 1.0,
        };
        let plain = perturb(&tri, Point::origin(), &u, 5, 3);
        assert_eq!(perturb_attempt(&tri, Point::origin(), &u, 5, 3, 0), plain);
        let again = perturb_attempt(&tri, Point::origin(), &u, 5, 3, 1);
        assert_eq!(again.redraws, 1);
        assert_ne!(again.vertices, plain.vertices);
        assert_eq!(again, perturb_attempt(&tri, Point::origin(), &u, 5, 3, 1));
    }

    #[test]
    fn zero_sigma_leaves_the_shape_unchanged() {
        let tri = [
            Point::new(0.0, 0.0),
            Point::new(1.0, 0.0),
            Point::new(0.0, 1.0),
        ];
        let u = Uncertainty {
            sigma_vertex: 0.0,
            sigma_com: 0.0,
        };
        let p = perturb(&tri, Point::new(0.3, 0.3), &u, 1, 2);
        assert_eq!(p.vertices, tri.to_vec());
        assert_eq!(p.center_of_mass, Point::new(0.3, 0.3));
    }

    /// The sampler's offsets have the configured mean and spread.
    #[test]
    fn offsets_have_the_configured_mean_and_spread() {
        let nominal: Vec<Point> = (0..10)
            .map(|i| Point::new(i as f64, (i * i) as f64))
            .collect();
        let u = Uncertainty {
            sigma_vertex: 2.0,
            sigma_com: 5.0,
        };
        let (mut n, mut sum, mut sum2) = (0.0, 0.0, 0.0);
        let (mut cn, mut csum, mut csum2) = (0.0, 0.0, 0.0);
        for k in 0..4000 {
            let p = perturb(&nominal, Point::origin(), &u, 11, k);
            for (v, w) in p.vertices.iter().zip(&nominal) {
                for d in [v.x - w.x, v.y - w.y] {
                    n += 1.0;
                    sum += d;
                    sum2 += d * d;
                }
            }
            for d in [p.center_of_mass.x, p.center_of_mass.y] {
                cn += 1.0;
                csum += d;
                csum2 += d * d;
            }
        }
        let (mean, sd) = (sum / n, (sum2 / n - (sum / n).powi(2)).sqrt());
        let (cmean, csd) = (csum / cn, (csum2 / cn - (csum / cn).powi(2)).sqrt());
        // 80,000 vertex draws: standard error of the mean 0.007, of the sd about 0.005.
        assert!(mean.abs() < 0.03, "vertex mean {mean}");
        assert!((sd - 2.0).abs() < 0.03, "vertex sd {sd}");
        // 8,000 centre draws with sigma 5: standard error 0.056 (mean), 0.04 (sd).
        assert!(cmean.abs() < 0.25, "com mean {cmean}");
        assert!((csd - 5.0).abs() < 0.2, "com sd {csd}");
    }

    #[test]
    fn streams_of_one_seed_are_independent_draws() {
        let tri = [
            Point::new(0.0, 0.0),
            Point::new(1.0, 0.0),
            Point::new(0.0, 1.0),
        ];
        let u = Uncertainty {
            sigma_vertex: 1.0,
            sigma_com: 1.0,
        };
        let a = perturb(&tri, Point::origin(), &u, 5, 0);
        let b = perturb(&tri, Point::origin(), &u, 5, 1);
        let c = perturb(&tri, Point::origin(), &u, 6, 0);
        assert_ne!(a.center_of_mass, b.center_of_mass);
        assert_ne!(a.center_of_mass, c.center_of_mass);
    }
}
