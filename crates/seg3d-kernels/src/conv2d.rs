//! A 2D convolution with its weights packed once, run on NHWC tensors.

use crate::bound::layer_bound;
use crate::call::{ConvCall, Grid, Shape};
use crate::chain::{ChainLayer, RowSource, forward_chain};
use crate::conv1x1;
use crate::error::{KernelError, Result};
use crate::im2col;
use crate::isa::{Isa, Machine};
use crate::packed::{AlignedBuf, PackedMatrix, padded_bias};
use crate::spec::{Algorithm, ConvSpec, Epilogue};
use crate::spec_check::{check_len, checked_product};
use crate::threading::{SharedMut, filled_vec};
use crate::winograd;

/// How to pack a [`PackedConv2d`]: both `None` by default (best available).
#[derive(Debug, Clone, Copy, Default)]
pub struct PackOptions {
    /// The instruction set; `None` reads [`Isa::from_env`].
    pub isa: Option<Isa>,
    /// The algorithm; `None` picks [`Algorithm::auto`].
    pub algorithm: Option<Algorithm>,
}

#[derive(Debug)]
enum Weights {
    /// `[K x C_out]`: `K = C_in` (1x1) or `k*k*C_in` in `(ky, kx, c_in)` order (im2col).
    Matrix(PackedMatrix),
    /// 36 matrices `U_e` `[C_in x C_out]`.
    Winograd(Vec<PackedMatrix>),
}

/// A convolution ready to run: weights packed once for an [`Algorithm`] and an [`Isa`].
///
/// Layouts: weights OIHW `[C_out, C_in, k, k]` (PyTorch's), bias `[C_out]`, input NHWC
/// `[n, h, w, C_in]`, output and residual NHWC `[n, ho, wo, C_out]` with
/// `ho = (h + 2p - k) / s + 1` (likewise `wo`), all dense, row-major, `f32`.
///
/// `out[n, y, x, o] = bias[o] + Σ_{ky, kx, c} in[n, s*y - p + ky, s*x - p + kx, c] *
/// weight[o, c, ky, kx]` (zero outside the input), then the [`Epilogue`]: `+ residual`, ReLU.
#[derive(Debug)]
pub struct PackedConv2d {
    spec: ConvSpec,
    algorithm: Algorithm,
    isa: Isa,
    machine: Machine,
    weights: Weights,
    bias: AlignedBuf,
    /// Per output channel, the error bound's scale per unit of input magnitude.
    abs_weight: Vec<f64>,
    abs_bias: Vec<f64>,
}

impl PackedConv2d {
    /// Packs `weight_oihw` and `bias` with the best algorithm for `spec` and the instruction
    /// set [`Isa::from_env`] picks.
    pub fn new(weight_oihw: &[f32], bias: &[f32], spec: ConvSpec) -> Result<Self> {
        Self::with_options(weight_oihw, bias, spec, PackOptions::default())
    }

    /// Packs with the given options.
    pub fn with_options(weight_oihw: &[f32], bias: &[f32], spec: ConvSpec, options: PackOptions) -> Result<Self> {
        spec.validate()?;
        let isa = match options.isa {
            Some(isa) => isa,
            None => Isa::from_env()?,
        };
        let machine = Machine::new(isa).ok_or(KernelError::IsaUnavailable { isa })?;
        let algorithm = options.algorithm.unwrap_or_else(|| Algorithm::auto(&spec));
        algorithm.check(&spec)?;
        let (cin, cout, k) = (spec.in_channels, spec.out_channels, spec.kernel);
        let expected = checked_product("weight", &[cout, cin, k, k])?;
        check_len("weight", weight_oihw.len(), expected, || format!("OIHW [{cout}, {cin}, {k}, {k}]"))?;
        check_len("bias", bias.len(), cout, || format!("[{cout}]"))?;
        let nr = isa.tile_cols();
        let weights = match algorithm {
            Algorithm::Gemm1x1 => Weights::Matrix(conv1x1::pack(weight_oihw, &spec, nr)),
            Algorithm::Im2col => Weights::Matrix(im2col::pack(weight_oihw, &spec, nr)),
            Algorithm::Winograd4x4 => Weights::Winograd(winograd::pack(weight_oihw, &spec, nr)),
        };
        let abs_weight = match algorithm {
            Algorithm::Winograd4x4 => winograd::abs_weight_scale(weight_oihw, &spec),
            _ => weight_oihw.chunks_exact(cin * k * k).map(|w| w.iter().map(|v| f64::from(*v).abs()).sum()).collect(),
        };
        Ok(PackedConv2d {
            spec,
            algorithm,
            isa,
            machine,
            weights,
            bias: padded_bias(bias, nr),
            abs_weight,
            abs_bias: bias.iter().map(|b| f64::from(*b).abs()).collect(),
        })
    }

    /// The conv's shape.
    pub fn spec(&self) -> ConvSpec {
        self.spec
    }

    /// The algorithm the weights were packed for.
    pub fn algorithm(&self) -> Algorithm {
        self.algorithm
    }

    /// The instruction set the weights were packed for.
    pub fn isa(&self) -> Isa {
        self.isa
    }

    /// Output `[ho, wo]` of an input `[h, w]` (see [`ConvSpec::output_hw`]).
    pub fn output_hw(&self, hw: [usize; 2]) -> Result<[usize; 2]> {
        self.spec.output_hw(hw)
    }

    /// Roundings an output passes (the `n` of its `γ_n`): `k*k*C_in + 2` for the GEMM
    /// algorithms (the sum, bias, residual), `C_in + 14` for Winograd (see the crate docs).
    pub fn roundings(&self) -> usize {
        let s = &self.spec;
        match self.algorithm {
            Algorithm::Winograd4x4 => s.in_channels + winograd::EXTRA_ROUNDINGS,
            _ => s.kernel * s.kernel * s.in_channels + 2,
        }
    }

    /// A bound on `|computed - exact|` of every output, for inputs with `|x| <= max_abs_input`
    /// and residuals with `|r| <= max_abs_residual` (0 without a residual), against the exact
    /// convolution of the same f32 weights and inputs: `γ_n · max_o (W_o x̂ + |b_o| + r̂)` with
    /// `n` = [`PackedConv2d::roundings`] and `W_o = Σ |weight[o]|` for the GEMM algorithms, the
    /// Winograd scale of the crate docs otherwise.
    pub fn error_bound(&self, max_abs_input: f64, max_abs_residual: f64) -> f64 {
        layer_bound(self.roundings(), &self.abs_weight, &self.abs_bias, max_abs_input, max_abs_residual)
    }

    /// Runs a 1x1 conv of stride 1 (packed for [`Algorithm::Gemm1x1`]: a linear layer
    /// `[rows, C_in] -> [rows, C_out]`) on input rows that `fill` makes on the fly, into `out`
    /// (`[rows, C_out]`, row-major), with the bias and `epilogue` fused. `fill(first, buf)`
    /// writes the `buf.len() / C_in` consecutive rows from row `first` on into `buf`; each
    /// block of rows is made by the task that multiplies it, into a scratch of one block, so
    /// the whole input never exists at once (a gather, bilinear sampling or any other row
    /// source fused with the GEMM). The results are those of [`PackedConv2d::forward`] on the
    /// same rows, bit for bit. It is [`crate::forward_chain`] of this one layer.
    pub fn forward_rows(
        &self,
        rows: usize,
        fill: impl Fn(usize, &mut [f32]) + Sync,
        out: &mut [f32],
        epilogue: Epilogue<'_>,
    ) -> Result<()> {
        let cout = self.spec.out_channels;
        let layout = || format!("[{rows}, {cout}]");
        check_output(&[rows, cout], out.len(), &epilogue, layout)?;
        let residual = epilogue.residual.map(|r| {
            move |first: usize, buf: &mut [f32]| buf.copy_from_slice(&r[first * cout..first * cout + buf.len()])
        });
        let layer =
            ChainLayer { conv: self, residual: residual.as_ref().map(|f| f as RowSource<'_>), relu: epilogue.relu };
        forward_chain(&[layer], rows, fill, out, cout, |_, last, out| out.copy_from_slice(last))
    }

    /// The weights of a 1x1 conv of stride 1 packed for [`Algorithm::Gemm1x1`] (a linear layer
    /// on rows), or why this conv is not one.
    pub(crate) fn rows_matrix(&self) -> Result<&PackedMatrix> {
        match &self.weights {
            Weights::Matrix(m) if self.algorithm == Algorithm::Gemm1x1 && self.spec.stride == 1 => Ok(m),
            _ => Err(KernelError::AlgorithmUnsupported {
                algorithm: self.algorithm,
                spec: self.spec,
                reason: "rows made on the fly need a 1x1 conv of stride 1 packed for Gemm1x1",
            }),
        }
    }

    /// Output channel `o` of this linear layer (a 1x1 conv of stride 1 packed for
    /// [`Algorithm::Gemm1x1`]) as a layer of its own: its one output is, bit for bit, channel
    /// `o` of this layer's output on the same rows (the same products and sums, in one column
    /// of a panel). A head that needs one class per row runs that class's layer instead of all.
    pub fn output_channel(&self, o: usize) -> Result<PackedConv2d> {
        let matrix = self.rows_matrix()?;
        if o >= self.spec.out_channels {
            return Err(KernelError::InvalidSpec {
                field: "out_channels",
                value: self.spec.out_channels,
                reason: "must exceed the output channel asked for",
            });
        }
        let spec = ConvSpec { out_channels: 1, ..self.spec };
        let nr = self.isa.tile_cols();
        Ok(PackedConv2d {
            spec,
            algorithm: self.algorithm,
            isa: self.isa,
            machine: self.machine,
            weights: Weights::Matrix(PackedMatrix::pack(matrix.k, 1, nr, |row, _| matrix.at(row, o))),
            bias: padded_bias(&self.bias.as_slice()[o..o + 1], nr),
            abs_weight: vec![self.abs_weight[o]],
            abs_bias: vec![self.abs_bias[o]],
        })
    }

    /// The machine the weights were packed for.
    pub(crate) fn machine(&self) -> Machine {
        self.machine
    }

    /// The bias, padded to whole panels.
    pub(crate) fn padded_bias(&self) -> &AlignedBuf {
        &self.bias
    }

    /// The call of this conv on `input` of `shape`, with `epilogue`.
    fn call<'a>(&'a self, shape: Shape, input: &'a [f32], epilogue: Epilogue<'a>) -> ConvCall<'a> {
        ConvCall {
            machine: self.machine,
            mr: self.isa.tile_rows(),
            spec: &self.spec,
            shape,
            bias: &self.bias,
            input,
            residual: epilogue.residual,
            relu: epilogue.relu,
        }
    }

    /// Runs the conv on NHWC `input` of `[n, h, w]` pixels into NHWC `out`, with the bias and
    /// `epilogue` fused. Every buffer length is checked against the shapes.
    pub fn forward(&self, input: &[f32], dims: [usize; 3], out: &mut [f32], epilogue: Epilogue<'_>) -> Result<()> {
        let len = out.len();
        self.run(input, dims, SharedMut::new(out), len, epilogue)
    }

    /// [`PackedConv2d::forward`] into a new NHWC buffer `[n, ho, wo, C_out]`, returned. The
    /// buffer is not zeroed first (the kernels write every value of it, and nothing reads it
    /// before): a model's activations are tens of megabytes, and zeroing them cost a pass over
    /// the memory on one thread per conv. Same values as `forward`, bit for bit.
    pub fn forward_vec(&self, input: &[f32], [n, h, w]: [usize; 3], epilogue: Epilogue<'_>) -> Result<Vec<f32>> {
        let [ho, wo] = self.spec.output_hw([h, w])?;
        let len = checked_product("output", &[n, ho, wo, self.spec.out_channels])?;
        // SAFETY: `run`, returning `Ok` for an output of `len` values, wrote each of them (every
        // output pixel's `C_out` values, by one tile of one algorithm: see `gemm_over_pixels`
        // and `winograd::forward`).
        unsafe { filled_vec(len, |out| self.run(input, [n, h, w], SharedMut::uninit(out), len, epilogue)) }
    }

    /// `forward` into `out`, `out_len` values writable (and not yet read) at its pointer.
    fn run(
        &self,
        input: &[f32],
        [n, h, w]: [usize; 3],
        out: SharedMut,
        out_len: usize,
        epilogue: Epilogue<'_>,
    ) -> Result<()> {
        let (cin, cout) = (self.spec.in_channels, self.spec.out_channels);
        let expected_in = checked_product("input", &[n, h, w, cin])?;
        check_len("input", input.len(), expected_in, || format!("NHWC [{n}, {h}, {w}, {cin}]"))?;
        let [ho, wo] = self.spec.output_hw([h, w])?;
        let layout = || format!("NHWC [{n}, {ho}, {wo}, {cout}]");
        if check_output(&[n, ho, wo, cout], out_len, &epilogue, layout)? == 0 {
            return Ok(());
        }
        let call = self.call(Shape { input: Grid { h, w }, output: Grid { h: ho, w: wo }, images: n }, input, epilogue);
        match (&self.weights, self.algorithm) {
            (Weights::Matrix(m), Algorithm::Gemm1x1) => conv1x1::forward(&call, m, out),
            (Weights::Matrix(m), _) => im2col::forward(&call, m, out),
            (Weights::Winograd(u), _) => winograd::forward(&call, u, out),
        }
        Ok(())
    }
}

/// Checks the output's and the residual's lengths against `dims` (laid out as `layout` says);
/// returns their common length.
fn check_output(dims: &[usize], out_len: usize, epilogue: &Epilogue<'_>, layout: impl Fn() -> String) -> Result<usize> {
    let expected = checked_product("output", dims)?;
    check_len("output", out_len, expected, &layout)?;
    if let Some(r) = epilogue.residual {
        check_len("residual", r.len(), expected, &layout)?;
    }
    Ok(expected)
}
