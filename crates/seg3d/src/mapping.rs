//! `seg3d map`: a posed sequence fused into one object map ([`seg3d_map`]). Each frame's
//! detections (the model's, or a label image's) are lifted, associated with the map's objects
//! and fused; each frame's report names the object each detection went to. At the end the map
//! is written: `objects.json`, one cloud per object, the background, `scene.ply` with a
//! per-point object id, `detections3d.json` whose ids are the objects' and `viewer.html`.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use seg3d_core::{Instances, RigidTransform};
use seg3d_io::FrameReport;
use seg3d_lift::Lifter;
use seg3d_map::{FrameAssociation, MapFrame, ObjectMap};
use serde::Serialize;

use crate::categories::Categories;
use crate::error::{Error, Result};
use crate::inputs::Frame;
use crate::map_options::{MapOptions, MapTimings};
use crate::map_outputs;
use crate::map_scoring::{MapScore, MapScorer};
use crate::outputs;
use crate::pipeline::{Pipeline, ms};

/// Where a frame's detections come from.
pub enum MaskSource<'a> {
    /// The model.
    Model(&'a Pipeline),
    /// A label image per frame (`dir/<colour file's stem>.png`, 0 background, value `v` object
    /// `v`), class of value `v` the `v`-th name (as `seg3d synth` writes them).
    Labels {
        /// The folder of label images.
        dir: PathBuf,
        /// Class names by label value (first = value 1).
        class_names: Vec<String>,
    },
}

/// One line of `frames.jsonl`.
#[derive(Debug, Serialize)]
pub struct FrameLine<'a> {
    /// Its name (the colour file's stem).
    pub name: &'a str,
    /// Its time, when known.
    pub timestamp: Option<f64>,
    /// Its detections with the object each went to.
    pub detections: Vec<outputs::DetectionRecord>,
    /// What the frame did to the map (frame index, object per detection, objects created,
    /// missed, removed, merged), written as the line's own fields.
    #[serde(flatten)]
    pub association: &'a FrameAssociation,
    /// Stage timings.
    pub timings_ms: MapTimings,
}

/// A sequence being mapped.
pub struct SequenceMapper<'a> {
    source: MaskSource<'a>,
    options: MapOptions,
    lifter: Option<Lifter>,
    map: ObjectMap,
    categories: Categories,
    log: std::io::BufWriter<std::fs::File>,
    timings: Vec<MapTimings>,
    scorer: Option<MapScorer>,
}

/// Whether a map writes files of this name at the top of its folder.
pub fn is_map_output(name: &str) -> bool {
    outputs::is_frame_output(name) || matches!(name, "objects.json" | "frames.jsonl" | "score.json")
}

impl<'a> SequenceMapper<'a> {
    /// Starts a map, preparing the output folder.
    pub fn new(source: MaskSource<'a>, options: MapOptions, categories: Categories) -> Result<SequenceMapper<'a>> {
        options.lift.validate()?;
        let map = ObjectMap::new(options.config.clone())?;
        outputs::prepare_dir(&options.out, options.force, is_map_output)?;
        let path = options.out.join("frames.jsonl");
        let file = std::fs::File::create(&path).map_err(|e| Error::Write { path, message: e.to_string() })?;
        Ok(SequenceMapper {
            source,
            options,
            lifter: None,
            map,
            categories,
            log: std::io::BufWriter::new(file),
            timings: Vec::new(),
            scorer: None,
        })
    }

    /// Scores the map against the ground truth of the `seg3d synth --sequence` folder `dir`
    /// as it is built; [`SequenceMapper::finish`] writes `score.json`.
    pub fn with_ground_truth(mut self, dir: &Path) -> Result<SequenceMapper<'a>> {
        self.scorer = Some(MapScorer::open(dir)?);
        Ok(self)
    }

    /// The map so far.
    pub fn map(&self) -> &ObjectMap {
        &self.map
    }

    /// Detects (or reads) and lifts frame `index`, fuses it at `camera_to_world`, writes its
    /// report and its `frames.jsonl` line.
    pub fn add_frame(
        &mut self,
        index: usize,
        frame: &Frame,
        camera_to_world: &RigidTransform,
        timestamp: Option<f64>,
    ) -> Result<FrameAssociation> {
        let t0 = Instant::now();
        let instances = match &self.source {
            MaskSource::Model(p) => p.detect(frame)?,
            MaskSource::Labels { dir, class_names } => {
                masks_by_value(&dir.join(format!("{}.png", frame.name)), frame, class_names)?
            }
        };
        let detect_ms = if matches!(self.source, MaskSource::Model(_)) { ms(t0) } else { 0.0 };
        let t1 = Instant::now();
        if self.lifter.as_ref().is_none_or(|l| *l.camera() != frame.camera) {
            self.lifter = Some(Lifter::new(frame.camera.clone(), self.options.lift.clone())?);
        }
        let lifter = self.lifter.as_mut().expect("set above");
        let lifted = lifter.lift(&frame.depth, Some(frame.color.view()), instances.as_slice())?;
        let lift_ms = ms(t1);
        let t2 = Instant::now();
        let depth_kind = lifted.depth_kind;
        let input = MapFrame {
            index,
            camera: &frame.camera,
            depth: &frame.depth,
            depth_kind,
            camera_to_world,
            instances: instances.as_slice(),
            lifted: &lifted,
        };
        let assoc = self.map.integrate(&input)?;
        let map_ms = ms(t2);
        let t3 = Instant::now();
        let mut report = FrameReport::of(&lifted);
        for (r, id) in report.instances.iter_mut().zip(&assoc.object_ids) {
            r.object_id = *id;
        }
        let dir = self.options.out.join("frames").join(outputs::file_safe_keep_case(&frame.name));
        outputs::prepare_dir(&dir, self.options.force, |n| n == "report.json")?;
        report.write(dir.join("report.json"), false)?;
        let mut timings = MapTimings { detect_ms, lift_ms, map_ms, write_ms: 0.0 };
        timings.write_ms = ms(t3);
        self.log_frame(&frame.name, timestamp, &instances, &assoc, timings)?;
        if let Some(s) = &mut self.scorer {
            s.add_frame(index, &frame.name, &instances, &assoc)?;
        }
        self.timings.push(timings);
        Ok(assoc)
    }

    fn log_frame(
        &mut self,
        name: &str,
        timestamp: Option<f64>,
        instances: &Instances,
        a: &FrameAssociation,
        timings_ms: MapTimings,
    ) -> Result<()> {
        let detections = outputs::DetectionRecord::all_with(instances, &self.categories);
        let line = FrameLine { name, timestamp, detections, association: a, timings_ms };
        let path = self.options.out.join("frames.jsonl");
        let text =
            serde_json::to_string(&line).map_err(|e| Error::Write { path: path.clone(), message: e.to_string() })?;
        writeln!(self.log, "{text}").map_err(|e| Error::Write { path, message: e.to_string() })
    }

    /// Writes the map (and `score.json` when scored); returns what `objects.json` says and
    /// the score.
    pub fn finish(mut self) -> Result<(map_outputs::MapSummary, Option<MapScore>)> {
        let path = self.options.out.join("frames.jsonl");
        self.log.flush().map_err(|e| Error::Write { path, message: e.to_string() })?;
        let summary = map_outputs::write_map(&self.map, &self.options, &self.categories, &self.timings)?;
        let score = self.scorer.as_ref().map(|s| s.score(&summary.objects));
        if let Some(score) = &score {
            let path = self.options.out.join("score.json");
            let text = serde_json::to_string_pretty(score)
                .map_err(|e| Error::Write { path: path.clone(), message: e.to_string() })?;
            seg3d_io::write_output_file(&path, format!("{text}\n").as_bytes(), false)?;
        }
        Ok((summary, score))
    }
}

/// The instances of a label image, class of value `v` `class_names[v - 1]` (`object` past its
/// end): one per value present, in increasing order, each with its value as its label.
pub fn masks_by_value(path: &Path, frame: &Frame, class_names: &[String]) -> Result<Instances> {
    let labels = crate::inputs::read_label_image(path, &frame.camera)?;
    crate::inputs::instances_of_labels(&labels, &frame.camera, |_, v| class_names.get(v as usize - 1).cloned(), true)
}
