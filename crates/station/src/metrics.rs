//! `/metrics`: request counters by interface and outcome, a latency histogram, the queue
//! depth and backend restarts, in the Prometheus (OpenMetrics) text format.

use std::sync::Mutex;
use std::time::Duration;

use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::encoding::text::encode;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{Histogram, exponential_buckets};
use prometheus_client::registry::Registry;

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct RequestLabels {
    interface: &'static str,
    outcome: &'static str,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct InterfaceLabels {
    interface: &'static str,
}

/// The station's metrics.
pub struct Metrics {
    registry: Mutex<Registry>,
    requests: Family<RequestLabels, Counter>,
    latency: Family<InterfaceLabels, Histogram>,
    queue_depth: Gauge,
    restarts: Gauge,
}

impl Metrics {
    pub fn new() -> Metrics {
        let requests = Family::<RequestLabels, Counter>::default();
        // 0.5 ms to about 33 s in factors of 2.
        let latency = Family::<InterfaceLabels, Histogram>::new_with_constructor(|| {
            Histogram::new(exponential_buckets(0.0005, 2.0, 17))
        });
        let queue_depth = Gauge::default();
        let restarts = Gauge::default();
        let mut registry = Registry::with_prefix("pushgrasp_station");
        registry.register(
            "requests",
            "Requests answered, by interface and outcome",
            requests.clone(),
        );
        registry.register(
            "latency_seconds",
            "From a request's arrival to its answer",
            latency.clone(),
        );
        registry.register(
            "queue_depth",
            "Requests waiting to run",
            queue_depth.clone(),
        );
        registry.register(
            "restarts",
            "Stage processes restarted by the station",
            restarts.clone(),
        );
        Metrics {
            registry: Mutex::new(registry),
            requests,
            latency,
            queue_depth,
            restarts,
        }
    }

    /// Counts one answer; `latency` for answers that went through the station.
    pub fn count(&self, interface: &'static str, outcome: &'static str, latency: Option<Duration>) {
        self.requests
            .get_or_create(&RequestLabels { interface, outcome })
            .inc();
        if let Some(latency) = latency {
            self.latency
                .get_or_create(&InterfaceLabels { interface })
                .observe(latency.as_secs_f64());
        }
    }

    /// The text exposition, with the current queue depth and restart count.
    pub fn encode(&self, queued: usize, restarts: u64) -> String {
        self.queue_depth
            .set(i64::try_from(queued).unwrap_or(i64::MAX));
        self.restarts
            .set(i64::try_from(restarts).unwrap_or(i64::MAX));
        let mut out = String::new();
        if let Ok(registry) = self.registry.lock() {
            // Writing to a String cannot fail.
            let _ = encode(&mut out, &registry);
        }
        out
    }
}

impl Default for Metrics {
    fn default() -> Self {
        Metrics::new()
    }
}
