//! Lifting and measuring a 640x480 frame with 10 instances on one core.
//!
//! `cargo bench -p seg3d-lift --bench lift`

use criterion::{Criterion, criterion_group, criterion_main};
use seg3d_core::{Camera, DepthImage, DepthKind, Instance, Mask, RgbView};
use seg3d_lift::{LiftConfig, Lifter, SizeConfig};

#[path = "../tests/common/mod.rs"]
mod common;
use common::{Shape, render};

fn scene() -> (Camera, DepthImage, Vec<u8>, Vec<Instance>) {
    let camera = Camera::pinhole(640, 480, 525.0, 525.0, 319.5, 239.5);
    let mut shapes = Vec::new();
    for i in 0..10 {
        let (col, row) = ((i % 5) as f64, (i / 5) as f64);
        let center = [-0.8 + 0.4 * col, -0.25 + 0.5 * row, 1.6 + 0.1 * i as f64];
        shapes.push(if i % 3 == 0 {
            Shape::Sphere { center, radius: 0.12 }
        } else {
            Shape::Box { center, half: [0.13, 0.15, 0.1], yaw: 0.3 * i as f64 }
        });
    }
    shapes.push(Shape::Wall { z0: 3.0 });
    let r = render(&camera, &shapes, DepthKind::Z);
    let rgb: Vec<u8> = (0..640 * 480 * 3).map(|i| (i % 251) as u8).collect();
    let instances = (0..10)
        .map(|k| {
            // Masks bleed 2 px, as a segmenter's do.
            let m = common::dilate_bool(&r.mask_of(k), 640, 480, 2);
            Instance {
                mask: Mask::new(640, 480, m).unwrap(),
                class_name: format!("object{k}"),
                score: 0.9,
                bbox: None,
                label: None,
            }
        })
        .collect();
    let depth = DepthImage::from_metres(640, 480, r.depth).unwrap();
    (camera, depth, rgb, instances)
}

fn bench(c: &mut Criterion) {
    let (camera, depth, rgb, instances) = scene();
    let color = RgbView::new(640, 480, &rgb).unwrap();
    let mut lifter = Lifter::new(camera.clone(), LiftConfig::default()).unwrap();
    let frame = lifter.lift(&depth, Some(color), &instances).unwrap();
    let pts: usize = frame.instances.iter().map(|i| i.counts.points).sum();
    eprintln!("scene: {pts} object points in 10 instances, {} background points", frame.background.len());
    c.bench_function("lift+measure 640x480, 10 instances (Lifter reused)", |b| {
        b.iter(|| lifter.lift(&depth, Some(color), &instances).unwrap())
    });
    let no_size = LiftConfig { size: SizeConfig { enabled: false, ..SizeConfig::default() }, ..LiftConfig::default() };
    let mut plain = Lifter::new(camera.clone(), no_size).unwrap();
    c.bench_function("lift+measure 640x480, 10 instances, sizes off", |b| {
        b.iter(|| plain.lift(&depth, Some(color), &instances).unwrap())
    });
    let mut raw = Lifter::new(camera, LiftConfig::raw()).unwrap();
    c.bench_function("lift 640x480, no instances, raw config (Open3D equivalent)", |b| {
        b.iter(|| raw.lift(&depth, Some(color), &[]).unwrap())
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
