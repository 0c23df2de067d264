//! `weights-convert FILE.safetensors OUT`: a seg3d file written before digests gets them, its
//! tensors and other metadata unchanged; damage already in a file is never sealed in; an
//! existing output (the input itself included) is replaced only with `--force`. And every
//! safetensors file the repository ships (`models/`, `tests/fixtures/`) records digests that
//! match.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::process::Command;

use safetensors::SafeTensors;
use seg3d_model::{DIGEST_METADATA_KEY, DigestStatus, ModelError, WeightFile};

struct Run {
    ok: bool,
    stdout: String,
    stderr: String,
}

fn weights_convert(args: &[&Path], flags: &[&str]) -> Run {
    let out = Command::new(env!("CARGO_BIN_EXE_weights-convert")).args(args).args(flags).output().expect("it runs");
    Run {
        ok: out.status.success(),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    }
}

/// Every tensor as (dtype, shape, bytes), by name.
type Tensors = BTreeMap<String, (safetensors::Dtype, Vec<usize>, Vec<u8>)>;

fn tensors(path: &Path) -> Tensors {
    let bytes = std::fs::read(path).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    st.tensors().into_iter().map(|(n, v)| (n, (v.dtype(), v.shape().to_vec(), v.data().to_vec()))).collect()
}

fn metadata(path: &Path) -> BTreeMap<String, String> {
    let bytes = std::fs::read(path).unwrap();
    let (_, header) = SafeTensors::read_metadata(&bytes).unwrap();
    header.metadata().clone().unwrap_or_default().into_iter().collect()
}

/// `path` rewritten the way files were written before digests: its tensors, its metadata less
/// the digests (safetensors' own writer, so another layout too).
fn without_digests(path: &Path, out: &Path) {
    let bytes = std::fs::read(path).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let meta: HashMap<String, String> = metadata(path).into_iter().filter(|(k, _)| k != DIGEST_METADATA_KEY).collect();
    std::fs::write(out, safetensors::serialize(st.tensors(), Some(meta)).unwrap()).unwrap();
    assert_eq!(WeightFile::open(out).unwrap().verify_digests().unwrap(), DigestStatus::NotRecorded);
}

fn repo_file(rel: &str) -> PathBuf {
    seg3d_testkit::repo_root().join(rel)
}

/// Weights (f32 and bf16) and a stage-output fixture with integer tensors and no config.
const CASES: &[&str] = &[
    "models/tv_synth_r18n.safetensors",
    "tests/fixtures/tv_r18n_bf16.safetensors",
    "tests/fixtures/d2_prn_tum.safetensors",
];

#[test]
fn a_file_without_digests_gets_them_with_its_tensors_unchanged() {
    let dir = tempfile::tempdir().unwrap();
    for rel in CASES {
        let plain = dir.path().join("plain.safetensors");
        let sealed = dir.path().join("sealed.safetensors");
        let _ = std::fs::remove_file(&sealed);
        without_digests(&repo_file(rel), &plain);
        let r = weights_convert(&[&plain, &sealed], &[]);
        assert!(r.ok, "{rel}: {}{}", r.stdout, r.stderr);
        let n = tensors(&plain).len();
        assert!(r.stdout.contains(&format!("SHA-256 of {n} tensors")), "{rel}: {}", r.stdout);
        // Bit-identical tensors, the same metadata plus the digests, and they verify (and the
        // finite check of `seg3d inspect` passes on every dtype the file holds).
        assert_eq!(tensors(&sealed), tensors(&plain), "{rel}: tensors changed");
        let mut meta = metadata(&sealed);
        assert!(meta.remove(DIGEST_METADATA_KEY).is_some(), "{rel}: no digests written");
        assert_eq!(meta, metadata(&plain), "{rel}: metadata changed");
        assert_eq!(WeightFile::open(&sealed).unwrap().verify().unwrap(), DigestStatus::Verified { tensors: n });
        // The layout is deterministic: sealing the file once more writes the same bytes.
        let again = dir.path().join("again.safetensors");
        let _ = std::fs::remove_file(&again);
        let r = weights_convert(&[&sealed, &again], &[]);
        assert!(r.ok && r.stdout.contains("recorded digests already and they matched"), "{}{}", r.stdout, r.stderr);
        assert_eq!(std::fs::read(&again).unwrap(), std::fs::read(&sealed).unwrap(), "{rel}: sealing is not stable");
    }
}

#[test]
fn digests_are_added_in_place_only_with_force() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("model.safetensors");
    without_digests(&repo_file(CASES[0]), &file);
    let before = std::fs::read(&file).unwrap();
    let r = weights_convert(&[&file, &file], &[]);
    assert!(!r.ok && r.stderr.contains("already exists; pass --force to replace it"), "{}", r.stderr);
    assert_eq!(std::fs::read(&file).unwrap(), before, "the file changed without --force");

    let r = weights_convert(&[&file, &file], &["--force"]);
    assert!(r.ok, "{}{}", r.stdout, r.stderr);
    assert!(matches!(WeightFile::open(&file).unwrap().verify().unwrap(), DigestStatus::Verified { .. }));
    let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(left.len(), 1, "a temporary file was left behind: {left:?}");
}

#[test]
fn damage_is_never_sealed_in() {
    let dir = tempfile::tempdir().unwrap();
    let mut bytes = std::fs::read(repo_file(CASES[0])).unwrap();
    let (name, at) = {
        let st = SafeTensors::deserialize(&bytes).unwrap();
        let (name, v) = st.tensors().into_iter().max_by_key(|(n, v)| (v.data().len(), n.clone())).unwrap();
        (name, v.data().as_ptr() as usize - bytes.as_ptr() as usize + 17)
    };
    bytes[at] ^= 0x80;
    let damaged = dir.path().join("damaged.safetensors");
    std::fs::write(&damaged, &bytes).unwrap();
    let out = dir.path().join("out.safetensors");
    let r = weights_convert(&[&damaged, &out], &[]);
    assert!(!r.ok, "a damaged file was sealed: {}", r.stdout);
    assert!(r.stderr.contains("cannot add digests") && r.stderr.contains(&format!("tensor `{name}`")), "{}", r.stderr);
    assert!(r.stderr.contains("corrupt"), "{}", r.stderr);
    assert!(!out.exists(), "an output was written");
    let r = weights_convert(&[&damaged, &damaged], &["--force"]);
    assert!(!r.ok);
    assert_eq!(std::fs::read(&damaged).unwrap(), bytes, "the damaged file was rewritten");
}

#[test]
fn checkpoint_options_and_other_files_are_refused_with_the_fix() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.safetensors");
    let input = repo_file(CASES[0]);
    let r = weights_convert(&[&input, &out], &["--preset", "maskrcnn_resnet50_fpn", "--dtype", "f16"]);
    assert!(!r.ok, "{}", r.stdout);
    assert!(r.stderr.contains("already a safetensors file") && r.stderr.contains("--preset, --dtype"), "{}", r.stderr);
    assert!(!out.exists());

    // A file that only looks like one at the start (a header length that fits, then `{`).
    let fake = dir.path().join("fake.safetensors");
    let mut bytes = 20u64.to_le_bytes().to_vec();
    bytes.extend_from_slice(b"{\"a\": 1, \"b\": [2, 3]} and more");
    std::fs::write(&fake, bytes).unwrap();
    let r = weights_convert(&[&fake, &out], &[]);
    assert!(
        !r.ok && r.stderr.contains("cannot add digests") && r.stderr.contains(&fake.display().to_string()),
        "{}",
        r.stderr
    );
    assert!(!out.exists());
}

/// Every safetensors file under `models/` and `tests/fixtures/` records digests, and they match.
#[test]
fn every_shipped_safetensors_file_records_matching_digests() {
    let mut checked = 0;
    for folder in ["models", "tests/fixtures"] {
        for entry in std::fs::read_dir(repo_file(folder)).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "safetensors") {
                let file = WeightFile::open(&path).unwrap();
                match file.verify() {
                    Ok(DigestStatus::Verified { tensors }) => assert_eq!(tensors, self::tensors(&path).len()),
                    Ok(DigestStatus::NotRecorded) => {
                        panic!("{} records no digests: add them with `weights-convert F F --force`", path.display())
                    }
                    Err(e @ ModelError::CorruptTensor { .. }) => panic!("{e}"),
                    Err(e) => panic!("{}: {e}", path.display()),
                }
                checked += 1;
            }
        }
    }
    // 3 shipped models, 6 fixture weights, 13 fixtures of stage outputs and detections.
    assert!(checked >= 22, "only {checked} safetensors files found");
}
