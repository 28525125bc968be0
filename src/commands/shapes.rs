//! `pushgrasp shapes`: the built-in part library.

use anyhow::Result;
use clap::Args;
use pushgrasp_core::{Point, Polygon};

use crate::args::input_error;

#[derive(Debug, Args)]
pub struct ShapesArgs {
    /// Print this built-in part as a shape file (JSON) instead of the list.
    #[arg(value_name = "NAME")]
    pub name: Option<String>,

    /// Print the list as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, serde::Serialize)]
struct Entry {
    name: String,
    description: String,
    vertices: usize,
    r_max: f64,
    d_max: f64,
    center_of_mass_given: bool,
}

pub fn run(args: &ShapesArgs) -> Result<()> {
    if let Some(name) = &args.name {
        let json = pushgrasp_shapes::builtin_json(name).ok_or_else(|| {
            input_error(format!(
                "unknown built-in shape `{name}`; available: {}",
                pushgrasp_shapes::builtin_names().join(", ")
            ))
        })?;
        print!("{json}");
        return Ok(());
    }
    let mut entries = Vec::new();
    for file in pushgrasp_shapes::all_builtins() {
        let points: Vec<Point> = file
            .vertices
            .iter()
            .map(|&[x, y]| Point::new(x, y))
            .collect();
        let polygon = Polygon::new(&points)
            .map_err(|e| anyhow::anyhow!("built-in shape {} is invalid: {e}", file.name))?;
        entries.push(Entry {
            name: file.name,
            description: file.description,
            vertices: polygon.len(),
            r_max: polygon.max_radius(),
            d_max: polygon.max_diameter(),
            center_of_mass_given: file.center_of_mass.is_some(),
        });
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&entries)?);
    } else {
        println!(
            "{:<16} {:>8} {:>7} {:>7} {:>4}  description",
            "name", "vertices", "R_max", "D_max", "CoM"
        );
        for e in &entries {
            println!(
                "{:<16} {:>8} {:>7.1} {:>7.1} {:>4}  {}",
                e.name,
                e.vertices,
                e.r_max,
                e.d_max,
                if e.center_of_mass_given { "set" } else { "-" },
                e.description
            );
        }
        println!("\n(units: px; CoM `set` = nominal centre of mass given off the area centroid)");
    }
    Ok(())
}
