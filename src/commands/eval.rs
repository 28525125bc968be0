//! `pushgrasp eval`: one jaw-1 approach on one exact shape, explained step by step.

use anyhow::{Result, bail};
use clap::Args;
use pushgrasp_core::mechanics::closure::JawTwoFeature;
use pushgrasp_core::mechanics::contact::ContactKind;
use pushgrasp_core::{Approach, Explanation, Part, Point, Vector, explain};

use crate::args::{ModelArgs, ShapeArgs, build_model, input_error, parse_point};

#[derive(Debug, Args)]
pub struct EvalArgs {
    #[command(flatten)]
    pub shape: ShapeArgs,

    /// A point on jaw 1's approach line (usually on the part's boundary).
    #[arg(help_heading = "Evaluation", long, value_name = "X,Y", value_parser = parse_point, allow_hyphen_values = true, requires = "direction", conflicts_with = "grasp")]
    pub point: Option<Point>,

    /// Jaw 1's direction of motion, pointing into the part (normalised here).
    #[arg(help_heading = "Evaluation", long, value_name = "DX,DY", value_parser = parse_point, allow_hyphen_values = true, requires = "point")]
    pub direction: Option<Point>,

    /// Use candidate grasp INDEX of `pushgrasp plan` with the same parameters.
    #[arg(help_heading = "Evaluation", long, value_name = "INDEX", value_parser = crate::args::parse_size)]
    pub grasp: Option<usize>,

    /// Evaluate on perturbation K of the run (same --seed and sigmas) instead
    /// of the nominal shape.
    #[arg(help_heading = "Evaluation", long, value_name = "K", value_parser = crate::args::parse_whole_number)]
    pub perturbation: Option<u64>,

    #[command(flatten)]
    pub planner: ModelArgs,

    /// Print the explanation as JSON.
    #[arg(help_heading = "Output", long)]
    pub json: bool,

    #[command(flatten)]
    pub pictures: crate::pictures::PictureArgs,
}

pub fn run(args: &EvalArgs) -> Result<()> {
    let shape = args.shape.load()?;
    let model = build_model(&shape, args.planner.params_for(&shape))?;
    let approach = match (args.grasp, args.point, args.direction) {
        (Some(index), _, _) => {
            let Some(candidate) = model.candidates.grasps().get(index) else {
                bail!(input_error(format!(
                    "grasp {index} does not exist: this shape has {} candidates with these parameters",
                    model.candidates.len()
                )));
            };
            Approach {
                origin: candidate.point,
                direction: candidate.direction,
            }
        }
        (None, Some(point), Some(direction)) => {
            let d = Vector::new(direction.x, direction.y);
            if d.norm().is_nan() || d.norm() == 0.0 {
                bail!(input_error("--direction must be a non-zero vector"));
            }
            Approach {
                origin: point,
                direction: d.normalize(),
            }
        }
        _ => bail!(input_error(
            "give either --grasp INDEX or both --point X,Y and --direction DX,DY"
        )),
    };
    let part = match args.perturbation {
        Some(k) => {
            let p = model.perturbation(k);
            Part::new(p.vertices, p.center_of_mass)
        }
        None => Part::new(model.nominal.vertices().to_vec(), model.center_of_mass),
    };
    let explanation = explain(&part, &approach, &model.push);
    let title = match (args.grasp, args.perturbation) {
        (Some(g), Some(k)) => format!("{}, grasp {g}, perturbation {k}", shape.file.name),
        (Some(g), None) => format!("{}, grasp {g}, nominal shape", shape.file.name),
        (None, Some(k)) => format!("{}, perturbation {k}", shape.file.name),
        (None, None) => format!("{}, nominal shape", shape.file.name),
    };
    args.pictures
        .write_explanation(&part, &explanation, &title, &shape.file.units)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&explanation)?);
    } else {
        print!("{}", render(&explanation, &shape.file.units));
    }
    Ok(())
}

/// The explanation as readable steps, every length followed by `units`
/// (the part's length unit; `units` when it has none).
pub fn render(e: &Explanation, units: &str) -> String {
    use std::fmt::Write as _;
    let unit = match units.trim() {
        "" => "units",
        u => u,
    };
    let mut out = String::new();
    let _ = writeln!(
        out,
        "approach: through ({:.3}, {:.3}) {unit} along ({:.4}, {:.4}); gripper width {:.3} {unit}; mu {}",
        e.approach_origin.x,
        e.approach_origin.y,
        e.approach_direction.x,
        e.approach_direction.y,
        e.gripper_width,
        e.friction
    );
    let _ = writeln!(
        out,
        "shape: {:?}; centre of mass ({:.3}, {:.3}) {unit}",
        e.shape, e.center_of_mass.x, e.center_of_mass.y
    );
    match &e.first_contact {
        Err(f) => {
            let _ = writeln!(out, "1. first contact of jaw 1: none ({f:?})");
        }
        Ok(c) => {
            let kind = match c.kind {
                ContactKind::Vertex { vertex } => format!("vertex {vertex} on the jaw face"),
                ContactKind::JawEnd { edge, end } => format!("jaw end ({end:?}) on edge {edge}"),
                ContactKind::Flush { edge } => format!("edge {edge} flush on the jaw"),
            };
            let _ = writeln!(
                out,
                "1. first contact of jaw 1: {kind} at ({:.3}, {:.3}) {unit}, jaw offset {:+.3} {unit}",
                c.point.x, c.point.y, c.jaw_offset
            );
        }
    }
    if let Some(f) = &e.push_failure
        && e.push.is_none()
    {
        let _ = writeln!(out, "2. zero-slip push: no aligning edge ({f:?})");
    }
    if let Some(p) = &e.push {
        let _ = writeln!(
            out,
            "2. zero-slip push aligns edge {} (length {:.3} {unit}): contact angle phi = {:+.3} deg",
            p.aligned_edge, p.edge_length, p.contact_angle_deg
        );
        let _ = writeln!(
            out,
            "   d = {:.3} {unit}, g = {:.3} {unit}, r = {:.3} {unit}, b1 = {:.3} {unit}, b2 = {:.3} {unit}, g + r tan(phi) = {:.3} {unit}",
            p.d, p.g, p.r, p.b1, p.b2, p.rotation_bound
        );
        let _ = writeln!(
            out,
            "   final jaw span [{:.3}, {:.3}] {unit}, contact section S1 = [{:.3}, {:.3}] {unit}",
            p.jaw_span.0, p.jaw_span.1, p.contact_section.0, p.contact_section.1
        );
        for c in &p.conditions {
            let _ = writeln!(
                out,
                "   {} {:<62} {}  ({})",
                c.id,
                c.name,
                if c.passed { "pass" } else { "FAIL" },
                c.detail.describe(unit)
            );
        }
    }
    if let Some(c) = &e.closure {
        let _ = writeln!(out, "3. jaw 2 closes at opening {:.3} {unit}:", c.opening);
        for (check, point) in c.checks.iter().zip(&c.contact_points) {
            let what = match check.feature {
                JawTwoFeature::Vertex { vertex, .. } => format!("vertex {vertex}"),
                JawTwoFeature::JawEnd { edge, .. } => format!("jaw end on edge {edge}"),
                JawTwoFeature::Flush { edge, lo, hi } => {
                    format!("edge {edge} flush over [{lo:.3}, {hi:.3}] {unit}")
                }
            };
            let _ = writeln!(
                out,
                "   condition {}: {what} at ({:.3}, {:.3}) {unit}: friction cone {} (angle {:.2} deg), opposite S1 {} -> {}",
                check.condition,
                point.x,
                point.y,
                if check.in_friction_cone { "yes" } else { "no" },
                check.cone_angle.to_degrees(),
                if check.opposite_contact_section {
                    "yes"
                } else {
                    "no"
                },
                if check.passes() { "pass" } else { "fail" }
            );
        }
    }
    let _ = writeln!(
        out,
        "verdict: {} ({})",
        if e.outcome.verdict.is_success() {
            "SUCCESS"
        } else {
            "FAILURE"
        },
        e.reason
    );
    out
}
