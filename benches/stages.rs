//! Every stage of the detector on flex at the full COCO size: R-50-FPN (torchvision's
//! `maskrcnn_resnet50_fpn` layout, seeded random weights written once to ~/.cache/seg3d-bench),
//! the TUM desk frame (640x480, resized to 800x1067), then lifting the detections through its
//! depth image.
//!
//! ```sh
//! export CARGO_TARGET_DIR=$HOME/.cache/seg3d-target
//! cargo bench --workspace --bench stages
//! ```
//!
//! Stages that depend on the detections run on a fixed set: the first `DETECTIONS` RPN
//! proposals with labels cycling through the classes, so the mask stages see the same work
//! whatever the random box head scores.

mod support;

use burn::tensor::Device;
use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use seg3d::pipeline::instances_of;
use seg3d_lift::{LiftConfig, Lifter};
use seg3d_model::fast_rcnn::RawDetection;
use seg3d_model::{MaskRcnn, ModelConfig};
use support::{bench_frame, mask_stage, random_weights, sync};

const DETECTIONS: usize = 100;

fn fixed_detections(model: &MaskRcnn, proposals: &[[f32; 4]], n: usize) -> Vec<RawDetection> {
    let classes = model.config().num_classes;
    let first_label = usize::from(model.config().flavour == seg3d_model::config::Flavour::Torchvision);
    proposals
        .iter()
        .take(n)
        .enumerate()
        .map(|(i, b)| RawDetection {
            bbox: *b,
            score: 0.9 - 0.005 * i as f32,
            label: first_label + i % (classes - first_label),
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    seg3d::allocator::tune_for_inference(); // as the seg3d binary does
    let device = Device::flex();
    let frame = bench_frame();
    let config = ModelConfig::torchvision_maskrcnn_resnet50_fpn_coco();
    let weights = random_weights("random-torchvision", &config, 1);
    let model = MaskRcnn::load(&weights, &device).expect("load");

    let mut g = c.benchmark_group("stages_flex_r50fpn_800x1067");
    g.sample_size(10);
    g.bench_function("preprocess", |b| {
        b.iter(|| {
            let pre = model.preprocess(frame.image()).unwrap();
            let x = model.input_tensor(&pre);
            sync(&device);
            x
        })
    });
    let pre = model.preprocess(frame.image()).unwrap();
    g.bench_function("backbone", |b| {
        b.iter(|| {
            let f = model.bottom_up(&pre);
            sync(&device);
            f
        })
    });
    let bottom_up = model.bottom_up(&pre);
    g.bench_function("fpn", |b| {
        b.iter_batched(
            || bottom_up.clone(),
            |x| {
                let f = model.pyramid(x);
                sync(&device);
                f
            },
            BatchSize::LargeInput,
        )
    });
    let features = model.pyramid(bottom_up);
    g.bench_function("rpn", |b| b.iter(|| model.proposals(&features, &pre).unwrap()));
    let proposals = model.proposals(&features, &pre).unwrap();
    g.bench_function("box_roi_align", |b| {
        b.iter(|| {
            let p = model.box_pooled(&features, &proposals.boxes, &pre);
            sync(&device);
            p
        })
    });
    let pooled = model.box_pooled(&features, &proposals.boxes, &pre);
    g.bench_function("box_head", |b| {
        b.iter_batched(|| pooled.clone(), |p| model.box_head_on_pooled(p).unwrap(), BatchSize::LargeInput)
    });
    let head = model.box_head_on_pooled(pooled).unwrap();
    g.bench_function("box_post", |b| b.iter(|| model.box_postprocess(&proposals.boxes, &head, &pre)));

    let raw = fixed_detections(&model, &proposals.boxes, DETECTIONS);
    let boxes: Vec<[f32; 4]> = raw.iter().map(|d| d.bbox).collect();
    let labels: Vec<usize> = raw.iter().map(|d| d.label).collect();
    g.bench_function(format!("mask_roi_align_{DETECTIONS}"), |b| {
        b.iter(|| {
            let p = model.mask_pooled(&features, &boxes, &pre);
            sync(&device);
            p
        })
    });
    let mask_pooled = model.mask_pooled(&features, &boxes, &pre);
    g.bench_function(format!("mask_head_{DETECTIONS}"), |b| {
        b.iter_batched(
            || mask_pooled.clone(),
            |p| model.mask_head_on_pooled(p, &labels).unwrap().unwrap(),
            BatchSize::LargeInput,
        )
    });
    let (masks, side) = mask_stage(&model, &features, &raw, &pre, |_| ());
    g.bench_function(format!("paste_{DETECTIONS}"), |b| b.iter(|| model.finish(&raw, &masks, side, &pre)));
    let detections = model.finish(&raw, &masks, side, &pre);

    // PointRend's subdivision head, on the same boxes (its own weights and features).
    let pr_config = ModelConfig::detectron2_pointrend_rcnn_r50_fpn_3x_coco();
    let pr_weights = random_weights("random-pointrend", &pr_config, 1);
    let pr = MaskRcnn::load(&pr_weights, &device).expect("load PointRend");
    let pr_pre = pr.preprocess(frame.image()).unwrap();
    let pr_features = pr.features(&pr_pre);
    let pr_raw = fixed_detections(&pr, &proposals.boxes, DETECTIONS);
    g.bench_function(format!("point_rend_head_{DETECTIONS}"), |b| {
        b.iter(|| pr.mask_probabilities(&pr_features, &pr_raw, &pr_pre).unwrap())
    });

    // Lifting the detections' masks through the frame's depth (the shared TUM frame when present).
    if let Some((lift_frame, camera)) = tum_rgbd() {
        if (lift_frame.color.width() as usize, lift_frame.color.height() as usize) == (frame.width, frame.height) {
            let instances = instances_of(&detections, &lift_frame).unwrap();
            let mut lifter = Lifter::new(camera, LiftConfig::default()).unwrap();
            g.bench_function(format!("lift_{DETECTIONS}"), |b| {
                b.iter(|| lifter.lift(&lift_frame.depth, Some(lift_frame.color.view()), &instances).unwrap())
            });
        }
    } else {
        eprintln!("*** lift stage skipped: the TUM desk frame (colour, depth, camera) is absent");
    }
    g.finish();
}

fn tum_rgbd() -> Option<(seg3d::Frame, seg3d_lift::Camera)> {
    let dir = support::shared_sample_data()?.join("tum_desk");
    let camera = seg3d::inputs::read_camera(&dir.join("camera.json")).ok()?;
    let frame = seg3d::inputs::read_frame(&dir.join("color.png"), &dir.join("depth.png"), &camera, None).ok()?;
    Some((frame, camera))
}

criterion_group!(benches, bench);
criterion_main!(benches);
