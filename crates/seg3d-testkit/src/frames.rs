//! The real RGB-D frames (TUM desk, Redwood living room) the tests run on. They are committed
//! under `data/rgbd/` with their licences and attribution (see its README); a folder of the
//! same layout named by `$SEG3D_SAMPLE_DATA` is looked in first, and `../shared/data/rgbd/`
//! beside the checkout last. A test never passes without its frame: a missing file panics
//! with where it was looked for and how to get it, and a file whose SHA-256 differs from the
//! one the README records panics too (the expected values of the tests belong to those bytes).

use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

use crate::fixtures::repo_root;

/// The SHA-256 of every committed frame image, as `data/rgbd/README.md` lists them.
const FRAME_SHA256: &[(&str, &str)] = &[
    ("tum_desk/color.png", "a84f24b35cfa73f3180d63a6f6068cbae637ff5c3612c8ef05882ce3979607cc"),
    ("tum_desk/depth.png", "a27d96e82731bc84a7af16704837ff7c5492c132ca875af6dcf47685ee6c94a4"),
    ("redwood_livingroom/color.jpg", "29468161241d7ef92312991cf0019d7ccf199db1fafbf783d27288ef279d270a"),
    ("redwood_livingroom/depth.png", "3eff7854dd5f056fe6f67ce68999a632fbc1fe6f3555cc00f83528312d6cb186"),
];

/// The folders searched, in order.
pub fn search_path() -> Vec<PathBuf> {
    let root = repo_root();
    let mut dirs: Vec<PathBuf> = std::env::var_os("SEG3D_SAMPLE_DATA").map(PathBuf::from).into_iter().collect();
    dirs.push(root.join("data/rgbd"));
    dirs.push(root.join("../shared/data/rgbd"));
    dirs
}

/// `frame/file` (e.g. `frame_file("tum_desk", "color.png")`) from the first folder of
/// [`search_path`] holding it. Panics, saying how to get it, when none does, and when an image
/// is not the committed one.
pub fn frame_file(frame: &str, file: &str) -> PathBuf {
    let rel = format!("{frame}/{file}");
    let dirs = search_path();
    let Some(path) = dirs.iter().map(|d| d.join(&rel)).find(|p| p.is_file()) else {
        panic!(
            "the real RGB-D frame file {rel} is missing: it is committed under data/rgbd/ of the \
             repository (restore it with `git checkout -- data/rgbd`; its README names the sources, \
             Open3D's test data TUM_color.png / TUM_depth.png and the Redwood living room frame 0); \
             looked in {}",
            dirs.iter().map(|d| d.display().to_string()).collect::<Vec<_>>().join(", ")
        )
    };
    if let Some((_, want)) = FRAME_SHA256.iter().find(|(name, _)| *name == rel) {
        let got = sha256_hex(&std::fs::read(&path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display())));
        assert_eq!(
            &got,
            want,
            "{} is not the committed frame (SHA-256 differs; see data/rgbd/README.md)",
            path.display()
        );
    }
    path
}

/// The folder of one frame (`tum_desk`, `redwood_livingroom`), after checking its images.
pub fn frame_dir(frame: &str) -> PathBuf {
    let color = if frame == "redwood_livingroom" { "color.jpg" } else { "color.png" };
    frame_file(frame, color);
    frame_file(frame, "depth.png").parent().expect("a file has a folder").to_path_buf()
}

fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// An RGB8 image from disk: (width, height, pixels).
pub fn load_rgb(path: &Path) -> (usize, usize, Vec<u8>) {
    let img = image::open(path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display())).to_rgb8();
    (img.width() as usize, img.height() as usize, img.into_raw())
}

/// The sample frame (`data/sample`): RGB bytes, raw 16-bit depth (1000 units per metre),
/// width, height.
pub fn sample_rgbd() -> (Vec<u8>, Vec<u16>, u32, u32) {
    let dir = crate::repo_root().join("data/sample");
    let rgb = image::open(dir.join("color.png")).expect("data/sample/color.png").to_rgb8();
    let depth = image::open(dir.join("depth.png")).expect("data/sample/depth.png").to_luma16();
    let (w, h) = rgb.dimensions();
    (rgb.into_raw(), depth.into_raw(), w, h)
}
