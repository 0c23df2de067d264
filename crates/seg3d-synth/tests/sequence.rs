//! Posed sequences: same seed same bytes; orbits go all the way round and hand-held paths stay
//! within the configured distance and elevation; label ids name the same object in every frame
//! (its pixels, lifted through the depth and the frame's true pose, land in its world box);
//! `poses.txt` reads back through seg3d-io's TUM reader as the true poses, or with the
//! configured error; bad configurations and existing folders are refused by name.

use std::path::Path;

use seg3d_core::nalgebra::{Matrix3, Vector3};
use seg3d_io::{TumTrajectory, timestamp_from_file_name};
use seg3d_synth::pose_error::CameraToWorld;
use seg3d_synth::sequence_ground_truth::{PoseWorldGt, SequenceGroundTruth};
use seg3d_synth::{
    NoiseConfig, PathKind, PoseErrorConfig, SceneConfig, Sequence, SequenceConfig, SynthError, write_sequence,
};

/// The paper's setting at `w x h` (its field of view kept).
fn paper_scene(w: u32, h: u32) -> SceneConfig {
    SceneConfig { width: w, height: h, focal_px: Some(525.0 * w as f64 / 640.0), ..SceneConfig::paper() }
}

fn config(path: PathKind, frames: u32) -> SequenceConfig {
    SequenceConfig { scene: paper_scene(160, 120), path, frames, ..SequenceConfig::default() }
}

fn read_gt(dir: &Path) -> SequenceGroundTruth {
    SequenceGroundTruth::from_json(&std::fs::read_to_string(dir.join("ground_truth.json")).unwrap()).unwrap()
}

fn matrix(rows: &[[f64; 3]; 3]) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| rows[i][j])
}

fn position(p: &PoseWorldGt) -> Vector3<f64> {
    Vector3::from(p.position_world_m)
}

/// Every file under `dir`, relative path and bytes, sorted.
fn tree(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            let sub = p.file_name().unwrap().to_string_lossy().into_owned();
            out.extend(tree(&p).into_iter().map(|(n, b)| (format!("{sub}/{n}"), b)));
        } else {
            out.push((p.file_name().unwrap().to_string_lossy().into_owned(), std::fs::read(&p).unwrap()));
        }
    }
    out.sort();
    out
}

/// The angle of a rotation, degrees (computed with the platform's acos: a test may).
fn angle_deg(r: &Matrix3<f64>) -> f64 {
    ((r.trace() - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees()
}

#[test]
fn same_seed_gives_the_same_bytes_and_every_frame_its_own_pose() {
    let mut c = config(PathKind::Handheld, 4);
    c.noise = Some(NoiseConfig::kinect());
    c.pose_error =
        Some(PoseErrorConfig { noise_m: 0.01, noise_deg: 0.5, drift_m_per_frame: 0.001, ..Default::default() });
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    write_sequence(&a, &Sequence::generate(&c, 5, 2).unwrap(), false).unwrap();
    write_sequence(&b, &Sequence::generate(&c, 5, 2).unwrap(), false).unwrap();
    let (ta, tb) = (tree(&a), tree(&b));
    let names: Vec<&str> = ta.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names.len(), 3 * 4 + 4, "{names:?}");
    for f in ["camera.json", "poses.txt", "poses_true.txt", "ground_truth.json", "color/000003.png"] {
        assert!(names.contains(&f), "{f} missing: {names:?}");
    }
    assert!(ta == tb, "two runs with the same seed differ");
    let gt = read_gt(&a);
    for (i, f) in gt.frames.iter().enumerate() {
        for g in &gt.frames[i + 1..] {
            let moved = (position(&f.camera_to_world) - position(&g.camera_to_world)).norm();
            assert!(moved > 0.01, "frames {} and {} are {moved} m apart", f.index, g.index);
        }
    }
    // Another seed, another sequence.
    let other = Sequence::generate(&c, 6, 2).unwrap();
    assert_ne!(other.poses[0].pose, Sequence::generate(&c, 5, 2).unwrap().poses[0].pose);
}

#[test]
fn an_orbit_goes_all_the_way_round_at_one_distance_and_elevation() {
    let n = 12;
    let seq = Sequence::generate(&config(PathKind::Orbit, n), 3, 0).unwrap();
    let target = seq.scene.target;
    // The first frame is the scene's own view.
    assert_eq!(seq.poses[0].pose, seq.scene.pose);
    let mut azimuths: Vec<f64> = seq
        .poses
        .iter()
        .map(|p| {
            let d = p.pose.position - target;
            let horizontal = (d.x * d.x + d.y * d.y).sqrt();
            assert!((d.norm() - seq.scene.distance_m).abs() < 1e-9);
            assert!((d.z.atan2(horizontal).to_degrees() - seq.scene.elevation_deg).abs() < 1e-9);
            // The optical axis (the third row of world-to-camera) points at the target.
            let axis = Vector3::new(p.pose.rotation[(2, 0)], p.pose.rotation[(2, 1)], p.pose.rotation[(2, 2)]);
            assert!((axis - (-d / d.norm())).norm() < 1e-12);
            d.y.atan2(d.x).to_degrees()
        })
        .collect();
    azimuths.sort_by(f64::total_cmp);
    let gaps: Vec<f64> = azimuths.windows(2).map(|w| w[1] - w[0]).chain([azimuths[0] + 360.0 - azimuths[11]]).collect();
    for g in &gaps {
        assert!((g - 30.0).abs() < 1e-9, "the 12 cameras are not evenly round the circle: gaps {gaps:?}");
    }
    let [d0, d1] = seq.config.scene.distance_m;
    assert!((d0..=d1).contains(&seq.scene.distance_m));
}

#[test]
fn a_handheld_path_sweeps_an_arc_within_the_distance_and_elevation_ranges() {
    let n = 40;
    for seed in 0..6 {
        let seq = Sequence::generate(&config(PathKind::Handheld, n), seed, 1).unwrap();
        let [d0, d1] = seq.config.scene.distance_m;
        let [e0, e1] = seq.config.scene.elevation_deg;
        let target = seq.scene.target;
        let mut azimuths = Vec::new();
        for p in &seq.poses {
            let d = p.pose.position - target;
            let elevation = d.z.atan2((d.x * d.x + d.y * d.y).sqrt()).to_degrees();
            assert!(d0 - 1e-9 <= d.norm() && d.norm() <= d1 + 1e-9, "seed {seed}: distance {}", d.norm());
            assert!(e0 - 1e-9 <= elevation && elevation <= e1 + 1e-9, "seed {seed}: elevation {elevation}");
            assert!((p.look_at - target).norm() <= 0.03 * 3f64.sqrt(), "the look-at point wobbles by cm only");
            azimuths.push(d.y.atan2(d.x).to_degrees());
        }
        // Unwrapped, the azimuth moves one way in small steps and sweeps 150-220 degrees.
        let steps: Vec<f64> = azimuths.windows(2).map(|w| (w[1] - w[0] + 540.0).rem_euclid(360.0) - 180.0).collect();
        let sweep: f64 = steps.iter().sum();
        assert!((150.0..=220.0).contains(&sweep), "seed {seed}: sweep {sweep}");
        assert!(steps.iter().all(|s| *s > 0.0 && *s < 220.0 / (n - 1) as f64 + 1e-9), "seed {seed}: {steps:?}");
        // Distance varies smoothly: no jump between neighbours beyond a small share of the range.
        let dist: Vec<f64> = seq.poses.iter().map(|p| p.distance_m).collect();
        assert!(dist.windows(2).all(|w| (w[1] - w[0]).abs() < 0.25 * (d1 - d0)), "seed {seed}: {dist:?}");
        assert!(dist.iter().any(|d| (d - dist[0]).abs() > 1e-3), "seed {seed}: the distance never varies");
    }
}

/// The world points of frame `gt.frames[k]`'s pixels labelled `id`, through its depth and its
/// true pose.
fn lifted_world_points(dir: &Path, gt: &SequenceGroundTruth, k: usize, id: u16) -> Vec<Vector3<f64>> {
    let f = &gt.frames[k];
    let depth = image::open(dir.join("depth").join(&f.file_name)).unwrap().to_luma16();
    let labels = image::open(dir.join("labels").join(&f.file_name)).unwrap().to_luma16();
    let c = &gt.camera;
    let scale = c.depth_scale.unwrap();
    let (r, t) = (matrix(&f.camera_to_world.rotation_camera_to_world), position(&f.camera_to_world));
    let mut out = Vec::new();
    for (u, v, l) in labels.enumerate_pixels() {
        if l.0[0] == id {
            let z = depth.get_pixel(u, v).0[0] as f64 / scale;
            assert!(z > 0.0, "a labelled pixel without depth (noise is off)");
            let cam = Vector3::new((u as f64 - c.cx) / c.fx * z, (v as f64 - c.cy) / c.fy * z, z);
            out.push(r * cam + t);
        }
    }
    out
}

#[test]
fn an_id_is_the_same_object_in_every_frame() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("seq");
    let seq = Sequence::generate(&config(PathKind::Orbit, 4), 11, 0).unwrap();
    let written = write_sequence(&dir, &seq, false).unwrap();
    let gt = read_gt(&dir);
    assert_eq!(gt, written, "ground_truth.json reads back as written");
    assert!(!gt.objects.is_empty());
    for o in &gt.objects {
        let (rot, base) = (matrix(&o.rotation_world), Vector3::from(o.base_world_m));
        let d = &o.dimensions_m;
        let mut seen_in = 0;
        for (k, f) in gt.frames.iter().enumerate() {
            let points = lifted_world_points(&dir, &gt, k, o.id);
            let record = f.objects.iter().find(|r| r.id == o.id);
            assert_eq!(points.len(), record.map_or(0, |r| r.visible_px), "frame {k} object {}", o.id);
            // Depth is stored to 1 mm: points land within a few mm of the box.
            let tol = 0.003;
            for p in &points {
                let l = rot.transpose() * (p - base);
                let inside = l.x.abs() <= d.width / 2.0 + tol
                    && l.y.abs() <= d.depth / 2.0 + tol
                    && -tol <= l.z
                    && l.z <= d.height + tol;
                assert!(inside, "frame {k}: a pixel labelled {} lifts to {l:?}, outside its box {d:?}", o.id);
            }
            seen_in += usize::from(points.len() >= 10);
        }
        assert!(seen_in >= 2, "object {} is seen in {seen_in} frames only", o.id);
    }
}

fn tum_poses(path: &Path) -> Vec<(f64, CameraToWorld)> {
    let t = TumTrajectory::from_file(path).unwrap();
    t.poses()
        .iter()
        .map(|p| {
            let r = matrix(&p.camera_to_world.rotation());
            (p.timestamp, CameraToWorld { position: p.camera_to_world.translation(), rotation: r })
        })
        .collect()
}

#[test]
fn poses_txt_reads_back_through_the_tum_reader_as_the_true_poses() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("seq");
    let gt = write_sequence(&dir, &Sequence::generate(&config(PathKind::Handheld, 3), 2, 0).unwrap(), false).unwrap();
    assert!(!dir.join("poses_true.txt").exists(), "no pose error, no second trajectory");
    let poses = tum_poses(&dir.join("poses.txt"));
    assert_eq!(poses.len(), 3);
    for ((timestamp, p), f) in poses.iter().zip(&gt.frames) {
        // The frame's file name stands for its timestamp, so `seg3d run` pairs them by time.
        assert_eq!(timestamp_from_file_name(&f.file_name), Some(*timestamp));
        assert_eq!(p.position, position(&f.camera_to_world));
        let r = matrix(&f.camera_to_world.rotation_camera_to_world);
        assert!((p.rotation - r).abs().max() < 1e-14, "frame {}: {:?} vs {r:?}", f.index, p.rotation);
        // The rotation's camera z axis points from the camera towards its look-at point.
        let ahead = (Vector3::from(f.look_at_world_m) - p.position).normalize();
        assert!((p.rotation.column(2) - ahead).norm() < 1e-12);
    }
}

/// The translation and rotation error of each written pose against the true one.
fn errors(seq: &Sequence) -> Vec<(Vector3<f64>, f64)> {
    seq.poses
        .iter()
        .zip(&seq.written)
        .map(|(t, w)| {
            let truth = seg3d_synth::sequence::camera_to_world(t);
            (w.position - truth.position, angle_deg(&(w.rotation * truth.rotation.transpose())))
        })
        .collect()
}

#[test]
fn pose_noise_has_the_configured_spread() {
    let (sigma_m, sigma_deg) = (0.01, 0.5);
    let n = 600;
    let mut c = config(PathKind::Orbit, n);
    c.pose_error = Some(PoseErrorConfig { noise_m: sigma_m, noise_deg: sigma_deg, ..Default::default() });
    let e = errors(&Sequence::generate(&c, 4, 0).unwrap());
    // Each axis is a unit-variance normal times sigma: the mean square length is 3 sigma², with
    // a standard error of at most sigma² sqrt(2 / (3 n)) per axis mean (Var(n²) <= 2).
    let bound = |sigma: f64| 3.0 * sigma * sigma * (2.0 / (3.0 * n as f64)).sqrt();
    let mean_sq_t = e.iter().map(|(t, _)| t.norm_squared()).sum::<f64>() / (3 * n) as f64;
    let mean_sq_r = e.iter().map(|(_, a)| a * a).sum::<f64>() / (3 * n) as f64;
    assert!(
        (mean_sq_t - sigma_m * sigma_m).abs() < bound(sigma_m),
        "translation: {mean_sq_t} vs {}",
        sigma_m * sigma_m
    );
    assert!(
        (mean_sq_r - sigma_deg * sigma_deg).abs() < bound(sigma_deg),
        "rotation: {mean_sq_r} vs {}",
        sigma_deg.powi(2)
    );
    let mean_t = e.iter().map(|(t, _)| *t).sum::<Vector3<f64>>() / n as f64;
    assert!(mean_t.norm() < 3.0 * sigma_m * (3.0 / n as f64).sqrt(), "noise without drift is centred: {mean_t:?}");
}

#[test]
fn pose_drift_grows_with_the_frame_number_and_is_written() {
    let (m, deg) = (0.002, 0.1);
    let mut c = config(PathKind::Handheld, 20);
    c.pose_error = Some(PoseErrorConfig { drift_m_per_frame: m, drift_deg_per_frame: deg, ..Default::default() });
    let seq = Sequence::generate(&c, 9, 0).unwrap();
    let e = errors(&seq);
    for (k, (t, a)) in e.iter().enumerate() {
        assert!((t.norm() - k as f64 * m).abs() < 1e-12, "frame {k}: {} m off", t.norm());
        assert!((a - k as f64 * deg).abs() < 1e-5, "frame {k}: {a} degrees off");
        // One direction throughout.
        assert!((t - e[1].0 * k as f64).norm() < 1e-12);
    }
    // Written: poses.txt holds the drifting poses, poses_true.txt the true ones.
    c.frames = 3;
    let seq = Sequence::generate(&c, 9, 0).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let gt = write_sequence(tmp.path(), &seq, false).unwrap();
    let (written, truth) = (tum_poses(&tmp.path().join("poses.txt")), tum_poses(&tmp.path().join("poses_true.txt")));
    for (k, f) in gt.frames.iter().enumerate() {
        assert_eq!(truth[k].1.position, position(&f.camera_to_world));
        assert_eq!(written[k].1.position, position(f.written_camera_to_world.as_ref().unwrap()));
        assert!(((written[k].1.position - truth[k].1.position).norm() - k as f64 * m).abs() < 1e-12);
    }
}

#[test]
fn bad_configurations_name_their_field() {
    let field_of = |c: &SequenceConfig| match Sequence::generate(c, 0, 0) {
        Err(SynthError::InvalidField { field, .. }) => field,
        other => panic!("expected an invalid field, got {other:?}"),
    };
    assert_eq!(field_of(&config(PathKind::Orbit, 0)), "frames");
    let mut c = config(PathKind::Orbit, 3);
    c.pose_error = Some(PoseErrorConfig { noise_m: -0.01, ..Default::default() });
    assert_eq!(field_of(&c), "pose_error.noise_m");
    c.pose_error = Some(PoseErrorConfig { drift_deg_per_frame: f64::NAN, ..Default::default() });
    assert_eq!(field_of(&c), "pose_error.drift_deg_per_frame");
    let single =
        seg3d_synth::synthesize(&seg3d_synth::SynthConfig { scene: paper_scene(160, 120), noise: None }, 0, 0).unwrap();
    let err = SequenceGroundTruth::from_json(&single.ground_truth.to_json().unwrap()).unwrap_err();
    assert!(matches!(err, SynthError::Format { ref found, .. } if found == "seg3d-synth ground truth 1"), "{err}");
}

#[test]
fn an_existing_sequence_is_kept_unless_asked_and_stale_frames_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("seq");
    let seq =
        |frames| Sequence::generate(&SequenceConfig { scene: paper_scene(96, 72), frames, ..Default::default() }, 1, 0);
    write_sequence(&dir, &seq(3).unwrap(), false).unwrap();
    let before = tree(&dir);
    assert!(matches!(write_sequence(&dir, &seq(3).unwrap(), false), Err(SynthError::OutputExists { .. })));
    let err = write_sequence(&dir, &seq(2).unwrap(), true).unwrap_err();
    assert!(matches!(&err, SynthError::StaleFile { path } if path.ends_with("000002.png")), "{err}");
    assert!(tree(&dir) == before, "a refused write changes nothing");
    write_sequence(&dir, &seq(3).unwrap(), true).unwrap();
    assert!(tree(&dir) == before, "rewriting the same sequence gives the same bytes");
}
