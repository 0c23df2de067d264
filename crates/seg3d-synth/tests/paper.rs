//! The paper's setting: the scene preset (camera, distances, view from above the table), its
//! four objects at the paper's sizes or at random ones, the clock's ground-truth diameter, the
//! Kinect-like depth noise (its σ on a flat plane against the disparity model), and a clock
//! standing face-on lifting to its diameter.

mod common;

use seg3d_core::nalgebra::Vector3;
use seg3d_synth::classes::paper_size;
use seg3d_synth::scene::Object;
use seg3d_synth::texture::Material;
use seg3d_synth::{
    Axis, Diameter, Disparity, NoiseConfig, ObjectClass, Rng, SceneConfig, SizeMode, SynthConfig, SynthError, frame_of,
    synthesize,
};

fn paper(sizes: SizeMode, noise: bool) -> SynthConfig {
    SynthConfig { scene: SceneConfig { sizes, ..SceneConfig::paper() }, noise: noise.then(NoiseConfig::kinect) }
}

#[test]
fn the_paper_preset_is_a_kinect_at_a_table() {
    let config = paper(SizeMode::Random, false);
    for index in 0..6 {
        let f = synthesize(&config, 5, index).unwrap();
        let gt = &f.ground_truth;
        let c = &gt.camera;
        assert_eq!((c.width, c.height, c.fx, c.fy, c.cx, c.cy), (640, 480, 525.0, 525.0, 319.5, 239.5));
        let pose = &gt.camera_pose;
        assert!((0.5..1.2).contains(&pose.distance_m), "distance {}", pose.distance_m);
        assert!((30.0..60.0).contains(&pose.elevation_deg), "elevation {}", pose.elevation_deg);
        assert!((-30.0..30.0).contains(&pose.azimuth_deg), "azimuth {}", pose.azimuth_deg);
        // Looking down: the camera is above the table top by distance * sin(elevation).
        let above = pose.position_world_m[2] - gt.table.height_m;
        assert!((0.5 * 0.5 - 1e-12..1.2 * 0.866_026).contains(&above), "camera {above} m above the table");
        assert!((1..=4).contains(&gt.objects.len()));
        assert!(gt.objects.iter().all(|o| ObjectClass::PAPER.contains(&o.class)), "{:?}", gt.class_names);
    }
}

/// Scenes of `config` (at half the preset's resolution, the same field of view: sizes do not
/// depend on it) until every paper class and both clock stances have been seen.
fn objects_covering_the_paper_classes(config: &SynthConfig) -> Vec<seg3d_synth::ground_truth::ObjectGt> {
    let scene = SceneConfig { width: 320, height: 240, focal_px: Some(262.5), ..config.scene.clone() };
    let config = SynthConfig { scene, ..config.clone() };
    let mut all = Vec::new();
    for index in 0..40 {
        all.extend(synthesize(&config, 11, index).unwrap().ground_truth.objects);
        let stance = |axis| all.iter().any(|o| o.diameter.is_some_and(|d: Diameter| d.axis == axis));
        if ObjectClass::PAPER.iter().all(|c| all.iter().any(|o| o.class == *c))
            && stance(Axis::Depth)
            && stance(Axis::Height)
        {
            return all;
        }
    }
    panic!("40 scenes without every paper class and both clock stances");
}

#[test]
fn paper_sizes_are_the_papers_and_the_clock_says_which_extent_is_its_diameter() {
    for o in objects_covering_the_paper_classes(&paper(SizeMode::Paper, false)) {
        let d = o.dimensions_m;
        let (w, h, dp) = (d.width, d.height, d.depth);
        match o.class {
            ObjectClass::Book => assert_eq!((w, dp, h), (0.203, 0.127, 0.025)),
            ObjectClass::Bottle => assert_eq!((w, dp, h), (0.06, 0.06, 0.126)),
            ObjectClass::Cup => assert_eq!((w, dp, h), (0.076, 0.076, 0.095)),
            ObjectClass::Clock => {
                let diameter = o.diameter.expect("a clock has a diameter");
                assert_eq!(diameter.diameter_m, paper_size::CLOCK_DIAMETER_M);
                match diameter.axis {
                    // Standing on its edge: the diameter is the width and the height.
                    Axis::Depth => assert_eq!((w, h, dp), (0.228, 0.228, 0.04)),
                    // Lying flat: the width and the depth.
                    Axis::Height => assert_eq!((w, dp, h), (0.228, 0.228, 0.04)),
                    Axis::Width => panic!("a clock's axis is never its width"),
                }
            }
            other => panic!("{other} in a paper scene"),
        }
        if o.class != ObjectClass::Clock {
            assert!(o.diameter.is_none(), "{}: {:?}", o.class, o.diameter);
        }
    }
}

#[test]
fn random_sizes_stay_in_the_class_ranges() {
    for o in objects_covering_the_paper_classes(&paper(SizeMode::Random, false)) {
        let d = o.dimensions_m;
        let inside = |x: f64, lo: f64, hi: f64| (lo..hi).contains(&x);
        let ok = match o.class {
            ObjectClass::Book => {
                inside(d.width, 0.15, 0.28) && inside(d.depth, 0.10, 0.21) && inside(d.height, 0.012, 0.05)
            }
            ObjectClass::Bottle => inside(d.width, 0.06, 0.09) && inside(d.height, 0.18, 0.30),
            ObjectClass::Cup => inside(d.width, 0.07, 0.10) && inside(d.height, 0.08, 0.12),
            ObjectClass::Clock => {
                let dia = o.diameter.unwrap();
                let thickness = match dia.axis {
                    Axis::Depth => d.depth,
                    _ => d.height,
                };
                inside(dia.diameter_m, 0.16, 0.32) && inside(thickness, 0.02, 0.05)
            }
            _ => false,
        };
        assert!(ok, "{} out of its range: {d:?}", o.class);
    }
}

#[test]
fn paper_sizes_for_a_class_the_paper_did_not_measure_are_refused() {
    let config = SynthConfig {
        scene: SceneConfig {
            sizes: SizeMode::Paper,
            classes: vec![ObjectClass::Cup, ObjectClass::Ball],
            ..SceneConfig::paper()
        },
        noise: None,
    };
    match synthesize(&config, 1, 0) {
        Err(SynthError::InvalidConfig(m)) => assert!(m.contains("sizes = paper") && m.contains("`ball`"), "{m}"),
        other => panic!("expected InvalidConfig, got {other:?}"),
    }
    // Without a size for every class nothing is built.
    assert!(ObjectClass::Box.build_paper(&mut Rng::new(1, 0)).is_none());
}

#[test]
fn only_clocks_carry_a_diameter_in_the_json() {
    let config = paper(SizeMode::Random, true);
    let frame = (0..20)
        .map(|index| synthesize(&config, 11, index).unwrap())
        .find(|f| f.ground_truth.objects.iter().any(|o| o.class == ObjectClass::Clock))
        .expect("a clock in 20 scenes");
    let json = frame.ground_truth.to_json().unwrap();
    let value: serde_json::Value = serde_json::from_str(&json).unwrap();
    let mut clocks = 0;
    for o in value["objects"].as_array().unwrap() {
        if o["class"] == "clock" {
            clocks += 1;
            let axis = o["diameter"]["axis"].as_str().unwrap();
            assert!(axis == "depth" || axis == "height", "{axis}");
            assert!(o["diameter"]["diameter_m"].as_f64().unwrap() >= 0.16);
        } else {
            assert!(o.get("diameter").is_none(), "{}", o["class"]);
        }
    }
    assert!(clocks > 0);
    assert_eq!(seg3d_synth::GroundTruth::from_json(&json).unwrap(), frame.ground_truth, "the JSON reads back");
    assert_eq!(value["noise"]["disparity"]["steps_per_px"], 8.0, "the noise model is recorded");
}

#[test]
fn kinect_noise_sigma_of_a_flat_plane_matches_the_disparity_model_at_two_distances() {
    let noise = NoiseConfig::kinect();
    let k = Disparity::KINECT;
    let (w, h) = (640u32, 480u32);
    let color = vec![128u8; (w * h * 3) as usize];
    let mut sigmas = Vec::new();
    for (z0, stream) in [(0.6, 1), (1.2, 3)] {
        // A plane at z0 in the image centre, tilted about the image's vertical axis so that its
        // depth runs over z0 ± 4 % (± 21 and ± 5 disparity steps at 0.6 and 1.2 m): the
        // quantisation's rounding error is uniform only on average over where in a step the
        // disparity falls (at a disparity on a step or half-way between two it is 0.5 % off
        // the model, either way), and the tilt spreads the pixels over many steps. Adjacent
        // pixels differ by 0.1 mm at most, far below the 2 cm edge threshold: no holes or
        // flying pixels, only the dropout and the disparity error.
        let truth: Vec<f64> = (0..w * h).map(|i| z0 * (1.0 + 0.08 * ((i % w) as f64 / w as f64 - 0.5))).collect();
        let (noisy, _) = seg3d_synth::noise::apply(&noise, w, h, &truth, &color, &mut Rng::new(9, stream));
        let kept: Vec<(f64, f64)> = noisy.into_iter().zip(truth).filter(|&(d, _)| d > 0.0).collect();
        let n = kept.len() as f64;
        assert!(n > 0.99 * (w * h) as f64, "only the 0.2 % dropout has no depth: {n}");
        // Every depth is on the disparity grid: f b / z' is a whole number of 1/8 px.
        for &(d, _) in &kept {
            let steps = k.focal_baseline() / d * k.steps_per_px;
            assert!((steps - steps.round()).abs() < 1e-6, "{d} m is not on the 1/8 px grid ({steps})");
        }
        let mean = kept.iter().map(|(d, z)| d - z).sum::<f64>() / n;
        let sigma = (kept.iter().map(|(d, z)| (d - z - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        // The model, z² / (f b) sqrt(σ_d² + q² / 12) with q = 1/8 px written out here, as the
        // RMS over the plane's depths.
        let at = |z: f64| z * z / (525.0 * 0.075) * (0.06f64 * 0.06 + 0.125 * 0.125 / 12.0).sqrt();
        assert!((k.sigma_m(z0) - at(z0)).abs() < 1e-15 && (noise.depth_sigma_m(z0) - at(z0)).abs() < 1e-15);
        let model = (kept.iter().map(|(_, z)| at(*z).powi(2)).sum::<f64>() / n).sqrt();
        // Tolerance: the sample σ of n independent errors has a standard error of
        // σ sqrt((κ - 1) / 4n) for kurtosis κ, at most σ / sqrt(2n) here (κ <= 3: an
        // Irwin-Hall draw plus a rounding error is lighter-tailed than a normal); 5 of those.
        // Plus 1e-3 for the model's approximations: what is left of the 0.5 % sub-step effect
        // over the plane's steps, and the curvature of 1/d across σ_d ((σ_d / d)² < 1e-5).
        let tol = 5.0 / (2.0 * n).sqrt() + 1e-3;
        eprintln!(
            "flat plane at {z0} m: measured sigma {:.4} mm, model {:.4} mm ({:+.2} %, tolerance {:.2} %), mean error {:+.4} mm",
            sigma * 1e3,
            model * 1e3,
            (sigma / model - 1.0) * 100.0,
            tol * 100.0,
            mean * 1e3
        );
        assert!((sigma / model - 1.0).abs() <= tol, "at {z0} m: sigma {sigma} against the model's {model}");
        // Unbiased to within 5 standard errors of the mean plus the 1/d curvature (z σ_d² / d²,
        // under 1e-5 m here).
        assert!(mean.abs() <= 5.0 * model / n.sqrt() + 1e-5, "at {z0} m: mean error {mean}");
        sigmas.push(sigma);
    }
    // Twice the distance, four times the error: σ grows as z².
    let ratio = sigmas[1] / sigmas[0];
    assert!((ratio / 4.0 - 1.0).abs() <= 2.0 * (5.0 / (2.0 * 0.99 * (w * h) as f64).sqrt() + 1e-3), "ratio {ratio}");
}

#[test]
fn a_clock_standing_face_on_lifts_to_its_diameter() {
    // The camera at the clock's centre height looking along +y at its face: the silhouette is
    // the front face, a circle of the clock's diameter at one depth (rays beyond its rim
    // diverge from the axis and miss the side behind it). Pixels of 0.25 mm at 1 m, as in
    // tests/ground_truth.rs.
    let (size, f, eye_h) = (961, 4000.0, 1.0);
    let r = paper_size::CLOCK_DIAMETER_M / 2.0;
    let mut rng = Rng::new(0, 0);
    let (dims, prims) = loop {
        let (dims, prims) = ObjectClass::Clock.build_paper(&mut rng).unwrap();
        if dims.height > dims.depth {
            break (dims, prims);
        }
    };
    let t = dims.depth;
    let clock = Object::new(
        1,
        ObjectClass::Clock,
        dims,
        prims,
        Vector3::new(0.0, t / 2.0, eye_h - r),
        0.0,
        Material::solid([0.9, 0.9, 0.85], 0.05),
    );
    let frame = frame_of(common::bare_scene(size, f, -1.0, eye_h, vec![clock]), None, 0, 0);
    let tmp = tempfile::tempdir().unwrap();
    let back = common::write_and_read(tmp.path(), "clock", &frame);
    let diameter = back.gt.objects[0].diameter.unwrap();
    assert_eq!((diameter.axis, diameter.diameter_m), (Axis::Depth, 0.228));
    let lifted = common::lift_true_masks(&back);
    let m = lifted.instances[0].measurements.expect("points");
    let extent = |k: usize| m.aabb.max[k] - m.aabb.min[k];
    // The face is 1 m away: its depth is exactly 1000 mm, a flat face.
    assert!(extent(2) < 1e-9, "a flat face: depth extent {}", extent(2));
    // The outermost pixel centres lie up to one pixel footprint (1 m / f) inside the circle on
    // each side (the row or column through the centre is within half a pixel of it, which
    // shortens the chord by (eps / 2)² / 2r, nothing here); never outside it.
    let eps = 1.0 / f;
    for (k, name) in [(0, "width"), (1, "height")] {
        let e = extent(k) - diameter.diameter_m;
        eprintln!("face-on clock {name}: {:.3} mm (true {:.1} mm, error {:+.3} mm)", extent(k) * 1e3, 228.0, e * 1e3);
        assert!(e <= 1e-9 && e >= -2.0 * eps - 1e-9, "{name} off by {e} m (bound -{})", 2.0 * eps);
    }
}
