//! Where a server is in its life: loading, ready, draining; and how many admitted requests it
//! has still to answer.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use tokio::sync::Notify;

use crate::server_metrics::{IN_FLIGHT, ServerMetrics};

/// A server's state, shared by its handlers and its shutdown.
#[derive(Default)]
pub struct Lifecycle {
    ready: AtomicBool,
    draining: AtomicBool,
    in_flight: AtomicUsize,
    drain_started: Notify,
}

impl Lifecycle {
    /// Every model is loaded.
    pub fn set_ready(&self) {
        self.ready.store(true, Ordering::SeqCst);
    }

    /// True once every model is loaded.
    pub fn is_ready(&self) -> bool {
        self.ready.load(Ordering::SeqCst)
    }

    /// A shutdown began: from now on requests are refused.
    pub fn start_draining(&self) {
        self.draining.store(true, Ordering::SeqCst);
        self.drain_started.notify_waiters();
    }

    /// True once a shutdown began.
    pub fn is_draining(&self) -> bool {
        self.draining.load(Ordering::SeqCst)
    }

    /// Waits until a shutdown begins.
    pub async fn draining(&self) {
        let started = self.drain_started.notified();
        if !self.is_draining() {
            started.await;
        }
    }

    /// Admitted requests not yet answered.
    pub fn in_flight(&self) -> usize {
        self.in_flight.load(Ordering::SeqCst)
    }

    /// Counts one admitted request of `model` until the guard drops.
    pub fn enter(self: &Arc<Self>, metrics: &Arc<ServerMetrics>, model: &str) -> InFlight {
        self.in_flight.fetch_add(1, Ordering::SeqCst);
        metrics.add(IN_FLIGHT, model, 1.0);
        InFlight { lifecycle: self.clone(), metrics: metrics.clone(), model: model.to_string() }
    }
}

/// One admitted request, counted while it lives.
pub struct InFlight {
    lifecycle: Arc<Lifecycle>,
    metrics: Arc<ServerMetrics>,
    model: String,
}

impl Drop for InFlight {
    fn drop(&mut self) {
        self.lifecycle.in_flight.fetch_sub(1, Ordering::SeqCst);
        self.metrics.add(IN_FLIGHT, &self.model, -1.0);
    }
}
