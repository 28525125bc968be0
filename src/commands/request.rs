//! `pushgrasp request`: ask a running station for a plan, with `plan`'s shape and parameter
//! flags, and print what `plan` prints.

use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::Args;
use pushgrasp_core::Weighting;
use pushgrasp_station::{
    ErrorKind, PhotoInput, PlanCall, PlanParameters, StationRequest, StationResponse,
};

use crate::args::{PlannerArgs, ShapeArgs, input_error, positive_seconds};
use crate::commands::station::{DEFAULT_STATION, with_station_block};
use crate::exit::InputError;

#[derive(Debug, Args)]
pub struct RequestArgs {
    #[command(flatten)]
    pub shape: ShapeArgs,

    #[command(flatten)]
    pub planner: PlannerArgs,

    /// The station on this host, over iceoryx2 (default: `default`).
    #[arg(
        long,
        value_name = "NAME",
        conflicts_with = "url",
        help_heading = "Station"
    )]
    pub station: Option<String>,

    /// A station over HTTP, e.g. http://cell-7:8080.
    #[arg(long, value_name = "URL", help_heading = "Station")]
    pub url: Option<String>,

    /// The request's id (to cancel it from elsewhere); default: the station picks one.
    #[arg(long, value_name = "ID", help_heading = "Station")]
    pub request_id: Option<String>,

    /// Ask the station to answer within this many milliseconds (best result so far).
    #[arg(long, value_name = "MS", help_heading = "Station", value_parser = crate::args::parse_whole_number)]
    pub deadline_ms: Option<u64>,

    /// Cancel the request with this id instead of sending a plan request.
    #[arg(long, value_name = "ID", help_heading = "Station")]
    pub cancel: Option<String>,

    /// Seconds to wait for the answer.
    #[arg(
        long,
        default_value_t = 600.0,
        value_name = "S",
        help_heading = "Station"
    )]
    pub timeout: f64,

    /// Print the `plan --json` document (with the answer's `station` block).
    #[arg(long, help_heading = "Output")]
    pub json: bool,

    /// Number of grasps in the ranked table.
    #[arg(long, default_value_t = 10, help_heading = "Output", value_parser = crate::args::parse_size)]
    pub top: usize,
}

/// `plan`'s parameter flags as the request's parameters (the forms `plan` parses).
fn parameters(planner: &PlannerArgs) -> PlanParameters {
    let g = &planner.model.grasp;
    let n = &planner.model.noise;
    let s = &planner.sampling;
    PlanParameters {
        perturbations: s.perturbations.map(|v| v as u64),
        rho: Some(g.rho),
        angles: Some(g.angles as u64),
        angle_range: Some(g.angle_range),
        dc: Some(g.dc),
        di: Some(g.di),
        mu: Some(g.mu),
        gripper_width: Some(g.gripper_width.to_string()),
        vertex_sigma: n.vertex_sigma.map(|v| v.to_string()),
        com_sigma: n.com_sigma.map(|v| v.to_string()),
        weighting: Some(
            match s.weighting {
                Weighting::Uniform => "uniform",
                Weighting::Density => "density",
            }
            .to_string(),
        ),
        seed: Some(n.seed),
        invalid_shapes: Some(n.invalid_shapes.to_string()),
        no_stable_flush: g.no_stable_flush,
        stop: Some(s.stop.to_string()),
        policy: Some(s.policy.to_string()),
    }
}

/// The request for the part the shape flags name, loaded here so that a bad file gets
/// exactly `plan`'s message.
fn plan_call(args: &RequestArgs) -> Result<PlanCall> {
    let shape = args.shape.load()?;
    let mut call = PlanCall {
        request_id: args.request_id.clone().unwrap_or_default(),
        params: parameters(&args.planner),
        deadline_ms: args.deadline_ms,
        top: Some(args.top),
        ..PlanCall::default()
    };
    match &shape.image {
        Some(image) => {
            let v = &args.shape.vision;
            call.image = Some(PhotoInput {
                bytes: image.bytes.clone(),
                name: Some(shape.file.name.clone()),
                threshold: Some(image.threshold.map_or("otsu".into(), |t| t.to_string())),
                polarity: Some(image.polarity.clone()),
                pick: Some(image.pick.clone()),
                scale: v.scale,
                image_di: Some(v.image_di),
                min_blob: Some(v.min_blob),
            });
            call.com = shape.user_center_of_mass.map(|p| [p.x, p.y]);
        }
        None => {
            let mut file = shape.file.clone();
            file.center_of_mass = shape.center_of_mass.map(|p| [p.x, p.y]);
            call.shape = Some(serde_json::to_value(&file)?);
        }
    }
    Ok(call)
}

enum Transport {
    Ipc(pushgrasp_station::ipc::StationClient),
    Http(String),
}

impl Transport {
    fn call(&self, request: &StationRequest, timeout: Duration) -> Result<StationResponse> {
        match self {
            Transport::Ipc(client) => Ok(client.call(request, timeout)?),
            Transport::Http(url) => {
                let agent: ureq::Agent = ureq::Agent::config_builder()
                    .http_status_as_error(false)
                    .timeout_global(Some(timeout))
                    .build()
                    .into();
                let base = url.trim_end_matches('/');
                let response = match request {
                    StationRequest::Plan(call) => {
                        agent.post(&format!("{base}/v1/plan")).send_json(call)
                    }
                    StationRequest::Cancel { request_id } => {
                        agent.delete(&format!("{base}/v1/plan/{request_id}")).call()
                    }
                    StationRequest::Status => agent.get(&format!("{base}/v1/status")).call(),
                };
                let mut response = response.with_context(|| format!("asking {base}"))?;
                let body = response
                    .body_mut()
                    .with_config()
                    .limit(pushgrasp_station::wire::MAX_DOCUMENT_BYTES as u64)
                    .read_to_string()
                    .with_context(|| format!("reading the answer of {base}"))?;
                if matches!(request, StationRequest::Status) {
                    return Ok(StationResponse::Status(serde_json::from_str(&body)?));
                }
                serde_json::from_str(&body).with_context(|| {
                    format!(
                        "the answer of {base} (HTTP {}) is not a station response",
                        response.status()
                    )
                })
            }
        }
    }
}

/// The station the flags name, over HTTP or iceoryx2.
fn connect(args: &RequestArgs) -> Result<Transport> {
    Ok(match &args.url {
        Some(url) => Transport::Http(url.clone()),
        None => {
            let name = args.station.as_deref().unwrap_or(DEFAULT_STATION);
            pushgrasp_station::check_name(name).map_err(input_error)?;
            Transport::Ipc(
                pushgrasp_station::ipc::StationClient::connect(name)
                    .context("connecting to the station")?,
            )
        }
    })
}

/// `--cancel ID`.
fn cancel(transport: &Transport, request_id: &str, timeout: Duration) -> Result<()> {
    let answer = transport.call(
        &StationRequest::Cancel {
            request_id: request_id.to_string(),
        },
        timeout,
    )?;
    match answer {
        StationResponse::Cancelled { found: true, .. } => {
            println!("cancelled {request_id}");
            Ok(())
        }
        StationResponse::Cancelled { found: false, .. } => Err(InputError(format!(
            "no queued or running request has the id `{request_id}`"
        ))
        .into()),
        other => bail!("unexpected answer to a cancel: {other:?}"),
    }
}

pub fn run(args: &RequestArgs) -> Result<()> {
    let timeout = positive_seconds("--timeout", args.timeout)?;
    if let Some(request_id) = &args.cancel {
        return cancel(&connect(args)?, request_id, timeout);
    }
    // The input first: a bad shape is invalid input (3) whether or not a station runs.
    let call = plan_call(args)?;
    let transport = connect(args)?;
    match transport.call(&StationRequest::Plan(Box::new(call)), timeout)? {
        StationResponse::Planned {
            result,
            text,
            station,
            ..
        } => {
            if let Some(warnings) = result.get("warnings").and_then(|w| w.as_array()) {
                for warning in warnings.iter().filter_map(|w| w.as_str()) {
                    eprintln!("warning: {warning}");
                }
            }
            if args.json {
                println!(
                    "{}",
                    with_station_block(&result, &serde_json::to_value(&station)?)
                );
            } else {
                print!("{text}");
            }
            Ok(())
        }
        StationResponse::Error { kind, message, .. } => Err(match kind {
            ErrorKind::InvalidInput | ErrorKind::BadRequest => InputError(message).into(),
            _ => anyhow::anyhow!(message),
        }),
        other => bail!("unexpected answer to a plan request: {other:?}"),
    }
}
