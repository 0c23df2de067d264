//! The object map on frames made by hand: a box 1.5 m in front of a wall 2 m away, seen by a
//! camera that slides sideways. The box keeps one id while it moves across the image; an object
//! that stops being detected where the depth still shows it loses existence and is removed when
//! the rule says; a detector that renames the object in turn makes a duplicate that is merged.

use seg3d_core::nalgebra::Vector3;
use seg3d_core::{Camera, DepthImage, DepthKind, Instance, Mask, RigidTransform};
use seg3d_lift::{LiftConfig, lift_frame};
use seg3d_map::{FrameAssociation, MapConfig, MapFrame, ObjectMap};

const W: u32 = 96;
const H: u32 = 72;
const F: f64 = 90.0;

fn camera() -> Camera {
    Camera::pinhole(W, H, F, F, (W as f64 - 1.0) / 2.0, (H as f64 - 1.0) / 2.0)
}

/// Whether pixel (u, v) of a camera at x = `tx` sees the box (world |x|, |y| < 0.2 at z = 1.5).
fn on_box(u: u32, v: u32, tx: f64) -> bool {
    let c = camera();
    let x = (u as f64 - c.cx) / F * 1.5 + tx;
    let y = (v as f64 - c.cy) / F * 1.5;
    x.abs() < 0.2 && y.abs() < 0.2
}

fn pose(tx: f64) -> RigidTransform {
    RigidTransform::from_rotation([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], Vector3::new(tx, 0.0, 0.0))
        .unwrap()
}

/// Frame `index` from a camera at x = `tx`, with the box detected as `class` (or not at all).
fn integrate(map: &mut ObjectMap, index: usize, tx: f64, class: Option<&str>) -> FrameAssociation {
    let depth: Vec<f32> = (0..H).flat_map(|v| (0..W).map(move |u| if on_box(u, v, tx) { 1.5 } else { 2.0 })).collect();
    let depth = DepthImage::from_metres(W, H, depth).unwrap();
    let instances: Vec<Instance> = class
        .map(|c| Instance {
            mask: Mask::from_fn(W, H, |u, v| on_box(u, v, tx)),
            class_name: c.into(),
            score: 0.9,
            bbox: None,
            label: None,
        })
        .into_iter()
        .collect();
    let lifted = lift_frame(&camera(), &depth, None, &instances, &LiftConfig::default()).unwrap();
    let (cam, pose) = (camera(), pose(tx));
    let frame = MapFrame {
        index,
        camera: &cam,
        depth: &depth,
        depth_kind: DepthKind::Z,
        camera_to_world: &pose,
        instances: &instances,
        lifted: &lifted,
    };
    map.integrate(&frame).unwrap()
}

fn config() -> MapConfig {
    // The box covers about 2 400 of the 6 912 pixels; 5 mm voxels for a coarse camera.
    MapConfig { voxel_m: 0.005, min_visible_px: 300, ..MapConfig::default() }
}

#[test]
fn a_box_keeps_its_id_while_the_camera_slides_and_its_points_stay_in_one_place() {
    let mut map = ObjectMap::new(config()).unwrap();
    let mut ids = Vec::new();
    for k in 0..8 {
        let a = integrate(&mut map, k, 0.03 * k as f64, Some("box"));
        ids.push(a.object_ids[0].unwrap());
    }
    assert!(ids.iter().all(|&i| i == ids[0]), "{ids:?}");
    assert_eq!(map.objects().len(), 1);
    let o = &map.objects()[0];
    assert_eq!((o.views, o.missed, o.first_frame, o.last_frame), (8, 0, 0, 7));
    // In the world the box's face is at z = 1.5 within |x|, |y| < 0.2, whichever frame saw it.
    let s = o.summary(map.config());
    let [lo, hi] = s.bounds_m;
    assert!((lo[2] - 1.5).abs() < 0.005 && (hi[2] - 1.5).abs() < 0.005, "{lo:?} {hi:?}");
    assert!(lo[0] > -0.2 && hi[0] < 0.2 && lo[1] > -0.2 && hi[1] < 0.2, "{lo:?} {hi:?}");
}

#[test]
fn an_object_no_longer_detected_loses_existence_and_is_removed_when_the_rule_says() {
    let c = config();
    let mut map = ObjectMap::new(c.clone()).unwrap();
    for k in 0..4 {
        integrate(&mut map, k, 0.0, Some("box"));
    }
    let id = map.objects()[0].id;
    // The rule: removed once views + missed >= min_expected and views / (views + missed) falls
    // below min_existence.
    let views = 4.0;
    let removed_after = (1..).find(|&m| views / (views + m as f64) < c.min_existence).unwrap();
    for m in 1..=removed_after {
        let a = integrate(&mut map, 3 + m, 0.0, None);
        assert_eq!(a.missed, vec![id], "frame {}", 3 + m);
        if m < removed_after {
            assert!(a.removed.is_empty(), "removed early, after {m} misses");
            assert_eq!(map.objects()[0].missed, m as u32);
        } else {
            assert_eq!(a.removed, vec![id]);
        }
    }
    assert!(map.objects().is_empty());
}

#[test]
fn an_object_the_detector_renames_is_merged_back_into_the_first() {
    let mut map = ObjectMap::new(config()).unwrap();
    for k in 0..3 {
        integrate(&mut map, k, 0.0, Some("book"));
    }
    let first = map.objects()[0].id;
    // Called a clock now: the class gate keeps it from the book, so it starts an object, which
    // fills the same voxels and is merged into the book at once; the frame's detection is then
    // the book's.
    let a = integrate(&mut map, 3, 0.0, Some("clock"));
    assert_eq!(a.created.len(), 1);
    let second = a.created[0];
    assert_ne!(second, first);
    assert_eq!(a.merged, vec![(second, first)]);
    assert_eq!(a.object_ids, vec![Some(first)]);
    // Until clocks hold `class_gate` of the object's scores, each clock detection starts an
    // object that is merged back at once; from then on it matches directly.
    let gate = map.config().class_gate;
    for k in 4..7 {
        let before = map.objects()[0].probability_of("clock");
        let c = integrate(&mut map, k, 0.0, Some("clock"));
        assert_eq!(c.object_ids, vec![Some(first)], "frame {k}");
        assert_eq!(c.created.is_empty(), before >= gate, "frame {k}: P(clock) was {before}");
        assert_eq!(c.merged.len(), c.created.len(), "frame {k}");
    }
    assert_eq!(map.objects().len(), 1);
    let o = &map.objects()[0];
    assert_eq!((o.id, o.views), (first, 7));
    let p = o.class_probabilities();
    assert_eq!(p[0].0, "clock");
    assert!((p[0].1 - 4.0 / 7.0).abs() < 1e-9 && (p[1].1 - 3.0 / 7.0).abs() < 1e-9, "{p:?}");
}
