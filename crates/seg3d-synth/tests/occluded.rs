//! Occluded sequences (`SequenceConfig::occluder`): one object is hidden by at least 30 % in
//! every frame that shows it, the frames together show all of it (its visible pixels, lifted
//! through the depth and the true pose into its own frame, span its width and height), the
//! occluders stand on the table beside it without touching it, the ground truth names it;
//! without the option a sequence is what it was.

use std::path::Path;

use seg3d_core::nalgebra::Vector3;
use seg3d_synth::sequence_ground_truth::SequenceGroundTruth;
use seg3d_synth::{
    NoiseConfig, ObjectClass, PathKind, SceneConfig, Sequence, SequenceConfig, SynthError, write_sequence,
};

/// The paper's setting at `w x h` (its field of view kept).
fn paper_scene(w: u32, h: u32) -> SceneConfig {
    SceneConfig { width: w, height: h, focal_px: Some(525.0 * w as f64 / 640.0), ..SceneConfig::paper() }
}

/// FNV-1a, 64 bits.
fn fnv(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// Every file under `dir`, relative path and its FNV-1a hash, sorted.
fn hashes(dir: &Path) -> Vec<(String, u64)> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        let name = p.file_name().unwrap().to_string_lossy().into_owned();
        if p.is_dir() {
            out.extend(hashes(&p).into_iter().map(|(n, h)| (format!("{name}/{n}"), h)));
        } else {
            out.push((name, fnv(&std::fs::read(&p).unwrap())));
        }
    }
    out.sort();
    out
}

/// Without the occluder a sequence is byte for byte what it was before the option existed:
/// the hashes were made by the generator of commit e4c1083, not by this one.
#[test]
fn without_the_occluder_sequences_are_unchanged() {
    let tmp = tempfile::tempdir().unwrap();
    let mut got = Vec::new();
    for (path, seed) in [(PathKind::Handheld, 3), (PathKind::Orbit, 4)] {
        let c = SequenceConfig {
            scene: paper_scene(64, 48),
            path,
            frames: 3,
            noise: Some(NoiseConfig::kinect()),
            ..SequenceConfig::default()
        };
        let dir = tmp.path().join(format!("{path}"));
        write_sequence(&dir, &Sequence::generate(&c, seed, 1).unwrap(), false).unwrap();
        got.extend(hashes(&dir).into_iter().map(|(n, h)| (format!("{path}/{n}"), h)));
    }
    let want: &[(&str, u64)] = &[
        ("handheld/camera.json", 4703124772693533278),
        ("handheld/color/000000.png", 14077855396993411875),
        ("handheld/color/000001.png", 3515417100794313481),
        ("handheld/color/000002.png", 11336553748334571699),
        ("handheld/depth/000000.png", 8234882321154903877),
        ("handheld/depth/000001.png", 5105228119883083312),
        ("handheld/depth/000002.png", 8075683736264403158),
        ("handheld/ground_truth.json", 2173967824759864336),
        ("handheld/labels/000000.png", 4007678787023985618),
        ("handheld/labels/000001.png", 2527917161965902811),
        ("handheld/labels/000002.png", 5996949139513737287),
        ("handheld/poses.txt", 12458909673536269961),
        ("orbit/camera.json", 4703124772693533278),
        ("orbit/color/000000.png", 7009684527796674355),
        ("orbit/color/000001.png", 14339358937968931028),
        ("orbit/color/000002.png", 3987131814003723999),
        ("orbit/depth/000000.png", 16390275261818456111),
        ("orbit/depth/000001.png", 3593140017798658042),
        ("orbit/depth/000002.png", 6250238452602609483),
        ("orbit/ground_truth.json", 15253615869506729026),
        ("orbit/labels/000000.png", 6064819992988232957),
        ("orbit/labels/000001.png", 11193385911925242980),
        ("orbit/labels/000002.png", 8049060391449633032),
        ("orbit/poses.txt", 1505053842512660811),
    ];
    let got_ref: Vec<(&str, u64)> = got.iter().map(|(n, h)| (n.as_str(), *h)).collect();
    assert_eq!(got_ref, want, "sequence bytes changed");
}

fn occluded(seed: u64) -> (SequenceConfig, Sequence) {
    let c = SequenceConfig {
        scene: paper_scene(160, 120),
        path: PathKind::Handheld,
        frames: 12,
        occluder: true,
        ..SequenceConfig::default()
    };
    let seq = Sequence::generate(&c, seed, 0).unwrap();
    (c, seq)
}

/// The corners of a cuboid object's box, world frame.
fn corners(o: &seg3d_synth::scene::Object) -> Vec<Vector3<f64>> {
    let (w, d, h) = (o.dims.width / 2.0, o.dims.depth / 2.0, o.dims.height);
    let mut out = Vec::new();
    for (x, y, z) in
        [(-w, -d, 0.0), (w, -d, 0.0), (-w, d, 0.0), (w, d, 0.0), (-w, -d, h), (w, -d, h), (-w, d, h), (w, d, h)]
    {
        out.push(o.position + o.rotation * Vector3::new(x, y, z));
    }
    out
}

#[test]
fn the_target_is_a_third_hidden_in_every_frame_yet_shown_whole_by_all() {
    for seed in [1, 2, 3, 4] {
        let (_, seq) = occluded(seed);
        let occ = seq.occlusion.expect("an occluded sequence names its target");
        let target = &seq.scene.objects[occ.target as usize - 1];
        assert_eq!(target.id, occ.target);
        assert!([ObjectClass::Cup, ObjectClass::Bottle, ObjectClass::Box].contains(&target.class));
        let cam = &seq.scene.camera;
        let (mut lo, mut hi) = (Vector3::repeat(f64::INFINITY), Vector3::repeat(f64::NEG_INFINITY));
        let mut shown = 0;
        for k in 0..seq.frames() {
            let f = seq.render_frame(k);
            let s = f.clean.stats[occ.target as usize - 1];
            let labelled = f.clean.labels.iter().filter(|&&l| l == occ.target).count();
            assert_eq!(labelled, s.visible_px, "seed {seed} frame {k}: stats and labels disagree");
            if s.visible_px == 0 {
                continue;
            }
            shown += 1;
            assert!(s.occlusion() >= 0.3, "seed {seed} frame {k}: only {:.3} hidden ({s:?})", s.occlusion());
            let pose = &seq.poses[k as usize].pose;
            let to_world = pose.rotation.transpose();
            for (i, &l) in f.clean.labels.iter().enumerate() {
                if l != occ.target {
                    continue;
                }
                let (u, v) = ((i % cam.width as usize) as f64, (i / cam.width as usize) as f64);
                let z = f.clean.depth_m[i];
                let p_cam = Vector3::new((u - cam.cx) / cam.fx * z, (v - cam.cy) / cam.fy * z, z);
                let world = to_world * p_cam + pose.position;
                let local = target.rotation.transpose() * (world - target.position);
                lo = lo.inf(&local);
                hi = hi.sup(&local);
            }
        }
        assert!(shown >= 2, "seed {seed}: the target shows in {shown} frames");
        let span = hi - lo;
        assert!(span.x >= 0.9 * target.dims.width, "seed {seed}: seen {:.3} of width {:.3}", span.x, target.dims.width);
        assert!(
            span.z >= 0.9 * target.dims.height,
            "seed {seed}: seen {:.3} of height {:.3}",
            span.z,
            target.dims.height
        );
        // The occluders stand on the table, on the cameras' side of the target, apart from it
        // and from each other.
        let table_z = seq.scene.table.height;
        let mut xs = Vec::new();
        for &id in &occ.occluders {
            let o = &seq.scene.objects[id as usize - 1];
            assert!((o.position.z - table_z).abs() < 1e-12, "seed {seed}: occluder {id} floats");
            assert!(o.dims.height > target.dims.height, "seed {seed}: occluder {id} lower than the target");
            let local: Vec<Vector3<f64>> =
                corners(o).iter().map(|c| target.rotation.transpose() * (c - target.position)).collect();
            assert!(
                local.iter().all(|c| c.y < -target.dims.depth / 2.0),
                "seed {seed}: occluder {id} cuts into the target"
            );
            let (x0, x1) = local.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), c| (a.min(c.x), b.max(c.x)));
            xs.push((x0, x1));
            for c in corners(o) {
                assert!(c.x.abs() <= seq.scene.table.size[0] / 2.0 && c.y.abs() <= seq.scene.table.size[1] / 2.0);
            }
        }
        xs.sort_by(|a, b| a.0.total_cmp(&b.0));
        assert!(xs[0].1 < xs[1].0, "seed {seed}: the occluders overlap: {xs:?}");
    }
}

#[test]
fn the_ground_truth_names_the_target_and_the_option_needs_a_handheld_path() {
    let (_, seq) = occluded(5);
    let tmp = tempfile::tempdir().unwrap();
    write_sequence(tmp.path(), &seq, false).unwrap();
    let gt = SequenceGroundTruth::from_json(&std::fs::read_to_string(tmp.path().join("ground_truth.json")).unwrap())
        .unwrap();
    let occ = seq.occlusion.unwrap();
    assert_eq!(gt.occluded_target, Some(occ.target));
    assert_eq!(gt.occluders, occ.occluders.to_vec());
    for f in &gt.frames {
        if let Some(o) = f.objects.iter().find(|o| o.id == occ.target) {
            assert!(o.occlusion >= 0.3, "frame {}: {}", f.index, o.occlusion);
        }
    }
    let orbit = SequenceConfig { path: PathKind::Orbit, occluder: true, ..SequenceConfig::default() };
    match Sequence::generate(&orbit, 1, 0) {
        Err(SynthError::InvalidField { field: "occluder", .. }) => {}
        other => panic!("an occluded orbit was not refused by field: {other:?}"),
    }
    let mut balls = SequenceConfig { path: PathKind::Handheld, occluder: true, ..SequenceConfig::default() };
    balls.scene.classes = vec![ObjectClass::Ball];
    assert!(matches!(balls.validate(), Err(SynthError::InvalidField { field: "occluder", .. })));
}
