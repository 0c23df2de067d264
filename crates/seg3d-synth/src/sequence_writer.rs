//! Writing a sequence's folder: `color/`, `depth/` and `labels/` with one PNG per frame
//! (`000000.png`, ...), `camera.json`, `poses.txt` (TUM), `poses_true.txt` (when the poses
//! have error) and `ground_truth.json`. No file is replaced unless asked.

use std::path::{Path, PathBuf};

use crate::error::{Result, SynthError};
use crate::exact::quaternion_xyzw;
use crate::pose_error::CameraToWorld;
use crate::sequence::Sequence;
use crate::sequence_ground_truth::{FrameGt, SequenceGroundTruth, frame_file_name};
use crate::writer::{png, u16_bytes, write_file};

/// The per-frame folders of a sequence, in the order each frame's files are written.
pub const FRAME_DIRS: [&str; 3] = ["color", "depth", "labels"];
/// The TUM trajectory of the written (possibly perturbed) poses.
pub const POSES_FILE: &str = "poses.txt";
/// The TUM trajectory of the true poses, written when the poses have error.
pub const POSES_TRUE_FILE: &str = "poses_true.txt";
/// The camera intrinsics.
pub const CAMERA_FILE: &str = "camera.json";
/// The ground truth ([`SequenceGroundTruth`]).
pub const GROUND_TRUTH_FILE: &str = "ground_truth.json";

/// A TUM trajectory: two comment lines, then per frame `k tx ty tz qx qy qz qw`, the
/// camera-to-world pose of the optical frame (x right, y down, z forward) with timestamp `k`,
/// the number its file name `00000k.png` stands for. Numbers are printed exactly (shortest
/// round-trip form).
pub fn tum_poses(poses: &[CameraToWorld]) -> String {
    let mut s = String::from(
        "# seg3d-synth: camera-to-world of the optical frame (x right, y down, z forward), metres; timestamp = frame number\n\
         # timestamp tx ty tz qx qy qz qw\n",
    );
    for (k, p) in poses.iter().enumerate() {
        let [qx, qy, qz, qw] = quaternion_xyzw(&p.rotation);
        let t = p.position;
        s.push_str(&format!("{k} {} {} {} {qx} {qy} {qz} {qw}\n", t.x, t.y, t.z));
    }
    s
}

/// Every file the sequence's folder gets.
fn planned_files(dir: &Path, seq: &Sequence) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> =
        (0..seq.frames()).flat_map(|k| FRAME_DIRS.iter().map(move |d| dir.join(d).join(frame_file_name(k)))).collect();
    let mut top = vec![CAMERA_FILE, POSES_FILE, GROUND_TRUTH_FILE];
    if seq.config.pose_error.is_some() {
        top.push(POSES_TRUE_FILE);
    }
    files.extend(top.iter().map(|n| dir.join(n)));
    files
}

/// Refuses existing files without `overwrite`, and with it files of an earlier output that
/// would contradict the new one.
fn check_outputs(dir: &Path, seq: &Sequence, overwrite: bool) -> Result<()> {
    if !overwrite {
        return match planned_files(dir, seq).into_iter().find(|p| p.exists()) {
            Some(path) => Err(SynthError::OutputExists { path }),
            None => Ok(()),
        };
    }
    if seq.config.pose_error.is_none() && dir.join(POSES_TRUE_FILE).exists() {
        return Err(SynthError::StaleFile { path: dir.join(POSES_TRUE_FILE) });
    }
    for d in FRAME_DIRS {
        let Ok(entries) = std::fs::read_dir(dir.join(d)) else { continue };
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            let frame = name.strip_suffix(".png").filter(|s| s.len() == 6).and_then(|s| s.parse::<u32>().ok());
            if frame.is_some_and(|k| k >= seq.frames()) {
                return Err(SynthError::StaleFile { path: e.path() });
            }
        }
    }
    Ok(())
}

fn create_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|source| SynthError::Write { path: dir.to_path_buf(), source })
}

/// Renders frame `frame` and writes its colour, depth and label images.
fn write_frame(dir: &Path, seq: &Sequence, frame: u32, overwrite: bool) -> Result<FrameGt> {
    let f = seq.render_frame(frame);
    let (w, h) = (f.clean.width, f.clean.height);
    let name = frame_file_name(frame);
    let images = [
        (FRAME_DIRS[0], f.color.clone(), image::ExtendedColorType::Rgb8),
        (FRAME_DIRS[1], u16_bytes(&f.depth_u16), image::ExtendedColorType::L16),
        (FRAME_DIRS[2], u16_bytes(&f.clean.labels), image::ExtendedColorType::L16),
    ];
    for (sub, bytes, kind) in images {
        let path = dir.join(sub).join(&name);
        write_file(&path, &png(&path, w, h, &bytes, kind)?, overwrite)?;
    }
    Ok(FrameGt::new(seq, frame, &f.clean))
}

/// Renders every frame of `seq` and writes the sequence's folder `dir` (created if missing).
/// With `overwrite = false` nothing is written when any of its files exists; with it, files
/// are replaced, but a folder holding frames beyond the new last one (or true poses the new
/// sequence does not have) is refused ([`SynthError::StaleFile`]). Returns the ground truth.
pub fn write_sequence(dir: &Path, seq: &Sequence, overwrite: bool) -> Result<SequenceGroundTruth> {
    check_outputs(dir, seq, overwrite)?;
    for d in FRAME_DIRS {
        create_dir(&dir.join(d))?;
    }
    let frames = (0..seq.frames()).map(|k| write_frame(dir, seq, k, overwrite)).collect::<Result<Vec<_>>>()?;
    let gt = SequenceGroundTruth::new(seq, frames);
    let mut camera = serde_json::to_string_pretty(&seq.scene.camera)?;
    camera.push('\n');
    write_file(&dir.join(CAMERA_FILE), camera.as_bytes(), overwrite)?;
    write_file(&dir.join(POSES_FILE), tum_poses(&seq.written).as_bytes(), overwrite)?;
    if seq.config.pose_error.is_some() {
        let truth: Vec<CameraToWorld> = seq.poses.iter().map(crate::sequence::camera_to_world).collect();
        write_file(&dir.join(POSES_TRUE_FILE), tum_poses(&truth).as_bytes(), overwrite)?;
    }
    let mut json = gt.to_json()?;
    json.push('\n');
    write_file(&dir.join(GROUND_TRUTH_FILE), json.as_bytes(), overwrite)?;
    Ok(gt)
}
