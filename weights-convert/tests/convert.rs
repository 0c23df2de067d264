//! The `weights-convert` binary on the checkpoints `tests/reference/convert_reference.py` wrote
//! from the committed fixture weights, the way torchvision and detectron2 write theirs: the
//! converted tensors equal the originals, the converted files run through the model and
//! match the parity fixtures, and broken or hostile inputs fail with a clear message and leave
//! no file behind.

use std::path::{Path, PathBuf};
use std::process::Command;

use safetensors::SafeTensors;
use seg3d_model::{DigestStatus, MaskRcnn, ModelConfig, ModelError, WeightFile};

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_weights-convert")
}

fn ckpt(name: &str) -> PathBuf {
    seg3d_testkit::fixture_path(&format!("convert/{name}"))
}

/// The config a fixture weights file carries, written to `dir/<name>.json`.
fn config_file(dir: &Path, fixture: &str) -> PathBuf {
    let config =
        WeightFile::open(seg3d_testkit::fixture_path(&format!("{fixture}.safetensors"))).unwrap().config().unwrap();
    let path = dir.join(format!("{fixture}.json"));
    std::fs::write(&path, config.to_json()).unwrap();
    path
}

struct Run {
    ok: bool,
    stdout: String,
    stderr: String,
}

fn run(args: &[&std::ffi::OsStr]) -> Run {
    let out = Command::new(bin()).args(args).output().expect("the binary runs");
    Run {
        ok: out.status.success(),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    }
}

fn convert(input: &Path, output: &Path, extra: &[&str]) -> Run {
    let mut args: Vec<&std::ffi::OsStr> = vec![input.as_os_str(), output.as_os_str()];
    args.extend(extra.iter().map(std::ffi::OsStr::new));
    let r = run(&args);
    eprintln!("{}{}", r.stdout, r.stderr);
    r
}

/// A stored tensor: name, dtype, shape, bytes.
type Stored = (String, safetensors::Dtype, Vec<usize>, Vec<u8>);

/// Every tensor, sorted by name; and the config.
fn contents(path: &Path) -> (Vec<Stored>, ModelConfig) {
    let bytes = std::fs::read(path).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let mut t: Vec<_> =
        st.tensors().into_iter().map(|(n, v)| (n, v.dtype(), v.shape().to_vec(), v.data().to_vec())).collect();
    t.sort_by(|a, b| a.0.cmp(&b.0));
    (t, WeightFile::open(path).unwrap().config().unwrap())
}

/// The converted file holds exactly the fixture's tensors, bit for bit, and its config.
fn assert_same_as_fixture(converted: &Path, fixture: &str) {
    let (ours, our_config) = contents(converted);
    let (theirs, their_config) = contents(&seg3d_testkit::fixture_path(&format!("{fixture}.safetensors")));
    assert_eq!(ours.len(), theirs.len(), "tensor count");
    for (a, b) in ours.iter().zip(&theirs) {
        assert_eq!(a.0, b.0, "names");
        assert_eq!((a.1, &a.2), (b.1, &b.2), "{}: dtype and shape", a.0);
        assert!(a.3 == b.3, "{}: values differ", a.0);
    }
    assert_eq!(our_config, their_config);
}

/// The folder holds only `expected` (no temporary or partial files).
fn assert_only(dir: &Path, expected: &[&str]) {
    let mut names: Vec<String> =
        std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    names.sort();
    let mut expected: Vec<String> = expected.iter().map(|s| s.to_string()).collect();
    expected.sort();
    assert_eq!(names, expected, "files in {}", dir.display());
}

fn fixture_parameters(fixture: &str) -> usize {
    WeightFile::open(seg3d_testkit::fixture_path(&format!("{fixture}.safetensors")))
        .unwrap()
        .tensor_infos()
        .unwrap()
        .iter()
        .map(|t| t.shape.iter().product::<usize>())
        .sum()
}

fn summary_number(stdout: &str, label: &str) -> usize {
    let line = stdout.lines().find(|l| l.trim_start().starts_with(label)).unwrap_or_else(|| panic!("no {label} line"));
    let digits: String = line[line.find(label).unwrap() + label.len()..]
        .trim_start()
        .chars()
        .take_while(|c| c.is_ascii_digit() || *c == ',')
        .filter(|c| *c != ',')
        .collect();
    digits.parse().unwrap()
}

#[test]
fn torchvision_legacy_pth_converts_to_the_fixture_and_matches_torchvision() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = config_file(dir.path(), "tv_r18n");
    let out = dir.path().join("tv.safetensors");
    let r = convert(&ckpt("tv_r18n.pth"), &out, &["--config", cfg.to_str().unwrap()]);
    assert!(r.ok, "{}", r.stderr);
    assert!(r.stdout.contains("legacy torch.save stream"), "{}", r.stdout);
    assert_same_as_fixture(&out, "tv_r18n");
    let tensors = WeightFile::open(&out).unwrap().tensor_infos().unwrap().len();
    assert_eq!(summary_number(&r.stdout, "tensors:"), tensors);
    assert!(r.stdout.contains(&format!("{} parameters", thousands(fixture_parameters("tv_r18n")))), "{}", r.stdout);
    assert_eq!(summary_number(&r.stdout, "written:") as u64, std::fs::metadata(&out).unwrap().len());
    assert_only(dir.path(), &["tv.safetensors", "tv_r18n.json"]);
    seg3d_testkit::parity::end_to_end_with(&out, "tv", "r18n", "synth", "flex");
}

fn thousands(n: usize) -> String {
    let s = n.to_string();
    let mut out = String::new();
    for (i, c) in s.chars().enumerate() {
        if i > 0 && (s.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(c);
    }
    out
}

#[test]
fn a_data_parallel_f16_checkpoint_loses_its_prefix_counters_and_extra_head() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = config_file(dir.path(), "tv_r18n_f16");
    let input = ckpt("tv_r18n_f16_module.pth");
    let out = dir.path().join("tv16.safetensors");
    // The keypoint head is not part of the model: an error unless --allow-extra.
    let r = convert(&input, &out, &["--config", cfg.to_str().unwrap(), "--dtype", "f16"]);
    assert!(!r.ok);
    assert!(r.stderr.contains("1 unexpected (roi_heads.keypoint_predictor.kps_score_lowres.weight)"), "{}", r.stderr);
    assert!(r.stderr.contains("--allow-extra"), "{}", r.stderr);
    assert_eq!(r.stderr.trim().lines().count(), 1, "one line: {}", r.stderr);
    assert_only(dir.path(), &["tv_r18n_f16.json"]);

    let r = convert(&input, &out, &["--config", cfg.to_str().unwrap(), "--dtype", "f16", "--allow-extra"]);
    assert!(r.ok, "{}", r.stderr);
    assert_same_as_fixture(&out, "tv_r18n_f16");
    let infos = WeightFile::open(&out).unwrap().tensor_infos().unwrap();
    let batch_norms = infos.iter().filter(|t| t.name.ends_with(".running_mean")).count();
    assert!(batch_norms > 0);
    assert!(r.stdout.contains(&format!("dropped {batch_norms} num_batches_tracked")), "{}", r.stdout);
    // Every tensor of the file had the prefix: the model's, the counters and the extra head.
    let prefixed = infos.len() + batch_norms + 1;
    assert!(r.stdout.contains(&format!("stripped the `module.` prefix of {prefixed} names")), "{}", r.stdout);
    assert!(r.stdout.contains("dropped 1 tensors the model does not use"), "{}", r.stdout);
    seg3d_testkit::parity::low_precision_matches(&out, "tv_r18n_f16_synth.safetensors");

    // Stored as f32 instead, the values are the same (f16 -> f32 is exact).
    let out32 = dir.path().join("tv32.safetensors");
    let r = convert(&input, &out32, &["--config", cfg.to_str().unwrap(), "--allow-extra"]);
    assert!(r.ok, "{}", r.stderr);
    let (a, _) = contents(&out32);
    let (b, _) = contents(&out);
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.1, safetensors::Dtype::F32);
        let xs: Vec<f32> = x.3.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect();
        let ys: Vec<f32> = y.3.chunks_exact(2).map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32()).collect();
        assert_eq!(xs, ys, "{}", x.0);
    }
}

#[test]
fn bf16_output_rounds_like_torch() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = config_file(dir.path(), "tv_r18n_bf16");
    let out = dir.path().join("bf16.safetensors");
    let r = convert(&ckpt("tv_r18n.pth"), &out, &["--config", cfg.to_str().unwrap(), "--dtype", "bf16"]);
    assert!(r.ok, "{}", r.stderr);
    // tv_r18n_bf16 is torch's `.to(torch.bfloat16)` of the same f32 weights.
    assert_same_as_fixture(&out, "tv_r18n_bf16");
    seg3d_testkit::parity::low_precision_matches(&out, "tv_r18n_bf16_synth.safetensors");
}

#[test]
fn detectron2_model_zoo_pkl_converts_to_the_fixture_and_matches_detectron2() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = config_file(dir.path(), "d2_prn");
    let out = dir.path().join("prn.safetensors");
    let r = convert(&ckpt("d2_prn.pkl"), &out, &["--config", cfg.to_str().unwrap()]);
    assert!(r.ok, "{}", r.stderr);
    assert!(r.stdout.contains("pickle of numpy arrays"), "{}", r.stdout);
    assert!(
        r.stdout.contains("not converted (not needed for inference): __author__, matching_heuristics"),
        "{}",
        r.stdout
    );
    assert!(r.stdout.contains("dropped 2 pixel_mean/pixel_std buffers"), "{}", r.stdout);
    assert!(!r.stdout.contains("warning"), "the buffers agree with the config: {}", r.stdout);
    assert_same_as_fixture(&out, "d2_prn");
    seg3d_testkit::parity::end_to_end_with(&out, "d2", "prn", "synth", "flex");
}

#[test]
fn detectron2_training_pth_drops_the_optimizer_and_matches_detectron2() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = config_file(dir.path(), "d2_mrcnn");
    let out = dir.path().join("mrcnn.safetensors");
    let r = convert(&ckpt("d2_mrcnn.pth"), &out, &["--config", cfg.to_str().unwrap()]);
    assert!(r.ok, "{}", r.stderr);
    assert!(r.stdout.contains("torch.save archive"), "{}", r.stdout);
    assert!(r.stdout.contains("state dict: the file's \"model\" entry"), "{}", r.stdout);
    assert!(
        r.stdout.contains("not converted (not needed for inference): optimizer, scheduler, iteration"),
        "{}",
        r.stdout
    );
    assert_same_as_fixture(&out, "d2_mrcnn");
    seg3d_testkit::parity::end_to_end_with(&out, "d2", "mrcnn", "synth", "flex");
}

#[test]
fn an_existing_output_needs_force() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = config_file(dir.path(), "d2_mrcnn");
    let out = dir.path().join("mrcnn.safetensors");
    std::fs::write(&out, b"keep me").unwrap();
    let r = convert(&ckpt("d2_mrcnn.pth"), &out, &["--config", cfg.to_str().unwrap()]);
    assert!(!r.ok);
    assert!(r.stderr.contains("already exists; pass --force"), "{}", r.stderr);
    assert_eq!(std::fs::read(&out).unwrap(), b"keep me");
    let r = convert(&ckpt("d2_mrcnn.pth"), &out, &["--config", cfg.to_str().unwrap(), "--force"]);
    assert!(r.ok, "{}", r.stderr);
    assert_same_as_fixture(&out, "d2_mrcnn");
    assert_only(dir.path(), &["mrcnn.safetensors", "d2_mrcnn.json"]);
}

/// Runs a conversion that must fail; returns its one-line message after checking that the
/// output folder is left empty.
fn failure(input: &Path, extra: &[&str]) -> String {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.safetensors");
    let r = convert(input, &out, extra);
    assert!(!r.ok, "the conversion should fail: {}", r.stdout);
    assert_only(dir.path(), &[]);
    let msg = r.stderr.trim().to_string();
    assert_eq!(msg.lines().count(), 1, "one line: {msg}");
    assert!(msg.starts_with("weights-convert: cannot convert"), "{msg}");
    msg
}

#[test]
fn truncated_files_are_reported_as_truncated() {
    let dir = tempfile::tempdir().unwrap();
    for (name, expect) in [
        ("tv_r18n.pth", "truncated"),
        ("tv_r18n_f16_module.pth", "truncated"),
        ("d2_prn.pkl", "truncated"),
        ("d2_mrcnn.pth", "truncated"),
    ] {
        let data = std::fs::read(ckpt(name)).unwrap();
        for cut in [data.len() / 3, data.len() - 1] {
            let path = dir.path().join(format!("cut_{cut}_{name}"));
            std::fs::write(&path, &data[..cut]).unwrap();
            let msg = failure(&path, &["--preset", "mask_rcnn_R_50_FPN_3x"]);
            assert!(msg.contains(expect), "{name} cut at {cut}: {msg}");
        }
    }
}

#[test]
fn a_torchvision_checkpoint_with_a_detectron2_preset_is_the_wrong_model() {
    let msg = failure(&ckpt("tv_r18n.pth"), &["--preset", "mask_rcnn_R_50_FPN_3x"]);
    assert!(msg.contains("preset mask_rcnn_R_50_FPN_3x does not fit this checkpoint"), "{msg}");
    assert!(msg.contains("detectron2 names (backbone.bottom_up.*)"), "{msg}");
    assert!(msg.contains("torchvision names (backbone.body.*)"), "{msg}");
}

#[test]
fn a_narrow_model_under_the_full_size_preset_lists_the_shapes() {
    let msg = failure(&ckpt("tv_r18n.pth"), &["--preset", "maskrcnn_resnet50_fpn"]);
    assert!(msg.contains("does not fit preset maskrcnn_resnet50_fpn"), "{msg}");
    // Sorted by name: the basic blocks lack the bottlenecks' third conv, and the stem is
    // narrower than ResNet-50's 64 channels.
    let stem = WeightFile::open(seg3d_testkit::fixture_path("tv_r18n.safetensors"))
        .unwrap()
        .config()
        .unwrap()
        .backbone
        .stem_channels;
    assert_ne!(stem, 64);
    assert!(msg.contains("missing (backbone.body.layer1.0.bn3.bias [256]"), "{msg}");
    assert!(
        msg.contains(&format!("with the wrong shape (backbone.body.bn1.bias: expected [64], found [{stem}]")),
        "{msg}"
    );
    assert!(msg.contains("--config FILE"), "{msg}");
}

#[test]
fn detection_names_the_preset_it_tried() {
    // d2_prn has the R-50 topology ([3, 4, 6, 3] bottlenecks) and a point head, so the names
    // say pointrend_rcnn_R_50_FPN_3x_coco; its narrow widths then do not fit.
    let msg = failure(&ckpt("d2_prn.pkl"), &[]);
    assert!(msg.contains("preset pointrend_rcnn_R_50_FPN_3x_coco (detected from the tensor names)"), "{msg}");
    assert!(msg.contains("wrong shape"), "{msg}");
    // ResNet-18 basic blocks are no preset at all.
    let msg = failure(&ckpt("tv_r18n.pth"), &[]);
    assert!(msg.contains("cannot tell which model this is"), "{msg}");
    assert!(msg.contains("basic blocks"), "{msg}");
    assert!(msg.contains("pass --preset NAME or --config FILE"), "{msg}");
}

#[test]
fn a_shape_mismatch_names_the_tensor_and_both_shapes() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = WeightFile::open(seg3d_testkit::fixture_path("tv_r18n.safetensors")).unwrap().config().unwrap();
    config.num_classes += 1;
    config.class_names.push("extra".into());
    let cfg = dir.path().join("more_classes.json");
    std::fs::write(&cfg, config.to_json()).unwrap();
    let n = config.num_classes;
    let fc = config.box_head.fc_dim;
    let msg = failure(&ckpt("tv_r18n.pth"), &["--config", cfg.to_str().unwrap()]);
    let expected = format!("roi_heads.box_predictor.cls_score.weight: expected [{n}, {fc}], found [{}, {fc}]", n - 1);
    assert!(msg.contains(&expected), "{msg}");
    assert!(msg.contains("Fix the config"), "{msg}");
}

#[test]
fn malicious_pickles_are_refused_by_name() {
    for name in ["malicious.pkl", "malicious.pth"] {
        let msg = failure(&ckpt(name), &[]);
        assert!(msg.contains("`os.system`") && msg.contains("nothing was executed"), "{name}: {msg}");
    }
}

#[test]
fn not_a_checkpoint() {
    let msg = failure(&seg3d_testkit::fixture_path("synthetic.png"), &[]);
    assert!(msg.contains("not a checkpoint"), "{msg}");
    // The binary adds digests to a safetensors input (tests/add_digests.rs); the library's
    // checkpoint reader refuses one and says what it is.
    let err = seg3d_convert::read_checkpoint(&seg3d_testkit::fixture_path("tv_r18n.safetensors")).err().unwrap();
    let msg = err.to_string();
    assert!(msg.contains("not a checkpoint") && msg.contains("safetensors") && msg.contains("add_digests"), "{msg}");
}

#[test]
fn unknown_preset_lists_the_presets() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o.safetensors");
    let r = convert(&ckpt("d2_prn.pkl"), &out, &["--preset", "mask_rcnn"]);
    assert!(!r.ok);
    assert!(
        r.stderr.contains("unknown preset `mask_rcnn`; the presets are maskrcnn_resnet50_fpn, mask_rcnn_R_50_FPN_3x"),
        "{}",
        r.stderr
    );
    assert_only(dir.path(), &[]);
}

/// A seeded byte position generator (splitmix64), so the damaged files are the same every run.
struct Positions(u64);

impl Positions {
    fn next(&mut self, below: usize) -> usize {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) % below as u64) as usize
    }
}

/// `weights-convert` records a SHA-256 of every tensor and of the config; a file damaged after
/// that (bytes flipped or zeroed at seeded random places, almost all inside the tensor data) is
/// refused at load and by `verify` (what `seg3d inspect` runs), naming the damaged tensor.
#[test]
fn damaged_weights_are_refused_naming_the_damaged_tensor() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = config_file(dir.path(), "tv_r18n");
    let out = dir.path().join("tv.safetensors");
    assert!(convert(&ckpt("tv_r18n.pth"), &out, &["--config", cfg.to_str().unwrap()]).ok);
    let clean = std::fs::read(&out).unwrap();
    let st = SafeTensors::deserialize(&clean).unwrap();
    // Byte range of every tensor in the file.
    let mut ranges: Vec<(String, std::ops::Range<usize>)> = st
        .tensors()
        .into_iter()
        .map(|(n, v)| {
            let start = v.data().as_ptr() as usize - clean.as_ptr() as usize;
            (n, start..start + v.data().len())
        })
        .collect();
    ranges.sort_by_key(|r| r.1.start);
    let data_start = ranges[0].1.start;
    let count = ranges.len();
    assert_eq!(WeightFile::open(&out).unwrap().verify().unwrap(), DigestStatus::Verified { tensors: count });
    let owner = |pos: usize| ranges.iter().find(|(_, r)| r.contains(&pos)).map(|(n, _)| n.clone()).unwrap();

    let mut positions = Positions(2026);
    let header = String::from_utf8_lossy(&clean[..data_start]).into_owned();
    for case in 0..12 {
        let mut bytes = clean.clone();
        let expected = match case {
            // A digit of the config (`min_size`) changed: still valid JSON, still a valid config.
            10 => {
                let at = header.find("min_size\\\":").unwrap() + "min_size\\\":".len();
                assert!(bytes[at].is_ascii_digit());
                bytes[at] = if bytes[at] == b'7' { b'6' } else { b'7' };
                "__metadata__.seg3d_config".to_string()
            }
            // One hex digit of a recorded digest changed.
            11 => {
                let (name, _) = &ranges[count / 2];
                let key = format!("{name}\\\":\\\"");
                let at = header.find(&key).unwrap() + key.len();
                bytes[at] = if bytes[at] == b'a' { b'b' } else { b'a' };
                name.clone()
            }
            _ => {
                let mut damaged = Vec::new();
                for k in 0..1 + case % 3 {
                    let mut pos = data_start + positions.next(clean.len() - data_start);
                    if (case + k) % 2 == 0 {
                        bytes[pos] ^= 1 << positions.next(8);
                    } else {
                        // Zero a byte that is not zero already.
                        while bytes[pos] == 0 {
                            pos = data_start + positions.next(clean.len() - data_start);
                        }
                        bytes[pos] = 0;
                    }
                    damaged.push(owner(pos));
                }
                damaged.into_iter().min().unwrap()
            }
        };
        let path = dir.path().join(format!("damaged_{case}.safetensors"));
        std::fs::write(&path, &bytes).unwrap();
        let err = MaskRcnn::load(&path, &burn::tensor::Device::flex()).expect_err("a damaged file must not load");
        assert!(matches!(&err, ModelError::CorruptTensor { name, .. } if *name == expected), "case {case}: {err}");
        assert!(err.to_string().contains("corrupt") && err.to_string().contains(&expected), "{err}");
        let err = WeightFile::open(&path).unwrap().verify().expect_err("verify must refuse it too");
        assert!(matches!(&err, ModelError::CorruptTensor { name, .. } if *name == expected), "case {case}: {err}");
    }
}
