//! The ground truth agrees with the scene's own depth and labels, read back from the written
//! files with seg3d-lift's readers:
//! - label values are exactly the ground truth's ids, with its pixel counts and boxes;
//! - every table-top pixel has the depth of the analytic ray-plane intersection with the table
//!   plane given in the ground truth (to the PNG's 0.5 mm rounding);
//! - every lifted point of every true mask lies on its object's surface (placed by the ground
//!   truth's pose and shape) to within 1 mm;
//! - lifting the true masks gives the true sizes within 1 mm where the view shows them.
//!
//! What can be compared. A depth camera sees only the front of an object, and seg3d-lift's
//! PCA box holds the visible surface; so the sizes are checked on views where the full extent
//! is observable: a camera at mid-height looking horizontally at a face-on box (its front face
//! spans the full width and height), a cup and a bottle (the front of the side spans the full
//! height; the silhouette's width is `2R sqrt(1 - R²/D²)`, within 0.06 mm of the diameter
//! here), and a ball (silhouette `2R sqrt(1 - R²/D²)`, 0.44 mm short of the diameter). Width
//! and height are checked against the truth (1 mm) and against the analytic silhouette with its
//! pixel-lattice bound. The extent along the viewing direction is that of the visible surface
//! (0 for a face, set at the tangent rim for round objects), so it is only checked not to
//! exceed the truth. Pixels are 0.25 mm at the object (f = 4000 px at 1 m): the outermost pixel
//! centre lies up to one pixel inside the silhouette (further at a grazing rim), so 1 mm needs
//! pixels well below 1 mm; at a Kinect's f = 525 a pixel is 1.9 mm at 1 m and 7.6 mm at 4 m,
//! and no lifting can measure to 1 mm there.

mod common;

use seg3d_core::nalgebra::Vector3;
use seg3d_lift::Measurements;
use seg3d_synth::classes::{Dimensions, ObjectClass};
use seg3d_synth::scene::Object;
use seg3d_synth::texture::Material;
use seg3d_synth::{Primitive, frame_of, synthesize};

const SEEDS: [(u64, u64); 4] = [(1, 0), (2, 5), (3, 1), (42, 7)];

#[test]
fn label_values_are_the_ground_truth_ids() {
    let tmp = tempfile::tempdir().unwrap();
    for (seed, index) in SEEDS {
        let frame = synthesize(&common::small_config(false), seed, index).unwrap();
        let r = common::write_and_read(tmp.path(), &format!("s{seed}_{index}"), &frame);
        let gt = &r.gt;
        assert!((1..=8).contains(&gt.objects.len()), "{} objects", gt.objects.len());
        assert_eq!(gt.class_names, gt.objects.iter().map(|o| o.class.name().to_string()).collect::<Vec<_>>());
        let mut present: Vec<u16> = r.labels.iter().copied().filter(|&l| l > 0).collect();
        present.sort_unstable();
        present.dedup();
        let ids: Vec<u16> = gt.objects.iter().map(|o| o.id).collect();
        assert_eq!(present, ids, "seed {seed}: label values vs ground-truth ids");
        assert_eq!(ids, (1..=ids.len() as u16).collect::<Vec<_>>(), "ids are 1..=n in order");
        let w = r.camera.width as usize;
        for o in &gt.objects {
            let px: Vec<usize> = (0..r.labels.len()).filter(|&i| r.labels[i] == o.id).collect();
            assert_eq!(px.len(), o.visible_px, "object {} pixel count", o.id);
            assert!(o.visible_px >= 20 && o.unoccluded_px >= o.visible_px);
            assert!((0.0..1.0).contains(&o.occlusion));
            let x0 = px.iter().map(|i| i % w).min().unwrap() as u32;
            let x1 = px.iter().map(|i| i % w).max().unwrap() as u32 + 1;
            let y0 = px.iter().map(|i| i / w).min().unwrap() as u32;
            let y1 = px.iter().map(|i| i / w).max().unwrap() as u32 + 1;
            assert_eq!(o.bbox_px, [x0, y0, x1, y1], "object {} box", o.id);
            assert_eq!(o.extents_sorted_m, o.dimensions_m.sorted_extents());
        }
    }
}

#[test]
fn table_pixels_have_the_analytic_ray_plane_depth() {
    let tmp = tempfile::tempdir().unwrap();
    for (seed, index) in SEEDS {
        let frame = synthesize(&common::small_config(false), seed, index).unwrap();
        let r = common::write_and_read(tmp.path(), &format!("s{seed}_{index}"), &frame);
        let (gt, cam) = (&r.gt, &r.camera);
        let n = gt.table.plane_normal_camera;
        let rot = gt.camera_pose.rotation_world_to_camera;
        let eye = gt.camera_pose.position_world_m;
        let (hx, hy) = (gt.table.size_m[0] / 2.0, gt.table.size_m[1] / 2.0);
        let (mut checked, mut worst) = (0usize, 0.0f64);
        for v in 0..cam.height {
            for u in 0..cam.width {
                let i = (v * cam.width + u) as usize;
                if r.labels[i] != 0 {
                    continue;
                }
                let (xn, yn) = cam.normalized(u as f64, v as f64).unwrap();
                let denom = n[0] * xn + n[1] * yn + n[2];
                let z = gt.table.plane_offset_m / denom;
                if z.is_nan() || z <= 0.0 {
                    continue;
                }
                // The hit in the world frame: R^T p + eye.
                let p = [xn * z, yn * z, z];
                let world: Vec<f64> = (0..3).map(|k| (0..3).map(|j| rot[j][k] * p[j]).sum::<f64>() + eye[k]).collect();
                if world[0].abs() > hx - 0.005 || world[1].abs() > hy - 0.005 {
                    continue;
                }
                let err = (r.depth.get(u, v) as f64 - z).abs();
                worst = worst.max(err);
                checked += 1;
            }
        }
        eprintln!("seed {seed}: {checked} table pixels, worst |depth - ray-plane distance| = {:.3} mm", worst * 1e3);
        assert!(checked > 500, "seed {seed}: only {checked} table pixels");
        assert!(worst <= 0.5e-3 + 1e-6, "seed {seed}: {worst} m off the analytic plane");
        // The optical axis goes through the target on the table top at the scene's distance.
        let t = gt.camera_pose.target_world_m;
        let on_axis: Vec<f64> = (0..3).map(|j| (0..3).map(|k| rot[j][k] * (t[k] - eye[k])).sum()).collect();
        assert!(on_axis[0].abs() < 1e-12 && on_axis[1].abs() < 1e-12);
        assert!((on_axis[2] - gt.camera_pose.distance_m).abs() < 1e-12);
    }
}

/// Signed distance from a local-frame point to a primitive's surface (exact for cuboids,
/// cylinders and spheres; for a frustum the distance across its side, which is exact near it).
fn sdf(p: &Primitive, q: Vector3<f64>) -> f64 {
    let box_sdf = |d: [f64; 3]| {
        let outside = d.iter().map(|x| x.max(0.0).powi(2)).sum::<f64>().sqrt();
        outside + d[0].max(d[1]).max(d[2]).min(0.0)
    };
    match *p {
        Primitive::Cuboid { min, max } => {
            box_sdf([0, 1, 2].map(|k| (q[k] - (min[k] + max[k]) / 2.0).abs() - (max[k] - min[k]) / 2.0))
        }
        Primitive::Cylinder { radius, z0, z1 } => {
            let rxy = (q.x * q.x + q.y * q.y).sqrt();
            let dr = rxy - radius;
            let dz = (q.z - (z0 + z1) / 2.0).abs() - (z1 - z0) / 2.0;
            (dr.max(0.0).powi(2) + dz.max(0.0).powi(2)).sqrt() + dr.max(dz).min(0.0)
        }
        Primitive::Frustum { r0, r1, z0, z1 } => {
            let k = (r1 - r0) / (z1 - z0);
            let rz = r0 + k * (q.z.clamp(z0, z1) - z0);
            let rxy = (q.x * q.x + q.y * q.y).sqrt();
            let dr = (rxy - rz) / (1.0 + k * k).sqrt();
            let dz = (q.z - (z0 + z1) / 2.0).abs() - (z1 - z0) / 2.0;
            (dr.max(0.0).powi(2) + dz.max(0.0).powi(2)).sqrt() + dr.max(dz).min(0.0)
        }
        Primitive::Sphere { radius, cz } => (q - Vector3::new(0.0, 0.0, cz)).norm() - radius,
        Primitive::HorizontalCylinder { radius, y0, y1, cz } => {
            let rxz = (q.x * q.x + (q.z - cz) * (q.z - cz)).sqrt();
            let dr = rxz - radius;
            let dy = (q.y - (y0 + y1) / 2.0).abs() - (y1 - y0) / 2.0;
            (dr.max(0.0).powi(2) + dy.max(0.0).powi(2)).sqrt() + dr.max(dy).min(0.0)
        }
    }
}

#[test]
fn every_lifted_point_lies_on_its_objects_surface() {
    let tmp = tempfile::tempdir().unwrap();
    let frames = SEEDS.map(|(seed, index)| synthesize(&common::small_config(false), seed, index).unwrap());
    let worst = worst_distance_from_the_surface(tmp.path(), &frames);
    eprintln!("worst distance of a lifted true-mask point from its object's surface: {:.3} mm", worst * 1e3);
}

#[test]
fn every_lifted_point_of_a_paper_scene_lies_on_its_objects_surface() {
    // The paper's setting (640x480, f = 525, 0.5-1.2 m): books, bottles, cups and clocks, the
    // clocks standing on their edge (a horizontal cylinder) and lying flat.
    let tmp = tempfile::tempdir().unwrap();
    let config = seg3d_synth::SynthConfig { scene: seg3d_synth::SceneConfig::paper(), noise: None };
    let frames: Vec<_> = (0..4).map(|index| synthesize(&config, 3, index).unwrap()).collect();
    let shapes: Vec<&Primitive> =
        frames.iter().flat_map(|f| f.scene.objects.iter().map(|o| &o.primitives[0])).collect();
    assert!(shapes.iter().any(|p| matches!(p, Primitive::HorizontalCylinder { .. })), "a standing clock");
    let classes: Vec<ObjectClass> = frames.iter().flat_map(|f| f.scene.objects.iter().map(|o| o.class)).collect();
    assert!(ObjectClass::PAPER.iter().all(|c| classes.contains(c)), "every paper class: {classes:?}");
    let worst = worst_distance_from_the_surface(tmp.path(), &frames);
    eprintln!("paper scenes: worst distance of a lifted true-mask point from its surface: {:.3} mm", worst * 1e3);
}

/// Writes the frames, lifts their true masks and checks that every point lies within 1 mm of
/// its object's surface; returns the largest distance.
fn worst_distance_from_the_surface(tmp: &std::path::Path, frames: &[seg3d_synth::SynthFrame]) -> f64 {
    let mut overall = 0.0f64;
    for frame in frames {
        let (seed, index) = (frame.ground_truth.seed, frame.ground_truth.index);
        let r = common::write_and_read(tmp, &format!("s{seed}_{index}"), frame);
        let lifted = common::lift_true_masks(&r);
        for (o, inst) in r.gt.objects.iter().zip(&lifted.instances) {
            assert_eq!(inst.cloud.len(), o.visible_px, "noise off: every mask pixel has depth");
            let rc = o.pose.rotation_camera;
            let c = o.pose.center_camera_m;
            let mut worst = 0.0f64;
            for p in inst.cloud.points() {
                let d = [p[0] as f64 - c[0], p[1] as f64 - c[1], p[2] as f64 - c[2]];
                // local = Rc^T (p - c) + (0, 0, h / 2)
                let l: Vec<f64> = (0..3).map(|k| (0..3).map(|j| rc[j][k] * d[j]).sum()).collect();
                let q = Vector3::new(l[0], l[1], l[2] + o.dimensions_m.height / 2.0);
                let dist = o.shape.iter().map(|s| sdf(s, q)).fold(f64::INFINITY, f64::min);
                worst = worst.max(dist.abs());
            }
            overall = overall.max(worst);
            assert!(worst <= 1e-3, "seed {seed} object {} ({}): a point is {worst} m off the surface", o.id, o.class);
        }
    }
    overall
}

/// Extent along the OBB axis closest to camera axis `k`.
fn extent_along(m: &Measurements, k: usize) -> f64 {
    (0..3).max_by(|&a, &b| m.obb.axes[a][k].abs().total_cmp(&m.obb.axes[b][k].abs())).map(|i| m.obb.extents[i]).unwrap()
}

/// Image size and focal length of the fine camera: 0.25 mm pixels at 1 m.
const SIZE: u32 = 961;
const F: f64 = 4000.0;

// Long on purpose (issue 27): one end-to-end story per object, step by step: render it at a
// known distance, lift its true mask, and hold each measured extent to the true one, each
// bound derived in a comment beside its check.
#[test]
fn lifting_the_true_masks_gives_the_true_sizes_within_1_mm() {
    let tmp = tempfile::tempdir().unwrap();
    let eye_h = 1.0;
    let material = Material::solid([0.6, 0.3, 0.2], 0.05);
    // (object, distance from the camera to its axis, visible width, visible height)
    let mut cases: Vec<(Object, f64)> = Vec::new();
    let cuboid = |w: f64, d: f64, h: f64| {
        (
            Dimensions { width: w, height: h, depth: d },
            vec![Primitive::Cuboid { min: [-w / 2.0, -d / 2.0, 0.0], max: [w / 2.0, d / 2.0, h] }],
        )
    };
    // A face-on box whose front face is exactly 1 m away (so its depth is exactly 1000 mm).
    let (dims, prims) = cuboid(0.2003, 0.1, 0.1207);
    cases.push((
        Object::new(1, ObjectClass::Box, dims, prims, Vector3::new(0.0, 0.05, eye_h - 0.1207 / 2.0), 0.0, material),
        1.05,
    ));
    let (r, h) = (0.04, 0.1013);
    let cup = vec![Primitive::Cylinder { radius: r, z0: 0.0, z1: h }];
    let dims = Dimensions { width: 2.0 * r, height: h, depth: 2.0 * r };
    cases.push((
        Object::new(1, ObjectClass::Cup, dims, cup, Vector3::new(0.0, 0.04, eye_h - h / 2.0), 17.0, material),
        1.04,
    ));
    let (r, rn, h) = (0.035, 0.013, 0.2201);
    let bottle = vec![
        Primitive::Cylinder { radius: r, z0: 0.0, z1: 0.6 * h },
        Primitive::Frustum { r0: r, r1: rn, z0: 0.6 * h, z1: 0.75 * h },
        Primitive::Cylinder { radius: rn, z0: 0.75 * h, z1: h },
    ];
    let dims = Dimensions { width: 2.0 * r, height: h, depth: 2.0 * r };
    cases.push((
        Object::new(1, ObjectClass::Bottle, dims, bottle, Vector3::new(0.0, 0.035, eye_h - h / 2.0), 0.0, material),
        1.035,
    ));
    let r = 0.08;
    let dims = Dimensions { width: 2.0 * r, height: 2.0 * r, depth: 2.0 * r };
    let ball = vec![Primitive::Sphere { radius: r, cz: r }];
    cases
        .push((Object::new(1, ObjectClass::Ball, dims, ball, Vector3::new(0.0, 0.08, eye_h - r), 0.0, material), 1.08));

    for (obj, axis_distance) in cases {
        let class = obj.class;
        let dims = obj.dims;
        let scene = common::bare_scene(SIZE, F, -1.0, eye_h, vec![obj]);
        let frame = frame_of(scene, None, 0, 0);
        let r = common::write_and_read(tmp.path(), class.name(), &frame);
        let lifted = common::lift_true_masks(&r);
        let m = lifted.instances[0].measurements.expect("points");
        assert_eq!(m.point_count, r.gt.objects[0].visible_px);
        // In these views the camera's x and y axes are the object's width and height axes, so
        // the lifted points' axis-aligned box measures width and height. (The PCA box agrees for
        // the symmetric box and cup, see below; a bottle's neck, narrower and further back,
        // tilts its PCA axes in the y-z plane, and a ball's x and y spreads are equal, so its
        // PCA axes in that plane are arbitrary.)
        let extent = |k: usize| m.aabb.max[k] - m.aabb.min[k];
        let (wx, hy, dz) = (extent(0), extent(1), extent(2));
        if matches!(class, ObjectClass::Box | ObjectClass::Cup) {
            for k in 0..3 {
                assert!(
                    (extent_along(&m, k) - extent(k)).abs() < 1e-5,
                    "{class}: PCA and axis-aligned extents, axis {k}"
                );
            }
        }
        // A round object of radius R seen from distance D to its axis (centre) shows a
        // silhouette 2R sqrt(1 - R²/D²) wide. The outermost pixel centre lies up to one pixel
        // footprint eps = D/f inside it, where the surface is grazing: there the hit is
        // x_n sqrt(2 R eps) nearer than the rim, which moves it inwards by up to x_n times that
        // (x_n = R / sqrt(D² - R²), the rim's ray slope). Per side the shortfall is at most
        // eps + x_n sqrt(2 R eps).
        let (visible_width, lattice) = match class {
            ObjectClass::Box => (dims.width, 2.0 * (axis_distance - dims.depth / 2.0) / F),
            _ => {
                let (rad, d) = (dims.width / 2.0, axis_distance);
                let eps = d / F;
                let slope = rad / (d * d - rad * rad).sqrt();
                (2.0 * rad * (1.0 - rad * rad / (d * d)).sqrt(), 2.0 * (eps + slope * (2.0 * rad * eps).sqrt()))
            }
        };
        let (ew, eh, ev) = (wx - dims.width, hy - dims.height, wx - visible_width);
        eprintln!(
            "{class}: width {:.3} mm (true {:.3}: error {:+.3} mm; silhouette {:.3}: error {:+.3} mm, lattice \
             bound -{:.3}), height {:.3} mm (true {:.3}: error {:+.3} mm), visible depth extent {:.2} mm \
             (true depth {:.2})",
            wx * 1e3,
            dims.width * 1e3,
            ew * 1e3,
            visible_width * 1e3,
            ev * 1e3,
            lattice * 1e3,
            hy * 1e3,
            dims.height * 1e3,
            eh * 1e3,
            dz * 1e3,
            dims.depth * 1e3
        );
        // Against the visible silhouette: short by at most the lattice bound, never wider but
        // for the depth PNG's rounding (0.5 mm of z scales x = x_n z by up to 0.5 mm / 1 m).
        let rounding = 0.5e-3 * (dims.width.max(dims.height) / 2.0) / (axis_distance - dims.depth / 2.0) * 2.0;
        assert!(ev <= rounding && ev >= -lattice, "{class}: silhouette width off by {ev} m (bound {lattice})");
        if class == ObjectClass::Ball {
            // The ball's height is its vertical silhouette, as its width.
            let eh = hy - visible_width;
            assert!(eh <= rounding && eh >= -lattice, "{class}: silhouette height off by {eh} m");
        } else {
            // Boxes, cups and bottles show their full height: the truth within 1 mm.
            assert!(eh.abs() <= 1e-3 && hy <= dims.height + rounding, "{class}: height off by {eh} m");
        }
        // And the true width within 1 mm (guaranteed by the bounds for the box and the cup;
        // measured for the bottle and the ball, whose bounds allow 1.2 and 2 mm).
        assert!(ew.abs() <= 1e-3, "{class}: width off by {ew} m");
        assert!((hy - dims.height).abs() <= 1e-3, "{class}: height off by {} m", hy - dims.height);
        assert!(dz <= dims.depth + 1e-3, "{class}: the visible surface is no deeper than the object");
        if class == ObjectClass::Box {
            assert!(dz < 1e-6, "a face-on box shows a flat face: depth extent {dz}");
        }
    }
}
