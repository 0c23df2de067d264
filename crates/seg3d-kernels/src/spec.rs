//! What a convolution is: its shape, the algorithm that runs it, and the fused epilogue.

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
