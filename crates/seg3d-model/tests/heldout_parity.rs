//! The shipped models run by seg3d give PyTorch's detections on a held-out scene: the scene
//! `seg3d demo --tabletop` runs (seed 7, scene 6, 320x240, 1-3 m, noise; the training scenes are
//! seed 1000), regenerated here with seg3d-synth. The models are models/tv_synth_r18n.safetensors
//! (torchvision Mask R-CNN, trained by training/train_maskrcnn.py) and
//! models/d2_synth_prn_r18n.safetensors (detectron2 PointRend, trained by
//! training/train_pointrend.py). The references (tests/fixtures/MODEL_heldout.safetensors) are
//! torchvision 0.29.2's output and the detectron2 reference's (tests/reference/detectron2_ref)
//! for the same weights and image, written by training/heldout_fixture.py. The model of the
//! paper's setting, models/d2_paper_prn_r18n.safetensors, is checked the same way on the scene
//! `seg3d demo` runs first by default (seed 7, scene 6 of `seg3d synth --preset paper --sizes
//! paper --noise`, 640x480; its training scenes are seeds 1000 and 1001 of that preset).
//!
//! Tolerances are those of the other parity tests (tests/torchvision_parity.rs): the same number
//! of detections, each reference detection matched by one of ours with the same label, box IoU
//! >= 0.999 and score within 1e-4; every binary mask at IoU >= 0.99.

use seg3d_model::{MaskRcnn, RgbImage};
use seg3d_synth::{NoiseConfig, SceneConfig, SizeMode, SynthConfig};
use seg3d_testkit::parity::matches_reference;
use seg3d_testkit::{Fixture, device};

/// The tabletop demo's scene, as `seg3d demo --tabletop` generates it (`seg3d synth --seed 7 --first 6
/// --size 320x240 --distance 1 3 --noise`).
fn heldout_scene() -> (usize, usize, Vec<u8>) {
    let scene = SceneConfig { width: 320, height: 240, distance_m: [1.0, 3.0], ..SceneConfig::default() };
    let config = SynthConfig { scene, noise: Some(NoiseConfig::default()) };
    let frame = seg3d_synth::synthesize(&config, 7, 6).unwrap();
    (320, 240, frame.color)
}

/// The first scene of `seg3d demo --paper`: the paper's setting at the paper's sizes, with the
/// Kinect-like noise.
fn paper_scene() -> (usize, usize, Vec<u8>) {
    let config = SynthConfig {
        scene: SceneConfig { sizes: SizeMode::Paper, ..SceneConfig::paper() },
        noise: Some(NoiseConfig::kinect()),
    };
    let frame = seg3d_synth::synthesize(&config, 7, 6).unwrap();
    (640, 480, frame.color)
}

#[test]
fn shipped_mask_rcnn_matches_pytorch_on_a_heldout_scene() {
    matches_pytorch_on_the_heldout_scene("tv_synth_r18n");
}

#[test]
fn shipped_point_rend_matches_pytorch_on_a_heldout_scene() {
    matches_pytorch_on_the_heldout_scene("d2_synth_prn_r18n");
}

#[test]
fn shipped_paper_point_rend_matches_pytorch_on_a_heldout_paper_scene() {
    matches_pytorch_on(paper_scene(), "d2_paper_prn_r18n");
}

fn matches_pytorch_on_the_heldout_scene(name: &str) {
    matches_pytorch_on(heldout_scene(), name);
}

fn matches_pytorch_on((w, h, pixels): (usize, usize, Vec<u8>), name: &str) {
    let fx = Fixture::open(&format!("{name}_heldout.safetensors"));
    // The scene is the one PyTorch saw.
    assert_eq!(fx.usizes("input.size"), vec![h, w]);
    let sum: f64 = pixels.iter().map(|&p| p as f64).sum();
    assert_eq!(sum, fx.get("input.byte_sum").values[0], "regenerated scene differs from the fixture's");
    for (i, v) in fx.usizes("input.sample_idx").iter().zip(fx.usizes("input.sample")) {
        assert_eq!(pixels[*i] as usize, v, "pixel byte {i} differs from the fixture's");
    }

    let weights = seg3d_testkit::repo_root().join("models").join(format!("{name}.safetensors"));
    let model = MaskRcnn::load(&weights, &device("flex")).expect("the shipped model loads");
    let dets = model.detect(RgbImage::new(w, h, &pixels).unwrap()).unwrap();
    let n_ref = fx.boxes("det.boxes").len();
    assert!(n_ref > 0, "the reference has no detection: the shipped model finds nothing");
    assert_eq!(fx.get("det.masks_bits").shape[0], n_ref, "the fixture stores every mask");
    let (iou, ds, worst_mask_iou) = matches_reference(&dets, &fx, w, h, 1e-4);
    eprintln!(
        "{name} on the held-out scene: {} detections, worst box IoU {iou:.6}, worst score diff {ds:.2e}, \
         worst mask IoU {worst_mask_iou:.5}",
        dets.len()
    );
}
