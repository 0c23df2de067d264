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
use seg3d_lift::{LiftConfig, Lifter};
use seg3d_model::{Flavour, MaskHead, MaskRcnn, ModelConfig, RawDetection, floats};
use support::{bench_frame, mask_stage, random_weights, sync};

const DETECTIONS: usize = 100;

fn fixed_detections(model: &MaskRcnn, proposals: &[[f32; 4]], n: usize) -> Vec<RawDetection> {
    let classes = model.config().num_classes;
    let first_label = usize::from(model.config().flavour == Flavour::Torchvision);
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

// Long on purpose (issue 27): one walk down the pipeline, each stage timed on the output the
// stage before gave (kept for the next); split up, every function would take and return the
// whole chain of intermediate values.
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
    let body = model.backbone().body();
    let fpn = model.backbone().fpn();
    g.bench_function("backbone", |b| {
        b.iter(|| {
            let f = body.forward(model.input_tensor(&pre));
            sync(&device);
            f
        })
    });
    let bottom_up = body.forward(model.input_tensor(&pre));
    g.bench_function("fpn", |b| {
        b.iter_batched(
            || bottom_up.clone(),
            |x| {
                let f = fpn.forward(x);
                sync(&device);
                f
            },
            BatchSize::LargeInput,
        )
    });
    let features = fpn.forward(bottom_up);
    let rpn = model.proposal_generator();
    g.bench_function("rpn", |b| b.iter(|| rpn.forward(&features, &pre).unwrap()));
    let proposals = rpn.forward(&features, &pre).unwrap();
    let heads = model.roi_heads();
    // The box pooler reads a host copy of the levels made on first use (once per image);
    // timed as part of the pass, like the detector's own first call.
    g.bench_function("box_roi_align", |b| {
        b.iter(|| {
            let p = heads.box_pooled(&features, &proposals.boxes, &pre);
            sync(&device);
            p
        })
    });
    let pooled = heads.box_pooled(&features, &proposals.boxes, &pre);
    g.bench_function("box_head", |b| {
        b.iter_batched(|| pooled.clone(), |p| heads.box_predictions(p).unwrap(), BatchSize::LargeInput)
    });
    let head = heads.box_predictions(pooled).unwrap();
    let predictor = heads.box_predictor();
    g.bench_function("box_post", |b| {
        b.iter(|| predictor.inference(&proposals.boxes, &head.class_logits, &head.box_regression, pre.resized))
    });

    let raw = fixed_detections(&model, &proposals.boxes, DETECTIONS);
    let boxes: Vec<[f32; 4]> = raw.iter().map(|d| d.bbox).collect();
    let labels: Vec<usize> = raw.iter().map(|d| d.label).collect();
    let MaskHead::Standard(mask_head) = heads.mask_head() else {
        panic!("the torchvision layout has the standard head")
    };
    g.bench_function(format!("mask_roi_align_{DETECTIONS}"), |b| {
        b.iter(|| {
            let p = mask_head.pooled(&features, &boxes, pre.resized[0]);
            sync(&device);
            p
        })
    });
    let mask_pooled = mask_head.pooled(&features, &boxes, pre.resized[0]);
    g.bench_function(format!("mask_head_{DETECTIONS}"), |b| {
        b.iter_batched(
            || mask_pooled.clone(),
            |p| floats(mask_head.probabilities(p, &labels)).unwrap(),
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
        b.iter(|| pr.roi_heads().mask_probabilities(&pr_features, &pr_raw, &pr_pre).unwrap())
    });

    // Lifting the detections' masks through the TUM desk frame's depth.
    let (lift_frame, camera) = tum_rgbd();
    let instances =
        seg3d_model::as_instances(&detections, lift_frame.color.width(), lift_frame.color.height()).unwrap();
    let mut lifter = Lifter::new(camera, LiftConfig::default()).unwrap();
    g.bench_function(format!("lift_{DETECTIONS}"), |b| {
        b.iter(|| lifter.lift(&lift_frame.depth, Some(lift_frame.color.view()), &instances).unwrap())
    });
    g.finish();
}

fn tum_rgbd() -> (seg3d::Frame, seg3d_core::Camera) {
    let dir = support::tum_desk_dir();
    let camera = seg3d::inputs::read_camera(&dir.join("camera.json")).unwrap();
    let frame = seg3d::inputs::read_frame(&dir.join("color.png"), &dir.join("depth.png"), &camera, None).unwrap();
    (frame, camera)
}

criterion_group!(benches, bench);
criterion_main!(benches);
