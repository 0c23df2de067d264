//! Camera poses per frame: TUM RGB-D `groundtruth.txt` (matched to frames by
//! nearest timestamp) and Open3D's `trajectory.log` (one pose per frame, in
//! frame order). Each pose is camera-to-world: it maps points of the camera
//! frame (x right, y down, z forward, metres) to the world frame.

use std::path::{Path, PathBuf};

use crate::error::{IoError, Result};
use seg3d_core::RigidTransform;
use seg3d_core::nalgebra::Vector3;

/// The largest time difference, seconds, between a frame and the pose
/// matched to it by default: the TUM benchmark's `associate.py` default
/// (`--max_difference 0.02`).
pub const DEFAULT_MAX_TIME_DIFFERENCE_S: f64 = 0.02;

/// The name of the frame the poses map into, as written in outputs.
pub const WORLD_FRAME_ID: &str = "world";

/// One pose of a TUM trajectory.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TimedPose {
    /// Seconds (TUM: Unix time).
    pub timestamp: f64,
    /// Camera to world.
    pub camera_to_world: RigidTransform,
    /// Its line in the file, from 1.
    pub line: usize,
}

/// A TUM RGB-D trajectory (`groundtruth.txt`): one pose per line,
/// `timestamp tx ty tz qx qy qz qw` (translation in metres, unit
/// quaternion), `#` starting a comment line; commas and tabs also separate
/// values, as the benchmark's own tools accept.
#[derive(Clone, Debug, PartialEq)]
pub struct TumTrajectory {
    path: PathBuf,
    poses: Vec<TimedPose>,
}

fn pose_file_err(path: &Path, line: usize, message: String) -> IoError {
    IoError::PoseFile { path: path.to_path_buf(), location: format!("line {line}"), message }
}

fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|source| IoError::Read { path: path.to_path_buf(), source })
}

/// Parses whitespace-, comma- or tab-separated numbers.
fn numbers(text: &str) -> std::result::Result<Vec<f64>, String> {
    text.split([' ', '\t', ','])
        .filter(|t| !t.is_empty())
        .map(|t| t.parse::<f64>().map_err(|_| format!("{t:?} is not a number")))
        .collect()
}

impl TumTrajectory {
    /// Reads a `groundtruth.txt`.
    pub fn from_file(path: impl AsRef<Path>) -> Result<TumTrajectory> {
        let path = path.as_ref();
        TumTrajectory::parse(&read_text(path)?, path)
    }

    /// Parses the text of a `groundtruth.txt` (`path` names it in errors).
    pub fn parse(text: &str, path: &Path) -> Result<TumTrajectory> {
        let mut poses = Vec::new();
        for (i, line) in text.lines().enumerate() {
            let n = i + 1;
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let v = numbers(line).map_err(|m| pose_file_err(path, n, m))?;
            if v.len() != 8 {
                return Err(pose_file_err(
                    path,
                    n,
                    format!("{} values, but a TUM pose line is the 8 values `timestamp tx ty tz qx qy qz qw`", v.len()),
                ));
            }
            if !v[0].is_finite() {
                return Err(pose_file_err(path, n, format!("timestamp {} is not a finite number", v[0])));
            }
            let camera_to_world =
                RigidTransform::from_quaternion(Vector3::new(v[1], v[2], v[3]), [v[4], v[5], v[6], v[7]]).map_err(
                    |source| IoError::InvalidPose { path: path.to_path_buf(), location: format!("line {n}"), source },
                )?;
            poses.push(TimedPose { timestamp: v[0], camera_to_world, line: n });
        }
        if poses.is_empty() {
            return Err(IoError::PoseFile {
                path: path.to_path_buf(),
                location: "whole file".into(),
                message: "no pose lines (`timestamp tx ty tz qx qy qz qw`); is this a TUM groundtruth.txt?".into(),
            });
        }
        poses.sort_by(|a, b| a.timestamp.total_cmp(&b.timestamp));
        if let Some(w) = poses.windows(2).find(|w| w[0].timestamp == w[1].timestamp) {
            return Err(pose_file_err(
                path,
                w[1].line,
                format!(
                    "timestamp {} also appears on line {}; each pose needs its own time",
                    w[1].timestamp, w[0].line
                ),
            ));
        }
        Ok(TumTrajectory { path: path.to_path_buf(), poses })
    }

    /// The poses, sorted by timestamp.
    pub fn poses(&self) -> &[TimedPose] {
        &self.poses
    }

    /// The pose nearest in time to `timestamp` (the earlier one on a tie),
    /// if it is at most `max_time_difference_s` away; otherwise a
    /// [`IoError::NoPoseNear`] naming the frame's timestamp and the
    /// nearest pose.
    pub fn nearest(&self, timestamp: f64, max_time_difference_s: f64) -> Result<&TimedPose> {
        let after = self.poses.partition_point(|p| p.timestamp < timestamp);
        let candidates = [after.checked_sub(1), (after < self.poses.len()).then_some(after)];
        let best = candidates
            .into_iter()
            .flatten()
            .map(|i| &self.poses[i])
            .min_by(|a, b| (a.timestamp - timestamp).abs().total_cmp(&(b.timestamp - timestamp).abs()))
            .expect("a trajectory has at least one pose");
        let difference = (best.timestamp - timestamp).abs();
        // A NaN timestamp or tolerance refuses too.
        if difference.is_nan() || max_time_difference_s.is_nan() || difference > max_time_difference_s {
            return Err(IoError::NoPoseNear {
                path: self.path.clone(),
                timestamp,
                nearest: best.timestamp,
                nearest_line: best.line,
                difference,
                tolerance_s: max_time_difference_s,
            });
        }
        Ok(best)
    }
}

/// One pose of an Open3D `trajectory.log`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LogPose {
    /// The metadata line's three integers (Open3D writes `i i i+1`).
    pub metadata: [i64; 3],
    /// Camera to world (the 4x4 matrix as written; Open3D's `extrinsic` is
    /// its inverse).
    pub camera_to_world: RigidTransform,
    /// The metadata line's number in the file, from 1.
    pub line: usize,
}

/// An Open3D `trajectory.log` (`PinholeCameraTrajectory`'s LOG format): per
/// frame, a line of three integers then the four rows of the 4x4
/// camera-to-world matrix. Frame `i` of a sequence gets the `i`-th pose.
#[derive(Clone, Debug, PartialEq)]
pub struct TrajectoryLog {
    path: PathBuf,
    poses: Vec<LogPose>,
}

impl TrajectoryLog {
    /// Reads a `trajectory.log`.
    pub fn from_file(path: impl AsRef<Path>) -> Result<TrajectoryLog> {
        let path = path.as_ref();
        TrajectoryLog::parse(&read_text(path)?, path)
    }

    /// Parses the text of a `trajectory.log` (`path` names it in errors).
    pub fn parse(text: &str, path: &Path) -> Result<TrajectoryLog> {
        let mut lines = text
            .lines()
            .enumerate()
            .map(|(i, l)| (i + 1, l.trim()))
            .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
        let mut poses = Vec::new();
        while let Some((n, meta)) = lines.next() {
            let bad_meta = || {
                pose_file_err(
                    path,
                    n,
                    format!(
                        "{meta:?} is not a metadata line of three integers; each pose of a trajectory.log is \
                         a line `i j k` then the 4 rows of a 4x4 matrix"
                    ),
                )
            };
            let metadata: Vec<i64> =
                meta.split_whitespace().map(|t| t.parse().map_err(|_| bad_meta())).collect::<Result<_>>()?;
            let metadata: [i64; 3] = metadata.try_into().map_err(|_| bad_meta())?;
            let mut m = [[0.0; 4]; 4];
            for (r, row) in m.iter_mut().enumerate() {
                let Some((rn, text)) = lines.next() else {
                    return Err(pose_file_err(
                        path,
                        n,
                        format!("the file ends after {r} of the 4 matrix rows of the pose started here"),
                    ));
                };
                let v = numbers(text).map_err(|e| pose_file_err(path, rn, e))?;
                *row = v.try_into().map_err(|v: Vec<f64>| {
                    pose_file_err(path, rn, format!("{} values, but a matrix row has 4", v.len()))
                })?;
            }
            let camera_to_world = RigidTransform::from_matrix(m).map_err(|source| IoError::InvalidPose {
                path: path.to_path_buf(),
                location: format!("pose {} (line {n})", poses.len()),
                source,
            })?;
            poses.push(LogPose { metadata, camera_to_world, line: n });
        }
        if poses.is_empty() {
            return Err(IoError::PoseFile {
                path: path.to_path_buf(),
                location: "whole file".into(),
                message: "no poses; is this an Open3D trajectory.log?".into(),
            });
        }
        Ok(TrajectoryLog { path: path.to_path_buf(), poses })
    }

    /// The poses, in file order.
    pub fn poses(&self) -> &[LogPose] {
        &self.poses
    }

    /// The pose of frame `index` (0-based, in sequence order).
    pub fn frame(&self, index: usize) -> Result<&LogPose> {
        self.poses.get(index).ok_or_else(|| IoError::NoPoseForFrame {
            path: self.path.clone(),
            message: format!(
                "holds {} poses but frame {index} (0-based) was asked for; a trajectory.log needs one pose per frame",
                self.poses.len()
            ),
        })
    }
}

/// Which frame of a sequence a pose is wanted for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FramePosition {
    /// 0-based position in the sequence (what `trajectory.log` is indexed by).
    pub index: usize,
    /// Capture time, seconds (what TUM trajectories are matched by), e.g.
    /// from [`timestamp_from_file_name`].
    pub timestamp: Option<f64>,
}

/// Camera poses from either file format.
#[derive(Clone, Debug, PartialEq)]
pub enum CameraPoses {
    /// TUM `groundtruth.txt`, matched by timestamp.
    Tum(TumTrajectory),
    /// Open3D `trajectory.log`, matched by frame index.
    Open3dLog(TrajectoryLog),
}

impl CameraPoses {
    /// Reads a pose file: `*.log` as Open3D's `trajectory.log`, anything
    /// else as TUM's `groundtruth.txt`.
    pub fn from_file(path: impl AsRef<Path>) -> Result<CameraPoses> {
        let path = path.as_ref();
        if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("log")) {
            Ok(CameraPoses::Open3dLog(TrajectoryLog::from_file(path)?))
        } else {
            Ok(CameraPoses::Tum(TumTrajectory::from_file(path)?))
        }
    }

    /// The camera-to-world pose of a frame: by nearest timestamp (within
    /// `max_time_difference_s`) for TUM, by index for `trajectory.log`.
    pub fn camera_to_world(&self, frame: &FramePosition, max_time_difference_s: f64) -> Result<RigidTransform> {
        match self {
            CameraPoses::Tum(t) => {
                let Some(ts) = frame.timestamp else {
                    return Err(IoError::NoPoseForFrame {
                        path: t.path.clone(),
                        message: format!(
                            "TUM poses are matched by timestamp but frame {} has none; name the colour \
                             images by their capture time as TUM does (e.g. 1305031102.175304.png)",
                            frame.index
                        ),
                    });
                };
                Ok(t.nearest(ts, max_time_difference_s)?.camera_to_world)
            }
            CameraPoses::Open3dLog(l) => Ok(l.frame(frame.index)?.camera_to_world),
        }
    }
}

/// The capture time TUM encodes in a frame's file name (`1305031102.175304.png`
/// -> 1305031102.175304 s); `None` when the name's stem is not a number.
pub fn timestamp_from_file_name(path: impl AsRef<Path>) -> Option<f64> {
    let stem = path.as_ref().file_stem()?.to_str()?;
    stem.parse::<f64>().ok().filter(|t| t.is_finite())
}
