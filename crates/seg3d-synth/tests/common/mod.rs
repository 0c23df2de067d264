//! Helpers shared by the generator's tests: reading a written scene folder back with
//! seg3d-lift's readers, lifting its true masks, and building hand-made scenes.

#![allow(dead_code)]

use std::path::Path;

use seg3d_core::nalgebra::Vector3;
use seg3d_core::{Camera, DepthImage, Instance, Mask};
use seg3d_lift::{LiftConfig, LiftedFrame, OutlierFilter, lift_frame};
use seg3d_synth::scene::{CameraPose, Object, Room};
use seg3d_synth::{GroundTruth, Scene, SceneConfig, SynthConfig, SynthFrame, synthesize};

/// A written scene read back through the public file formats only.
pub struct ReadBack {
    pub camera: Camera,
    pub depth: DepthImage,
    pub labels: Vec<u16>,
    pub gt: GroundTruth,
}

pub fn read_scene(dir: &Path) -> ReadBack {
    let camera = seg3d_io::read_camera(dir.join("camera.json")).expect("camera.json parses as a seg3d camera");
    let depth = seg3d_io::read_depth_png(dir.join("depth.png"), camera.depth_scale.expect("camera has a depth scale"))
        .expect("depth.png reads as 16-bit depth");
    let img = image::open(dir.join("labels.png")).expect("labels.png decodes");
    assert_eq!(img.color(), image::ColorType::L16, "labels.png is 16-bit grey");
    let labels = img.to_luma16().into_raw();
    let gt = GroundTruth::from_json(&std::fs::read_to_string(dir.join("ground_truth.json")).unwrap()).unwrap();
    ReadBack { camera, depth, labels, gt }
}

/// Lifting exactly the pixels of each true mask: no hole filling, no erosion, no filter.
pub fn exact_config() -> LiftConfig {
    LiftConfig { fill_holes: false, erosion_px: 0, filter: OutlierFilter::None, ..LiftConfig::default() }
}

/// Lifts every object of a read-back scene with its true mask.
pub fn lift_true_masks(r: &ReadBack) -> LiftedFrame {
    let (w, h) = (r.camera.width, r.camera.height);
    let instances: Vec<Instance> =
        r.gt.objects
            .iter()
            .map(|o| Instance {
                mask: Mask::new(w, h, r.labels.iter().map(|&l| l == o.id).collect()).unwrap(),
                class_name: o.class.name().into(),
                score: 1.0,
                bbox: None,
                label: None,
            })
            .collect();
    lift_frame(&r.camera, &r.depth, None, &instances, &exact_config()).unwrap()
}

/// Writes a frame to a fresh folder under `tmp` and reads it back.
pub fn write_and_read(tmp: &Path, name: &str, frame: &SynthFrame) -> ReadBack {
    let dir = tmp.join(name);
    seg3d_synth::write_scene(&dir, frame, false).unwrap();
    read_scene(&dir)
}

/// A small generated scene.
pub fn small_config(noise: bool) -> SynthConfig {
    SynthConfig {
        scene: SceneConfig { width: 320, height: 240, ..SceneConfig::default() },
        noise: noise.then(seg3d_synth::NoiseConfig::default),
    }
}

/// A scene with no table and a far room, a camera at height `eye_h` looking horizontally
/// along +y from `(0, eye_y, eye_h)`, with `f` px focal length on a `size x size` image whose
/// principal point is its centre pixel, and the given objects.
pub fn bare_scene(size: u32, f: f64, eye_y: f64, eye_h: f64, objects: Vec<Object>) -> Scene {
    let mut scene = synthesize(&small_config(false), 1, 0).unwrap().scene;
    let c = (size as f64 - 1.0) / 2.0;
    let mut camera = Camera::pinhole(size, size, f, f, c, c);
    camera.depth_scale = Some(1000.0);
    camera.depth_kind = Some(seg3d_core::DepthKind::Z);
    scene.camera = camera;
    scene.pose = CameraPose::look_at(Vector3::new(0.0, eye_y, eye_h), Vector3::new(0.0, eye_y + 1.0, eye_h));
    scene.target = Vector3::new(0.0, 0.0, eye_h);
    scene.room = Room { min: Vector3::new(-6.0, -6.0, 0.0), max: Vector3::new(6.0, 6.0, 3.0), ..scene.room };
    scene.table.parts.clear();
    scene.objects = objects;
    scene
}
