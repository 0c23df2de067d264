//! Starting and stopping a server. It listens at once (liveness answers while the models
//! load), loads each model and runs one warm-up frame through it, then reports ready. On a stop
//! (SIGTERM, SIGINT, or [`RunningServer::stop`]) readiness turns 503 and new requests are
//! refused with 503, admitted ones finish, and the server exits, within the shutdown timeout.

use std::future::{Future, IntoFuture};
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use tokio::sync::{Notify, watch};

use crate::config::ServeConfig;
use crate::error::ServeError;
use crate::events::{EventSink, ServerEvent};
use crate::lifecycle::Lifecycle;
use crate::routes::{self, AppState};
use crate::served_model::ServedModel;
use crate::server_metrics::{MODEL_LOAD_SECONDS, MODEL_WARMUP_SECONDS, ServerMetrics};

/// After the last admitted request is answered, the server goes on refusing new ones (503)
/// this long before it closes its socket, so that a client that sends one more request right
/// then gets a status rather than a reset connection.
const LINGER: Duration = Duration::from_millis(250);

/// What stops a server.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopOn {
    /// SIGTERM or SIGINT, or [`RunningServer::stop`].
    Signals,
    /// [`RunningServer::stop`] only.
    Call,
}

/// A started server.
pub struct RunningServer {
    addr: SocketAddr,
    stop: watch::Sender<bool>,
    thread: JoinHandle<Result<(), ServeError>>,
}

impl RunningServer {
    /// The address it listens on.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Begins the shutdown.
    pub fn stop(&self) {
        let _ = self.stop.send(true);
    }

    /// Waits until the server has stopped: `Ok` when every admitted request was answered.
    pub fn wait(self) -> Result<(), ServeError> {
        self.thread
            .join()
            .unwrap_or_else(|_| Err(ServeError::Runtime(std::io::Error::other("the server thread panicked"))))
    }
}

/// Checks `config`, listens on its address and starts serving on threads of its own; the
/// models load in the background (see [`ServerEvent`] for what it reports to `events`).
pub fn start(config: ServeConfig, events: EventSink, stop_on: StopOn) -> Result<RunningServer, ServeError> {
    config.validate()?;
    for m in &config.models {
        seg3d::inputs::exists(&m.weights, "weights file").map_err(|source| ServeError::Model {
            name: m.name.clone(),
            weights: m.weights.clone(),
            source: Box::new(source),
        })?;
    }
    // Decoding and encoding run on blocking threads, one per admitted request at most.
    let slots = config.models.len() * (config.workers + config.queue);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .thread_name("seg3d-serve")
        .max_blocking_threads(slots + 2)
        .build()
        .map_err(ServeError::Runtime)?;
    let listener = runtime
        .block_on(tokio::net::TcpListener::bind(config.listen))
        .map_err(|source| ServeError::Bind { addr: config.listen, source })?;
    let addr = listener.local_addr().map_err(ServeError::Runtime)?;
    let (stop, stopped) = watch::channel(false);
    let thread = std::thread::Builder::new()
        .name("seg3d-serve".into())
        .spawn(move || {
            let outcome = runtime.block_on(serve(listener, addr, config, events, stopped, stop_on));
            // A model still loading when the server stopped is not waited for.
            runtime.shutdown_timeout(Duration::from_millis(100));
            outcome
        })
        .map_err(ServeError::Runtime)?;
    Ok(RunningServer { addr, stop, thread })
}

async fn serve(
    listener: tokio::net::TcpListener,
    addr: SocketAddr,
    config: ServeConfig,
    events: EventSink,
    stopped: watch::Receiver<bool>,
    stop_on: StopOn,
) -> Result<(), ServeError> {
    let stop_requested = stop_requested(stopped, stop_on)?;
    let metrics = Arc::new(ServerMetrics::new());
    let models: Vec<Arc<ServedModel>> = config.models.iter().map(|m| Arc::new(ServedModel::new(m, &config))).collect();
    let lifecycle = Arc::new(Lifecycle::default());
    let app = Arc::new(AppState {
        models,
        metrics: metrics.clone(),
        config,
        lifecycle: lifecycle.clone(),
        events: events.clone(),
    });
    events(&ServerEvent::Listening { addr });

    let load_failed = Arc::new(Notify::new());
    let load_error = Arc::new(Mutex::new(None));
    tokio::spawn(load_all(app.clone(), load_failed.clone(), load_error.clone()));
    tokio::spawn(async move {
        let mut every = tokio::time::interval(Duration::from_secs(5));
        loop {
            every.tick().await;
            metrics.upkeep();
        }
    });

    let timeout = app.config.shutdown_timeout;
    let drain = {
        let app = app.clone();
        async move {
            tokio::select! {
                _ = stop_requested => {}
                _ = load_failed.notified() => {}
            }
            drain(&app).await;
        }
    };
    let server = axum::serve(listener, routes::router(app.clone())).with_graceful_shutdown(drain);
    // Past the timeout, connections with requests still running are dropped.
    let deadline = async {
        lifecycle.draining().await;
        tokio::time::sleep(timeout).await;
    };
    tokio::select! {
        served = server.into_future() => served.map_err(ServeError::Runtime)?,
        _ = deadline => {}
    }
    if let Some(e) = load_error.lock().unwrap_or_else(|p| p.into_inner()).take() {
        return Err(e);
    }
    match app.lifecycle.in_flight() {
        0 => {
            events(&ServerEvent::Drained);
            Ok(())
        }
        abandoned => Err(ServeError::Abandoned { abandoned, timeout_s: timeout.as_secs_f64() }),
    }
}

/// A future that completes when a stop is asked for. Signal handlers are installed before
/// this returns, so that a signal sent once the server says it listens is never missed.
fn stop_requested(
    mut stopped: watch::Receiver<bool>,
    stop_on: StopOn,
) -> Result<impl Future<Output = ()> + Send + 'static, ServeError> {
    use tokio::signal::unix::{SignalKind, signal};
    let signals = match stop_on {
        StopOn::Signals => Some((
            signal(SignalKind::terminate()).map_err(ServeError::Runtime)?,
            signal(SignalKind::interrupt()).map_err(ServeError::Runtime)?,
        )),
        StopOn::Call => None,
    };
    Ok(async move {
        let call = async {
            let _ = stopped.wait_for(|s| *s).await;
        };
        match signals {
            Some((mut term, mut int)) => {
                tokio::select! {
                    _ = call => {}
                    _ = term.recv() => {}
                    _ = int.recv() => {}
                }
            }
            None => call.await,
        }
    })
}

/// Loads the models one after the other; the first failure stops the server.
async fn load_all(app: Arc<AppState>, failed: Arc<Notify>, error: Arc<Mutex<Option<ServeError>>>) {
    for model in app.models.clone() {
        let loading = {
            let (app, model) = (app.clone(), model.clone());
            tokio::task::spawn_blocking(move || model.load(&app.config, app.metrics.clone()))
        };
        let loaded = loading.await.unwrap_or_else(|e| {
            Err(ServeError::Runtime(std::io::Error::other(format!("loading model `{}` panicked: {e}", model.name))))
        });
        match loaded {
            Ok((load_s, warmup_s)) => {
                app.metrics.set(MODEL_LOAD_SECONDS, &model.name, load_s);
                app.metrics.set(MODEL_WARMUP_SECONDS, &model.name, warmup_s);
                let backend = model.loaded().map(|l| l.backend.clone()).unwrap_or_default();
                (app.events)(&ServerEvent::Loaded {
                    model: model.name.clone(),
                    weights: model.weights.clone(),
                    backend,
                    load_s,
                    warmup_s,
                });
            }
            Err(e) => {
                *error.lock().unwrap_or_else(|p| p.into_inner()) = Some(e);
                failed.notify_one();
                return;
            }
        }
    }
    app.lifecycle.set_ready();
    (app.events)(&ServerEvent::Ready);
}

/// Refuses new requests and waits (within the shutdown timeout) for admitted ones.
async fn drain(app: &AppState) {
    let started = Instant::now();
    app.lifecycle.start_draining();
    (app.events)(&ServerEvent::Draining { in_flight: app.lifecycle.in_flight() });
    let timeout = app.config.shutdown_timeout;
    while app.lifecycle.in_flight() > 0 && started.elapsed() < timeout {
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    if app.lifecycle.in_flight() == 0 {
        tokio::time::sleep(LINGER.min(timeout.saturating_sub(started.elapsed()))).await;
    }
}
