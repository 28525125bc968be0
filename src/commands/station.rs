//! `pushgrasp station`: a long-running grasp service (iceoryx2 and HTTP), and
//! `pushgrasp station status`.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand};
use pushgrasp_events::{Progress, StopReason};
use pushgrasp_run::{Run, RunFailure};
use pushgrasp_station::{
    BackendError, ErrorKind, Failure, Job, PlanCall, Planned, Planner, Station, StationConfig,
    StationRequest, StationResponse, event,
};

use crate::args::{LoadedShape, PlannerArgs, build_model_quietly, input_error, positive_seconds};
use crate::commands::plan::{MAX_WORKERS, plan_document};
use crate::exit::InputError;
use crate::image::VisionArgs;
use crate::run::{record_dir, run_info, watch_signals};

/// The station a name-less `station` or `request` uses.
pub const DEFAULT_STATION: &str = "default";

#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct StationArgs {
    #[command(subcommand)]
    pub command: Option<StationCommand>,

    /// The station's name: its iceoryx2 services are `pushgrasp/station/NAME/...`
    /// (lower-case letters, digits and `-`, at most 20).
    #[arg(long, default_value = DEFAULT_STATION, value_name = "NAME")]
    pub name: String,

    /// Evaluation workers: worker processes of the warm backend, threads per request of
    /// the in-process one (0: one per core; at most 64).
    #[arg(long, default_value_t = 0, value_name = "M", value_parser = crate::args::parse_size)]
    pub workers: usize,

    /// What runs the requests: `warm` (stage processes started once and kept up, restarted
    /// when they die) or `in-process` (stage threads of the station per request; for
    /// debugging).
    #[arg(long, value_enum, default_value_t = BackendKind::Warm, value_name = "BACKEND")]
    pub backend: BackendKind,

    /// Record every request's run to DIR/<run-id>/ (default DIR: ./runs).
    #[arg(long, value_name = "DIR", num_args = 0..=1)]
    pub record: Option<Option<PathBuf>>,

    /// Keep only the last N recorded run directories of this station.
    #[arg(long, value_name = "N", requires = "record", value_parser = crate::args::parse_size)]
    pub retain: Option<usize>,

    /// Also serve HTTP/JSON on this address (e.g. 127.0.0.1:8080; port 0: any free port).
    #[arg(long, value_name = "ADDR")]
    pub http: Option<SocketAddr>,

    /// Requests that may wait; more get a "busy" answer at once.
    #[arg(long, default_value_t = 64, value_name = "N", value_parser = crate::args::parse_size)]
    pub queue: usize,

    /// Answers kept for repeated parts (same part, parameters and seed); 0: no cache.
    #[arg(long, default_value_t = 256, value_name = "N", value_parser = crate::args::parse_size)]
    pub cache: usize,

    /// Warm backend: stage-process restarts allowed in any minute; beyond that the station
    /// stops serving and reports why (`/healthz` 503, `station status`).
    #[arg(long, default_value_t = 20, value_name = "N", value_parser = crate::args::parse_small_count)]
    pub restart_limit: u32,

    /// Seconds a worker may hold a lease before it is given to another worker.
    #[arg(long, default_value_t = 10.0, value_name = "S")]
    pub lease_timeout: f64,

    /// Warm backend: a request whose run brings no news (model, progress, result) for this
    /// many seconds is stalled: every stage process is started again and the request is
    /// retried once. At least twice the lease timeout plus 5 s.
    #[arg(long, default_value_t = 60.0, value_name = "S")]
    pub stall_limit: f64,
}

/// `station --backend`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BackendKind {
    Warm,
    InProcess,
}

#[derive(Debug, Subcommand)]
pub enum StationCommand {
    /// The state of a running station: queue, counts, backend.
    Status {
        /// The station's name.
        #[arg(long, default_value = DEFAULT_STATION, value_name = "NAME")]
        name: String,
        /// Print the status as JSON.
        #[arg(long)]
        json: bool,
    },
}

pub fn run(args: &StationArgs) -> Result<()> {
    match &args.command {
        Some(StationCommand::Status { name, json }) => status(name, *json),
        None => serve(args),
    }
}

fn status(name: &str, json: bool) -> Result<()> {
    pushgrasp_station::check_name(name).map_err(input_error)?;
    let client = pushgrasp_station::ipc::StationClient::connect(name)?;
    let answer = client.call(&StationRequest::Status, Duration::from_secs(10))?;
    let StationResponse::Status(status) = answer else {
        bail!("the station answered a status request with something else");
    };
    if json {
        println!("{}", serde_json::to_string(&status)?);
    } else {
        println!(
            "station {} (pid {}, backend {}, {} workers), up {:.0} s",
            status.name, status.pid, status.backend, status.workers, status.uptime_s
        );
        println!(
            "queue {}/{}, running {}",
            status.queued,
            status.queue_capacity,
            status.running.as_deref().unwrap_or("-")
        );
        println!(
            "answered {}, failed {}, busy {}, cache hits {} ({} entries), restarts {}",
            status.answered,
            status.failed,
            status.rejected_busy,
            status.cache_hits,
            status.cache_entries,
            status.restarts
        );
        if let Some(http) = &status.http {
            println!("http {http}");
        }
        if !status.processes.is_empty() {
            let processes: Vec<String> = status
                .processes
                .iter()
                .map(|p| format!("{} {}", p.name, p.pid))
                .collect();
            println!("processes: {}", processes.join(", "));
        }
        if let Some(problem) = &status.problem {
            println!("UNHEALTHY: {problem}");
        }
    }
    Ok(())
}

fn serve(args: &StationArgs) -> Result<()> {
    pushgrasp_station::check_name(&args.name).map_err(input_error)?;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    if args.workers > MAX_WORKERS {
        bail!(input_error(format!(
            "--workers {} is more than {MAX_WORKERS}",
            args.workers
        )));
    }
    let workers = match args.workers {
        0 => cores.min(MAX_WORKERS),
        n => n,
    } as u32;
    if !(args.lease_timeout.is_finite() && args.lease_timeout > 0.0) {
        bail!(input_error(
            "--lease-timeout must be a positive number of seconds"
        ));
    }
    let stall_limit = positive_seconds("--stall-limit", args.stall_limit)?;
    if args.queue == 0 {
        bail!(input_error("--queue must be at least 1"));
    }
    let signals = watch_signals()?;
    let config = StationConfig {
        name: args.name.clone(),
        queue: args.queue,
        cache_entries: args.cache,
        record_dir: record_dir(&args.record),
        retain: args.retain,
        workers,
    };
    let planner = StationPlanner {
        lease_timeout_ms: (args.lease_timeout * 1000.0).round() as u64,
    };
    let backend: Box<dyn pushgrasp_station::Backend> = match args.backend {
        BackendKind::InProcess => Box::new(pushgrasp_station::InProcessBackend),
        BackendKind::Warm => {
            let exe = std::env::current_exe().context("locating the pushgrasp executable")?;
            let prefix = pushgrasp_station::ipc::warm_prefix(&args.name)?;
            let mut config = pushgrasp_run::WarmConfig::new(exe, prefix, workers);
            config.restart.max_per_minute = args.restart_limit;
            config.stall_limit = stall_limit;
            let warm = pushgrasp_run::WarmHandle::start(config)
                .context("starting the station's stage processes")?;
            Box::new(pushgrasp_station::WarmBackend::new(warm))
        }
    };
    let station =
        Station::start(config, Box::new(planner), backend).context("starting the station")?;
    let ipc = match pushgrasp_station::ipc::IpcServer::start(station.clone()) {
        Ok(ipc) => ipc,
        Err(e) => {
            station.shutdown();
            return Err(e).context(format!("serving station `{}` over iceoryx2", args.name));
        }
    };
    let http = match args.http {
        Some(address) => match pushgrasp_station::http::HttpServer::start(station.clone(), address)
        {
            Ok(http) => Some(http),
            Err(e) => {
                station.shutdown();
                let _ = ipc.stop();
                return Err(e).context(format!("serving HTTP on {address}"));
            }
        },
        None => None,
    };
    event(
        "listening",
        serde_json::json!({
            "name": args.name,
            "service": pushgrasp_station::ipc::service_name(&args.name),
            "http": http.as_ref().map(|h| h.address().to_string()),
        }),
    );
    while !signals.cancel.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(50));
    }
    // Stop intake, answer or cancel what is queued and running, then close the interfaces.
    station.shutdown();
    if let Some(http) = http {
        http.stop();
    }
    let leftovers = ipc.stop();
    event(
        "shutdown",
        serde_json::json!({
            "leftover_shared_memory_files": leftovers.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
        }),
    );
    match signals.received() {
        Some(signal) => Err(anyhow::Error::new(signal).context("the station stopped")),
        None => Ok(()),
    }
}

/// The flags of a request's parameters, parsed exactly as `plan` parses them.
#[derive(Debug, Parser)]
#[command(name = "request", allow_negative_numbers = true)]
struct RequestFlags {
    #[command(flatten)]
    planner: PlannerArgs,
    #[command(flatten)]
    vision: VisionArgs,
}

/// `plan`'s code, behind the station.
struct StationPlanner {
    lease_timeout_ms: u64,
}

fn invalid(error: anyhow::Error) -> Failure {
    let kind = match crate::exit::code_for(&error) {
        crate::exit::INPUT => ErrorKind::InvalidInput,
        _ => ErrorKind::Failed,
    };
    Failure {
        kind,
        message: crate::exit::describe(&error),
    }
}

fn parse_flags(call: &PlanCall) -> Result<RequestFlags, Failure> {
    let mut argv = vec!["request".to_string()];
    argv.extend(call.params.to_flags());
    if let Some(photo) = &call.image {
        let mut push = |flag: &str, value: Option<String>| {
            if let Some(v) = value {
                argv.push(flag.to_string());
                argv.push(v);
            }
        };
        push("--threshold", photo.threshold.clone());
        push("--polarity", photo.polarity.clone());
        push("--pick", photo.pick.clone());
        push("--scale", photo.scale.map(|v| v.to_string()));
        push("--image-di", photo.image_di.map(|v| v.to_string()));
        push("--min-blob", photo.min_blob.map(|v| v.to_string()));
    }
    RequestFlags::try_parse_from(argv).map_err(|e| {
        let text = e.render().to_string();
        let first = text.lines().next().unwrap_or_default();
        Failure {
            kind: match crate::exit::code_for_clap(&e) {
                crate::exit::INPUT => ErrorKind::InvalidInput,
                _ => ErrorKind::BadRequest,
            },
            message: first.strip_prefix("error: ").unwrap_or(first).to_string(),
        }
    })
}

/// The part of a request, loaded and checked as `plan` loads its shape flags.
fn load_shape(call: &PlanCall, vision: &VisionArgs) -> Result<LoadedShape> {
    let com = call.com.map(|[x, y]| pushgrasp_core::Point::new(x, y));
    if let Some(point) = com
        && !(point.x.is_finite() && point.y.is_finite())
    {
        bail!(input_error("`com` must be a finite point"));
    }
    let given = [
        call.shape.is_some(),
        call.builtin.is_some(),
        call.image.is_some(),
    ];
    if given.iter().filter(|g| **g).count() > 1 {
        bail!(input_error(
            "give the part once: `shape`, `builtin` or `image`"
        ));
    }
    if let Some(photo) = &call.image {
        let outline = vision.contour_bytes(&photo.bytes, com)?;
        let name = photo.name.as_deref().unwrap_or("image");
        let image = vision.request(photo.bytes.clone());
        return Ok(LoadedShape::from_photo(outline, name, image, com));
    }
    let file = match (&call.shape, &call.builtin) {
        (Some(shape), _) => {
            pushgrasp_shapes::ShapeFile::from_json_str_with_name(&shape.to_string(), "request")
                .map_err(|e| InputError(e.to_string()))
                .context("the request's shape")?
        }
        (None, name) => {
            let name = name.as_deref().unwrap_or(pushgrasp_shapes::DEFAULT_SHAPE);
            pushgrasp_shapes::builtin(name).ok_or_else(|| {
                InputError(format!(
                    "unknown built-in shape `{name}`; available: {}",
                    pushgrasp_shapes::builtin_names().join(", ")
                ))
            })?
        }
    };
    Ok(LoadedShape::from_file(file, com))
}

impl Planner for StationPlanner {
    fn plan(&self, call: &PlanCall, job: &Job<'_>) -> Result<Planned, Failure> {
        let flags = parse_flags(call)?;
        let shape = load_shape(call, &flags.vision).map_err(invalid)?;
        let params = flags.planner.params_for(&shape);
        let mode = job.backend.mode();
        let mut info = run_info(&job.run_id, &params, job.backend.mode_name(), job.workers);
        info.lease_timeout_ms = self.lease_timeout_ms;
        let requested = params.perturbations;
        let mut run = Run::new(info, shape.request(params.clone()), job.workers, mode);
        run.cancel = job.cancel.clone();
        run.record_dir = job.record_dir.clone();
        run.deadline = job.deadline;
        let start = Instant::now();
        let mut executed = job.backend.execute(&run, &mut |_: &Progress| {});
        // The answer's document needs the model. A warm run hands back the one the contour
        // stage built (what validation changed in the input is not in the model event: it
        // is taken from the request), so it is not built twice on the two cores the stages
        // plan on. Otherwise, and when the run failed, it is built here: a part it cannot
        // be built for gets the message `plan` gives.
        let carried = executed.as_mut().ok().and_then(|f| f.model.take());
        let model = match carried.zip(pushgrasp_core::Polygon::validate(&shape.vertices).ok()) {
            Some((mut model, (_, report))) => {
                model.input_report = report;
                model
            }
            None => std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                build_model_quietly(&shape, params.clone())
            }))
            .map_err(|_| Failure {
                kind: ErrorKind::Failed,
                message: "building the object model panicked".into(),
            })?
            .map_err(invalid)?,
        };
        let finished = match executed {
            Ok(finished) => finished,
            Err(BackendError::Run(RunFailure::Cancelled)) => {
                return Err(Failure {
                    kind: ErrorKind::Cancelled,
                    message: "the request was cancelled while it ran; any recording was \
                              finished cleanly"
                        .into(),
                });
            }
            Err(e) => {
                return Err(invalid(
                    anyhow::Error::new(e).context("the planning pipeline failed"),
                ));
            }
        };
        let deadline_hit = finished.stop == Some(StopReason::Deadline);
        let elapsed = start.elapsed().as_secs_f64();
        let report = &finished.result.report;
        let (document, _) = plan_document(
            &shape,
            &model,
            report,
            elapsed,
            job.workers as usize,
            job.run_id.clone(),
            &finished,
        );
        let mut text = String::new();
        if deadline_hit {
            text.push_str(&format!(
                "STOPPED BY THE DEADLINE after {} of {requested} perturbations: the best result \
                 so far\n",
                report.perturbations
            ));
        }
        text.push_str(&document.render_text(report, call.top.unwrap_or(10)));
        if let Some(dir) = &finished.run_dir {
            text.push_str(&format!("recorded to {}\n", dir.display()));
        }
        let result = serde_json::to_value(&document).map_err(|e| Failure {
            kind: ErrorKind::Failed,
            message: format!("encoding the result: {e}"),
        })?;
        Ok(Planned {
            result,
            text,
            run_dir: finished.run_dir.clone(),
            deadline_hit,
        })
    }
}

/// The answer's `station` block merged into the `plan --json` document (what
/// `pushgrasp request --json` prints).
pub fn with_station_block(result: &serde_json::Value, block: &serde_json::Value) -> String {
    let mut document = result.clone();
    if let Some(object) = document.as_object_mut() {
        object.insert("station".into(), block.clone());
    }
    document.to_string()
}
