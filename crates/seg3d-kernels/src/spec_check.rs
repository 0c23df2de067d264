//! The checks of a convolution's spec and algorithm, and of buffer sizes, with the errors
//! they give. Apart from `spec.rs` so that the spec's types do not depend on the crate's
//! errors, which name them.

use crate::error::{KernelError, Result};
use crate::spec::{Algorithm, ConvSpec};

impl ConvSpec {
    /// Checks that every field is in range.
    pub fn validate(&self) -> Result<()> {
        let positive = [
            ("in_channels", self.in_channels),
            ("out_channels", self.out_channels),
            ("kernel", self.kernel),
            ("stride", self.stride),
        ];
        for (field, value) in positive {
            if value == 0 {
                return Err(KernelError::InvalidSpec { field, value, reason: "must be at least 1" });
            }
        }
        Ok(())
    }

    /// Output `[height, width]` for an input of `[height, width]`:
    /// `(h + 2p - k) / s + 1`, or [`KernelError::InputTooSmall`] when that would be empty.
    pub fn output_hw(&self, [h, w]: [usize; 2]) -> Result<[usize; 2]> {
        let side = |n: usize| (n + 2 * self.padding).checked_sub(self.kernel).map(|d| d / self.stride + 1);
        match (side(h), side(w)) {
            (Some(ho), Some(wo)) => Ok([ho, wo]),
            _ => Err(KernelError::InputTooSmall { height: h, width: w, kernel: self.kernel, padding: self.padding }),
        }
    }
}

impl Algorithm {
    /// Checks that the algorithm can run `spec`.
    pub fn check(self, spec: &ConvSpec) -> Result<()> {
        let reason = match self {
            Algorithm::Gemm1x1 if spec.kernel != 1 || spec.padding != 0 => "it needs kernel 1 and padding 0",
            Algorithm::Winograd4x4 if spec.kernel != 3 || spec.stride != 1 => "it needs kernel 3 and stride 1",
            _ => return Ok(()),
        };
        Err(KernelError::AlgorithmUnsupported { algorithm: self, spec: *spec, reason })
    }
}

/// `a * b * ...` or [`KernelError::SizeOverflow`].
pub(crate) fn checked_product(what: &'static str, factors: &[usize]) -> Result<usize> {
    factors.iter().try_fold(1usize, |acc, &f| acc.checked_mul(f)).ok_or(KernelError::SizeOverflow { what })
}

/// `Ok` if `got == expected`, else [`KernelError::BufferLength`] with the layout described.
pub(crate) fn check_len(
    buffer: &'static str,
    got: usize,
    expected: usize,
    layout: impl FnOnce() -> String,
) -> Result<()> {
    if got == expected { Ok(()) } else { Err(KernelError::BufferLength { buffer, got, expected, layout: layout() }) }
}
