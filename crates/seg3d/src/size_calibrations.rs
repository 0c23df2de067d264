//! Size calibration files: a [`SizeCalibration`] as JSON, read, checked and written, and the
//! one a weights file carries beside it (`<name>.size-calibration.json` next to
//! `<name>.safetensors`), which `seg3d run`, `map` and `demo` use for that model unless told
//! otherwise.

use std::path::{Path, PathBuf};

use seg3d_lift::SizeCalibration;

use crate::error::{Error, Result};

/// The suffix of the calibration file beside a weights file.
pub const SUFFIX: &str = "size-calibration.json";

/// The calibration file that belongs to `weights`: the same name with [`SUFFIX`] for its
/// extension.
pub fn beside(weights: &Path) -> PathBuf {
    weights.with_extension(SUFFIX)
}

/// Reads and checks the calibration at `path`.
pub fn read(path: &Path) -> Result<SizeCalibration> {
    let calibration: SizeCalibration =
        crate::inputs::read_json(path, "seg3d size calibration", "make one with `seg3d demo --calibrate-sizes`")?;
    calibration.validate().map_err(|e| Error::input(format!("{}: {e}", path.display())))?;
    Ok(calibration)
}

/// The calibration for `weights`: its file beside it, if there is one.
pub fn for_weights(weights: &Path) -> Result<Option<SizeCalibration>> {
    let path = beside(weights);
    if path.is_file() { read(&path).map(Some) } else { Ok(None) }
}

/// Writes `calibration` to `path`, replacing an existing file only with `force`.
pub fn write(path: &Path, calibration: &SizeCalibration, force: bool) -> Result<()> {
    crate::outputs::write_json_replacing(path, calibration, force)
}

#[cfg(test)]
mod tests {
    use super::*;
    use seg3d_lift::CalibrationSample;

    #[test]
    fn a_calibration_round_trips_and_bad_files_are_named() {
        let dir = std::env::temp_dir().join(format!("seg3d-size-calibration-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let weights = dir.join("model.safetensors");
        assert_eq!(beside(&weights), dir.join("model.size-calibration.json"));
        assert!(for_weights(&weights).unwrap().is_none());
        let samples: Vec<CalibrationSample> = (0..30)
            .map(|i| CalibrationSample {
                class_name: "cup".into(),
                dimension: i % 3,
                error_mm: i as f64,
                bound_mm: 2.0,
            })
            .collect();
        let c = SizeCalibration::from_samples(0.9, "test".into(), &samples).unwrap();
        write(&beside(&weights), &c, false).unwrap();
        assert_eq!(for_weights(&weights).unwrap(), Some(c.clone()));
        let e = write(&beside(&weights), &c, false).unwrap_err();
        assert!(matches!(e, Error::FileExists(_)), "{e}");
        std::fs::write(beside(&weights), "{\"level\": 0.9}").unwrap();
        let e = for_weights(&weights).unwrap_err().to_string();
        assert!(e.contains("model.size-calibration.json") && e.contains("--calibrate-sizes"), "{e}");
        let mut bad = c;
        bad.level = 2.0;
        write(&beside(&weights), &bad, true).unwrap();
        let e = for_weights(&weights).unwrap_err().to_string();
        assert!(e.contains("size.calibration.level"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
