//! The Prometheus metrics at `/metrics`: requests by model and status, latency histograms for
//! the queue, inference and lifting, in-flight requests, queue depth, model load times. Each
//! server has its own recorder (not the process-wide one), so that servers started side by
//! side (tests) keep their counts apart.

use metrics::{Recorder, with_local_recorder};
use metrics_exporter_prometheus::{Matcher, PrometheusBuilder, PrometheusHandle, PrometheusRecorder};

/// Requests answered, by `model` and HTTP `status`.
pub const REQUESTS: &str = "seg3d_requests_total";
/// Seconds from admission until a worker takes the frame, by `model`.
pub const QUEUE_SECONDS: &str = "seg3d_queue_duration_seconds";
/// Seconds the detector took, by `model`.
pub const INFERENCE_SECONDS: &str = "seg3d_inference_duration_seconds";
/// Seconds lifting took (requests with depth), by `model`.
pub const LIFT_SECONDS: &str = "seg3d_lift_duration_seconds";
/// Seconds from the request's arrival to its answer, by `model`.
pub const REQUEST_SECONDS: &str = "seg3d_request_duration_seconds";
/// Admitted requests not yet answered, by `model`.
pub const IN_FLIGHT: &str = "seg3d_requests_in_flight";
/// Admitted requests waiting for a worker, by `model`.
pub const QUEUE_DEPTH: &str = "seg3d_queue_depth";
/// Seconds loading took, by `model`.
pub const MODEL_LOAD_SECONDS: &str = "seg3d_model_load_seconds";
/// Seconds the warm-up pass took, by `model`.
pub const MODEL_WARMUP_SECONDS: &str = "seg3d_model_warmup_seconds";

/// Histogram buckets, seconds: from a queue that was empty to a frame on a slow CPU.
const BUCKETS: [f64; 16] =
    [0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 120.0];

/// One server's metrics.
pub struct ServerMetrics {
    recorder: PrometheusRecorder,
    handle: PrometheusHandle,
}

impl ServerMetrics {
    /// Empty metrics, described.
    pub fn new() -> ServerMetrics {
        let recorder = PrometheusBuilder::new()
            .set_buckets_for_metric(Matcher::Suffix("_duration_seconds".into()), &BUCKETS)
            .expect("the buckets are not empty")
            .build_recorder();
        let handle = recorder.handle();
        let metrics = ServerMetrics { recorder, handle };
        metrics.with(|| {
            metrics::describe_counter!(REQUESTS, "Inference requests answered, by model and HTTP status");
            metrics::describe_histogram!(QUEUE_SECONDS, "Seconds from admission until a worker took the frame");
            metrics::describe_histogram!(INFERENCE_SECONDS, "Seconds the detector took");
            metrics::describe_histogram!(LIFT_SECONDS, "Seconds lifting to 3D took (requests with depth)");
            metrics::describe_histogram!(REQUEST_SECONDS, "Seconds from a request's arrival to its answer");
            metrics::describe_gauge!(IN_FLIGHT, "Admitted inference requests not yet answered");
            metrics::describe_gauge!(QUEUE_DEPTH, "Admitted inference requests waiting for a worker");
            metrics::describe_gauge!(MODEL_LOAD_SECONDS, "Seconds loading the model took");
            metrics::describe_gauge!(MODEL_WARMUP_SECONDS, "Seconds the model's warm-up pass took");
        });
        metrics
    }

    fn with<T>(&self, f: impl FnOnce() -> T) -> T {
        with_local_recorder(&self.recorder as &dyn Recorder, f)
    }

    /// Counts one answered request.
    pub fn request(&self, model: &str, status: u16) {
        self.with(|| {
            metrics::counter!(REQUESTS, "model" => model.to_string(), "status" => status.to_string()).increment(1)
        });
    }

    /// Records `seconds` in histogram `name` of `model`.
    pub fn observe(&self, name: &'static str, model: &str, seconds: f64) {
        self.with(|| metrics::histogram!(name, "model" => model.to_string()).record(seconds));
    }

    /// Sets gauge `name` of `model`.
    pub fn set(&self, name: &'static str, model: &str, value: f64) {
        self.with(|| metrics::gauge!(name, "model" => model.to_string()).set(value));
    }

    /// Adds `delta` to gauge `name` of `model`.
    pub fn add(&self, name: &'static str, model: &str, delta: f64) {
        self.with(|| metrics::gauge!(name, "model" => model.to_string()).increment(delta));
    }

    /// The text exposition format.
    pub fn render(&self) -> String {
        self.handle.render()
    }

    /// Folds recent histogram samples into the buckets (call every few seconds: it keeps the
    /// recorder's memory bounded).
    pub fn upkeep(&self) {
        self.handle.run_upkeep();
    }
}

impl Default for ServerMetrics {
    fn default() -> Self {
        ServerMetrics::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_histograms_and_gauges_are_rendered_by_model() {
        let m = ServerMetrics::new();
        m.request("a", 200);
        m.request("a", 200);
        m.request("a", 503);
        m.observe(INFERENCE_SECONDS, "a", 0.07);
        m.set(IN_FLIGHT, "a", 3.0);
        m.add(IN_FLIGHT, "a", -1.0);
        let text = m.render();
        assert!(text.contains("seg3d_requests_total{model=\"a\",status=\"200\"} 2"), "{text}");
        assert!(text.contains("seg3d_requests_total{model=\"a\",status=\"503\"} 1"), "{text}");
        assert!(text.contains("seg3d_inference_duration_seconds_bucket{model=\"a\",le=\"0.1\"} 1"), "{text}");
        assert!(text.contains("seg3d_inference_duration_seconds_bucket{model=\"a\",le=\"0.05\"} 0"), "{text}");
        assert!(text.contains("seg3d_requests_in_flight{model=\"a\"} 2"), "{text}");
        // A second server's recorder is its own.
        assert!(!ServerMetrics::new().render().contains("model=\"a\""));
    }
}
