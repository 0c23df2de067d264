//! Gravity-aligned sizes of analytic objects on a table, against the truth.
//!
//! Scenes: a Kinect-class camera (640x480, f = 525 px) looks down 15°, 30°
//! or 45° at a table; the object stands on the table with its middle on the
//! optical axis 0.5, 0.8 or 1.2 m away. Objects: a box face-on and turned
//! 45° about the vertical, a lying book (203 x 150 x 35 mm, yawed 30°), an
//! upright cylinder (a 76 mm cup), a ball, and a 228 mm clock (a disc 30 mm
//! thick) standing on its edge facing the camera and lying flat. Depth and the true mask are
//! ray-cast at pixel centres; the probability map is the true area coverage
//! (16x16 sub-pixel rays). Lifting uses the default configuration (2 px
//! erosion, median ± 8 MAD filter, sizes from the support plane).
//!
//! "Pixel equivalent" below is `z / f` at the object's middle (z = range to
//! it, the aim point): 0.95 mm at 0.5 m, 2.3 mm at 1.2 m.

mod common;

use common::Rng;
use common::tabletop::{Frame, Solid, Tabletop, V3, coverage, render};
use seg3d_core::{CoreError, DepthImage, Instance, Mask, ProbabilityMap};
use seg3d_lift::{
    DepthNoise, DiameterMethod, LiftConfig, LiftError, LiftedFrame, ObjectSize, ShapeHint, SizeConfig, SizeError,
    SizeEstimate, lift_frame,
};

#[derive(Clone, Copy, Debug, PartialEq)]
enum Kind {
    BoxFaceOn,
    BoxTurned,
    Book,
    /// The book yawed 15°: one end face is seen within 2-4° of grazing.
    BookYawed15,
    Cup,
    Ball,
    ClockStanding,
    /// The clock standing turned 75° from face-on: its face is a sliver beside the rim.
    ClockNearEdgeOn,
    ClockLying,
}

const KINDS: [Kind; 7] =
    [Kind::BoxFaceOn, Kind::BoxTurned, Kind::Book, Kind::Cup, Kind::Ball, Kind::ClockStanding, Kind::ClockLying];

/// Every kind at 0.5, 0.8 and 1.2 m, looking down 15°, 30° and 45°.
fn all_scenes() -> Vec<(Kind, f64, f64)> {
    let mut v = Vec::new();
    for kind in KINDS {
        for d in DISTANCES {
            for dep in DEPRESSIONS {
                v.push((kind, d, dep));
            }
        }
    }
    v
}

/// True sizes, metres; `None` where the object has no such size.
#[derive(Clone, Copy, Debug, Default)]
struct Truth {
    length: Option<f64>,
    width: Option<f64>,
    height: f64,
    diameter: Option<f64>,
}

struct Scene {
    name: String,
    class: &'static str,
    top: Tabletop,
    /// The object first, then the table (and whatever else).
    solids: Vec<Solid>,
    truth: Truth,
}

fn scene(kind: Kind, distance: f64, depression: f64) -> Scene {
    let (cup_r, cup_h, ball_r, clock_r, clock_t) = (0.038, 0.10, 0.05, 0.114, 0.03);
    let (aim, class) = match kind {
        Kind::BoxFaceOn | Kind::BoxTurned => (0.05, "box"),
        Kind::Book | Kind::BookYawed15 => (0.0175, "book"),
        Kind::Cup => (cup_h / 2.0, "cup"),
        Kind::Ball => (ball_r, "ball"),
        Kind::ClockStanding | Kind::ClockNearEdgeOn => (clock_r, "clock"),
        Kind::ClockLying => (clock_t / 2.0, "clock"),
    };
    let top = Tabletop::new(distance, depression, aim);
    let base = top.base(0.0, 0.0);
    let (object, truth) = match kind {
        Kind::BoxFaceOn | Kind::BoxTurned => {
            let yaw = if kind == Kind::BoxFaceOn { 0.0 } else { 45.0 };
            (
                top.cuboid(base, yaw, 0.20, 0.12, 0.10),
                Truth { length: Some(0.20), width: Some(0.12), height: 0.10, diameter: None },
            )
        }
        Kind::Book | Kind::BookYawed15 => (
            top.cuboid(base, if kind == Kind::Book { 30.0 } else { 15.0 }, 0.203, 0.150, 0.035),
            Truth { length: Some(0.203), width: Some(0.150), height: 0.035, diameter: None },
        ),
        Kind::Cup => (
            Solid::Cylinder { base, axis: top.up, radius: cup_r, height: cup_h },
            Truth { height: cup_h, diameter: Some(2.0 * cup_r), ..Truth::default() },
        ),
        Kind::Ball => (
            Solid::Sphere { center: base + top.up * ball_r, radius: ball_r },
            Truth { height: 2.0 * ball_r, diameter: Some(2.0 * ball_r), ..Truth::default() },
        ),
        Kind::ClockStanding | Kind::ClockNearEdgeOn => {
            let center = base + top.up * clock_r;
            let turn = if kind == Kind::ClockStanding { 0.0 } else { 75f64.to_radians() };
            let axis = top.forward * turn.cos() + top.right * turn.sin();
            (
                Solid::Cylinder { base: center - axis * (clock_t / 2.0), axis, radius: clock_r, height: clock_t },
                Truth { height: 2.0 * clock_r, diameter: Some(2.0 * clock_r), ..Truth::default() },
            )
        }
        Kind::ClockLying => (
            Solid::Cylinder { base, axis: top.up, radius: clock_r, height: clock_t },
            Truth { height: clock_t, diameter: Some(2.0 * clock_r), ..Truth::default() },
        ),
    };
    let solids = vec![object, top.table()];
    Scene { name: format!("{kind:?} {distance} m {depression}°"), class, top, solids, truth }
}

fn lift(sc: &Scene, depth: Vec<f32>, masks: Vec<Mask>, config: &LiftConfig) -> LiftedFrame {
    let cam = &sc.top.camera;
    let depth = DepthImage::from_metres(cam.width, cam.height, depth).unwrap();
    let instances: Vec<Instance> = masks
        .into_iter()
        .map(|mask| Instance { mask, class_name: sc.class.into(), score: 1.0, bbox: None, label: None })
        .collect();
    lift_frame(cam, &depth, None, &instances, config).unwrap()
}

fn true_mask(sc: &Scene, frame: &Frame) -> Mask {
    Mask::new(sc.top.camera.width, sc.top.camera.height, frame.id.iter().map(|&i| i == 0).collect()).unwrap()
}

fn soft_mask(sc: &Scene, frame: &Frame) -> Mask {
    let cam = &sc.top.camera;
    let p = coverage(cam, &sc.solids, frame, 0, 16);
    Mask::from_probability(ProbabilityMap::new(cam.width, cam.height, p).unwrap())
}

/// (name, measured, truth) of every size the scene's truth has.
fn compare<'a>(size: &'a ObjectSize, truth: &Truth) -> Vec<(&'static str, &'a SizeEstimate, f64)> {
    let mut out = vec![("height", &size.height, truth.height)];
    if let Some(l) = truth.length {
        let f = size.footprint.as_ref().expect("a footprint");
        out.push(("length", &f.length, l));
        out.push(("width", &f.width, truth.width.unwrap()));
    }
    if let Some(d) = truth.diameter {
        out.push(("diameter", &size.diameter.as_ref().expect("a diameter").value, d));
    }
    out
}

/// One measured size of one scene.
struct Record {
    scene: String,
    kind: Kind,
    depression: f64,
    size: &'static str,
    err_mm: f64,
    est: SizeEstimate,
    /// z / f at the object's middle, mm.
    px_mm: f64,
    /// Scene geometry: the smallest sine of the angle between the view ray
    /// and a visible planar face of the object (see `hidden_band_mm`).
    min_face_sine: f64,
}

impl Record {
    fn err_px(&self) -> f64 {
        self.err_mm / self.px_mm
    }
}

/// The smallest |sin| of the angle between the ray to the object's middle
/// and one of its visible planar faces (a cuboid's three, a standing disc's
/// face and its rim's top); 1 for the other shapes.
fn min_face_sine(sc: &Scene) -> f64 {
    let ray = V3::new(0.0, 0.0, 1.0);
    let faces: Vec<V3> = match sc.solids[0] {
        Solid::Cuboid { axes, .. } => axes.iter().flat_map(|a| [*a, -a]).filter(|n| n.dot(&ray) < 0.0).collect(),
        Solid::Cylinder { axis, .. } if axis.dot(&sc.top.up).abs() < 0.5 => vec![-axis, sc.top.up],
        _ => return 1.0,
    };
    faces.iter().map(|n| n.dot(&ray).abs()).fold(1.0, f64::min)
}

/// Lifts every scene with the mask from `mask_of` and the depth from
/// `depth_of`, prints a table and returns one record per size.
fn measure_all(
    label: &str,
    scenes: &[(Kind, f64, f64)],
    mut depth_of: impl FnMut(&Frame) -> Vec<f32>,
    mask_of: impl Fn(&Scene, &Frame) -> Mask,
    config: &LiftConfig,
) -> Vec<Record> {
    eprintln!("\n{label}");
    eprintln!(
        "{:<28} {:>8} {:>9} {:>9} {:>8} {:>7} {:>8}",
        "scene", "size", "truth mm", "meas mm", "err mm", "err px", "unc mm"
    );
    let mut out = Vec::new();
    for &(kind, d, dep) in scenes {
        let sc = scene(kind, d, dep);
        let frame = render(&sc.top.camera, &sc.solids);
        let mask = mask_of(&sc, &frame);
        let lifted = lift(&sc, depth_of(&frame), vec![mask], config);
        let obj = &lifted.instances[0];
        let size = obj.size.as_ref().unwrap_or_else(|| panic!("{}: no size: {:?}", sc.name, obj.size_error));
        assert!(!size.truncated && !size.occluded && !size.lower_bound, "{}: flags {size:?}", sc.name);
        let px_mm = d / sc.top.camera.fx * 1e3;
        for (name, est, truth) in compare(size, &sc.truth) {
            let err = est.value_mm - truth * 1e3;
            eprintln!(
                "{:<28} {name:>8} {:>9.2} {:>9.2} {:>+8.3} {:>+7.3} {:>8.3}",
                sc.name,
                truth * 1e3,
                est.value_mm,
                err,
                err / px_mm,
                est.uncertainty_mm
            );
            assert!(!est.lower_bound);
            out.push(Record {
                scene: sc.name.clone(),
                kind,
                depression: dep,
                size: name,
                err_mm: err,
                est: *est,
                px_mm,
                min_face_sine: min_face_sine(&sc),
            });
        }
    }
    out
}

/// Asserts a size is within its stated uncertainty plus `slack_mm`.
fn assert_within_stated(r: &Record, slack_mm: f64) {
    assert!(
        r.err_mm.abs() <= r.est.uncertainty_mm + slack_mm,
        "{} {}: error {:.3} mm > stated uncertainty {:.3} mm",
        r.scene,
        r.size,
        r.err_mm,
        r.est.uncertainty_mm
    );
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

const DISTANCES: [f64; 3] = [0.5, 0.8, 1.2];
const DEPRESSIONS: [f64; 3] = [15.0, 30.0, 45.0];

/// f32 depth rounding (6e-8 z, 0.07 µm at 1.2 m) moves a size by far less
/// than this; it is the slack on "error <= bound" for exact data.
const FLOAT_SLACK_MM: f64 = 1e-3;

/// Ray-cast depth has no mixed pixels, so true binary masks need no
/// erosion; an area-coverage mask takes in pixels whose centre sees the
/// background (coverage >= 0.5, centre outside), and 1 px of erosion
/// drops exactly those. The default 2 px is tested separately.
fn config_with_erosion(erosion_px: u32) -> LiftConfig {
    LiftConfig { erosion_px, ..LiftConfig::default() }
}

/// Scenes where a face the silhouette runs along is narrower in the image
/// than the erosion plus a pixel, for every shape: the 15°-yawed book's end
/// face (2-4° from grazing), and the standing clock's 30 mm rim seen from 15°
/// down (its top 1.7-9.6° from grazing, 0-2.5 px).
fn hidden_face(kind: Kind, depression: f64) -> bool {
    kind == Kind::BookYawed15 || (kind == Kind::ClockStanding && depression == 15.0)
}

#[test]
fn true_binary_masks_without_noise_measure_within_the_pixel_bound() {
    let scenes: Vec<_> = all_scenes().into_iter().filter(|s| !hidden_face(s.0, s.2)).collect();
    let recs = measure_all(
        "true binary masks, no noise, no erosion",
        &scenes,
        |f| f.depth.clone(),
        true_mask,
        &config_with_erosion(0),
    );
    for r in &recs {
        assert_within_stated(r, FLOAT_SLACK_MM);
        // Noise-free, the bound is the outline's localisation alone.
        assert!(r.est.depth_mm < 0.01, "{} {}: depth term {} on exact depth", r.scene, r.size, r.est.depth_mm);
    }
    let within = recs.iter().filter(|r| r.err_px().abs() <= 0.5).count();
    let worst = recs.iter().map(|r| r.err_px().abs()).fold(0.0, f64::max);
    eprintln!(
        "{within} of {} sizes within 0.5 px; median |error| {:.3} px, worst {worst:.3} px",
        recs.len(),
        median(recs.iter().map(|r| r.err_px().abs()).collect())
    );
}

#[test]
fn soft_probability_maps_measure_within_half_a_pixel() {
    let scenes: Vec<_> = all_scenes().into_iter().filter(|s| !hidden_face(s.0, s.2)).collect();
    let config = config_with_erosion(1);
    let soft = measure_all(
        "area-coverage probability maps (16x16 rays per pixel), no noise",
        &scenes,
        |f| f.depth.clone(),
        soft_mask,
        &config,
    );
    let binary = measure_all("the same scenes with binary masks", &scenes, |f| f.depth.clone(), true_mask, &config);
    for r in &soft {
        assert_within_stated(r, FLOAT_SLACK_MM);
        // Half a pixel at the object's range, except looking down 15°: there a
        // top face is seen 8-11° from grazing and its far edge's ~0.11 px image
        // localisation spans 0.6-0.8 px on the face (1 / sin 10° = 5.8 x).
        if r.depression >= 30.0 {
            assert!(r.err_px().abs() <= 0.5, "{} {}: error {:.3} px > 0.5 px", r.scene, r.size, r.err_px());
        }
    }
    // A standing disc's diameter is its height (one number twice, from its top's points, not
    // its outline): the comparison counts it once.
    let outline_sizes = |recs: &[Record]| -> Vec<f64> {
        recs.iter()
            .filter(|r| !(r.kind == Kind::ClockStanding && r.size == "diameter"))
            .map(|r| r.err_px().abs())
            .collect()
    };
    let m_soft = median(outline_sizes(&soft));
    let m_bin = median(outline_sizes(&binary));
    let worst = soft.iter().map(|r| r.err_px().abs()).fold(0.0, f64::max);
    eprintln!("median |error|: probability maps {m_soft:.3} px, binary masks {m_bin:.3} px; worst soft {worst:.3} px");
    // The sub-pixel gain: a binary mask's outline is the pixel edge, which
    // for a slanted side is up to 0.5 px out and the extreme picks that; the
    // probability crossing is within ~0.1 px.
    assert!(m_soft < m_bin / 2.0, "no sub-pixel gain: {m_soft} vs {m_bin}");
    let u_soft = median(soft.iter().map(|r| r.est.pixel_mm / r.px_mm).collect());
    let u_bin = median(binary.iter().map(|r| r.est.pixel_mm / r.px_mm).collect());
    eprintln!("median stated pixel bound: probability maps {u_soft:.3} px, binary masks {u_bin:.3} px");
    assert!(u_soft < u_bin, "probability maps should tighten the stated bound: {u_soft} vs {u_bin}");
}

#[test]
fn default_erosion_hides_faces_narrower_than_it() {
    // The default 2 px erosion on exact depth: a face narrower in the image
    // than the erosion has no points, and the outline next to it is lifted on
    // the neighbouring face's plane (or not lifted): the size can be off by
    // the hidden band, (erosion + 1) px on that plane, 3 z / (f sin γ) with γ
    // the least angle between the view ray and a visible face. That happens
    // near every silhouette vertex where two faces meet at a narrow angle,
    // and along whole faces in the hidden-face scenes.
    let mut scenes = all_scenes();
    for d in DISTANCES {
        for dep in DEPRESSIONS {
            scenes.push((Kind::BookYawed15, d, dep));
        }
    }
    let recs = measure_all(
        "true binary masks, no noise, default 2 px erosion",
        &scenes,
        |f| f.depth.clone(),
        true_mask,
        &LiftConfig::default(),
    );
    let mut over = Vec::new();
    for r in &recs {
        let band_mm = 3.0 * r.px_mm / r.min_face_sine;
        let bound = r.est.uncertainty_mm + band_mm;
        assert!(r.err_mm.abs() <= bound, "{} {}: error {:.3} mm > {bound:.3} mm", r.scene, r.size, r.err_mm);
        // Round shapes have no faces to hide but the standing clock's rim.
        if !matches!(r.kind, Kind::BoxFaceOn | Kind::BoxTurned | Kind::Book | Kind::BookYawed15 | Kind::ClockStanding) {
            assert!(
                r.err_mm.abs() <= r.est.uncertainty_mm + FLOAT_SLACK_MM,
                "{} {}: {:.3} mm",
                r.scene,
                r.size,
                r.err_mm
            );
        }
        if r.err_mm.abs() > r.est.uncertainty_mm + FLOAT_SLACK_MM {
            over.push(format!("{} {} {:+.2} mm (stated {:.2})", r.scene, r.size, r.err_mm, r.est.uncertainty_mm));
        }
    }
    eprintln!("{} of {} sizes beyond the stated uncertainty:\n  {}", over.len(), recs.len(), over.join("\n  "));
}

/// σ(z) = 1.5 mm (z / 1 m)², Kinect v1.
fn kinect_sigma(z: f64) -> f64 {
    1.5e-3 * z * z
}

/// Kinect-like disparity: `d = f b / z` with `f b = 525 px x 7.5 cm`,
/// Gaussian noise of 0.047 px, quantised to 1/8 px. Together σ(z) =
/// z² / (f b) · √(0.047² + (1/8)²/12) = 1.5 mm at 1 m, as `kinect_sigma`, but
/// as terraces a plane is cut into rather than independent noise.
/// The depth step of 1/8 px of disparity at 1 m: 0.125 / (f b).
const KINECT_STEP_AT_1M: f64 = 0.125 / (525.0 * 0.075);

fn kinect_disparity(z: f64, rng: &mut Rng) -> f64 {
    let fb = 525.0 * 0.075;
    let d = fb / z + 0.047 * rng.normal();
    fb / ((d * 8.0).round() / 8.0)
}

#[test]
fn kinect_noise_stays_within_the_stated_uncertainty() {
    let scenes: Vec<_> = all_scenes().into_iter().filter(|s| !hidden_face(s.0, s.2)).collect();
    for (label, noise, quantised) in [
        ("Kinect noise, sigma estimated from the plane", DepthNoise::default(), false),
        ("Kinect noise, sigma given", DepthNoise { sigma_at_1m_m: Some(1.5e-3), step_at_1m_m: 0.0 }, false),
        (
            "Kinect disparity noise, quantised (step given), sigma estimated from the plane",
            DepthNoise { sigma_at_1m_m: None, step_at_1m_m: KINECT_STEP_AT_1M },
            true,
        ),
    ] {
        // 1 px of erosion, as for exact depth (see `config_with_erosion`): the
        // default's hidden band is `default_erosion_hides_faces_narrower_than_it`.
        let config =
            LiftConfig { size: SizeConfig { depth_noise: noise, ..SizeConfig::default() }, ..config_with_erosion(1) };
        let mut rng = Rng::new(3);
        let recs = measure_all(
            label,
            &scenes,
            |f| {
                f.depth
                    .iter()
                    .map(|&z| match (z > 0.0, quantised) {
                        (false, _) => 0.0,
                        (true, false) => z + (kinect_sigma(z as f64) * rng.normal()) as f32,
                        (true, true) => kinect_disparity(z as f64, &mut rng) as f32,
                    })
                    .collect()
            },
            true_mask,
            &config,
        );
        let mut worst: f64 = 0.0;
        for r in &recs {
            assert_within_stated(r, 0.0);
            worst = worst.max(r.err_mm.abs() / r.est.uncertainty_mm);
        }
        let m = median(recs.iter().map(|r| r.err_mm.abs()).collect());
        let mu = median(recs.iter().map(|r| r.est.uncertainty_mm).collect());
        eprintln!("median |error| {m:.2} mm, median uncertainty {mu:.2} mm, worst |error| / uncertainty {worst:.2}");
    }
}

#[test]
fn the_support_plane_is_recovered_within_1mm_and_02_degrees() {
    let mut rng = Rng::new(5);
    for noisy in [false, true] {
        for kind in [Kind::BoxTurned, Kind::Cup, Kind::ClockStanding] {
            for d in DISTANCES {
                for dep in DEPRESSIONS {
                    let sc = scene(kind, d, dep);
                    let frame = render(&sc.top.camera, &sc.solids);
                    let depth = if noisy {
                        frame
                            .depth
                            .iter()
                            .map(|&z| if z > 0.0 { z + (kinect_sigma(z as f64) * rng.normal()) as f32 } else { 0.0 })
                            .collect()
                    } else {
                        frame.depth.clone()
                    };
                    let lifted = lift(&sc, depth, vec![true_mask(&sc, &frame)], &LiftConfig::default());
                    let plane = lifted.instances[0].size.as_ref().expect("a size").support_plane;
                    let n = V3::from(plane.normal);
                    let angle = n.dot(&sc.top.up).clamp(-1.0, 1.0).acos().to_degrees();
                    // Height of the true contact point (the object's base) above the fitted plane.
                    let base = sc.top.base(0.0, 0.0);
                    let offset_err = plane.height(base);
                    eprintln!(
                        "{:<28} noise {noisy:<5}: normal off by {angle:.4}°, base off by {:+.4} mm",
                        sc.name,
                        offset_err * 1e3
                    );
                    assert!(angle <= 0.2, "{}: normal {angle}°", sc.name);
                    assert!(offset_err.abs() <= 1e-3, "{}: plane {offset_err} m off at the base", sc.name);
                }
            }
        }
    }
}

#[test]
fn shape_hints_pick_the_measurement() {
    let sc = scene(Kind::ClockStanding, 0.8, 30.0);
    let frame = render(&sc.top.camera, &sc.solids);
    let lifted = lift(&sc, frame.depth.clone(), vec![true_mask(&sc, &frame)], &LiftConfig::default());
    let s = lifted.instances[0].size.as_ref().unwrap();
    assert_eq!(s.shape, ShapeHint::Disc);
    assert_eq!(s.diameter.unwrap().method, DiameterMethod::DiscHeight);
    // Turned near edge-on, the face is a sliver and its width is not the diameter; the top's
    // height is, within the stated uncertainty, as face-on.
    for kind in [Kind::ClockStanding, Kind::ClockNearEdgeOn] {
        let sc = scene(kind, 0.8, 30.0);
        let frame = render(&sc.top.camera, &sc.solids);
        let lifted = lift(&sc, frame.depth.clone(), vec![true_mask(&sc, &frame)], &LiftConfig::default());
        let d = lifted.instances[0].size.as_ref().unwrap().diameter.unwrap();
        let err = d.value.value_mm - sc.truth.diameter.unwrap() * 1e3;
        assert_eq!(d.method, DiameterMethod::DiscHeight, "{}", sc.name);
        assert!(
            err.abs() <= d.value.uncertainty_mm,
            "{}: diameter off by {err} mm (± {})",
            sc.name,
            d.value.uncertainty_mm
        );
    }
    let sc = scene(Kind::ClockLying, 0.8, 30.0);
    let frame = render(&sc.top.camera, &sc.solids);
    let lifted = lift(&sc, frame.depth.clone(), vec![true_mask(&sc, &frame)], &LiftConfig::default());
    let s = lifted.instances[0].size.as_ref().unwrap();
    assert_eq!(s.diameter.unwrap().method, DiameterMethod::VerticalAxis);
    assert!(s.footprint.is_none(), "a lying disc's footprint is its diameter's circle");
    // A ball: the cone; its centre is the true centre.
    let sc = scene(Kind::Ball, 0.8, 30.0);
    let frame = render(&sc.top.camera, &sc.solids);
    let lifted = lift(&sc, frame.depth.clone(), vec![true_mask(&sc, &frame)], &LiftConfig::default());
    let d = lifted.instances[0].size.as_ref().unwrap().diameter.unwrap();
    assert_eq!(d.method, DiameterMethod::SphereCone);
    let Solid::Sphere { center, .. } = sc.solids[0] else { unreachable!() };
    // The centre is D = d / (1 - sin a) along the axis. With d exact, D and
    // the diameter 2 d sin a / (1 - sin a) both move by d ds / (1 - s)² times
    // 1 and 2: D's error is half the diameter's. Across the axis, the circle
    // fit's centre is within a pixel (it is a fit to hundreds of outline points).
    let dist = V3::from(d.center_m).norm();
    let bound = d.value.uncertainty_mm * 1e-3 / 2.0 + dist / sc.top.camera.fx;
    assert!((V3::from(d.center_m) - center).norm() <= bound, "{:?} vs {center:?} (bound {bound})", d.center_m);
    // A box-like class has a footprint and no diameter.
    let sc = scene(Kind::BoxTurned, 0.8, 30.0);
    let frame = render(&sc.top.camera, &sc.solids);
    let lifted = lift(&sc, frame.depth.clone(), vec![true_mask(&sc, &frame)], &LiftConfig::default());
    let s = lifted.instances[0].size.as_ref().unwrap();
    assert!(s.diameter.is_none() && s.footprint.is_some());
}

#[test]
fn a_truncated_object_is_flagged_and_its_sizes_are_lower_bounds() {
    // The box 0.45 m to the right at 0.8 m: its right 6 cm leave the image
    // (the image edge is 0.49 m out at that range).
    let mut sc = scene(Kind::BoxFaceOn, 0.8, 30.0);
    sc.solids[0] = sc.top.cuboid(sc.top.base(0.45, 0.0), 0.0, 0.20, 0.12, 0.10);
    let frame = render(&sc.top.camera, &sc.solids);
    let lifted = lift(&sc, frame.depth.clone(), vec![true_mask(&sc, &frame)], &LiftConfig::default());
    let s = lifted.instances[0].size.as_ref().unwrap();
    assert!(s.truncated && s.lower_bound && !s.occluded, "{s:?}");
    let f = s.footprint.unwrap();
    assert!(f.length.lower_bound && f.width.lower_bound && s.height.lower_bound);
    assert!(s.outline.on_image_border > 0);
    // It is a lower bound indeed: the visible part is shorter than the box.
    assert!(f.length.value_mm < 200.0 - 10.0, "{}", f.length.value_mm);
    // As the report writes it.
    let json = serde_json::to_string_pretty(&lifted.instances[0].size).unwrap();
    assert!(json.contains("\"truncated\": true") && json.contains("\"lower_bound\": true"));
}

#[test]
fn an_occluded_object_is_flagged_and_its_occluder_is_not() {
    // A cup at 0.8 m; a box 25 cm nearer, its right face on the cup's axis, hides its left half.
    let mut sc = scene(Kind::Cup, 0.8, 30.0);
    let occluder = sc.top.cuboid(sc.top.base(-0.05, -0.25), 0.0, 0.10, 0.06, 0.15);
    sc.solids.push(occluder);
    let frame = render(&sc.top.camera, &sc.solids);
    let (w, h) = (sc.top.camera.width, sc.top.camera.height);
    let box_mask = Mask::new(w, h, frame.id.iter().map(|&i| i == 2).collect()).unwrap();
    let cup_visible = frame.id.iter().filter(|&&i| i == 0).count();
    assert!(cup_visible > 500, "the cup must stay partly visible");
    for with_box_instance in [true, false] {
        let mut masks = vec![true_mask(&sc, &frame)];
        if with_box_instance {
            masks.push(box_mask.clone());
        }
        let lifted = lift(&sc, frame.depth.clone(), masks, &LiftConfig::default());
        let cup = lifted.instances[0].size.as_ref().unwrap();
        assert!(cup.occluded && cup.lower_bound && !cup.truncated, "instance {with_box_instance}: {:?}", cup.outline);
        assert!(cup.diameter.unwrap().value.lower_bound);
        if with_box_instance {
            let b = lifted.instances[1].size.as_ref().unwrap();
            assert!(!b.occluded, "the occluder: {:?}", b.outline);
        }
    }
    // Without the occluder, the same cup is not flagged.
    let sc = scene(Kind::Cup, 0.8, 30.0);
    let frame = render(&sc.top.camera, &sc.solids);
    let lifted = lift(&sc, frame.depth.clone(), vec![true_mask(&sc, &frame)], &LiftConfig::default());
    let cup = lifted.instances[0].size.as_ref().unwrap();
    assert!(!cup.occluded && cup.outline.occluded_points == 0, "{:?}", cup.outline);
}

#[test]
fn bad_inputs_give_typed_errors() {
    let sc = scene(Kind::BoxFaceOn, 0.8, 30.0);
    let frame = render(&sc.top.camera, &sc.solids);
    let (w, h) = (sc.top.camera.width, sc.top.camera.height);
    // A probability map of another size.
    let p = ProbabilityMap::new(w / 2, h / 2, vec![0.0; (w * h / 4) as usize]).unwrap();
    let e = true_mask(&sc, &frame).with_probability(p).unwrap_err();
    assert!(matches!(&e, CoreError::SizeMismatch { found: (320, 240), expected: (640, 480), .. }), "{e}");
    assert!(e.to_string().contains("probability map"), "{e}");
    // Probabilities that are not probabilities.
    for bad in [f32::NAN, 1.5, -0.1] {
        let e = ProbabilityMap::new(2, 1, vec![0.5, bad]).unwrap_err();
        assert!(matches!(e, CoreError::InvalidBuffer(_)) && e.to_string().contains("(1, 0)"), "{e}");
    }
    assert!(matches!(ProbabilityMap::new(2, 2, vec![0.5; 3]), Err(CoreError::InvalidBuffer(_))));
    // No valid depth around the object: too few plane points.
    let mask = true_mask(&sc, &frame);
    let depth: Vec<f32> = frame.depth.iter().zip(mask.as_slice()).map(|(&z, &m)| if m { z } else { 0.0 }).collect();
    let lifted = lift(&sc, depth, vec![mask.clone()], &LiftConfig::default());
    let obj = &lifted.instances[0];
    assert!(obj.size.is_none() && obj.measurements.is_some());
    match &obj.size_error {
        Some(SizeError::TooFewPlanePoints { found: 0, needed: 200, ring_px: 40 }) => {}
        other => panic!("{other:?}"),
    }
    let json = serde_json::to_string_pretty(&obj.size_error).unwrap();
    assert!(json.contains("\"reason\": \"too_few_plane_points\""), "{json}");
    // Scattered depth around it: no plane.
    let mut rng = Rng::new(1);
    let depth: Vec<f32> = frame
        .depth
        .iter()
        .zip(mask.as_slice())
        .map(|(&z, &m)| if m { z } else { (0.3 + 2.0 * rng.uniform()) as f32 })
        .collect();
    let lifted = lift(&sc, depth, vec![mask], &LiftConfig::default());
    assert!(
        matches!(lifted.instances[0].size_error, Some(SizeError::NoSupportPlane { planes: 0, .. })),
        "{:?} {:?}",
        lifted.instances[0].size_error,
        lifted.instances[0].size.as_ref().map(|s| s.support_plane)
    );
    // Bad options name their field.
    for (config, field) in [
        (SizeConfig { ring_px: 0, ..SizeConfig::default() }, "size.ring_px"),
        (SizeConfig { probability_sigma: -1.0, ..SizeConfig::default() }, "size.probability_sigma"),
        (SizeConfig { plane_threshold_m: f64::NAN, ..SizeConfig::default() }, "size.plane_threshold_m"),
        (
            SizeConfig {
                depth_noise: DepthNoise { sigma_at_1m_m: Some(-1e-3), step_at_1m_m: 0.0 },
                ..SizeConfig::default()
            },
            "size.depth_noise.sigma_at_1m_m",
        ),
    ] {
        let config = LiftConfig { size: config, ..LiftConfig::default() };
        let depth = DepthImage::from_metres(w, h, frame.depth.clone()).unwrap();
        let e = lift_frame(&sc.top.camera, &depth, None, &[], &config).unwrap_err();
        assert!(matches!(&e, LiftError::InvalidConfig { field: f, .. } if *f == field), "{e}");
    }
    // Sizes can be switched off, and the JSON config names the switch.
    let c: LiftConfig = serde_json::from_str(r#"{"size": {"enabled": false}}"#).unwrap();
    let lifted = lift(&sc, frame.depth.clone(), vec![true_mask(&sc, &frame)], &c);
    assert!(lifted.instances[0].size.is_none() && lifted.instances[0].size_error.is_none());
    let e = serde_json::from_str::<LiftConfig>(r#"{"size": {"ring": 3}}"#).unwrap_err().to_string();
    assert!(e.contains("unknown field `ring`"), "{e}");
}
