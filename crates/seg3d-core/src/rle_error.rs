//! Why a compressed RLE string or a run list is not a valid mask. Apart from `rle.rs` so that
//! the crate's error type, which wraps it, depends on no mask code.

/// Numbers longer than this are rejected: 12 groups hold 60 bits, so the
/// shifts stay inside an `i64`, and a 32-bit run difference needs only 7.
pub(crate) const MAX_GROUPS: usize = 12;

/// Why a compressed RLE string or a run list is not a valid mask.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum RleError {
    /// A character pycocotools never writes.
    #[error(
        "RLE counts: character {character:?} at position {position} is outside '0'..='o' \
         (ASCII 48-111), the alphabet of pycocotools' compressed RLE; give the \"counts\" string \
         exactly as pycocotools.mask.encode wrote it"
    )]
    BadCharacter {
        /// Byte offset in the string.
        position: usize,
        /// The character found.
        character: char,
    },
    /// The string ends in the middle of a number (its last character has the
    /// continuation bit `0x20` set).
    #[error("RLE counts: the string ends inside a number (after {position} characters); it was cut short")]
    Truncated {
        /// Length of the string.
        position: usize,
    },
    /// A number spans more characters than a 32-bit run can need.
    #[error(
        "RLE counts: the number starting at position {position} is longer than {MAX_GROUPS} characters; \
         a run of a 32-bit pycocotools RLE needs at most 7"
    )]
    NumberTooLong {
        /// Byte offset of the number's first character.
        position: usize,
    },
    /// A decoded run is negative or does not fit pycocotools' 32-bit counts.
    #[error("RLE counts: run {index} decodes to {value}, outside 0..=4294967295")]
    RunOutOfRange {
        /// Index of the run.
        index: usize,
        /// The decoded value.
        value: i64,
    },
    /// The runs do not cover the image exactly once.
    #[error(
        "RLE runs add up to {sum} pixels but \"size\" [{height}, {width}] has {}; \
         the size is [height, width] and must be the mask's",
        *height as u64 * *width as u64
    )]
    SumMismatch {
        /// Sum of the runs.
        sum: u64,
        /// Declared height.
        height: u32,
        /// Declared width.
        width: u32,
    },
}
