//! Running the pipeline from the command line: run identity, signals, progress.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result};
use pushgrasp_core::PlanParams;
use pushgrasp_events::{Progress, RunInfo};

/// Where `--record` with no directory writes.
pub const DEFAULT_RECORD_DIR: &str = "runs";

/// A fresh run id: UTC time plus a short random suffix, e.g. `20261212T214501Z-3fa2`.
pub fn new_run_id() -> String {
    let now = time::OffsetDateTime::now_utc();
    // 16 bits from the OS's random source tell apart runs started in the same
    // second; should it fail, the clock's nanoseconds and the process id do.
    let suffix = getrandom::u32()
        .unwrap_or_else(|_| now.nanosecond() ^ std::process::id().wrapping_mul(2_654_435_761))
        & 0xffff;
    format!(
        "{:04}{:02}{:02}T{:02}{:02}{:02}Z-{suffix:04x}",
        now.year(),
        u8::from(now.month()),
        now.day(),
        now.hour(),
        now.minute(),
        now.second()
    )
}

/// The run's identity record.
pub fn run_info(run_id: &str, params: &PlanParams, mode: &str, workers: u32) -> RunInfo {
    RunInfo {
        run_id: run_id.to_string(),
        pushgrasp_version: env!("CARGO_PKG_VERSION").to_string(),
        git_commit: env!("PUSHGRASP_GIT_COMMIT").to_string(),
        command_line: std::env::args().collect(),
        mode: mode.to_string(),
        workers,
        seed: params.seed,
        params: params.clone(),
        started_unix_ns: SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_nanos() as u64)
            .unwrap_or(0),
        // Leases big enough to keep round trips rare, small enough that the
        // workers finish together: about four leases per worker, 4 to 32 each.
        batch_size: (params.perturbations as u64 / (4 * u64::from(workers.max(1)))).clamp(4, 32),
        lease_timeout_ms: 10_000,
        progress_every: 0,
        leases_per_worker: 2,
        protocol: RunInfo::CURRENT_PROTOCOL,
        workers_draw: true,
    }
}

/// SIGINT and SIGTERM while a run is under way: a cancel flag the stages
/// watch (so they finish their logs and stop) and which signal came last.
pub struct Signals {
    pub cancel: Arc<AtomicBool>,
    last: Arc<AtomicUsize>,
}

impl Signals {
    /// The signal that cancelled the run, if one did.
    pub fn received(&self) -> Option<crate::exit::Interrupted> {
        match self.last.load(Ordering::Relaxed) {
            0 if !self.cancel.load(Ordering::Relaxed) => None,
            s if s == signal_hook::consts::SIGTERM as usize => {
                Some(crate::exit::Interrupted::Terminated)
            }
            // A cancel without a recorded signal came through the shared-memory
            // library's own handler, which it installs for SIGINT and SIGTERM
            // alike; Ctrl-C is by far the likelier.
            _ => Some(crate::exit::Interrupted::Interrupted),
        }
    }
}

/// Watches SIGINT and SIGTERM (see [`Signals`]).
pub fn watch_signals() -> Result<Signals> {
    // Let the shared-memory library install its handler first (its first
    // query does): our handlers, registered after it, then run before it and
    // chain to it, so both it and we see every signal and we know which one.
    let _ = pushgrasp_ipc::termination_requested();
    let cancel = Arc::new(AtomicBool::new(false));
    let last = Arc::new(AtomicUsize::new(0));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register_usize(signal, last.clone(), signal as usize)
            .context("installing the signal handler")?;
        signal_hook::flag::register(signal, cancel.clone())
            .context("installing the signal handler")?;
    }
    Ok(Signals { cancel, last })
}

/// The progress of `plan`: a bar on a terminal, JSON Lines with `--json`.
///
/// The bar's line fits the terminal (the bar itself takes what the text
/// leaves, so a 70-column terminal never wraps a number), with the ETA and
/// rates in SI units ("2.0 M eval/s"). At the end it is replaced by one
/// summary line that stays on screen.
pub struct ProgressView {
    bar: Option<indicatif::ProgressBar>,
    json: bool,
    last: std::sync::Mutex<Option<Progress>>,
}

/// A rate with an SI prefix and three significant digits: `2.0 M`, `850 k`, `12.5`.
pub fn human_rate(per_second: f64) -> String {
    if !per_second.is_finite() || per_second <= 0.0 {
        return "0".to_string();
    }
    let digits = |value: f64| -> usize { if value >= 100.0 { 0 } else { 1 } };
    // The prefix is chosen after rounding, so that 999,999 reads "1.0 M", not "1000 k".
    let shown = |value: f64| {
        let scale = if digits(value) == 0 { 1.0 } else { 10.0 };
        (value * scale).round() / scale
    };
    let (value, prefix) = [
        (1.0, ""),
        (1e3, " k"),
        (1e6, " M"),
        (1e9, " G"),
        (1e12, " T"),
    ]
    .into_iter()
    .map(|(scale, prefix)| (per_second / scale, prefix))
    .find(|&(value, prefix)| shown(value) < 1000.0 || prefix == " T")
    .unwrap_or((per_second, ""));
    let digits = digits(shown(value));
    format!("{value:.digits$}{prefix}")
}

/// The bar's message: rate, `g*` and `Q*`, short enough for 70 columns.
fn progress_message(p: &Progress) -> String {
    format!(
        "{} eval/s  g* {}  Q* {:.1}%",
        human_rate(p.evaluations_per_second),
        p.best.map_or("-".to_string(), |b| b.to_string()),
        p.q_star
    )
}

/// The line that stays when the run is over.
fn summary_line(p: &Progress, elapsed: std::time::Duration) -> String {
    format!(
        "N = {}/{} in {:.2} s, {} eval/s, g* {}, Q* {:.1}%",
        p.done,
        p.total,
        elapsed.as_secs_f64(),
        human_rate(p.evaluations_per_second),
        p.best.map_or("-".to_string(), |b| b.to_string()),
        p.q_star
    )
}

impl ProgressView {
    pub fn new(total: u64, json: bool, quiet: bool) -> ProgressView {
        use std::io::IsTerminal;
        let bar = (!json && !quiet && std::io::stderr().is_terminal()).then(|| {
            let bar = indicatif::ProgressBar::new(total);
            // `wide_bar` takes the columns the text leaves: the line never wraps.
            let style = indicatif::ProgressStyle::with_template(
                "{wide_bar:.cyan/blue} {pos}/{len}  {msg}  ETA {eta}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar());
            bar.set_style(style);
            bar
        });
        ProgressView {
            bar,
            json: json && !quiet,
            last: std::sync::Mutex::new(None),
        }
    }

    pub fn update(&self, p: &Progress) {
        if let Some(bar) = &self.bar {
            bar.set_position(p.done);
            bar.set_message(progress_message(p));
            if let Ok(mut last) = self.last.lock() {
                *last = Some(p.clone());
            }
        }
        if self.json {
            let line = serde_json::json!({ "type": "progress", "data": p });
            eprintln!("{line}");
        }
    }

    pub fn finish(&self) {
        if let Some(bar) = &self.bar {
            let last = self.last.lock().ok().and_then(|l| l.clone());
            match last {
                Some(p) => {
                    bar.set_style(
                        indicatif::ProgressStyle::with_template("{msg}")
                            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
                    );
                    bar.finish_with_message(summary_line(&p, bar.elapsed()));
                }
                None => bar.finish_and_clear(),
            }
        }
    }
}

/// `--record` resolved: `None` when not recording.
pub fn record_dir(record: &Option<Option<PathBuf>>) -> Option<PathBuf> {
    record.as_ref().map(|d| {
        d.clone()
            .unwrap_or_else(|| PathBuf::from(DEFAULT_RECORD_DIR))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_id_is_the_utc_time_and_a_random_hex_suffix() {
        let before = time::OffsetDateTime::now_utc();
        let ids: Vec<String> = (0..16).map(|_| new_run_id()).collect();
        let after = time::OffsetDateTime::now_utc();
        for id in &ids {
            let (stamp, suffix) = id.split_once("Z-").expect("YYYYMMDDTHHMMSSZ-xxxx");
            assert_eq!(stamp.len(), 15, "{id}");
            assert_eq!(&stamp[8..9], "T", "{id}");
            assert!(
                stamp[..8]
                    .bytes()
                    .chain(stamp[9..].bytes())
                    .all(|b| b.is_ascii_digit())
            );
            assert_eq!(suffix.len(), 4, "{id}");
            assert!(
                suffix
                    .bytes()
                    .all(|b| b.is_ascii_hexdigit() && !b.is_ascii_uppercase())
            );
            let seconds = |t: time::OffsetDateTime| {
                format!(
                    "{:04}{:02}{:02}T{:02}{:02}{:02}",
                    t.year(),
                    u8::from(t.month()),
                    t.day(),
                    t.hour(),
                    t.minute(),
                    t.second()
                )
            };
            assert!(
                (seconds(before).as_str()..=seconds(after).as_str()).contains(&stamp),
                "{id} not between {before:?} and {after:?}"
            );
        }
        // 16 draws of 16 random bits: all the same only with odds of 2^-240.
        let first = &ids[0][17..];
        assert!(ids.iter().any(|id| &id[17..] != first), "{ids:?}");
    }

    #[test]
    fn rates_have_si_prefixes() {
        assert_eq!(human_rate(2_012_345.0), "2.0 M");
        assert_eq!(human_rate(850_000.0), "850 k");
        assert_eq!(human_rate(12_500.0), "12.5 k");
        assert_eq!(human_rate(3.66e6), "3.7 M");
        assert_eq!(human_rate(42.0), "42.0");
        assert_eq!(human_rate(f64::NAN), "0");
        assert_eq!(human_rate(999_999.0), "1.0 M");
        assert_eq!(human_rate(999.96), "1.0 k");
        assert_eq!(human_rate(99.96), "100");
        assert_eq!(human_rate(5e15), "5000 T");
    }

    #[test]
    fn the_text_of_the_bar_fits_70_columns_with_room_for_a_bar() {
        let p = Progress {
            done: 100_000,
            total: 100_000,
            best: Some(12_345),
            q_star: 100.0,
            evaluations_per_second: 999e9,
        };
        // pos/len + message + ETA, as in the template.
        let text = format!("{}/{}  {}  ETA 59m", p.done, p.total, progress_message(&p));
        assert!(
            text.chars().count() <= 60,
            "{} columns: {text}",
            text.chars().count()
        );
        let line = summary_line(&p, std::time::Duration::from_secs(3));
        assert!(line.chars().count() <= 70, "{line}");
    }
}
