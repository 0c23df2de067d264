//! Analytic scenes: primitives ray-cast into exact depth and masks with a
//! known camera, lifted, and measured against the geometric truth.
//!
//! What is measured. A depth camera sees the front of an object, so the
//! truth is the extent of the *visible* surface along the PCA axes. Every
//! scene is symmetric under x -> -x and y -> -y about the optical axis
//! (principal point at the centre pixel of an odd-sized image), which makes
//! the camera axes principal axes of the lifted points, so the truth along
//! each axis has a closed form:
//! - face-on box (hx, hy, hz): front face only, extents (2hx, 2hy, 0);
//! - box of square footprint (half a) turned 45° about y, half-height b:
//!   two faces, extents (2a√2, 2b, a√2) -- the back corner is hidden;
//! - sphere of radius R at distance D: the cap inside the tangent cone,
//!   extents (2R√(1-R²/D²)) in every direction of the xy plane, depth R-R²/D;
//! - cylinder (axis y, radius R, half-height h): x 2R√(1-R²/D²), y 2h, depth R-R²/D;
//! - rectangle (hu, hv) tilted 45° about x: extents (2hu, 2hv, 0) in its plane.
//!
//! Pixel discretisation. The outermost pixel centre lies up to one pixel
//! inside the silhouette, so an extent is short by up to one pixel
//! footprint z/f per side. The "1 mm without noise" claim therefore needs
//! z/f <= 0.25 mm: these scenes use f = 4000 px per metre of distance
//! (f = 2000 px at 0.5 m ... 16000 px at 4 m) on a 1401x1401 image. At a
//! Kinect's f = 525 a pixel is 7.6 mm at 4 m and no lifting method can
//! measure to 1 mm. The depth extent of a sphere or cylinder is set by the
//! rim, where the surface is tangent to the view ray: one pixel inside the
//! rim the depth is already short by Δ = (depth at the rim) - (depth one
//! pixel inside), computed here exactly; that axis is checked against
//! [truth - Δ - 1 mm, truth + 1 mm] and Δ is printed.
//!
//! Noise. `noisy_scenes_stay_within_the_stated_bound` adds Gaussian depth
//! noise σ(z) = 1.5 mm · (z / 1 m)² (Kinect-like) at a Kinect camera
//! (640x480, f = 525) and checks every extent against
//! 2·√2·z_max/f (discretisation) + 2·6·σ(z_max)·g, where g is the largest
//! |(x_n, y_n, 1)·axis| over the object's pixels (how far a depth error along
//! the ray moves a point along that axis) and 6σ bounds the extreme of up to
//! 10⁸ Gaussian samples.

// Axis loops index several parallel arrays; `for k in 0..3` is the clearest form.
#![allow(clippy::needless_range_loop)]

mod common;

use common::{Render, Rng, Shape, dilate_bool, render};
use seg3d_core::{Camera, DepthImage, DepthKind, Instance, Mask};
use seg3d_lift::{LiftConfig, LiftedInstance, Measurements, OutlierFilter, lift_frame};

const SQRT2: f64 = std::f64::consts::SQRT_2;

fn fine_camera(distance: f64) -> Camera {
    let f = 4000.0 * distance;
    Camera::pinhole(1401, 1401, f, f, 700.0, 700.0)
}

fn kinect_camera() -> Camera {
    Camera::pinhole(640, 480, 525.0, 525.0, 319.5, 239.5)
}

fn lift_object(camera: &Camera, r: &Render, mask: Vec<bool>, config: &LiftConfig) -> LiftedInstance {
    let depth = DepthImage::from_metres(r.width, r.height, r.depth.clone()).unwrap();
    let inst = Instance {
        mask: Mask::new(r.width, r.height, mask).unwrap(),
        class_name: "object".into(),
        score: 1.0,
        bbox: None,
        label: None,
    };
    let mut frame = lift_frame(camera, &depth, None, &[inst], config).unwrap();
    frame.instances.remove(0)
}

fn exact_config() -> LiftConfig {
    LiftConfig { erosion_px: 0, ..LiftConfig::default() }
}

/// Extent along the OBB axis closest to camera axis `k`, and how well it aligns.
fn extent_along(m: &Measurements, k: usize) -> (f64, f64) {
    (0..3).map(|i| (m.obb.extents[i], m.obb.axes[i][k].abs())).max_by(|a, b| a.1.total_cmp(&b.1)).unwrap()
}

#[derive(Clone, Copy)]
enum Kind {
    FaceOnBox,
    TurnedBox,
    Sphere,
    Cylinder,
    TiltedRect,
}

const KINDS: [Kind; 5] = [Kind::FaceOnBox, Kind::TurnedBox, Kind::Sphere, Kind::Cylinder, Kind::TiltedRect];

struct Scene {
    name: &'static str,
    shape: Shape,
    /// Truth along camera x, y, z (for the rectangle: u, v, normal).
    truth: [f64; 3],
    /// Whether the depth axis is set by a tangent rim (ill-conditioned).
    rim: bool,
}

fn scene(kind: Kind, d: f64) -> Scene {
    let s = d.min(1.0); // shrink objects at 0.5 m so they stay in view
    match kind {
        Kind::FaceOnBox => {
            let (hx, hy, hz) = (0.15 * s, 0.1 * s, 0.05 * s);
            Scene {
                name: "face-on box",
                shape: Shape::Box { center: [0.0, 0.0, d], half: [hx, hy, hz], yaw: 0.0 },
                truth: [2.0 * hx, 2.0 * hy, 0.0],
                rim: false,
            }
        }
        Kind::TurnedBox => {
            let (a, b) = (0.1 * s, 0.15 * s);
            Scene {
                name: "box turned 45°",
                shape: Shape::Box { center: [0.0, 0.0, d], half: [a, b, a], yaw: std::f64::consts::FRAC_PI_4 },
                truth: [2.0 * a * SQRT2, 2.0 * b, a * SQRT2],
                rim: false,
            }
        }
        Kind::Sphere => {
            let r = 0.1 * s;
            let w = 2.0 * r * (1.0 - r * r / (d * d)).sqrt();
            Scene {
                name: "sphere",
                shape: Shape::Sphere { center: [0.0, 0.0, d], radius: r },
                truth: [w, w, r - r * r / d],
                rim: true,
            }
        }
        Kind::Cylinder => {
            let (r, h) = (0.08 * s, 0.15 * s);
            Scene {
                name: "cylinder",
                shape: Shape::CylinderY { center: [0.0, 0.0, d], radius: r, half_height: h },
                truth: [2.0 * r * (1.0 - r * r / (d * d)).sqrt(), 2.0 * h, r - r * r / d],
                rim: true,
            }
        }
        Kind::TiltedRect => {
            let (hu, hv) = (0.15 * s, 0.1 * s);
            let t = std::f64::consts::FRAC_PI_4;
            Scene {
                name: "rectangle tilted 45°",
                shape: Shape::Rect {
                    center: [0.0, 0.0, d],
                    u_axis: [1.0, 0.0, 0.0],
                    v_axis: [0.0, t.cos(), t.sin()],
                    half: [hu, hv],
                },
                truth: [2.0 * hu, 2.0 * hv, 0.0],
                rim: false,
            }
        }
    }
}

/// Depth lost one pixel step inside the rim of a sphere or cylinder: the
/// surface depth at the rim minus the depth one pixel (diagonal for the
/// sphere, one column for the cylinder) further in.
fn rim_loss(sc: &Scene, camera: &Camera) -> f64 {
    let (center, r, step) = match sc.shape {
        Shape::Sphere { center, radius } => (center, radius, SQRT2 / camera.fx),
        Shape::CylinderY { center, radius, .. } => (center, radius, 1.0 / camera.fx),
        _ => return 0.0,
    };
    let d = center[2];
    let rho_rim = r / (d * d - r * r).sqrt();
    let z_rim = d - r * r / d;
    let inside = Shape::Sphere { center, radius: r }.hit([rho_rim - step, 0.0, 1.0]).unwrap();
    z_rim - inside
}

/// (measured, truth) per camera axis for a scene's lifted object.
fn compare(sc: &Scene, kind: Kind, m: &Measurements, min_align: f64) -> [(f64, f64); 3] {
    match kind {
        // Rotational symmetry: any pair of axes in the xy plane is principal.
        Kind::Sphere => {
            let zk = (0..3).max_by(|&a, &b| m.obb.axes[a][2].abs().total_cmp(&m.obb.axes[b][2].abs())).unwrap();
            assert!(m.obb.axes[zk][2].abs() > min_align, "sphere depth axis {:?}", m.obb.axes);
            let others: Vec<usize> = (0..3).filter(|&i| i != zk).collect();
            [
                (m.obb.extents[others[0]], sc.truth[0]),
                (m.obb.extents[others[1]], sc.truth[1]),
                (m.obb.extents[zk], sc.truth[2]),
            ]
        }
        Kind::TiltedRect => {
            let (ex, ax) = extent_along(m, 0);
            assert!(ax > min_align, "rectangle u axis misaligned: {:?}", m.obb.axes);
            // The other in-plane axis and the normal are the remaining two;
            // the normal is the one with ~zero extent.
            let mut rest: Vec<f64> = m.obb.extents.iter().copied().filter(|&e| e != ex).collect();
            rest.sort_by(|a, b| b.total_cmp(a));
            [(ex, sc.truth[0]), (rest[0], sc.truth[1]), (rest[1], sc.truth[2])]
        }
        _ => {
            let mut out = [(0.0, 0.0); 3];
            for k in 0..3 {
                let (e, align) = extent_along(m, k);
                assert!(align > min_align, "{}: axis {k} misaligned: {:?}", sc.name, m.obb.axes);
                out[k] = (e, sc.truth[k]);
            }
            out
        }
    }
}

#[test]
fn noise_free_extents_within_1mm_from_half_a_metre_to_four_metres() {
    let mut worst = 0.0f64;
    eprintln!("scene                 dist   err x (mm)  err y (mm)  err z (mm)  rim loss (mm)");
    for kind in KINDS {
        for d in [0.5, 1.0, 2.0, 4.0] {
            let sc = scene(kind, d);
            let camera = fine_camera(d);
            let r = render(&camera, &[sc.shape, Shape::Wall { z0: d + 1.0 }], DepthKind::Z);
            let obj = lift_object(&camera, &r, r.mask_of(0), &exact_config());
            assert_eq!(obj.counts.invalid_depth, 0);
            assert_eq!(obj.counts.outliers, 0, "{}: the robust filter dropped object points", sc.name);
            let m = obj.measurements.unwrap();
            let cmp = compare(&sc, kind, &m, 0.9999);
            let loss = if sc.rim { rim_loss(&sc, &camera) } else { 0.0 };
            let errs: Vec<f64> = cmp.iter().map(|(meas, truth)| meas - truth).collect();
            eprintln!(
                "{:<20} {d:>4.1} m  {:>+10.4}  {:>+10.4}  {:>+10.4}  {:>10.3}",
                sc.name,
                errs[0] * 1e3,
                errs[1] * 1e3,
                errs[2] * 1e3,
                loss * 1e3
            );
            for (k, e) in errs.iter().enumerate() {
                if k == 2 && sc.rim {
                    assert!(
                        *e <= 1e-3 && *e >= -loss - 1e-3,
                        "{} at {d} m: depth extent error {e} outside [-{loss} - 1 mm, 1 mm]",
                        sc.name
                    );
                } else {
                    assert!(e.abs() <= 1e-3, "{} at {d} m axis {k}: error {e} m > 1 mm", sc.name);
                    worst = worst.max(e.abs());
                }
            }
            // The centroid of a scene symmetric in x (and, but for the tilted
            // rectangle, in y) lies on that symmetry plane.
            assert!(m.centroid[0].abs() < 1e-6, "{:?}", m.centroid);
            if !matches!(kind, Kind::TiltedRect) {
                assert!(m.centroid[1].abs() < 1e-6, "{:?}", m.centroid);
            }
        }
    }
    eprintln!("worst well-conditioned extent error: {:.4} mm", worst * 1e3);
}

#[test]
fn noisy_scenes_stay_within_the_stated_bound() {
    let camera = kinect_camera();
    let sigma = |z: f64| 1.5e-3 * z * z;
    let mut rng = Rng::new(7);
    eprintln!("scene                 dist   err x / bound (mm)   err y / bound (mm)   err z / bound (mm)");
    for kind in KINDS {
        for d in [0.5, 1.0, 2.0, 4.0] {
            let sc = scene(kind, d);
            let mut r = render(&camera, &[sc.shape, Shape::Wall { z0: d + 1.0 }], DepthKind::Z);
            let mask = r.mask_of(0);
            let mut z_max: f64 = 0.0;
            for (i, z) in r.depth.iter_mut().enumerate() {
                if mask[i] {
                    z_max = z_max.max(*z as f64);
                }
                *z += (sigma(*z as f64) * rng.normal()) as f32;
            }
            let obj = lift_object(&camera, &r, mask, &exact_config());
            let m = obj.measurements.unwrap();
            // Noise tilts the PCA axes slightly (up to ~1° at 4 m here).
            let cmp = compare(&sc, kind, &m, 0.999);
            let disc = 2.0 * SQRT2 * z_max / camera.fx;
            let mut line = format!("{:<20} {d:>4.1} m", sc.name);
            for k in 0..3 {
                // The OBB axis the comparison used for camera axis k (for the
                // sphere and rectangle, the nearest one is as good a bound).
                let axis = m.obb.axes
                    [(0..3).max_by(|&a, &b| m.obb.axes[a][k].abs().total_cmp(&m.obb.axes[b][k].abs())).unwrap()];
                let g = obj
                    .cloud
                    .pixels()
                    .iter()
                    .map(|p| {
                        let xn = (p[0] as f64 - camera.cx) / camera.fx;
                        let yn = (p[1] as f64 - camera.cy) / camera.fy;
                        (xn * axis[0] + yn * axis[1] + axis[2]).abs()
                    })
                    .fold(0.0, f64::max);
                let rim = if k == 2 && sc.rim { rim_loss(&sc, &camera) } else { 0.0 };
                let bound = disc + 2.0 * 6.0 * sigma(z_max) * g + rim;
                let err = cmp[k].0 - cmp[k].1;
                line += &format!("   {:>+8.2} / {:>7.2}", err * 1e3, bound * 1e3);
                assert!(err.abs() <= bound, "{} at {d} m axis {k}: error {err} > bound {bound}", sc.name);
            }
            eprintln!("{line}");
        }
    }
}

#[test]
fn robust_filter_removes_mask_bleed_and_the_mean_band_does_not_always() {
    // A box turned 45° (visible depth 0.21 m) 1.5 m away, a wall 1 m behind
    // its centre, at a Kinect camera; the mask is the true mask dilated 3 px,
    // as a segmenter's soft edge gives.
    let camera = kinect_camera();
    let sc = scene(Kind::TurnedBox, 1.5);
    let r = render(&camera, &[sc.shape, Shape::Wall { z0: 2.5 }], DepthKind::Z);
    let exact = r.mask_of(0);
    let bled = dilate_bool(&exact, 640, 480, 3);
    let bleed_px = bled.iter().filter(|&&b| b).count() - exact.iter().filter(|&&b| b).count();
    // Discretisation bound at this camera (as in the noise test, no noise).
    let bound = 2.0 * SQRT2 * 1.5 / camera.fx;
    let err_with = |mask: &[bool], filter: OutlierFilter| {
        let config = LiftConfig { erosion_px: 0, filter, ..LiftConfig::default() };
        let obj = lift_object(&camera, &r, mask.to_vec(), &config);
        let m = obj.measurements.unwrap();
        let cmp = compare(&sc, Kind::TurnedBox, &m, 0.9999);
        let worst = cmp.iter().map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        (worst, obj.counts.outliers)
    };
    let (exact_err, _) = err_with(&exact, OutlierFilter::None);
    let (none_err, _) = err_with(&bled, OutlierFilter::None);
    let (mad_err, mad_dropped) = err_with(&bled, OutlierFilter::default());
    eprintln!("bleed: {bleed_px} px of wall in the mask; bound {:.2} mm", bound * 1e3);
    eprintln!("  exact mask, no filter     : worst extent error {:8.2} mm", exact_err * 1e3);
    eprintln!("  bled mask, no filter      : worst extent error {:8.2} mm", none_err * 1e3);
    eprintln!("  bled mask, median ± 8 MAD  : worst extent error {:8.2} mm ({mad_dropped} px dropped)", mad_err * 1e3);
    assert!(exact_err <= bound, "exact mask error {exact_err} > {bound}");
    assert!(none_err > 0.5, "the bleed should add the wall (1 m) to the depth extent: {none_err}");
    assert!(mad_err <= bound, "robust filter left error {mad_err} > bound {bound}");
    assert!(mad_dropped >= bleed_px * 9 / 10, "robust filter dropped {mad_dropped} of {bleed_px}");
    let mut mean_errs = Vec::new();
    for hw in [0.05, 0.1, 0.3, 0.6, 1.2] {
        let (e, dropped) = err_with(&bled, OutlierFilter::MeanBand { half_width_m: hw });
        eprintln!("  bled mask, mean ± {hw:<4} m  : worst extent error {:8.2} mm ({dropped} px dropped)", e * 1e3);
        // Never better than the robust band...
        assert!(e >= mad_err - 1e-9, "mean band {hw} beat the robust band: {e} < {mad_err}");
        mean_errs.push(e);
    }
    // ...and outside the bound at both ends: too narrow cuts the object
    // (the mean is pulled towards the wall), too wide keeps the wall.
    assert!(mean_errs[0] > bound && mean_errs[4] > bound, "{mean_errs:?}");
}

#[test]
fn ray_depth_comes_back_to_the_same_points_as_its_z_twin() {
    // Off-centre principal point and unequal focal lengths: a ray/z
    // conversion that used raw pixel indices instead of (u - cx) would fail.
    let camera = Camera::pinhole(320, 240, 300.0, 310.0, 171.3, 102.8);
    let shapes = [
        Shape::Sphere { center: [-0.3, 0.1, 0.9], radius: 0.2 },
        Shape::Box { center: [0.4, -0.2, 2.5], half: [0.3, 0.2, 0.3], yaw: 0.4 },
        Shape::Wall { z0: 4.0 },
    ];
    let rz = render(&camera, &shapes, DepthKind::Z);
    let rr = render(&camera, &shapes, DepthKind::Ray);
    let lift = |r: &Render, kind| {
        let depth = DepthImage::from_metres(r.width, r.height, r.depth.clone()).unwrap();
        let config = LiftConfig { depth_kind: Some(kind), ..LiftConfig::raw() };
        let inst = Instance {
            mask: Mask::new(r.width, r.height, r.mask_of(0)).unwrap(),
            class_name: "sphere".into(),
            score: 1.0,
            bbox: None,
            label: None,
        };
        lift_frame(&camera, &depth, None, &[inst], &config).unwrap()
    };
    let (fz, fr) = (lift(&rz, DepthKind::Z), lift(&rr, DepthKind::Ray));
    let mut worst = 0.0f32;
    for (a, b) in [(&fz.background, &fr.background), (&fz.instances[0].cloud, &fr.instances[0].cloud)] {
        assert_eq!(a.len(), b.len());
        assert_eq!(a.pixels(), b.pixels());
        for (p, q) in a.points().iter().zip(b.points()) {
            for k in 0..3 {
                worst = worst.max((p[k] - q[k]).abs());
            }
        }
    }
    eprintln!("ray vs z: worst coordinate difference {worst:e} m");
    assert!(worst <= 1e-6, "{worst}");
    // And the ray depths really differ from z (up to ~22 % at the corners here).
    let differ = rz.depth.iter().zip(&rr.depth).filter(|(z, r)| (*r - *z) > 1e-3).count();
    assert!(differ > rz.depth.len() / 2);
}
