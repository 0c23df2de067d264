//! Finding the shipped models (`models/*.safetensors` of the source tree) the way an installed
//! program finds its data files, in this order:
//!
//! 1. the folder named by the environment variable [`MODELS_ENV`] (`SEG3D_MODELS`);
//! 2. next to the executable: `<exe folder>/models` and `<exe folder>/../share/seg3d/models`
//!    (an unpacked release or a `make install`-style layout);
//! 3. a `models` folder in any folder above the executable's (a build inside the source tree:
//!    `target/debug/seg3d` finds `models/` at the top of the checkout);
//! 4. `models` in the current folder.
//!
//! The first folder holding the file wins; when none does, the error lists every place
//! searched and how to point seg3d at the file.

use std::path::{Path, PathBuf};

use crate::error::{Error, OptionField, Result};
use crate::message;

/// The environment variable naming a folder that holds the shipped models.
pub const MODELS_ENV: &str = "SEG3D_MODELS";

/// The PointRend model trained on synthetic tabletop scenes, the demo's default.
pub const DEMO_MODEL: &str = "d2_synth_prn_r18n.safetensors";

/// The PointRend model trained on scenes of the paper's setting (book, bottle, cup, clock at
/// 640x480), `seg3d demo --paper`'s default.
pub const PAPER_MODEL: &str = "d2_paper_prn_r18n.safetensors";

/// The plain Mask R-CNN trained on the same scenes as [`DEMO_MODEL`].
pub const PLAIN_MODEL: &str = "tv_synth_r18n.safetensors";

/// The folders searched for a shipped model, in order (see the module docs).
pub fn search_path() -> Vec<PathBuf> {
    let mut dirs = Vec::new();
    if let Some(dir) = std::env::var_os(MODELS_ENV) {
        dirs.push(PathBuf::from(dir));
    }
    if let Some(exe_dir) = std::env::current_exe().ok().and_then(|e| e.parent().map(Path::to_path_buf)) {
        dirs.push(exe_dir.join("models"));
        dirs.push(exe_dir.join("../share/seg3d/models"));
        dirs.extend(exe_dir.ancestors().skip(1).map(|a| a.join("models")));
    }
    if let Ok(cwd) = std::env::current_dir() {
        dirs.push(cwd.join("models"));
    }
    dirs
}

/// The path of the shipped model file `name`, from the first folder of [`search_path`] that
/// holds it.
pub fn find(name: &str) -> Result<PathBuf> {
    let dirs = search_path();
    dirs.iter().map(|d| d.join(name)).find(|p| p.is_file()).ok_or_else(|| {
        Error::Input(message![
            format!(
                "the shipped model {name} is not in any of {}; set {MODELS_ENV} to the folder holding it \
                 (models/ of the seg3d source tree) or give ",
                dirs.iter().map(|d| d.display().to_string()).collect::<Vec<_>>().join(", ")
            ),
            OptionField::Weights,
            " explicitly",
        ])
    })
}
