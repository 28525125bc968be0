//! The station over HTTP with JSON, for a cell controller on another host (axum on tokio).
//!
//! * `POST /v1/plan`: a [`PlanCall`] as JSON (`Content-Type: application/json`; a photo as
//!   base64 in `image.bytes`), as CBOR (`application/cbor`), or as `multipart/form-data` with
//!   a `request` part (the JSON call, optional) and an `image` part (the photo file).
//!   Answers a [`StationResponse`] as JSON: 200 planned, 400 not a request, 422 invalid
//!   input, 503 busy (with `Retry-After`) or shutting down, 409 cancelled, 500 failed.
//! * `DELETE /v1/plan/{request_id}`: cancel a queued or running request.
//! * `GET /v1/runs/{id}`: the answer of a run id or request id (the last 1024 answers).
//! * `GET /v1/status`, `GET /healthz`, `GET /metrics` (Prometheus text).

use std::net::SocketAddr;

use axum::Router;
use axum::body::Bytes;
use axum::extract::{DefaultBodyLimit, FromRequest, Multipart, Path, Request, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};

use crate::service::{Interface, Station};
use crate::wire::{
    ErrorKind, MAX_DOCUMENT_BYTES, PhotoInput, PlanCall, StationRequest, StationResponse, from_cbor,
};

/// A running HTTP interface.
pub struct HttpServer {
    address: SocketAddr,
    shutdown: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl HttpServer {
    /// Binds `address` (port 0: any free port) and serves `station` on a tokio runtime of
    /// its own.
    ///
    /// # Errors
    /// The address cannot be bound, or the runtime cannot start.
    pub fn start(station: Station, address: SocketAddr) -> std::io::Result<HttpServer> {
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .thread_name("station-http")
            .enable_all()
            .build()?;
        let listener = runtime.block_on(tokio::net::TcpListener::bind(address))?;
        let address = listener.local_addr()?;
        station.set_http_address(address.to_string());
        let (shutdown_tx, shutdown_rx) = tokio::sync::oneshot::channel::<()>();
        let app = router(station);
        let thread = std::thread::Builder::new()
            .name("station-http".into())
            .spawn(move || {
                runtime.block_on(async move {
                    let served = axum::serve(listener, app)
                        .with_graceful_shutdown(async {
                            let _ = shutdown_rx.await;
                        })
                        .await;
                    if let Err(e) = served {
                        crate::service::event(
                            "http_error",
                            serde_json::json!({ "message": e.to_string() }),
                        );
                    }
                });
            })?;
        Ok(HttpServer {
            address,
            shutdown: Some(shutdown_tx),
            thread: Some(thread),
        })
    }

    /// The bound address.
    pub fn address(&self) -> SocketAddr {
        self.address
    }

    /// Stops accepting connections and waits for open ones to finish (call after
    /// [`Station::shutdown`], which answers every request).
    pub fn stop(mut self) {
        if let Some(tx) = self.shutdown.take() {
            let _ = tx.send(());
        }
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

fn router(station: Station) -> Router {
    Router::new()
        .route("/v1/plan", post(plan))
        .route("/v1/plan/{request_id}", axum::routing::delete(cancel))
        .route("/v1/runs/{id}", get(run))
        .route("/v1/status", get(status))
        .route("/healthz", get(healthz))
        .route("/metrics", get(metrics))
        .layer(DefaultBodyLimit::max(MAX_DOCUMENT_BYTES))
        .with_state(station)
}

fn json_response(status: StatusCode, response: &StationResponse) -> Response {
    let mut out = (status, axum::Json(response)).into_response();
    if let StationResponse::Error {
        retry_after_ms: Some(ms),
        ..
    } = response
    {
        let seconds = ms.div_ceil(1000).max(1);
        if let Ok(v) = HeaderValue::from_str(&seconds.to_string()) {
            out.headers_mut().insert(header::RETRY_AFTER, v);
        }
    }
    out
}

fn status_of(response: &StationResponse) -> StatusCode {
    match response {
        StationResponse::Error { kind, .. } => match kind {
            ErrorKind::BadRequest => StatusCode::BAD_REQUEST,
            ErrorKind::InvalidInput => StatusCode::UNPROCESSABLE_ENTITY,
            ErrorKind::Busy | ErrorKind::ShuttingDown => StatusCode::SERVICE_UNAVAILABLE,
            ErrorKind::Cancelled => StatusCode::CONFLICT,
            ErrorKind::Failed => StatusCode::INTERNAL_SERVER_ERROR,
        },
        _ => StatusCode::OK,
    }
}

async fn submit(station: &Station, request: StationRequest) -> Response {
    let (tx, rx) = tokio::sync::oneshot::channel();
    station.submit(
        request,
        Interface::Http,
        Box::new(move |response| {
            let _ = tx.send(response);
        }),
    );
    match rx.await {
        Ok(response) => json_response(status_of(&response), &response),
        Err(_) => StatusCode::INTERNAL_SERVER_ERROR.into_response(),
    }
}

async fn plan(State(station): State<Station>, headers: HeaderMap, request: Request) -> Response {
    let content_type = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("application/json")
        .to_ascii_lowercase();
    let call = if content_type.starts_with("multipart/form-data") {
        match Multipart::from_request(request, &()).await {
            Ok(multipart) => multipart_call(multipart).await,
            Err(e) => Err(e.body_text()),
        }
    } else {
        match Bytes::from_request(request, &()).await {
            Ok(body) if content_type.starts_with("application/cbor") => {
                from_cbor::<PlanCall>(&body).map_err(|e| e.to_string())
            }
            Ok(body) => json_call(&body),
            Err(e) => Err(e.body_text()),
        }
    };
    match call {
        Ok(call) => submit(&station, StationRequest::Plan(Box::new(call))).await,
        Err(message) => {
            let response = station.bad_request(Interface::Http, message);
            json_response(StatusCode::BAD_REQUEST, &response)
        }
    }
}

/// A plan request as JSON, with or without its `"type": "plan"`.
fn json_call(body: &[u8]) -> Result<PlanCall, String> {
    let bad = |e: serde_json::Error| format!("not a station request: {e}");
    let mut value: serde_json::Value = serde_json::from_slice(body).map_err(bad)?;
    if let Some(object) = value.as_object_mut()
        && object.get("type").and_then(|t| t.as_str()) == Some("plan")
    {
        object.remove("type");
    }
    serde_json::from_value(value).map_err(bad)
}

/// `request` (JSON call) and `image` (file) parts.
async fn multipart_call(mut multipart: Multipart) -> Result<PlanCall, String> {
    let mut call = PlanCall::default();
    let mut image = None;
    while let Some(field) = multipart.next_field().await.map_err(|e| e.body_text())? {
        match field.name() {
            Some("request") => {
                let text = field.text().await.map_err(|e| e.body_text())?;
                call = json_call(text.as_bytes())?;
            }
            Some("image") => {
                let name = field
                    .file_name()
                    .and_then(|f| std::path::Path::new(f).file_stem())
                    .and_then(|s| s.to_str())
                    .map(str::to_string);
                let bytes = field.bytes().await.map_err(|e| e.body_text())?;
                image = Some((bytes.to_vec(), name));
            }
            other => {
                return Err(format!(
                    "unexpected form field {:?}; expected `request` and `image`",
                    other.unwrap_or("")
                ));
            }
        }
    }
    if let Some((bytes, name)) = image {
        let mut photo = call.image.take().unwrap_or_else(PhotoInput::default);
        photo.bytes = bytes;
        photo.name = photo.name.or(name);
        call.image = Some(photo);
    }
    Ok(call)
}

async fn cancel(State(station): State<Station>, Path(request_id): Path<String>) -> Response {
    submit(&station, StationRequest::Cancel { request_id }).await
}

async fn run(State(station): State<Station>, Path(id): Path<String>) -> Response {
    match station.answer(&id) {
        Some(response) => json_response(StatusCode::OK, &response),
        None => (
            StatusCode::NOT_FOUND,
            axum::Json(serde_json::json!({ "error": format!("no answer for `{id}` is kept") })),
        )
            .into_response(),
    }
}

async fn status(State(station): State<Station>) -> Response {
    axum::Json(station.status()).into_response()
}

async fn healthz(State(station): State<Station>) -> Response {
    match station.problem() {
        None => (StatusCode::OK, "ok\n").into_response(),
        Some(why) => (
            StatusCode::SERVICE_UNAVAILABLE,
            format!("unavailable: {why}\n"),
        )
            .into_response(),
    }
}

async fn metrics(State(station): State<Station>) -> Response {
    (
        [(
            header::CONTENT_TYPE,
            "application/openmetrics-text; version=1.0.0; charset=utf-8",
        )],
        station.metrics_text(),
    )
        .into_response()
}
