//! `--svg FILE` and `--png FILE`: pictures of results.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;
use pushgrasp_core::{Convergence, Explanation, ObjectModel, Part, PlanReport};
use pushgrasp_render::{ConvergencePicture, Curve, ExplanationPicture, PlanPicture};

/// Picture outputs.
#[derive(Debug, Clone, Args)]
#[command(next_help_heading = "Output")]
pub struct PictureArgs {
    /// Write an SVG picture of the result to FILE.
    #[arg(long, value_name = "FILE")]
    pub svg: Option<PathBuf>,

    /// Write a PNG picture of the result to FILE (rendered from the SVG).
    #[arg(long, value_name = "FILE")]
    pub png: Option<PathBuf>,
}

fn write(path: &Path, bytes: &[u8]) -> Result<()> {
    std::fs::write(path, bytes).with_context(|| format!("writing {}", path.display()))
}

impl PictureArgs {
    fn write_svg(&self, svg: &str) -> Result<()> {
        if let Some(path) = &self.svg {
            write(path, svg.as_bytes())?;
        }
        if let Some(path) = &self.png {
            let png = pushgrasp_render::render_png(svg, 1.0).context("rendering the PNG")?;
            write(path, &png)?;
        }
        Ok(())
    }

    fn wanted(&self) -> bool {
        self.svg.is_some() || self.png.is_some()
    }

    /// The plan picture: part, perturbations, approach lines scaled by Q, g*'s jaws.
    pub fn write_plan(
        &self,
        model: &ObjectModel,
        report: &PlanReport,
        title: &str,
        units: &str,
    ) -> Result<()> {
        if !self.wanted() {
            return Ok(());
        }
        let options = PlanPicture {
            title: title.to_string(),
            units: units.to_string(),
            ..PlanPicture::default()
        };
        self.write_svg(&pushgrasp_render::plan_svg(model, report, &options))
    }

    /// One (grasp, shape) pair, explained.
    pub fn write_explanation(
        &self,
        part: &Part,
        explanation: &Explanation,
        title: &str,
        units: &str,
    ) -> Result<()> {
        if !self.wanted() {
            return Ok(());
        }
        let options = ExplanationPicture {
            title: title.to_string(),
            units: units.to_string(),
            ..ExplanationPicture::default()
        };
        self.write_svg(&pushgrasp_render::explanation_svg(
            part,
            explanation,
            &options,
        ))
    }

    /// Q*(n) with the point where g* stops changing.
    pub fn write_convergence(&self, label: &str, convergence: &Convergence) -> Result<()> {
        if !self.wanted() {
            return Ok(());
        }
        let options = ConvergencePicture {
            title: format!("Q*(n) for {label}"),
            ..ConvergencePicture::default()
        };
        let curves = [Curve::from_convergence(label, convergence)];
        self.write_svg(&pushgrasp_render::convergence_svg(&curves, &options))
    }
}
