//! What a convolution is: its shape, the algorithm that runs it, and the fused epilogue.

use crate::error::{KernelError, Result};

/// Shape and placement of a square 2D convolution (dilation 1, groups 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvSpec {
    /// Input channels `C_in`.
    pub in_channels: usize,
    /// Output channels `C_out`.
    pub out_channels: usize,
    /// Kernel side `k` (the kernel is `k x k`).
    pub kernel: usize,
    /// Stride `s`, the same along both axes.
    pub stride: usize,
    /// Zero padding `p` on every side.
    pub padding: usize,
}

impl ConvSpec {
    /// A `k`x`k` conv with "same" padding (`k / 2`), as the detectors' convs are.
    pub fn same(in_channels: usize, out_channels: usize, kernel: usize, stride: usize) -> Self {
        ConvSpec { in_channels, out_channels, kernel, stride, padding: kernel / 2 }
    }

    /// `[C_out, C_in, k, k]`: the shape of the OIHW weights (PyTorch's layout).
    pub fn weight_shape(&self) -> [usize; 4] {
        [self.out_channels, self.in_channels, self.kernel, self.kernel]
    }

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

    /// Multiply-adds of one output pixel: `k * k * C_in * C_out`.
    pub fn macs_per_pixel(&self) -> usize {
        self.kernel * self.kernel * self.in_channels * self.out_channels
    }
}

/// How a [`crate::PackedConv2d`] computes its convolution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Algorithm {
    /// A 1x1 conv without padding: one GEMM `[pixels x C_in] x [C_in x C_out]` read straight
    /// from the input (stride `s` picks every `s`-th pixel of every `s`-th row), no copies.
    Gemm1x1,
    /// Winograd F(4x4, 3x3): 3x3, stride 1, any padding (error bound: crate docs).
    Winograd4x4,
    /// Any spec: a tile of im2col rows (order `ky, kx, c_in`) per block of output pixels, then
    /// the GEMM with the packed weights.
    Im2col,
}

impl Algorithm {
    /// The fastest algorithm for `spec`: [`Algorithm::Gemm1x1`] for 1x1 without padding,
    /// [`Algorithm::Winograd4x4`] for 3x3 stride 1, [`Algorithm::Im2col`] otherwise.
    pub fn auto(spec: &ConvSpec) -> Algorithm {
        if spec.kernel == 1 && spec.padding == 0 {
            Algorithm::Gemm1x1
        } else if spec.kernel == 3 && spec.stride == 1 {
            Algorithm::Winograd4x4
        } else {
            Algorithm::Im2col
        }
    }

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

/// What the kernel does to each output value after the convolution sum, in this order:
/// `y = conv(x) + bias`, then `y += residual` (if given), then `y = max(y, 0)` (if `relu`).
/// This is the order of a ResNet block's last conv: conv + bias + shortcut, then ReLU.
#[derive(Debug, Clone, Copy, Default)]
pub struct Epilogue<'a> {
    /// A tensor of the output's shape and layout (NHWC) added before the ReLU.
    pub residual: Option<&'a [f32]>,
    /// Clamp negative values to zero, last.
    pub relu: bool,
}

impl<'a> Epilogue<'a> {
    /// Bias only.
    pub fn bias() -> Self {
        Epilogue { residual: None, relu: false }
    }

    /// Bias, then ReLU.
    pub fn relu() -> Self {
        Epilogue { residual: None, relu: true }
    }

    /// Bias, then `residual`, then ReLU: the end of a residual block.
    pub fn residual_relu(residual: &'a [f32]) -> Self {
        Epilogue { residual: Some(residual), relu: true }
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
