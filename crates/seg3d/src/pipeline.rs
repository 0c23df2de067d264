//! Detection then lifting, for one frame at a time, with per-stage timings.

use std::path::Path;
use std::sync::Mutex;
use std::time::Instant;

use seg3d_core::{ColorImage, Instances};
use seg3d_lift::{LiftConfig, LiftedFrame, Lifter};
use seg3d_model::{MaskRcnn, RgbImage, WeightFile, as_instances};
use serde::Serialize;

use crate::error::{Error, OptionField, Result};
use crate::inputs::Frame;
use crate::message;

/// The user options that change what the model returns.
#[derive(Clone, Debug, Default)]
pub struct ModelOptions {
    /// Minimum detection score (the model's `box_head.score_thresh` otherwise).
    pub score_thresh: Option<f32>,
    /// At most this many detections per image.
    pub max_detections: Option<usize>,
    /// PointRend subdivision steps (PointRend models only).
    pub subdivision_steps: Option<usize>,
    /// Keep only detections of these classes.
    pub classes: Option<Vec<String>>,
    /// Resize the input so that its short side is this many pixels (the model's
    /// `input.min_size`, 800 for COCO models, otherwise). Smaller is faster and less accurate.
    pub min_size: Option<usize>,
    /// Cap on the resized long side (the model's `input.max_size` otherwise).
    pub max_size: Option<usize>,
}

/// Loads the model in `weights` on `device` with `options` applied to its config.
pub fn load_model(weights: &Path, device: &burn::tensor::Device, options: &ModelOptions) -> Result<MaskRcnn> {
    crate::inputs::exists(weights, "weights file")?;
    let file = WeightFile::open(weights)?;
    let mut config = file.config()?;
    if let Some(t) = options.score_thresh {
        if !(0.0..=1.0).contains(&t) {
            return Err(Error::InvalidOption(message![
                OptionField::ScoreThresh,
                format!(" {t} must be between 0 and 1")
            ]));
        }
        config.box_head.score_thresh = t;
    }
    if let Some(n) = options.max_detections {
        if n == 0 {
            return Err(Error::InvalidOption(message![OptionField::MaxDetections, " must be at least 1"]));
        }
        config.box_head.detections_per_img = n;
    }
    if let Some(n) = options.min_size {
        if n < 32 {
            return Err(Error::InvalidOption(message![
                OptionField::MinSize,
                format!(" {n} is too small; use at least 32 pixels")
            ]));
        }
        config.input.min_size = n;
        config.input.max_size = config.input.max_size.max(n);
    }
    if let Some(n) = options.max_size {
        if n < config.input.min_size {
            return Err(Error::InvalidOption(message![
                OptionField::MaxSize,
                format!(" {n} is below the short-side size {}; give ", config.input.min_size),
                OptionField::MinSize,
                " too",
            ]));
        }
        config.input.max_size = n;
    }
    if let Some(s) = options.subdivision_steps {
        match config.point_rend.as_mut() {
            Some(pr) => pr.subdivision_steps = s,
            None => {
                return Err(Error::InvalidOption(message![
                    OptionField::SubdivisionSteps,
                    format!(": {} is not a PointRend model (it has a standard mask head)", weights.display()),
                ]));
            }
        }
    }
    if let Some(classes) = &options.classes {
        for c in classes {
            if !config.class_names.iter().any(|n| n == c) {
                return Err(Error::InvalidOption(message![
                    OptionField::Classes,
                    format!(
                        ": the model has no class `{c}`; its classes are {}",
                        config.class_names.iter().filter(|n| !n.is_empty()).cloned().collect::<Vec<_>>().join(", ")
                    ),
                ]));
            }
        }
    }
    Ok(MaskRcnn::from_file(&file, config, device)?)
}

/// Milliseconds spent in each stage of one frame.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct Timings {
    /// Reading the input files.
    pub read_ms: f64,
    /// Running the detector.
    pub detect_ms: f64,
    /// Lifting the masks to clouds and measuring them.
    pub lift_ms: f64,
    /// Writing the outputs.
    pub write_ms: f64,
}

/// What one frame gives.
#[derive(Debug)]
pub struct FrameResult {
    /// The detections kept (after the class filter), in score order, each mask with the
    /// model's probabilities: what every writer reads.
    pub instances: Instances,
    /// The lifted instances (one per detection, same order) and background.
    pub lifted: LiftedFrame,
    /// Stage timings (`read_ms` and `write_ms` are filled in by the caller).
    pub timings: Timings,
}

/// A loaded model and lifting options. The lifter (with its per-pixel ray table) is kept
/// between frames of the same camera. A pipeline can be shared between threads (a server's
/// workers): detection runs on all of them at once, lifting one at a time.
pub struct Pipeline {
    model: MaskRcnn,
    lift_config: LiftConfig,
    classes: Option<Vec<String>>,
    lifter: Mutex<Option<Lifter>>,
}

impl Pipeline {
    /// A pipeline with `model` and `lift_config` (validated here).
    pub fn new(model: MaskRcnn, lift_config: LiftConfig) -> Result<Pipeline> {
        lift_config.validate()?;
        Ok(Pipeline { model, lift_config, classes: None, lifter: Mutex::new(None) })
    }

    /// Keeps only detections of these classes.
    pub fn with_classes(mut self, classes: Option<Vec<String>>) -> Pipeline {
        self.classes = classes;
        self
    }

    /// The model.
    pub fn model(&self) -> &MaskRcnn {
        &self.model
    }

    /// The lifting options.
    pub fn lift_config(&self) -> &LiftConfig {
        &self.lift_config
    }

    /// Runs the detector only: the instances it finds in `frame`'s colour image.
    pub fn detect(&self, frame: &Frame) -> Result<Instances> {
        self.detect_color(&frame.color)
    }

    /// Runs the detector only: the instances it finds in a colour image.
    pub fn detect_color(&self, c: &ColorImage) -> Result<Instances> {
        let image = RgbImage::new(c.width() as usize, c.height() as usize, c.as_bytes())?;
        let mut detections = self.model.detect(image)?;
        if let Some(classes) = &self.classes {
            detections.retain(|d| classes.contains(&d.class_name));
        }
        Ok(as_instances(&detections, c.width(), c.height())?)
    }

    /// Detects and lifts one frame.
    pub fn process(&self, frame: &Frame) -> Result<FrameResult> {
        let t0 = Instant::now();
        let instances = self.detect(frame)?;
        let detect_ms = ms(t0);
        let mut res = self.lift(frame, instances)?;
        res.timings.detect_ms = detect_ms;
        Ok(res)
    }

    /// Lifts the `instances` that [`Self::detect`] found in `frame`: the second half of
    /// [`Self::process`], for a caller that detects the next frame meanwhile (`detect_ms` is
    /// left at 0 for it to fill in).
    pub fn lift(&self, frame: &Frame, instances: Instances) -> Result<FrameResult> {
        let t1 = Instant::now();
        // After a panic while lifting (a bug, caught by a server) the cached lifter may be half
        // updated: it is dropped and built again.
        let mut lifter = self.lifter.lock().unwrap_or_else(|poisoned| {
            self.lifter.clear_poison();
            let mut lifter = poisoned.into_inner();
            *lifter = None;
            lifter
        });
        if lifter.as_ref().is_none_or(|l| *l.camera() != frame.camera) {
            *lifter = Some(Lifter::new(frame.camera.clone(), self.lift_config.clone())?);
        }
        let lifted =
            lifter.as_mut().expect("set above").lift(&frame.depth, Some(frame.color.view()), instances.as_slice())?;
        let lift_ms = ms(t1);
        Ok(FrameResult { instances, lifted, timings: Timings { lift_ms, ..Timings::default() } })
    }
}

/// Milliseconds since `t`.
pub fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}
