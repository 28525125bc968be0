//! Command-line argument groups shared by several subcommands, and their
//! conversion into validated planner inputs.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use pushgrasp_core::{
    GripperWidth, InvalidShapes, ObjectModel, PlanParams, Point, SigmaSpec, StopRule, Weighting,
};
use pushgrasp_shapes::{DEFAULT_SHAPE, ShapeFile};

use crate::exit::InputError;

/// Which part to plan for.
#[derive(Debug, Clone, Args)]
#[command(next_help_heading = "Shape")]
pub struct ShapeArgs {
    /// A built-in part (see `pushgrasp shapes`). Default: the built-in l_bracket.
    #[arg(long, value_name = "NAME", conflicts_with_all = ["polygon", "image", "outline"])]
    pub shape: Option<String>,

    /// A polygon file in the shape JSON format (see README, "Shape files").
    #[arg(long, value_name = "FILE", conflicts_with_all = ["image", "outline"])]
    pub polygon: Option<PathBuf>,

    /// A CAD outline, SVG or DXF, read in millimetres (see README, "CAD outlines").
    #[arg(long, value_name = "FILE", conflicts_with = "image")]
    pub outline: Option<PathBuf>,

    /// Which loop of `--outline`: an SVG element id, or a DXF layer name or entity handle.
    #[arg(long, value_name = "ID", requires = "outline")]
    pub outline_id: Option<String>,

    /// A photo (PNG or JPEG) of the part on a plain surface; its outline is contoured.
    #[arg(long, value_name = "FILE")]
    pub image: Option<PathBuf>,

    /// Nominal centre of mass `X,Y` (default: the file's, else the area centroid).
    #[arg(long, value_name = "X,Y", value_parser = parse_point, allow_hyphen_values = true)]
    pub com: Option<Point>,

    #[command(flatten)]
    pub vision: crate::image::VisionArgs,
}

/// A loaded part: its outline and nominal centre of mass.
#[derive(Debug, Clone)]
pub struct LoadedShape {
    pub file: ShapeFile,
    pub vertices: Vec<Point>,
    pub center_of_mass: Option<Point>,
    /// For a photo: what the contour stage gets to trace.
    pub image: Option<pushgrasp_events::ImageInput>,
    /// For a photo: the centre of mass the user gave, if any.
    pub user_center_of_mass: Option<Point>,
    /// For a photo: output units per image pixel (1 without `--scale`).
    pub units_per_pixel: Option<f64>,
}

impl LoadedShape {
    /// The plan request for this part.
    pub fn request(&self, params: pushgrasp_core::PlanParams) -> pushgrasp_events::PlanRequest {
        let image = self.image.clone();
        let (vertices, center_of_mass) = match &image {
            Some(_) => (Vec::new(), self.user_center_of_mass.map(|p| [p.x, p.y])),
            None => (
                self.vertices.iter().map(|p| [p.x, p.y]).collect(),
                self.center_of_mass.map(|p| [p.x, p.y]),
            ),
        };
        pushgrasp_events::PlanRequest {
            shape: pushgrasp_events::ShapeInput {
                name: self.file.name.clone(),
                units: self.file.units.clone(),
                vertices,
                center_of_mass,
            },
            image,
            params,
        }
    }
}

impl ShapeArgs {
    /// Loads the chosen built-in or file.
    pub fn load(&self) -> Result<LoadedShape> {
        self.vision.check()?;
        if let Some(path) = &self.image {
            let outline = self.vision.contour(path, self.com)?;
            let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("image");
            let bytes =
                std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
            return Ok(LoadedShape::from_photo(
                outline,
                stem,
                self.vision.request(bytes),
                self.com,
            ));
        }
        let file = match (&self.shape, &self.polygon, &self.outline) {
            (_, _, Some(path)) => load_outline(path, self.outline_id.as_deref())?,
            (_, Some(path), None) => ShapeFile::load(path)
                .map_err(|e| InputError(format!("{e}")))
                .with_context(|| format!("reading polygon file {}", path.display()))?,
            (name, None, None) => {
                let name = name.as_deref().unwrap_or(DEFAULT_SHAPE);
                pushgrasp_shapes::builtin(name).ok_or_else(|| {
                    InputError(format!(
                        "unknown built-in shape `{name}`; available: {}",
                        pushgrasp_shapes::builtin_names().join(", ")
                    ))
                })?
            }
        };
        Ok(LoadedShape::from_file(file, self.com))
    }
}

impl LoadedShape {
    /// A part from a shape file; `com` overrides the file's centre of mass.
    pub fn from_file(file: ShapeFile, com: Option<Point>) -> LoadedShape {
        let vertices = file
            .vertices
            .iter()
            .map(|&[x, y]| Point::new(x, y))
            .collect();
        let center_of_mass = com.or(file.center_of_mass.map(|[x, y]| Point::new(x, y)));
        LoadedShape {
            file,
            vertices,
            center_of_mass,
            image: None,
            user_center_of_mass: None,
            units_per_pixel: None,
        }
    }

    /// A part from a contoured photo: `image` is what the contour stage traces itself
    /// (`outline` is for checking the input up front and for the report); `com` is the
    /// centre of mass the user gave, if any.
    pub fn from_photo(
        outline: pushgrasp_vision::PartOutline,
        name: &str,
        image: pushgrasp_events::ImageInput,
        com: Option<Point>,
    ) -> LoadedShape {
        LoadedShape {
            vertices: outline.nominal.vertices().to_vec(),
            center_of_mass: Some(outline.center_of_mass),
            file: outline.shape_file(name),
            image: Some(image),
            user_center_of_mass: com,
            units_per_pixel: Some(outline.units_per_pixel),
        }
    }
}

/// Reads a CAD outline (SVG or DXF) as a shape file in millimetres, its
/// centre of mass the area centroid.
pub fn load_outline(path: &std::path::Path, id: Option<&str>) -> Result<ShapeFile> {
    let options = pushgrasp_outline::OutlineOptions {
        id: id.map(str::to_string),
        ..pushgrasp_outline::OutlineOptions::default()
    };
    let outline = pushgrasp_outline::read_outline(path, &options)
        .map_err(|e| InputError(e.to_string()))
        .with_context(|| format!("reading outline {}", path.display()))?;
    if let Some(note) = &outline.assumed {
        eprintln!("warning: {}: {note}", path.display());
    }
    let name = path
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("outline")
        .to_string();
    let file = ShapeFile {
        name,
        description: format!("{} of {}", outline.source, path.display()),
        units: outline.units.to_string(),
        vertices: outline.vertices,
        center_of_mass: None,
    };
    file.validate()
        .map_err(|e| InputError(e.to_string()))
        .with_context(|| format!("outline {}", path.display()))?;
    Ok(file)
}

/// Loads built-in part `name` with its own centre of mass.
pub fn load_builtin(name: &str) -> Result<LoadedShape> {
    let file = pushgrasp_shapes::builtin(name).ok_or_else(|| {
        InputError(format!(
            "unknown built-in shape `{name}`; available: {}",
            pushgrasp_shapes::builtin_names().join(", ")
        ))
    })?;
    let vertices = file
        .vertices
        .iter()
        .map(|&[x, y]| Point::new(x, y))
        .collect();
    let center_of_mass = file.center_of_mass.map(|[x, y]| Point::new(x, y));
    Ok(LoadedShape {
        file,
        vertices,
        center_of_mass,
        image: None,
        user_center_of_mass: None,
        units_per_pixel: None,
    })
}

/// N when `-n` is not given.
pub const DEFAULT_PERTURBATIONS: usize = 100;

/// The paper's vertex noise factor (variance 0.2 R_max at R_max = 200 px).
pub const PAPER_VERTEX_FACTOR: f64 = 0.2;
/// The paper's centre-of-mass noise factor (variance 0.7 R_max).
pub const PAPER_COM_FACTOR: f64 = 0.7;

/// Planner parameters of the grasp model (contact points, angles, friction,
/// jaws). Defaults are the paper's section V settings.
#[derive(Debug, Clone, Args)]
#[command(next_help_heading = "Planner")]
pub struct GraspArgs {
    /// rho: nominal contact points per mean edge of S_C.
    #[arg(long, default_value_t = 1.5, value_name = "R")]
    pub rho: f64,

    /// |Phi|: number of approach angles (odd, so that 0 degrees is included).
    #[arg(long, default_value_t = 5, value_name = "K", value_parser = parse_count)]
    pub angles: usize,

    /// Approach angles span [-DEG, +DEG] around the inward normal.
    #[arg(long, default_value_t = 15.0, value_name = "DEG")]
    pub angle_range: f64,

    /// d_C: filtering distance S_0 -> S_C, a fraction of R_max (0 merges collinear edges only).
    #[arg(long, default_value_t = 0.0, value_name = "F")]
    pub dc: f64,

    /// d_I: filtering distance S_I -> S_0, a fraction of R_max.
    #[arg(long, default_value_t = 0.0, value_name = "F")]
    pub di: f64,

    /// mu: friction coefficient between the jaws and the part.
    #[arg(long, default_value_t = 0.7, value_name = "M")]
    pub mu: f64,

    /// Jaw width: a length in polygon units (`50`) or a percentage of D_max (`25%`).
    #[arg(long, default_value = "25%", value_name = "W")]
    pub gripper_width: GripperWidth,

    /// Do not require the centre of mass over jaw 1's final contact section (Z4).
    #[arg(long)]
    pub no_stable_flush: bool,
}

/// The shape-noise model.
#[derive(Debug, Clone, Args)]
#[command(next_help_heading = "Uncertainty")]
pub struct NoiseArgs {
    /// Vertex noise. `paper-rel:F` (std sqrt(F/200)*R_max: the paper's variance
    /// F*R_max read at R_max = 200 px, scaled with the part), `rel:F` (std
    /// F*R_max), `paper:F` (variance F*R_max in polygon units squared) or
    /// `abs:S` / `S` (std in polygon units). Default: `paper-rel:0.2` for shape
    /// files; for photos `paper:0.2` in image pixels, converted to the output
    /// unit, so that --scale changes no Q.
    #[arg(long, value_name = "SPEC")]
    pub vertex_sigma: Option<SigmaSpec>,

    /// Centre-of-mass noise, same forms as --vertex-sigma. Default:
    /// `paper-rel:0.7`; for photos `paper:0.7` in image pixels.
    #[arg(long, value_name = "SPEC")]
    pub com_sigma: Option<SigmaSpec>,

    /// Run seed: perturbation k is a pure function of (seed, k).
    #[arg(long, default_value_t = 1, value_parser = parse_seed, value_name = "S")]
    pub seed: u64,

    /// Perturbed shapes that are not simple polygons: `resample` (draw that
    /// perturbation again from its own sub-stream, at most 10 draws),
    /// `evaluate` them as they are, or `reject` them (count as failures).
    #[arg(long, default_value = "resample", value_name = "POLICY")]
    pub invalid_shapes: InvalidShapes,
}

/// How many perturbations, and how they are folded into Q.
#[derive(Debug, Clone, Args)]
#[command(next_help_heading = "Uncertainty")]
pub struct SamplingArgs {
    /// N: number of shape perturbations (the maximum when --stop ends runs
    /// early). Default 100; 500 for `convergence`, as in the paper's study.
    #[arg(short = 'n', long, value_name = "N", value_parser = parse_perturbations)]
    pub perturbations: Option<usize>,

    /// How perturbations are weighted in Q: `uniform` (plain Monte Carlo mean)
    /// or `density` (the paper's literal density weighting).
    #[arg(long, default_value = "uniform", value_parser = parse_weighting, value_name = "W")]
    pub weighting: Weighting,

    /// Stopping rule: `fixed` (all N), `window[:W[:TOL[:MIN]]]` (the paper's
    /// moving-window heuristic; default 20, 0.05, 20; W and MIN whole numbers)
    /// or `confidence:H[:MIN]` (stop when Q*'s 95% interval is within +-H points).
    #[arg(long, default_value = "fixed", value_name = "RULE")]
    pub stop: StopRule,

    /// Allocation policy: which grasps each round of perturbations evaluates,
    /// `NAME[:KEY=VALUE,...]`: `fixed` (every grasp on every perturbation),
    /// `prune`, `lucb`, `thompson`, `ucb` or `gittins`, e.g.
    /// `prune:delta=0.1,round=10` (parameters and guarantees:
    /// docs/algorithm.md section 11). --stop applies on top of every policy.
    #[arg(long, default_value = "fixed", value_name = "POLICY")]
    pub policy: pushgrasp_core::allocation::Policy,
}

/// The parameters of one evaluation: grasp model and noise model (for `eval`).
#[derive(Debug, Clone, Args)]
pub struct ModelArgs {
    #[command(flatten)]
    pub grasp: GraspArgs,

    #[command(flatten)]
    pub noise: NoiseArgs,
}

impl ModelArgs {
    /// The planner parameters, with `sampling`'s settings and the default
    /// sigmas for shape files (see [`ModelArgs::params_for`] for photos).
    fn params_with(
        &self,
        perturbations: usize,
        weighting: Weighting,
        stop: StopRule,
        policy: pushgrasp_core::allocation::Policy,
    ) -> PlanParams {
        let g = &self.grasp;
        let n = &self.noise;
        PlanParams {
            input_filter: g.di,
            coarse_filter: g.dc,
            density: g.rho,
            angle_count: g.angles,
            angle_range_deg: g.angle_range,
            friction: g.mu,
            gripper_width: g.gripper_width,
            vertex_sigma: n
                .vertex_sigma
                .unwrap_or(SigmaSpec::PaperRelative(PAPER_VERTEX_FACTOR)),
            com_sigma: n
                .com_sigma
                .unwrap_or(SigmaSpec::PaperRelative(PAPER_COM_FACTOR)),
            perturbations,
            weighting,
            seed: n.seed,
            invalid_shapes: n.invalid_shapes,
            require_stable_flush: !g.no_stable_flush,
            stop_rule: stop,
            policy,
        }
    }

    /// The parameters for one evaluation of `shape` (N = 1).
    pub fn params_for(&self, shape: &LoadedShape) -> PlanParams {
        let params = self.params_with(
            1,
            Weighting::Uniform,
            StopRule::Fixed,
            pushgrasp_core::allocation::Policy::Fixed,
        );
        shape.default_noise(params, &self.noise)
    }
}

/// Planner parameters. Defaults are the paper's section V settings.
#[derive(Debug, Clone, Args)]
pub struct PlannerArgs {
    #[command(flatten)]
    pub model: ModelArgs,

    #[command(flatten)]
    pub sampling: SamplingArgs,
}

impl PlannerArgs {
    /// The validated planner parameters, with the default noise for shape
    /// files (use [`PlannerArgs::params_for`] when the shape may be a photo).
    pub fn params(&self) -> PlanParams {
        let s = &self.sampling;
        self.model.params_with(
            s.perturbations.unwrap_or(DEFAULT_PERTURBATIONS),
            s.weighting,
            s.stop,
            s.policy,
        )
    }

    /// The parameters for `shape`: for a photo, the default noise is in image pixels.
    pub fn params_for(&self, shape: &LoadedShape) -> PlanParams {
        shape.default_noise(self.params(), &self.model.noise)
    }
}

impl LoadedShape {
    /// Replaces the default sigmas of `params` (those `noise` leaves unset) for
    /// a photo: the paper's variances in image pixels, converted to the
    /// output unit. Contouring noise is a matter of pixels, and expressing
    /// the same pixels in millimetres (`--scale`) then changes no Q.
    fn default_noise(&self, mut params: PlanParams, noise: &NoiseArgs) -> PlanParams {
        let Some(units_per_pixel) = self.units_per_pixel else {
            return params;
        };
        // R_max of S_0 exactly as the model will compute it.
        let Ok(input) = pushgrasp_core::Polygon::new(&self.vertices) else {
            return params;
        };
        let r_max = pushgrasp_core::filter_polygon(&input, params.input_filter)
            .polygon
            .max_radius();
        let in_pixels = |factor: f64| {
            let r_max_px = r_max / units_per_pixel;
            SigmaSpec::Absolute(
                SigmaSpec::PaperVariance(factor).resolve(r_max_px) * units_per_pixel,
            )
        };
        if noise.vertex_sigma.is_none() {
            params.vertex_sigma = in_pixels(PAPER_VERTEX_FACTOR);
        }
        if noise.com_sigma.is_none() {
            params.com_sigma = in_pixels(PAPER_COM_FACTOR);
        }
        params
    }
}

/// Builds the object model, turning every validation failure into an input error.
pub fn build_model(shape: &LoadedShape, params: PlanParams) -> Result<ObjectModel> {
    let model = build_model_quietly(shape, params)?;
    for warning in model_warnings(&model) {
        eprintln!("warning: {warning}");
    }
    Ok(model)
}

/// [`build_model`] without printing the warnings (the station reports them in its answer).
pub fn build_model_quietly(shape: &LoadedShape, params: PlanParams) -> Result<ObjectModel> {
    ObjectModel::build(&shape.vertices, shape.center_of_mass, params)
        .map_err(|e| InputError(e.to_string()))
        .with_context(|| format!("preparing shape `{}`", shape.file.name))
}

/// What is accepted but almost certainly not meant.
pub fn model_warnings(model: &ObjectModel) -> Vec<String> {
    let mut warnings = Vec::new();
    let com = model.center_of_mass;
    let r_max = model.nominal.max_radius();
    let outside = model.nominal.distance_outside_hull(com);
    if outside > 1e-9 * r_max {
        warnings.push(format!(
            "the centre of mass ({}, {}) lies {} outside the part's convex hull ({:.0}% of R_max), \
             where no distribution of the part's mass can put it; no push can align such a part \
             and every Q will be near 0. Check --com or the shape file's center_of_mass",
            fmt_length(com.x),
            fmt_length(com.y),
            fmt_length(outside),
            100.0 * outside / r_max
        ));
    }
    warnings
}

/// A length with enough digits for its size: one decimal for everyday
/// magnitudes, four significant digits for tiny or huge ones (a part of size
/// 1e-9 is not "0.0").
pub fn fmt_length(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 || (0.1..1e7).contains(&a) {
        format!("{v:.1}")
    } else {
        format!("{v:.3e}")
    }
}

/// Runs `f` on a rayon pool of `threads` threads (0: one per core).
pub fn with_threads<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> Result<T> {
    Ok(thread_pool(threads)?.install(f))
}

/// A rayon pool of `threads` threads (0: one per core).
pub fn thread_pool(threads: usize) -> Result<rayon::ThreadPool> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .context("starting the worker thread pool")
}

pub fn parse_point(s: &str) -> Result<Point, String> {
    let (x, y) = s
        .split_once(',')
        .ok_or_else(|| format!("expected `X,Y`, got `{s}`"))?;
    let x: f64 = x
        .trim()
        .parse()
        .map_err(|_| format!("`{x}` is not a number"))?;
    let y: f64 = y
        .trim()
        .parse()
        .map_err(|_| format!("`{y}` is not a number"))?;
    if !(x.is_finite() && y.is_finite()) {
        return Err(format!("`{s}` is not a finite point"));
    }
    Ok(Point::new(x, y))
}

fn parse_weighting(s: &str) -> Result<Weighting, String> {
    match s {
        "uniform" => Ok(Weighting::Uniform),
        "density" => Ok(Weighting::Density),
        _ => Err(format!("expected `uniform` or `density`, got `{s}`")),
    }
}

/// Parses a stop rule (see [`StopRule`]'s `FromStr`).
pub fn parse_stop_rule(s: &str) -> Result<StopRule, String> {
    s.parse()
        .map_err(|e: pushgrasp_core::StopRuleParseError| e.to_string())
}

/// A whole number, with a message that says so (and accepts a sign, so that
/// `-5` gets this message rather than "unexpected argument").
fn parse_whole(s: &str, what: &str, range: std::ops::RangeInclusive<u64>) -> Result<u64, String> {
    let bad = || match *range.end() {
        u64::MAX => format!(
            "{what} must be a whole number of {} or more, got `{s}`",
            range.start()
        ),
        end => format!(
            "{what} must be a whole number in {}..={end}, got `{s}`",
            range.start()
        ),
    };
    let value: i128 = s.trim().parse().map_err(|_| bad())?;
    u64::try_from(value)
        .ok()
        .filter(|v| range.contains(v))
        .ok_or_else(bad)
}

/// `-n`: between 1 and 10,000,000 (the planner's limit).
pub fn parse_perturbations(s: &str) -> Result<usize, String> {
    parse_whole(s, "N (--perturbations)", 1..=10_000_000).map(|n| n as usize)
}

/// A count such as |Phi| (its range is checked with the other parameters).
pub fn parse_count(s: &str) -> Result<usize, String> {
    parse_whole(s, "the count", 0..=u32::MAX as u64).map(|n| n as usize)
}

/// A count, size, index or duration in whole units (`--queue`, `--grasp`,
/// `--deadline-ms`): any unsigned 64-bit number, with a range message for `-1`.
pub fn parse_whole_number(s: &str) -> Result<u64, String> {
    parse_whole(s, "the value", 0..=u64::MAX)
}

/// As [`parse_whole_number`], for a `usize` flag.
pub fn parse_size(s: &str) -> Result<usize, String> {
    let max = u64::try_from(usize::MAX).unwrap_or(u64::MAX);
    parse_whole(s, "the value", 0..=max).map(|n| usize::try_from(n).unwrap_or(usize::MAX))
}

/// As [`parse_whole_number`], for a `u32` flag.
pub fn parse_small_count(s: &str) -> Result<u32, String> {
    parse_whole(s, "the value", 0..=u64::from(u32::MAX))
        .map(|n| u32::try_from(n).unwrap_or(u32::MAX))
}

/// `--seed`: any unsigned 64-bit number.
pub fn parse_seed(s: &str) -> Result<u64, String> {
    parse_whole(s, "the seed", 0..=u64::MAX)
}

/// Fails with a usage-style input error.
pub fn input_error(message: impl Into<String>) -> anyhow::Error {
    InputError(message.into()).into()
}

/// A duration flag given in seconds: positive, finite and representable (a huge value is
/// an input error, not a panic).
pub fn positive_seconds(flag: &str, seconds: f64) -> anyhow::Result<std::time::Duration> {
    match std::time::Duration::try_from_secs_f64(seconds) {
        Ok(d) if seconds > 0.0 => Ok(d),
        _ => Err(input_error(format!(
            "{flag} must be a positive number of seconds"
        ))),
    }
}
