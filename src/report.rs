//! The plan result as a JSON document and as a terminal table.

use pushgrasp_core::{GripperWidth, ObjectModel, PlanReport, Point, SigmaSpec, StopRule, Vector};
use serde::Serialize;

use crate::args::{LoadedShape, fmt_length};

/// A sigma: like [`fmt_length`], with two decimals for everyday sizes.
fn fmt_small(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 || (0.1..1e7).contains(&a) {
        format!("{v:.2}")
    } else {
        format!("{v:.3e}")
    }
}

/// The share of non-simple first draws above which a run warns.
pub const REDRAW_WARNING_RATE: f64 = 0.05;

/// A warning when more than 5% of perturbations were not simple polygons at
/// their first draw: the noise is large for this outline (typically dense
/// outlines, whose short edges cross under noise of a few units).
pub fn redraw_warning(model: &ObjectModel, report: &PlanReport) -> Option<String> {
    let rate = report.shapes.invalid_first_draw_fraction();
    if rate <= REDRAW_WARNING_RATE {
        return None;
    }
    let shapes = &report.shapes;
    let what = match model.params.invalid_shapes {
        pushgrasp_core::InvalidShapes::Resample => format!(
            "were drawn again ({} still not simple after {} draws count as failures)",
            shapes.self_intersecting + shapes.inverted,
            pushgrasp_core::model::MAX_DRAW_ATTEMPTS
        ),
        pushgrasp_core::InvalidShapes::Reject => "count as failures".to_string(),
        pushgrasp_core::InvalidShapes::Evaluate => {
            "were evaluated as they are, though no real part has such a shape".to_string()
        }
    };
    Some(format!(
        "{:.0}% of the perturbed shapes were not simple polygons and {what}. The vertex \
         noise (sigma {}) is large against this outline's short edges ({} vertices): \
         simplify the outline (for example --di 0.002) or give a smaller --vertex-sigma",
        100.0 * rate,
        fmt_small(model.uncertainty.sigma_vertex),
        model.nominal.len()
    ))
}

/// `pushgrasp plan --json`: one document per run. Documented in the README.
#[derive(Debug, Serialize)]
pub struct PlanDocument {
    pub shape: ShapeSummary,
    pub params: EffectiveParams,
    /// |G|
    pub candidates: usize,
    pub contact_points: usize,
    pub occluded: usize,
    /// N evaluated (fewer than requested when a stop rule fired).
    pub perturbations: u64,
    pub stopped_early: bool,
    /// Grasp-perturbation evaluations the run used.
    pub evaluations: u64,
    /// Evaluations `fixed` would have used for the requested N (`N |G|`).
    pub fixed_evaluations: u64,
    /// Why an adaptive policy ended the run (absent for `fixed`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub allocation: Option<pushgrasp_core::allocation::AllocationSummary>,
    pub best: Option<BestGrasp>,
    pub grasps: Vec<GraspEntry>,
    pub nominal: NominalSummary,
    pub convergence: ConvergenceSummary,
    pub perturbed_shapes: pushgrasp_core::plan::ShapeCounts,
    /// The fraction of perturbations whose first draw was not a simple
    /// polygon (redrawn under `--invalid-shapes resample`).
    pub redraw_rate: f64,
    /// What was accepted but deserves attention (also printed on stderr).
    pub warnings: Vec<String>,
    pub elapsed_s: f64,
    pub evaluations_per_second: f64,
    /// The run id (every plan run has one, recorded or not).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub run_id: Option<String>,
    /// Where the run was recorded (`--record`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub run_dir: Option<std::path::PathBuf>,
}

#[derive(Debug, Serialize)]
pub struct ShapeSummary {
    pub name: String,
    pub units: String,
    pub input_vertices: usize,
    pub nominal_vertices: Vec<Point>,
    pub coarse_vertices: usize,
    pub center_of_mass: Point,
    pub area: f64,
    pub r_max: f64,
    pub d_max: f64,
    pub input_reversed: bool,
    pub merged_duplicates: usize,
}

#[derive(Debug, Serialize)]
pub struct EffectiveParams {
    pub d_i: f64,
    pub d_c: f64,
    pub rho: f64,
    pub angles: usize,
    pub angle_range_deg: f64,
    pub approach_angles_deg: Vec<f64>,
    pub mu: f64,
    pub gripper_width: f64,
    pub gripper_width_spec: GripperWidth,
    pub vertex_sigma: f64,
    pub vertex_sigma_spec: SigmaSpec,
    pub com_sigma: f64,
    pub com_sigma_spec: SigmaSpec,
    pub perturbations: usize,
    pub weighting: pushgrasp_core::Weighting,
    pub seed: u64,
    pub invalid_shapes: pushgrasp_core::InvalidShapes,
    pub require_stable_flush: bool,
    pub stop_rule: StopRule,
    /// The allocation policy in its canonical form (`fixed`, `prune:...`).
    pub policy: String,
    pub threads: usize,
}

#[derive(Debug, Serialize)]
pub struct BestGrasp {
    pub index: usize,
    pub q: f64,
}

#[derive(Debug, Serialize)]
pub struct GraspEntry {
    pub index: usize,
    pub point: Point,
    pub edge: usize,
    pub approach_deg: f64,
    pub direction: Vector,
    pub q: f64,
    pub ci95: (f64, f64),
    pub successes: u64,
    /// Perturbations that evaluated this grasp (N for `fixed`).
    pub evaluations: u64,
    pub nominal_force_closure: bool,
    pub main_failure: Option<pushgrasp_core::Verdict>,
}

#[derive(Debug, Serialize)]
pub struct NominalSummary {
    /// Candidates predicted to reach force closure on the nominal shape.
    pub force_closure: usize,
    /// How many of those are also best under uncertainty (Q = Q*).
    pub also_best: usize,
    pub fraction_best: f64,
    /// Mean Q of the nominal force-closure grasps relative to Q*.
    pub mean_q_relative: Option<f64>,
}

#[derive(Debug, Serialize)]
pub struct ConvergenceSummary {
    pub q_star: Vec<f64>,
    pub best: Vec<usize>,
    /// The n from which g* no longer changes.
    pub best_stable_from: usize,
}

impl PlanDocument {
    pub fn new(
        shape: &LoadedShape,
        model: &ObjectModel,
        report: &PlanReport,
        elapsed_s: f64,
        threads: usize,
    ) -> PlanDocument {
        let p = &model.params;
        let nominal_fc: std::collections::BTreeSet<usize> =
            report.nominal.force_closure.iter().copied().collect();
        let grasps = model
            .candidates
            .grasps()
            .iter()
            .zip(&report.grasps)
            .map(|(c, q)| GraspEntry {
                index: c.index,
                point: c.point,
                edge: c.edge,
                approach_deg: c.approach_angle.to_degrees(),
                direction: c.direction,
                q: q.q,
                ci95: q.ci95,
                successes: q.successes,
                evaluations: q.evaluations,
                nominal_force_closure: nominal_fc.contains(&c.index),
                main_failure: report.main_failure(c.index),
            })
            .collect();
        let evaluations = report
            .allocation
            .as_ref()
            .map_or(report.perturbations * model.candidates.len() as u64, |a| {
                a.evaluations
            });
        let fixed_evaluations = p.perturbations as u64 * model.candidates.len() as u64;
        PlanDocument {
            shape: ShapeSummary {
                name: shape.file.name.clone(),
                units: shape.file.units.clone(),
                input_vertices: model.input.len(),
                nominal_vertices: model.nominal.vertices().to_vec(),
                coarse_vertices: model.coarse.len(),
                center_of_mass: model.center_of_mass,
                area: model.nominal.area(),
                r_max: model.nominal.max_radius(),
                d_max: model.nominal.max_diameter(),
                input_reversed: model.input_report.reversed,
                merged_duplicates: model.input_report.merged_duplicates,
            },
            params: EffectiveParams {
                d_i: p.input_filter,
                d_c: p.coarse_filter,
                rho: p.density,
                angles: p.angle_count,
                angle_range_deg: p.angle_range_deg,
                approach_angles_deg: p.approach_angles().iter().map(|a| a.to_degrees()).collect(),
                mu: p.friction,
                gripper_width: model.gripper_width,
                gripper_width_spec: p.gripper_width,
                vertex_sigma: model.uncertainty.sigma_vertex,
                vertex_sigma_spec: p.vertex_sigma,
                com_sigma: model.uncertainty.sigma_com,
                com_sigma_spec: p.com_sigma,
                perturbations: p.perturbations,
                weighting: p.weighting,
                seed: p.seed,
                invalid_shapes: p.invalid_shapes,
                require_stable_flush: p.require_stable_flush,
                stop_rule: p.stop_rule,
                policy: p.policy.to_string(),
                threads,
            },
            candidates: model.candidates.len(),
            contact_points: model.candidates.contact_points(),
            occluded: model.candidates.occluded(),
            perturbations: report.perturbations,
            stopped_early: report.stopped_early,
            evaluations,
            fixed_evaluations,
            allocation: report.allocation.clone(),
            best: report.best.map(|index| BestGrasp {
                index,
                q: report.q_star,
            }),
            grasps,
            nominal: NominalSummary {
                force_closure: report.nominal.force_closure.len(),
                also_best: report.nominal.also_best,
                fraction_best: report.nominal.fraction_best,
                mean_q_relative: report.nominal.mean_q_relative,
            },
            convergence: ConvergenceSummary {
                q_star: report.convergence.q_star.clone(),
                best: report.convergence.best.clone(),
                best_stable_from: report.convergence.best_stable_from(),
            },
            perturbed_shapes: report.shapes,
            redraw_rate: report.shapes.invalid_first_draw_fraction(),
            warnings: Vec::new(),
            elapsed_s,
            evaluations_per_second: if elapsed_s > 0.0 {
                evaluations as f64 / elapsed_s
            } else {
                0.0
            },
            run_id: None,
            run_dir: None,
        }
    }

    /// The ranked table and summary for a terminal.
    pub fn render_text(&self, report: &PlanReport, top: usize) -> String {
        use std::fmt::Write as _;
        let mut out = String::new();
        let s = &self.shape;
        let p = &self.params;
        let _ = writeln!(
            out,
            "shape {} ({} vertices, R_max {} {u}, D_max {} {u}, centre of mass ({}, {}))",
            s.name,
            s.nominal_vertices.len(),
            fmt_length(s.r_max),
            fmt_length(s.d_max),
            fmt_length(s.center_of_mass.x),
            fmt_length(s.center_of_mass.y),
            u = s.units
        );
        let _ = writeln!(
            out,
            "gripper width {}, mu {}, sigma vertex {} / centre of mass {} ({} / {}), rho {}, |Phi| {} over +-{} deg, d_C {}, weighting {:?}, seed {}",
            fmt_length(p.gripper_width),
            p.mu,
            fmt_small(p.vertex_sigma),
            fmt_small(p.com_sigma),
            p.vertex_sigma_spec,
            p.com_sigma_spec,
            p.rho,
            p.angles,
            p.angle_range_deg,
            p.d_c,
            p.weighting,
            p.seed
        );
        let _ = writeln!(out);
        let _ = writeln!(
            out,
            "{:>4}  {:>6}  {:>15}  {:>18}  {:>4}  {:>7}  main failure",
            "rank", "Q", "95% CI", "contact point", "edge", "angle"
        );
        for (rank, &i) in report.ranking().iter().take(top).enumerate() {
            let g = &self.grasps[i];
            let _ = writeln!(
                out,
                "{:>4}  {:>6.1}  [{:>5.1}, {:>5.1}]  ({:>7.1}, {:>7.1})  {:>4}  {:>+6.1}°  {}",
                rank + 1,
                g.q,
                g.ci95.0,
                g.ci95.1,
                g.point.x,
                g.point.y,
                g.edge,
                g.approach_deg,
                g.main_failure.map_or("-", |v| v.describe())
            );
        }
        let _ = writeln!(out);
        match &self.best {
            Some(b) => {
                let g = &self.grasps[b.index];
                let _ = writeln!(
                    out,
                    "g* = grasp {} at ({:.1}, {:.1}) on edge {}, approach {:+.1}°: Q* = {:.1}% (95% CI {:.1}-{:.1})",
                    b.index, g.point.x, g.point.y, g.edge, g.approach_deg, b.q, g.ci95.0, g.ci95.1
                );
            }
            None => {
                let _ = writeln!(out, "no candidate grasps: nothing to rank");
            }
        }
        let _ = writeln!(
            out,
            "|G| = {} candidates ({} contact points, {} occluded pairs removed), N = {}{}; g* stable from n = {}",
            self.candidates,
            self.contact_points,
            self.occluded,
            self.perturbations,
            if self.stopped_early {
                " (stopped early)"
            } else {
                ""
            },
            self.convergence.best_stable_from
        );
        if let Some(a) = &self.allocation {
            let _ = writeln!(
                out,
                "policy {}: {} evaluations ({:.1}% of fixed's {}) in {} rounds, ended by {:?}",
                a.policy,
                a.evaluations,
                100.0 * a.evaluations as f64 / a.fixed_evaluations.max(1) as f64,
                a.fixed_evaluations,
                a.rounds,
                a.stop
            );
        }
        let ps = &self.perturbed_shapes;
        if ps.redrawn > 0 {
            let _ = writeln!(
                out,
                "perturbed shapes: {} of {} first draws were not simple and were drawn again \
                 ({:.1}%, {} redraws); {} still not simple after {} draws counted as failures",
                ps.redrawn,
                ps.total(),
                100.0 * self.redraw_rate,
                ps.redraws,
                ps.self_intersecting + ps.inverted,
                pushgrasp_core::model::MAX_DRAW_ATTEMPTS
            );
        } else if ps.self_intersecting + ps.inverted > 0 {
            let _ = writeln!(
                out,
                "perturbed shapes: {} simple, {} self-intersecting, {} inverted (policy: {})",
                ps.simple, ps.self_intersecting, ps.inverted, p.invalid_shapes
            );
        }
        let n = &self.nominal;
        let _ = writeln!(
            out,
            "ignoring uncertainty: {} grasps reach force closure on the nominal shape; {} of them ({:.0}%) are also best, their mean Q is {} of Q*",
            n.force_closure,
            n.also_best,
            100.0 * n.fraction_best,
            n.mean_q_relative
                .map_or("n/a".to_string(), |r| format!("{:.0}%", 100.0 * r))
        );
        let _ = writeln!(
            out,
            "time {:.3} s on {} thread(s): {:.0} grasp-perturbation evaluations per second",
            self.elapsed_s, p.threads, self.evaluations_per_second
        );
        out
    }
}

/// The CSV writer of pushgrasp's tables (`experiment`, `convergence`): commas,
/// `\n` line ends, a field quoted only when it holds a comma, a quote or a
/// line break (RFC 4180 quoting).
pub fn csv_writer<W: std::io::Write>(out: W) -> csv::Writer<W> {
    csv::WriterBuilder::new()
        .terminator(csv::Terminator::Any(b'\n'))
        .from_writer(out)
}

#[cfg(test)]
mod csv_tests {
    #[test]
    fn csv_fields_are_quoted_only_when_they_need_it() {
        let mut out = super::csv_writer(Vec::new());
        out.write_record(["l_bracket", "83.5", ""]).unwrap();
        out.write_record(["a,b", "say \"hi\"", "two\r\nlines"])
            .unwrap();
        let text = String::from_utf8(out.into_inner().unwrap()).unwrap();
        assert_eq!(
            text,
            "l_bracket,83.5,\n\"a,b\",\"say \"\"hi\"\"\",\"two\r\nlines\"\n"
        );
    }
}
