//! What the cross-checks against the Python references share: the committed fixtures and the
//! scenes they were made on.

use std::path::{Path, PathBuf};

use seg3d_synth::{SceneConfig, SynthConfig, synthesize, write_scene};

/// A file of `tests/fixtures`.
pub fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

/// A fixture's JSON.
pub fn fixture_json(name: &str) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(fixture(name)).unwrap()).unwrap()
}

/// Writes the scenes of `seg3d synth --seed 7 --count 8 --size 320x240 --distance 0.5 1.5`
/// into `dir` (the generator is deterministic, so these are the fixtures' scenes).
pub fn scenes(dir: &Path) {
    let config = SynthConfig {
        scene: SceneConfig { width: 320, height: 240, distance_m: [0.5, 1.5], ..SceneConfig::default() },
        noise: None,
    };
    for i in 0..8 {
        let frame = synthesize(&config, 7, i).unwrap();
        write_scene(&dir.join(format!("scene_{i:04}")), &frame, false).unwrap();
    }
}
