//! Library errors as the one line the command prints. The library names options by typed
//! fields ([`OptionField`]); here each becomes the flag that sets it (`--score-thresh`), and the
//! output-exists errors say to pass `--force`.

use seg3d::Error;
use seg3d::error::{Message, OptionField};
use seg3d_io::IoError;
use seg3d_lift::LiftError;
use seg3d_map::MapError;
use seg3d_viewer::ViewerError;

/// The flag that sets `field`.
pub fn flag(field: OptionField) -> &'static str {
    match field {
        OptionField::Associations => "--associations",
        OptionField::Backend => "--backend",
        OptionField::Classes => "--classes",
        OptionField::Count => "--count",
        OptionField::Device => "--device",
        OptionField::Extrinsics => "--extrinsics",
        OptionField::Force => "--force",
        OptionField::Resume => "--resume",
        OptionField::Frames => "--frames",
        OptionField::MaxDetections => "--max-detections",
        OptionField::MaxSize => "--max-size",
        OptionField::MaxTimeDifferenceS => "--max-time-difference-s",
        OptionField::MinSize => "--min-size",
        OptionField::Occluded => "--occluded",
        OptionField::Out => "--out",
        OptionField::Poses => "--poses",
        OptionField::PoseDrift => "--pose-drift",
        OptionField::PoseNoise => "--pose-noise",
        OptionField::ScoreThresh => "--score-thresh",
        OptionField::Sequence => "--sequence",
        OptionField::Sequences => "--sequences",
        OptionField::ShardCount => "--shard-count",
        OptionField::ShardIndex => "--shard-index",
        OptionField::SubdivisionSteps => "--subdivision-steps",
        OptionField::Weights => "--weights",
    }
}

/// The flag that sets the lifting config field `field` (its path in `LiftConfig`), if one does.
pub fn config_flag(field: &str) -> Option<&'static str> {
    match field {
        "depth_range" => Some("--depth-min/--depth-max"),
        "filter.k" => Some("--k"),
        "filter.half_width_m" => Some("--band"),
        _ => None,
    }
}

/// The flag of `seg3d map` that sets the map config field `field`, if one does.
pub fn map_flag(field: &str) -> Option<&'static str> {
    match field {
        "voxel_m" => Some("--voxel-mm"),
        "min_iou" => Some("--min-iou"),
        "min_score" => Some("--min-score"),
        "class_gate" => Some("--class-gate"),
        "min_views" => Some("--min-views"),
        "min_existence" => Some("--min-existence"),
        "merge_overlap" => Some("--merge-overlap"),
        _ => None,
    }
}

/// `message` with every field written as its flag.
pub fn with_flags(message: &Message) -> String {
    message.render(|f| flag(f).to_string())
}

/// The one line (`seg3d: warning: ...`) for a weights file that records no tensor digests: it
/// loads, but damage to its tensor data cannot be detected. Names the command that adds them.
pub fn no_digests_warning(weights: &std::path::Path) -> String {
    let w = weights.display();
    format!(
        "seg3d: warning: weights file {w} records no SHA-256 digests, so damage to its tensor data cannot be \
         detected; add them with `weights-convert {w} {w} --force` (tensors unchanged)"
    )
}

/// The line `seg3d: error: ...` prints for `e`.
pub fn describe(e: &Error) -> String {
    let text = match e {
        Error::InvalidOption(m) | Error::Input(m) | Error::Backend(m) => with_flags(m),
        Error::OutputExists(p) => {
            format!(
                "output folder {} already exists; pass --force to write into it, or choose another --out",
                p.display()
            )
        }
        Error::FileExists(p) => format!("{} already exists; pass --force or choose another --out", p.display()),
        Error::Io(io) | Error::Viewer(ViewerError::Io(io)) => describe_io(io),
        Error::Lift(LiftError::InvalidConfig { field, value, requirement }) => match config_flag(field) {
            Some(flag) => format!("{flag} (`{field}`) = {value} must {requirement}"),
            None => e.to_string(),
        },
        Error::Map(MapError::InvalidConfig { field, value, requirement }) => match map_flag(field) {
            Some(flag) => format!("{flag} (`{field}` = {value}) {requirement}"),
            None => e.to_string(),
        },
        other => other.to_string(),
    };
    one_line(&text)
}

/// An IO error, with the flag that raises the pose tolerance.
fn describe_io(e: &IoError) -> String {
    match e {
        IoError::NoPoseNear { path, timestamp, nearest, nearest_line, difference, tolerance_s } => format!(
            "no pose in {} within {tolerance_s} s of the frame at timestamp {timestamp:.6}: the nearest is at \
             {nearest:.6} (line {nearest_line}, {difference:.6} s away); use the poses recorded with these frames, \
             or raise {}",
            path.display(),
            flag(OptionField::MaxTimeDifferenceS)
        ),
        other => other.to_string(),
    }
}

/// Whitespace (line breaks of long messages) collapsed to single spaces.
pub fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fields_become_flags_and_nothing_else_changes() {
        let m = seg3d::message![OptionField::MaxSize, " 10 is below the `max_size` of ", OptionField::MinSize];
        // Only the typed fields turn into flags: the same words in the text stay as they are.
        assert_eq!(with_flags(&m), "--max-size 10 is below the `max_size` of --min-size");
        let e = Error::Io(IoError::NoPoseNear {
            path: "gt.txt".into(),
            timestamp: 1.0,
            nearest: 2.0,
            nearest_line: 3,
            difference: 1.0,
            tolerance_s: 0.02,
        });
        assert!(describe(&e).ends_with("or raise --max-time-difference-s"), "{}", describe(&e));
        // A lifting config field set by a flag is named by the flag; one no flag sets, by its path.
        let lift = |field| {
            Error::Lift(LiftError::InvalidConfig {
                field,
                value: "-1".into(),
                requirement: "be finite and >= 0".into(),
            })
        };
        assert_eq!(describe(&lift("filter.k")), "--k (`filter.k`) = -1 must be finite and >= 0");
        assert_eq!(describe(&lift("size.ring_px")), "invalid configuration: size.ring_px = -1 must be finite and >= 0");
    }
}
