//! Library errors as the one line the command prints. The library names options by their
//! field names in backticks (`` `score_thresh` ``); here they become the flags that set them
//! (`--score-thresh`), and the output-exists errors say to pass `--force`.

use seg3d::Error;

/// Option fields the library names, all spelt as their flag with `_` turned into `-`.
const FLAG_FIELDS: &[&str] = &[
    "associations",
    "backend",
    "classes",
    "count",
    "device",
    "extrinsics",
    "force",
    "max_detections",
    "max_size",
    "max_time_difference_s",
    "min_size",
    "out",
    "poses",
    "score_thresh",
    "subdivision_steps",
    "weights",
];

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
        Error::OutputExists(p) => {
            format!(
                "output folder {} already exists; pass --force to write into it, or choose another --out",
                p.display()
            )
        }
        Error::FileExists(p) => format!("{} already exists; pass --force or choose another --out", p.display()),
        other => with_flags(&other.to_string()),
    };
    one_line(&text)
}

/// `text` with every `` `field` `` of [`FLAG_FIELDS`] replaced by `--field` (dashes), and
/// seg3d-lift's unquoted pose tolerance field by its flag.
pub fn with_flags(text: &str) -> String {
    let mut out = text.replace("raise max_time_difference_s", "raise --max-time-difference-s");
    for field in FLAG_FIELDS {
        out = out.replace(&format!("`{field}`"), &format!("--{}", field.replace('_', "-")));
    }
    out
}

/// Whitespace (line breaks of long messages) collapsed to single spaces.
pub fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}
