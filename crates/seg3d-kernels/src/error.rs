//! Errors of packing and running the kernels.

use crate::isa::Isa;
use crate::spec::{Algorithm, ConvSpec};

/// Why a kernel could not be built or run.
#[derive(Debug, thiserror::Error)]
pub enum KernelError {
    /// A field of a [`ConvSpec`] is out of range.
    #[error("ConvSpec.{field} = {value} is invalid: {reason}")]
    InvalidSpec {
        /// The field, e.g. `kernel`.
        field: &'static str,
        /// Its value.
        value: usize,
        /// What it must be.
        reason: &'static str,
    },
    /// A field of a [`crate::PoolSpec`] is out of range.
    #[error("PoolSpec.{field} = {value} is invalid: {reason}")]
    InvalidPool {
        /// The field, e.g. `stride`.
        field: &'static str,
        /// Its value.
        value: usize,
        /// What it must be.
        reason: &'static str,
    },
    /// A buffer has the wrong number of values.
    #[error("{buffer} has {got} values but {expected} are needed ({layout})")]
    BufferLength {
        /// Which buffer: `weight`, `bias`, `input`, `output` or `residual`.
        buffer: &'static str,
        /// Values given.
        got: usize,
        /// Values needed.
        expected: usize,
        /// The layout and shape that sets `expected`, e.g. `NHWC [1, 14, 14, 256]`.
        layout: String,
    },
    /// The input is smaller than the kernel after padding, so the output would be empty.
    #[error(
        "input of {height}x{width} (padded by {padding}) is smaller than the {kernel}x{kernel} kernel: \
         the output would be empty"
    )]
    InputTooSmall {
        /// Input height.
        height: usize,
        /// Input width.
        width: usize,
        /// The spec's kernel side.
        kernel: usize,
        /// The spec's padding.
        padding: usize,
    },
    /// A buffer size overflows `usize`.
    #[error("{what} overflows usize: the shape is too large")]
    SizeOverflow {
        /// What was being sized.
        what: &'static str,
    },
    /// The requested algorithm cannot run this spec.
    #[error("algorithm {algorithm:?} cannot run {spec:?}: {reason}")]
    AlgorithmUnsupported {
        /// The algorithm asked for.
        algorithm: Algorithm,
        /// The conv.
        spec: ConvSpec,
        /// What the algorithm needs.
        reason: &'static str,
    },
    /// The layers of a [`crate::forward_chain`] do not fit together.
    #[error("layer {layer} of the chain: {reason}")]
    Chain {
        /// The layer's place in the chain, from 0.
        layer: usize,
        /// What does not fit.
        reason: String,
    },
    /// The taps of a [`crate::weighted_rows`] do not fit its table or output.
    #[error("weighted rows: {reason}")]
    Taps {
        /// What does not fit.
        reason: String,
    },
    /// `SEG3D_CPU_ISA` names no instruction set.
    #[error("SEG3D_CPU_ISA={value:?} is not one of avx512, avx2, scalar (unset it to pick the best at run time)")]
    UnknownIsa {
        /// The variable's value.
        value: String,
    },
    /// The instruction set asked for is not available on this CPU.
    #[error(
        "{isa:?} was asked for (SEG3D_CPU_ISA or the options) but this CPU lacks it; unset SEG3D_CPU_ISA or pick a lower one"
    )]
    IsaUnavailable {
        /// The instruction set asked for.
        isa: Isa,
    },
}

/// Result of the kernels.
pub type Result<T> = std::result::Result<T, KernelError>;
