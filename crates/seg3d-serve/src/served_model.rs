//! One served model: loaded once, warmed up, then run by its worker threads, which take frames
//! from a queue whose length is bounded by admission: a request is admitted only while a slot
//! (a worker, or a place in the queue) is free, and refused at once otherwise.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{Receiver, Sender, channel};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::Instant;

use seg3d::pipeline::{self, Pipeline};
use seg3d::{Frame, backend};
use seg3d_core::{Camera, ColorImage, DepthImage, Instances};
use seg3d_lift::LiftedFrame;
use tokio::sync::{OwnedSemaphorePermit, Semaphore, oneshot};

use crate::config::{ModelSource, ServeConfig};
use crate::error::ServeError;
use crate::request_error::RequestError;
use crate::request_frame::RequestFrame;
use crate::server_metrics::{INFERENCE_SECONDS, LIFT_SECONDS, QUEUE_DEPTH, QUEUE_SECONDS, ServerMetrics};

/// What one frame gave.
pub struct Inference {
    /// The detections.
    pub instances: Instances,
    /// The lifted frame, with depth.
    pub lifted: Option<LiftedFrame>,
    /// Waiting for a worker, seconds.
    pub queue_s: f64,
    /// The detector, seconds.
    pub detect_s: f64,
    /// Lifting, seconds.
    pub lift_s: f64,
}

type Reply = oneshot::Sender<Result<Inference, RequestError>>;

/// A frame for a worker.
struct Job {
    frame: RequestFrame,
    admitted: Instant,
    reply: Reply,
}

/// A loaded model, as the metadata describes it.
pub struct LoadedModel {
    /// Its class names, by class id.
    pub class_names: Vec<String>,
    /// Its backend.
    pub backend: String,
    jobs: Mutex<Sender<Job>>,
}

/// A model the server serves, loaded or still loading.
pub struct ServedModel {
    /// Its name.
    pub name: String,
    /// Its weights file.
    pub weights: String,
    loaded: OnceLock<LoadedModel>,
    slots: Arc<Semaphore>,
    capacity: usize,
    workers: usize,
    waiting: Arc<AtomicUsize>,
    /// Mean seconds per frame (f64 bits), for `Retry-After`.
    mean_s: Arc<AtomicU64>,
}

impl ServedModel {
    /// A model still to load from `source`, with `config`'s workers and queue.
    pub fn new(source: &ModelSource, config: &ServeConfig) -> ServedModel {
        ServedModel {
            name: source.name.clone(),
            weights: source.weights.display().to_string(),
            loaded: OnceLock::new(),
            slots: Arc::new(Semaphore::new(config.workers + config.queue)),
            capacity: config.workers + config.queue,
            workers: config.workers,
            waiting: Arc::new(AtomicUsize::new(0)),
            mean_s: Arc::new(AtomicU64::new(1.0f64.to_bits())),
        }
    }

    /// The model, once loaded.
    pub fn loaded(&self) -> Option<&LoadedModel> {
        self.loaded.get()
    }

    /// Loads the model, runs one warm-up frame through it and starts its workers; returns the
    /// load and warm-up times, seconds.
    pub fn load(&self, config: &ServeConfig, metrics: Arc<ServerMetrics>) -> Result<(f64, f64), ServeError> {
        let failed = |source: seg3d::Error| ServeError::Model {
            name: self.name.clone(),
            weights: self.weights.clone().into(),
            source: Box::new(source),
        };
        let t0 = Instant::now();
        let device = backend::device(config.backend, config.device.as_deref()).map_err(failed)?;
        let model = pipeline::load_model(Path::new(&self.weights), &device, &config.model_options).map_err(failed)?;
        let class_names = model.config().class_names.clone();
        let pipeline = Pipeline::new(model, config.lift.clone())
            .map_err(failed)?
            .with_classes(config.model_options.classes.clone());
        let load_s = t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        pipeline.process(&warm_up_frame()).map_err(failed)?;
        let warmup_s = t1.elapsed().as_secs_f64();
        self.mean_s.store(warmup_s.to_bits(), Ordering::Relaxed);

        let (jobs, queue) = channel::<Job>();
        let queue = Arc::new(Mutex::new(queue));
        let pipeline = Arc::new(pipeline);
        for i in 0..self.workers {
            let worker = Worker {
                model: self.name.clone(),
                pipeline: pipeline.clone(),
                queue: queue.clone(),
                waiting: self.waiting.clone(),
                mean_s: self.mean_s.clone(),
                metrics: metrics.clone(),
            };
            std::thread::Builder::new()
                .name(format!("seg3d-{}-{i}", self.name))
                .spawn(move || worker.run())
                .map_err(ServeError::Runtime)?;
        }
        let loaded = LoadedModel { class_names, backend: config.backend.to_string(), jobs: Mutex::new(jobs) };
        if self.loaded.set(loaded).is_err() {
            unreachable!("each model is loaded once, by the server's loading task");
        }
        Ok((load_s, warmup_s))
    }

    /// A slot for one request, or the 503 that says when to try again.
    pub fn admit(&self) -> Result<OwnedSemaphorePermit, RequestError> {
        self.slots.clone().try_acquire_owned().map_err(|_| {
            let waiting = self.waiting.load(Ordering::Relaxed);
            let mean_s = f64::from_bits(self.mean_s.load(Ordering::Relaxed));
            let retry = (mean_s * (waiting + self.workers) as f64 / self.workers as f64).ceil() as u64;
            RequestError::unavailable(
                format!(
                    "model `{}` is busy: {} requests are running or waiting, its limit; retry after {} s",
                    self.name,
                    self.capacity,
                    retry.max(1)
                ),
                retry,
            )
        })
    }

    /// Queues `frame` for a worker (the caller holds an admission slot); the answer comes on
    /// the returned channel.
    pub fn submit(
        &self,
        frame: RequestFrame,
        metrics: &ServerMetrics,
    ) -> Result<oneshot::Receiver<Result<Inference, RequestError>>, RequestError> {
        let loaded = self
            .loaded()
            .ok_or_else(|| RequestError::unavailable(format!("model `{}` is still loading", self.name), 1))?;
        let (reply, answer) = oneshot::channel();
        let waiting = self.waiting.fetch_add(1, Ordering::Relaxed) + 1;
        metrics.set(QUEUE_DEPTH, &self.name, waiting as f64);
        let job = Job { frame, admitted: Instant::now(), reply };
        let sent = loaded.jobs.lock().unwrap_or_else(|p| p.into_inner()).send(job);
        sent.map_err(|_| RequestError::internal(format!("model `{}` has no running worker", self.name)))?;
        Ok(answer)
    }
}

/// A frame of the model's default size for the warm-up pass: mid grey, flat depth 1 m away.
fn warm_up_frame() -> Frame {
    let (w, h) = (640u32, 480u32);
    let n = (w * h) as usize;
    Frame {
        name: "warm-up".into(),
        color: ColorImage::from_rgb8(w, h, vec![128; n * 3]).expect("the buffer fits the size"),
        depth: DepthImage::from_metres(w, h, vec![1.0; n]).expect("the buffer fits the size"),
        camera: Camera::pinhole(w, h, 525.0, 525.0, 319.5, 239.5),
    }
}

/// One worker thread of a model.
struct Worker {
    model: String,
    pipeline: Arc<Pipeline>,
    queue: Arc<Mutex<Receiver<Job>>>,
    waiting: Arc<AtomicUsize>,
    mean_s: Arc<AtomicU64>,
    metrics: Arc<ServerMetrics>,
}

impl Worker {
    /// Runs frames until the model's queue closes.
    fn run(self) {
        loop {
            let next = self.queue.lock().unwrap_or_else(|p| p.into_inner()).recv();
            let Ok(job) = next else { return };
            let waiting = self.waiting.fetch_sub(1, Ordering::Relaxed) - 1;
            self.metrics.set(QUEUE_DEPTH, &self.model, waiting as f64);
            let queue_s = job.admitted.elapsed().as_secs_f64();
            self.metrics.observe(QUEUE_SECONDS, &self.model, queue_s);
            if job.reply.is_closed() {
                // The request timed out or its client left while it waited: no one to answer.
                continue;
            }
            let frame = job.frame;
            let result = catch_unwind(AssertUnwindSafe(|| self.infer(frame, queue_s))).unwrap_or_else(|panic| {
                let what = panic
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| panic.downcast_ref::<String>().cloned())
                    .unwrap_or_else(|| "no message".into());
                Err(RequestError::internal(format!("model `{}` failed on this frame (a bug: {what})", self.model)))
            });
            let _ = job.reply.send(result);
        }
    }

    fn infer(&self, frame: RequestFrame, queue_s: f64) -> Result<Inference, RequestError> {
        let failed = |e: seg3d::Error| RequestError::internal(format!("model `{}` failed: {e}", self.model));
        let t0 = Instant::now();
        let (instances, lifted, detect_s, lift_s) = match frame.depth {
            None => {
                let instances = self.pipeline.detect_color(&frame.color).map_err(failed)?;
                (instances, None, t0.elapsed().as_secs_f64(), 0.0)
            }
            Some((depth, camera)) => {
                let input = Frame { name: String::new(), color: frame.color, depth, camera };
                let r = self.pipeline.process(&input).map_err(|e| match e {
                    // What the frame is (not the server) decides these.
                    seg3d::Error::Core(_) | seg3d::Error::Lift(_) => {
                        RequestError::bad_request(format!("the frame cannot be lifted: {e}"))
                    }
                    other => failed(other),
                })?;
                (r.instances, Some(r.lifted), r.timings.detect_ms / 1e3, r.timings.lift_ms / 1e3)
            }
        };
        self.metrics.observe(INFERENCE_SECONDS, &self.model, detect_s);
        if lifted.is_some() {
            self.metrics.observe(LIFT_SECONDS, &self.model, lift_s);
        }
        // A moving mean over about the last 8 frames, for Retry-After.
        let mean = f64::from_bits(self.mean_s.load(Ordering::Relaxed));
        self.mean_s.store(((mean * 7.0 + detect_s + lift_s) / 8.0).to_bits(), Ordering::Relaxed);
        Ok(Inference { instances, lifted, queue_s, detect_s, lift_s })
    }
}
