//! `pushgrasp log export RUN_DIR --out view.mcap`: a JSON-encoded copy of a
//! recorded run for Foxglove (and any generic MCAP reader), plus the channels
//! a person debugging a grasp wants to plot. The run's own logs stay as they
//! are (byte-exact CBOR); this writes a new file.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use pushgrasp_events::Event;
use pushgrasp_log::{JsonLogWriter, RunLog};
use serde_json::json;

use crate::exit::{Damaged, InputError};

/// Perturbations drawn in the exported scene.
const SCENE_PERTURBATIONS: u64 = 30;

/// What `export` wrote, for the summary line and `--json`.
#[derive(Debug, serde::Serialize)]
pub struct ExportSummary {
    pub output: PathBuf,
    pub files: usize,
    pub copied_messages: usize,
    pub derived_messages: usize,
    pub skipped_messages: usize,
    pub units: String,
    pub metres_per_unit: f64,
    pub warnings: Vec<String>,
    /// The stage logs that are damaged, unfinished or unreadable (exported in part or
    /// left out): the export is written all the same, and the command exits 5.
    pub damaged: Vec<String>,
}

/// The metres per polygon unit of the run's part: from its units (`mm`
/// from CAD, a scaled photo or a shape file in millimetres), or for a part
/// in pixels from `mm_per_px`.
fn scene_scale(units: &str, mm_per_px: Option<f64>, warnings: &mut Vec<String>) -> Result<f64> {
    if let Some(s) = mm_per_px
        && !(s.is_finite() && s > 0.0)
    {
        bail!(InputError(format!(
            "--scale must be a positive number of millimetres per pixel, got {s}"
        )));
    }
    match (pushgrasp_scene::metres_per_unit(units), mm_per_px) {
        (Some(m), None) => Ok(m),
        (Some(m), Some(_)) => {
            warnings.push(format!(
                "the part is already in {units}; --scale (for parts in pixels) is ignored"
            ));
            Ok(m)
        }
        (None, Some(s)) => Ok(s * 0.001),
        (None, None) => {
            warnings.push(format!(
                "the part is in `{units}`, which has no length: drawn at 1 {units} = 1 mm; give --scale MM_PER_PX for its true size"
            ));
            Ok(0.001)
        }
    }
}

/// The exported topic of a logged channel: `/<stage>/...` of file
/// `worker-1.mcap` becomes `/worker-1/...`, so that instances stay apart.
fn exported_topic(file_stem: &str, stage: &str, topic: &str) -> String {
    match topic.strip_prefix(&format!("/{stage}")) {
        Some(rest) if rest.is_empty() || rest.starts_with('/') => format!("/{file_stem}{rest}"),
        _ => format!("/{file_stem}{topic}"),
    }
}

/// The typed events the derived channels are built from.
#[derive(Default)]
struct Gathered {
    model: Option<(u64, pushgrasp_events::ObjectModel)>,
    result: Option<(u64, pushgrasp_events::PlanResult)>,
    progress: Vec<(u64, pushgrasp_events::Progress)>,
    /// Log times at which the aggregate stage received evaluation results.
    folded: Vec<u64>,
    first_time: Option<u64>,
    last_time: u64,
}

pub fn export(run_dir: &Path, out: &Path, mm_per_px: Option<f64>) -> Result<ExportSummary> {
    let run = pushgrasp_log::read_run(run_dir)
        .map_err(crate::exit::log_error)
        .with_context(|| format!("reading run directory {}", run_dir.display()))?;
    if run.files.is_empty() && !run.unreadable.is_empty() {
        let names: Vec<String> = run
            .unreadable
            .iter()
            .map(|(file, error)| format!("{} ({error})", file.file_name))
            .collect();
        bail!(Damaged(format!(
            "{}: no stage log is readable: {}",
            run_dir.display(),
            names.join(", ")
        )));
    }
    if run.files.is_empty() {
        bail!(InputError(format!(
            "{} holds no readable stage logs (<stage>[-<instance>].mcap)",
            run_dir.display()
        )));
    }
    let mut warnings = Vec::new();
    let mut damaged = Vec::new();
    for (file, error) in &run.unreadable {
        warnings.push(format!(
            "{} is not readable and is left out: {error}",
            file.file_name
        ));
        damaged.push(format!("{} (unreadable: {error})", file.file_name));
    }
    for f in &run.files {
        if let Some(recovery) = f.log.status.recovery() {
            warnings.push(format!(
                "{} is not a finished log; exporting what could be read",
                f.file.file_name
            ));
            damaged.push(format!("{} ({})", f.file.file_name, recovery.describe()));
        }
    }
    let mut writer =
        JsonLogWriter::create(out).with_context(|| format!("creating {}", out.display()))?;
    if let Some(info) = run
        .files
        .iter()
        .find(|f| f.file.name.stage == "plan")
        .or(run.files.first())
        .and_then(|f| f.log.run_info())
    {
        writer.write_metadata(pushgrasp_log::RUN_INFO, info)?;
    }

    let (copied, skipped, gathered) = copy_channels(&run, &mut writer, &mut warnings)?;
    let units = gathered
        .model
        .as_ref()
        .map(|(_, m)| m.units.clone())
        .unwrap_or_else(|| "px".into());
    let metres_per_unit = scene_scale(&units, mm_per_px, &mut warnings)?;
    let derived = write_derived(&mut writer, &gathered, metres_per_unit, &mut warnings)?;
    writer.write_metadata(
        "export",
        &BTreeMap::from([
            ("source".to_string(), run_dir.display().to_string()),
            ("units".to_string(), units.clone()),
            ("metres_per_unit".to_string(), metres_per_unit.to_string()),
        ]),
    )?;
    writer
        .finish()
        .with_context(|| format!("finishing {}", out.display()))?;
    Ok(ExportSummary {
        output: out.to_path_buf(),
        files: run.files.len(),
        copied_messages: copied,
        derived_messages: derived,
        skipped_messages: skipped,
        units,
        metres_per_unit,
        warnings,
        damaged,
    })
}

/// Copies every logged message as JSON, in merged log-time order, and
/// gathers the events the derived channels need. `/plan/viz` is left out:
/// it is drawn in polygon units, and `/scene` replaces it at true size.
fn copy_channels(
    run: &RunLog,
    writer: &mut JsonLogWriter,
    warnings: &mut Vec<String>,
) -> Result<(usize, usize, Gathered)> {
    // (file name, channel id) -> exported channel id, or None when left out.
    let mut channels: BTreeMap<(String, u16), Option<u16>> = BTreeMap::new();
    for f in &run.files {
        let stem = f.file.file_name.trim_end_matches(".mcap");
        for c in &f.log.channels {
            let exported = if c.topic == "/plan/viz" {
                None
            } else {
                let schema = f.log.schema(c.schema_id);
                let schema_id = match (c.message_encoding.as_str(), schema) {
                    ("cbor", Some(s)) => {
                        let data = pushgrasp_log::json_form_schema(&s.data)
                            .unwrap_or_else(|| b"{}".to_vec());
                        writer.add_schema(&s.name, &data)?
                    }
                    ("json", Some(s)) => writer.add_schema(&s.name, &s.data)?,
                    _ => 0,
                };
                let topic = exported_topic(stem, &f.file.name.stage, &c.topic);
                Some(writer.add_channel(&topic, schema_id, &c.metadata)?)
            };
            channels.insert((f.file.file_name.clone(), c.id), exported);
        }
    }
    let (mut copied, mut skipped) = (0, 0);
    let mut gathered = Gathered::default();
    for m in run.merged() {
        let (file, message) = (m.file, m.message);
        gathered.first_time.get_or_insert(message.log_time);
        gathered.last_time = gathered.last_time.max(message.log_time);
        let Some(&Some(channel)) = channels.get(&(file.file_name.clone(), message.channel_id))
        else {
            continue;
        };
        let data = match &*message.message_encoding {
            "cbor" => match pushgrasp_log::cbor_bytes_to_json(&message.data) {
                Ok(json) => serde_json::to_vec(&json)?,
                Err(_) => {
                    skipped += 1;
                    continue;
                }
            },
            "json" => message.data.clone(),
            _ => {
                skipped += 1;
                continue;
            }
        };
        writer.write(channel, message.log_time, &data)?;
        copied += 1;
        if message.schema_name.as_deref() == Some(pushgrasp_events::MESSAGE_REF_SCHEMA) {
            // A result the aggregator logged by reference (protocol 4) was folded then too.
            if let Ok(reference) = pushgrasp_events::MessageRef::decode(&message.data)
                && reference.header.schema == "pushgrasp.EvalResult"
                && file.name.stage == "aggregate"
            {
                gathered.folded.push(message.log_time);
            }
        } else if message.message_encoding.as_ref() == "cbor"
            && let Ok(decoded) = pushgrasp_events::decode(&message.data)
        {
            gather(
                &mut gathered,
                &file.name.stage,
                &message.topic,
                message.log_time,
                decoded.event,
            );
        }
    }
    if skipped > 0 {
        warnings.push(format!(
            "{skipped} logged messages are not decodable (CBOR) and were left out"
        ));
    }
    Ok((copied, skipped, gathered))
}

fn gather(g: &mut Gathered, stage: &str, topic: &str, time: u64, event: Event) {
    match event {
        Event::ObjectModel(m) if g.model.is_none() => g.model = Some((time, *m)),
        Event::PlanResult(r) if g.result.is_none() => g.result = Some((time, *r)),
        // The aggregate stage's own view; other stages log copies of the same events.
        Event::Progress(p) if stage == "aggregate" && topic.contains("/out/") => {
            g.progress.push((time, p));
        }
        Event::EvalResult(_) if stage == "aggregate" => g.folded.push(time),
        _ => {}
    }
}

/// JSON Schema of a flat object of the given `(field, type)` pairs, all required.
fn flat_schema(title: &str, description: &str, fields: &[(&str, serde_json::Value)]) -> Vec<u8> {
    let properties: serde_json::Map<String, serde_json::Value> = fields
        .iter()
        .map(|(k, v)| ((*k).to_string(), v.clone()))
        .collect();
    let required: Vec<&str> = fields.iter().map(|(k, _)| *k).collect();
    serde_json::to_vec(&json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "description": description,
        "type": "object",
        "properties": properties,
        "required": required,
        "additionalProperties": false,
    }))
    .unwrap_or_default()
}

fn number(description: &str) -> serde_json::Value {
    json!({"type": "number", "description": description})
}

fn integer(description: &str) -> serde_json::Value {
    json!({"type": "integer", "minimum": 0, "description": description})
}

fn nullable_integer(description: &str) -> serde_json::Value {
    json!({"type": ["integer", "null"], "minimum": 0, "description": description})
}

/// `/scene`, `/plot/q_star`, `/plot/gstar`, `/plot/progress` and `/result/grasps`.
fn write_derived(
    writer: &mut JsonLogWriter,
    g: &Gathered,
    metres_per_unit: f64,
    warnings: &mut Vec<String>,
) -> Result<usize> {
    let mut written = 0;
    let start = g.first_time.unwrap_or(0);
    let report = g.result.as_ref().map(|(t, r)| (*t, &r.report));

    // The scene: the part and perturbations when the model is known, the ranked plan at the end.
    match &g.model {
        Some((model_time, event)) => match event.to_model() {
            Ok(model) => {
                let schema = writer.add_schema(
                    pushgrasp_scene::FOXGLOVE_SCENE_UPDATE_SCHEMA_NAME,
                    pushgrasp_scene::FOXGLOVE_SCENE_UPDATE_SCHEMA.as_bytes(),
                )?;
                let meta = BTreeMap::from([
                    ("units".to_string(), event.units.clone()),
                    ("metres_per_unit".to_string(), metres_per_unit.to_string()),
                ]);
                let channel = writer.add_channel("/scene", schema, &meta)?;
                let shown = SCENE_PERTURBATIONS.min(model.params.perturbations as u64);
                let perturbations: Vec<_> = (0..shown).map(|k| model.perturbation(k)).collect();
                let first = pushgrasp_scene::foxglove_scene_update_json(
                    &model,
                    None,
                    &perturbations,
                    *model_time,
                    metres_per_unit,
                );
                writer.write(channel, *model_time, &first)?;
                written += 1;
                if let Some((time, report)) = report {
                    let last = pushgrasp_scene::foxglove_scene_update_json(
                        &model,
                        Some(report),
                        &perturbations,
                        time,
                        metres_per_unit,
                    );
                    writer.write(channel, time, &last)?;
                    written += 1;
                }
            }
            Err(e) => warnings.push(format!(
                "the logged object model does not rebuild ({e}); no /scene"
            )),
        },
        None => warnings.push("the run has no object model; no /scene".into()),
    }

    // Q*(n) and g*(n), one message per perturbation folded.
    if let Some((result_time, report)) = report {
        let q_schema = writer.add_schema(
            "pushgrasp.export.QStar",
            &flat_schema(
                "pushgrasp.export.QStar",
                "Q* after the first n perturbations (percent)",
                &[
                    ("n", integer("perturbations folded")),
                    ("q_star", number("Q* in percent")),
                ],
            ),
        )?;
        let g_schema = writer.add_schema(
            "pushgrasp.export.GStar",
            &flat_schema(
                "pushgrasp.export.GStar",
                "g*, the best candidate, after the first n perturbations",
                &[
                    ("n", integer("perturbations folded")),
                    ("grasp", integer("candidate index of g*")),
                ],
            ),
        )?;
        let q_channel = writer.add_channel("/plot/q_star", q_schema, &BTreeMap::new())?;
        let g_channel = writer.add_channel("/plot/gstar", g_schema, &BTreeMap::new())?;
        let c = &report.convergence;
        for (i, (&q, &best)) in c.q_star.iter().zip(&c.best).enumerate() {
            // The time the n-th result reached the aggregate stage (results are
            // folded in k order, so this is when Q*(n) could first be known).
            let time = g
                .folded
                .get(i)
                .copied()
                .unwrap_or(result_time)
                .min(result_time);
            let n = i + 1;
            writer.write(
                q_channel,
                time,
                &serde_json::to_vec(&json!({"n": n, "q_star": q}))?,
            )?;
            writer.write(
                g_channel,
                time,
                &serde_json::to_vec(&json!({"n": n, "grasp": best}))?,
            )?;
            written += 2;
        }

        // Every grasp's Q at the end.
        let grasp_item = json!({
            "type": "object",
            "properties": {
                "index": integer("candidate index"),
                "q": number("Q in percent"),
                "ci95_low": number("lower end of the 95% confidence interval of Q, percent"),
                "ci95_high": number("upper end of the 95% confidence interval of Q, percent"),
                "successes": integer("perturbations on which the grasp succeeded"),
                "evaluations": integer("perturbations it was evaluated on"),
            },
            "required": ["index", "q", "ci95_low", "ci95_high", "successes", "evaluations"],
            "additionalProperties": false,
        });
        let r_schema = writer.add_schema(
            "pushgrasp.export.GraspQualities",
            &flat_schema(
                "pushgrasp.export.GraspQualities",
                "Every candidate's Q at the end of the run, in candidate order",
                &[
                    ("perturbations", integer("perturbations folded")),
                    ("best", nullable_integer("g*")),
                    ("q_star", number("Q* in percent")),
                    ("grasps", json!({"type": "array", "items": grasp_item})),
                ],
            ),
        )?;
        let r_channel = writer.add_channel("/result/grasps", r_schema, &BTreeMap::new())?;
        let grasps: Vec<_> = report
            .grasps
            .iter()
            .map(|q| {
                json!({
                    "index": q.index,
                    "q": q.q,
                    "ci95_low": q.ci95.0,
                    "ci95_high": q.ci95.1,
                    "successes": q.successes,
                    "evaluations": q.evaluations,
                })
            })
            .collect();
        let message = json!({
            "perturbations": report.perturbations,
            "best": report.best,
            "q_star": report.q_star,
            "grasps": grasps,
        });
        writer.write(r_channel, result_time, &serde_json::to_vec(&message)?)?;
        written += 1;
    } else {
        warnings.push(
            "the run has no plan result; no /plot/q_star, /plot/gstar or /result/grasps".into(),
        );
    }

    // Progress, flat, for the Plot panel.
    if !g.progress.is_empty() {
        let p_schema = writer.add_schema(
            "pushgrasp.export.Progress",
            &flat_schema(
                "pushgrasp.export.Progress",
                "The aggregate stage's progress",
                &[
                    ("done", integer("perturbations folded")),
                    ("total", integer("perturbations planned")),
                    ("percent", number("done / total in percent")),
                    ("best", nullable_integer("current g*")),
                    ("q_star", number("current Q* in percent")),
                    (
                        "evaluations_per_second",
                        number("grasp-perturbation evaluations per second"),
                    ),
                    (
                        "elapsed_s",
                        number("seconds since the run's first logged message"),
                    ),
                ],
            ),
        )?;
        let p_channel = writer.add_channel("/plot/progress", p_schema, &BTreeMap::new())?;
        for (time, p) in &g.progress {
            let percent = if p.total > 0 {
                100.0 * p.done as f64 / p.total as f64
            } else {
                0.0
            };
            let message = json!({
                "done": p.done,
                "total": p.total,
                "percent": percent,
                "best": p.best,
                "q_star": p.q_star,
                "evaluations_per_second": finite_or_zero(p.evaluations_per_second),
                "elapsed_s": time.saturating_sub(start) as f64 * 1e-9,
            });
            writer.write(p_channel, *time, &serde_json::to_vec(&message)?)?;
            written += 1;
        }
    }
    Ok(written)
}

fn finite_or_zero(v: f64) -> f64 {
    if v.is_finite() { v } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn topics_name_their_file() {
        assert_eq!(
            exported_topic("worker-1", "worker", "/worker/out/eval_result"),
            "/worker-1/out/eval_result"
        );
        assert_eq!(
            exported_topic("plan", "plan", "/plan/in/progress"),
            "/plan/in/progress"
        );
        assert_eq!(
            exported_topic("aggregate", "aggregate", "/other"),
            "/aggregate/other"
        );
    }

    #[test]
    fn pixels_need_a_scale_and_millimetres_do_not() {
        let mut w = Vec::new();
        assert_eq!(scene_scale("mm", None, &mut w).unwrap_or(0.0), 0.001);
        assert!(w.is_empty());
        assert_eq!(scene_scale("px", Some(0.2), &mut w).unwrap_or(0.0), 0.0002);
        assert!(w.is_empty());
        assert_eq!(scene_scale("px", None, &mut w).unwrap_or(0.0), 0.001);
        assert_eq!(
            w.len(),
            1,
            "an unscaled pixel part is drawn at 1 px = 1 mm, with a warning"
        );
        assert!(scene_scale("px", Some(-1.0), &mut w).is_err());
    }
}
