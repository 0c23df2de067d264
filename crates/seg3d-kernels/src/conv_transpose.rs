//! Transposed convolution whose kernel equals its stride, without padding (the mask head's
//! 2x2/2 deconv): every input pixel writes its own `k x k` output block, so there is no
//! overlap and it is `k` GEMMs `[pixels x C_in] x [C_in x k*C_out]`, one per kernel row `ky`,
//! each writing the `k` adjacent output pixels `(k*y + ky, k*x .. k*x + k)` of input pixel
//! `(y, x)`: contiguous in NHWC.

use crate::call::Grid;
use crate::error::{KernelError, Result};
use crate::gemm::{BLOCK_ROWS, BlockEpilogue, BlockOp};
use crate::isa::{Isa, Machine};
use crate::packed::{AlignedBuf, PackedMatrix, padded_bias};
use crate::spec::Epilogue;
use crate::spec_check::{check_len, checked_product};
use crate::threading::{Shared, SharedMut, block_size, filled_vec};

/// Shape of a transposed conv with kernel = stride and no padding.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvTransposeSpec {
    /// Input channels `C_in`.
    pub in_channels: usize,
    /// Output channels `C_out`.
    pub out_channels: usize,
    /// Kernel side and stride `k`: the output is `k` times the input along both axes.
    pub kernel: usize,
}

/// A transposed conv with weights packed once. Input NHWC `[n, h, w, C_in]`, output NHWC
/// `[n, k*h, k*w, C_out]`: `out[n, k*y + ky, k*x + kx, o] = bias[o] + Σ_c in[n, y, x, c] *
/// weight[c, o, ky, kx]`, then the [`Epilogue`] (residual, ReLU).
#[derive(Debug)]
pub struct PackedConvTranspose2d {
    spec: ConvTransposeSpec,
    isa: Isa,
    machine: Machine,
    /// One `[C_in x k*C_out]` matrix per kernel row, columns `(kx, o)`.
    rows: Vec<PackedMatrix>,
    bias: AlignedBuf,
    /// Σ_c |weight[c, o, ky, kx]| per output column `(ky, kx, o)`, largest over `ky, kx`, per `o`.
    abs_weight: Vec<f64>,
    abs_bias: Vec<f64>,
}

impl PackedConvTranspose2d {
    /// Packs `weight` (PyTorch's `ConvTranspose2d` layout `[C_in, C_out, k, k]`, "IOHW") and
    /// `bias` (`[C_out]`) for the instruction set [`Isa::from_env`] picks.
    pub fn new(weight_iohw: &[f32], bias: &[f32], spec: ConvTransposeSpec) -> Result<Self> {
        Self::with_isa(weight_iohw, bias, spec, Isa::from_env()?)
    }

    /// As [`PackedConvTranspose2d::new`], for the given instruction set.
    pub fn with_isa(weight_iohw: &[f32], bias: &[f32], spec: ConvTransposeSpec, isa: Isa) -> Result<Self> {
        let machine = Machine::new(isa).ok_or(KernelError::IsaUnavailable { isa })?;
        for (field, value) in
            [("in_channels", spec.in_channels), ("out_channels", spec.out_channels), ("kernel", spec.kernel)]
        {
            if value == 0 {
                return Err(KernelError::InvalidSpec { field, value, reason: "must be at least 1" });
            }
        }
        let (cin, cout, k) = (spec.in_channels, spec.out_channels, spec.kernel);
        let expected = checked_product("weight", &[cin, cout, k, k])?;
        check_len("weight", weight_iohw.len(), expected, || format!("IOHW [{cin}, {cout}, {k}, {k}]"))?;
        check_len("bias", bias.len(), cout, || format!("[{cout}]"))?;
        let nr = isa.tile_cols();
        let at = |c: usize, o: usize, ky: usize, kx: usize| weight_iohw[((c * cout + o) * k + ky) * k + kx];
        let rows = (0..k)
            .map(|ky| PackedMatrix::pack(cin, k * cout, nr, |c, col| at(c, col % cout, ky, col / cout)))
            .collect();
        let tiled: Vec<f32> = (0..k).flat_map(|_| bias.iter().copied()).collect();
        let abs_weight = (0..cout)
            .map(|o| {
                let per_tap = |(ky, kx)| (0..cin).map(|c| f64::from(at(c, o, ky, kx)).abs()).sum::<f64>();
                (0..k).flat_map(|ky| (0..k).map(move |kx| (ky, kx))).map(per_tap).fold(0.0, f64::max)
            })
            .collect();
        Ok(PackedConvTranspose2d {
            spec,
            isa,
            machine,
            rows,
            bias: padded_bias(&tiled, nr),
            abs_weight,
            abs_bias: bias.iter().map(|b| f64::from(*b).abs()).collect(),
        })
    }

    /// The shape.
    pub fn spec(&self) -> ConvTransposeSpec {
        self.spec
    }

    /// The instruction set the weights were packed for.
    pub fn isa(&self) -> Isa {
        self.isa
    }

    /// Output `[k*h, k*w]` of an input `[h, w]`.
    pub fn output_hw(&self, [h, w]: [usize; 2]) -> [usize; 2] {
        [self.spec.kernel * h, self.spec.kernel * w]
    }

    /// A bound on `|computed - exact|` of every output, for inputs with `|x| <= max_abs_input`
    /// and residuals with `|r| <= max_abs_residual`: `γ_{C_in + 2} (Σ_c |w| x̂ + |b| + r̂)` (each
    /// output is a sum of `C_in` products, then the bias and residual, one rounding each).
    pub fn error_bound(&self, max_abs_input: f64, max_abs_residual: f64) -> f64 {
        crate::bound::layer_bound(
            self.spec.in_channels + 2,
            &self.abs_weight,
            &self.abs_bias,
            max_abs_input,
            max_abs_residual,
        )
    }

    /// Runs the transposed conv on NHWC `input` `[n, h, w, C_in]` into NHWC `out`
    /// `[n, k*h, k*w, C_out]`, with the bias and `epilogue` fused.
    pub fn forward(&self, input: &[f32], dims: [usize; 3], out: &mut [f32], epilogue: Epilogue<'_>) -> Result<()> {
        let len = out.len();
        self.run(input, dims, SharedMut::new(out), len, epilogue)
    }

    /// [`PackedConvTranspose2d::forward`] into a new NHWC buffer `[n, k*h, k*w, C_out]`,
    /// returned, not zeroed first (every value is written, none read before): as
    /// [`crate::PackedConv2d::forward_vec`]. Same values as `forward`, bit for bit.
    pub fn forward_vec(&self, input: &[f32], [n, h, w]: [usize; 3], epilogue: Epilogue<'_>) -> Result<Vec<f32>> {
        let k = self.spec.kernel;
        let len = checked_product("output", &[n, k * h, k * w, self.spec.out_channels])?;
        // SAFETY: `run`, returning `Ok` for an output of `len` values, wrote each of them: output
        // pixel `(k*y + ky, k*x + kx)` by the GEMM of kernel row `ky` on input pixel `(y, x)`.
        unsafe { filled_vec(len, |out| self.run(input, [n, h, w], SharedMut::uninit(out), len, epilogue)) }
    }

    /// `forward` into `out`, `out_len` values writable (and not yet read) at its pointer.
    fn run(
        &self,
        input: &[f32],
        [n, h, w]: [usize; 3],
        outp: SharedMut,
        out_len: usize,
        epilogue: Epilogue<'_>,
    ) -> Result<()> {
        let (cin, cout, k) = (self.spec.in_channels, self.spec.out_channels, self.spec.kernel);
        let expected_in = checked_product("input", &[n, h, w, cin])?;
        check_len("input", input.len(), expected_in, || format!("NHWC [{n}, {h}, {w}, {cin}]"))?;
        let [ho, wo] = [k * h, k * w];
        let expected_out = checked_product("output", &[n, ho, wo, cout])?;
        let layout = || format!("NHWC [{n}, {ho}, {wo}, {cout}]");
        check_len("output", out_len, expected_out, layout)?;
        if let Some(r) = epilogue.residual {
            check_len("residual", r.len(), expected_out, layout)?;
        }
        let pixels = n * h * w;
        if pixels == 0 {
            return Ok(());
        }
        let (input_grid, output_grid) = (Grid { h, w }, Grid { h: ho, w: wo });
        let mr = self.isa.tile_rows();
        let block = block_size(pixels, BLOCK_ROWS, mr);
        let inp = Shared::new(input);
        let residual = epilogue.residual.map(Shared::new);
        let relu = epilogue.relu;
        let machine = self.machine;
        let rows = &self.rows;
        let bias = &self.bias;
        use rayon::prelude::*;
        (0..pixels.div_ceil(block)).into_par_iter().for_each_init(
            || (Vec::new(), Vec::new(), Vec::new()),
            |(a_rows, c_rows, r_rows): &mut (Vec<*const f32>, Vec<*mut f32>, Vec<*const f32>), b| {
                let range = b * block..((b + 1) * block).min(pixels);
                a_rows.clear();
                // SAFETY: input pixel `p` holds `cin` values at `p * cin`.
                a_rows.extend(range.clone().map(|p| unsafe { inp.get().add(p * cin) }));
                for (ky, weights) in rows.iter().enumerate() {
                    let at = |p: usize| {
                        let (img, y, x) = input_grid.coords(p);
                        output_grid.index(img, k * y + ky, k * x) * cout
                    };
                    c_rows.clear();
                    r_rows.clear();
                    // SAFETY: output pixels `(k*y + ky, k*x .. k*x + k)` hold `k * cout` values
                    // from `at(p)`; only input pixel `p`'s block writes them.
                    c_rows.extend(range.clone().map(|p| unsafe { outp.get().add(at(p)) }));
                    if let Some(r) = residual {
                        // SAFETY: the residual has the output's shape.
                        r_rows.extend(range.clone().map(|p| unsafe { r.get().add(at(p)) }));
                    }
                    let e = BlockEpilogue { bias, residual: residual.map(|_| r_rows.as_slice()), relu };
                    // SAFETY: input rows hold `cin = weights.k` values, output and residual
                    // rows `k * cout = weights.n`, disjoint; packed for `machine`.
                    machine.run(unsafe { BlockOp::new(weights, a_rows, c_rows, Some(&e)) });
                }
            },
        );
        Ok(())
    }
}
