//! Winograd F(4x4, 3x3) for stride-1 3x3 convs (Lavin & Gray 2016, interpolation points
//! 0, ±1, ±2, ∞), on NHWC tensors.
//!
//! Output tile `(ty, tx)` covers output pixels `4ty..4ty+4 x 4tx..4tx+4` and reads the 6x6
//! input patch starting at `(4ty - p, 4tx - p)` (zeros outside the input). Per tile and input
//! channel `c`, `V_c = Bᵀ d_c B`; per output channel `o`, the transformed weights
//! `U_oc = G g_oc Gᵀ` are packed once, as 36 matrices `[C_in x C_out]` (one per element
//! `e = (i, j)` of the 6x6 domain); a block of `T` tiles then runs 36 GEMMs
//! `M_e = V_e [T x C_in] * U_e [C_in x C_out]`, and the output transform `Y = Aᵀ M A`, with
//! bias, residual and ReLU fused, writes the 4x4 outputs. Input and output transforms are
//! vectorised over channels (NHWC makes a pixel's channels contiguous).
//!
//! # Error bound
//!
//! `u = 2⁻²⁴` (f32 unit roundoff), `γ_n = n u / (1 - n u)`, `|·|` element-wise absolute
//! values. Every linear combination below is evaluated as a tree in which each input reaches
//! each output along exactly one path, whose coefficients multiply to the matrix entry, and
//! every operation (add, or fused multiply-add with an exact power-of-two or small-integer
//! constant) rounds once; a value that passes `D` roundings is `x (1 + θ)`, `|θ| ≤ γ_D`
//! (Higham, *Accuracy and Stability of Numerical Algorithms*, Lemma 3.1). Depths:
//! - weight transform: `G g Gᵀ` in f64, rounded to f32 once: within `γ_2` relative of
//!   `|G||g||Gᵀ|` (the f64 error, about 1e-15, is far inside the second `u`);
//! - input transform: each 1D pass (`bt_1d`) has depth 2, the 2D transform 4;
//! - the GEMM: a sum of `C_in` products, `C_in` roundings (FMA, in any chunking);
//! - output transform: each 1D pass (`at_1d`) has depth 3, the 2D transform 6;
//! - bias and residual: one rounding each.
//!
//! Composing them (`(1 + γ_a)(1 + γ_b) ≤ 1 + γ_{a+b}`), each output `ŷ` of the conv
//! `y = Σ_c conv(g_c, d_c) + b + r` satisfies
//!
//! ```text
//! |ŷ - y| ≤ γ_{C_in + 14} · ( S_W + |b| + |r| ),
//! S_W = [ |Aᵀ| ( Σ_c (|G| |g_c| |Gᵀ|) ⊙ (|Bᵀ| |d_c| |B|) ) |A| ]  at the output's place in its tile.
//! ```
//!
//! (ReLU is 1-Lipschitz and adds nothing.) With every `|d| ≤ x̂`, `(|Bᵀ||d||B|)_ij ≤ x̂ β_i β_j`
//! with `β = (10, 10, 10, 6, 6, 10)` the row sums of `|Bᵀ|`; with every `|g| ≤ ĝ`, the a-priori
//! form is `S_W ≤ C_in ĝ x̂ α_p α_q` for output `(p, q)` of the tile,
//! `α = (16, 17, 24, 48)` (`α_p = Σ_i |Aᵀ_pi| ‖G_i‖₁ β_i`). Direct convolution has
//! `|ŷ - y| ≤ γ_{9 C_in + 2} (Σ |g||d| + |b| + |r|)`, `Σ |g||d| ≤ 9 C_in ĝ x̂`: the Winograd bound
//! has a 9x smaller `γ` but a scale up to `48² / 9 = 256` times larger (16²/9 ≈ 28 at a tile's
//! first pixel), so worst-case it is about 28 times the direct one at a tile's last pixel and
//! 3 times at its first. [`crate::PackedConv2d::error_bound`] evaluates it for the packed
//! weights (per output channel, with `β` for `|Bᵀ||d||B|`), which the lead's parity tolerances
//! can use layer by layer; the tests check the exact per-output form against an f64 reference.
//! F(6x6, 3x3) needs the points ±1/2 as well; its `Aᵀ` has entries up to 32 (8 here) and its
//! bound grows accordingly, so it is not used.

// Index loops over the 6x6 and 4x4 matrices read as the formulas in the header.
#![allow(clippy::needless_range_loop)]

use pulp::Simd;

use crate::call::{ConvCall, Grid};
use crate::gemm::BlockOp;
use crate::isa::KernelOp;
use crate::microkernel::{Kernel, load, store};
use crate::packed::{AlignedBuf, LINE, PackedMatrix, round_up};
use crate::scratch::Scratch;
use crate::spec::ConvSpec;
use crate::threading::{Shared, SharedMut};

/// Output tile side.
pub(crate) const M: usize = 4;
/// Input tile side: `M + 3 - 1`.
pub(crate) const T: usize = 6;
/// Elements of the transformed domain.
pub(crate) const E: usize = T * T;

/// `Bᵀ` (6x6): `V = Bᵀ d B`.
pub(crate) const BT: [[f64; T]; T] = [
    [4.0, 0.0, -5.0, 0.0, 1.0, 0.0],
    [0.0, -4.0, -4.0, 1.0, 1.0, 0.0],
    [0.0, 4.0, -4.0, -1.0, 1.0, 0.0],
    [0.0, -2.0, -1.0, 2.0, 1.0, 0.0],
    [0.0, 2.0, -1.0, -2.0, 1.0, 0.0],
    [0.0, 4.0, 0.0, -5.0, 0.0, 1.0],
];

/// `G` (6x3): `U = G g Gᵀ`.
pub(crate) const G: [[f64; 3]; T] = [
    [1.0 / 4.0, 0.0, 0.0],
    [-1.0 / 6.0, -1.0 / 6.0, -1.0 / 6.0],
    [-1.0 / 6.0, 1.0 / 6.0, -1.0 / 6.0],
    [1.0 / 24.0, 1.0 / 12.0, 1.0 / 6.0],
    [1.0 / 24.0, -1.0 / 12.0, 1.0 / 6.0],
    [0.0, 0.0, 1.0],
];

/// `Aᵀ` (4x6): `Y = Aᵀ M A`.
pub(crate) const AT: [[f64; T]; M] = [
    [1.0, 1.0, 1.0, 1.0, 1.0, 0.0],
    [0.0, 1.0, -1.0, 2.0, -2.0, 0.0],
    [0.0, 1.0, 1.0, 4.0, 4.0, 0.0],
    [0.0, 1.0, -1.0, 8.0, -8.0, 1.0],
];

/// Roundings on the way to an output beyond the `C_in` of the GEMM (see the module header):
/// 2 (weights) + 4 (input transform) + 6 (output transform) + 2 (bias, residual).
pub(crate) const EXTRA_ROUNDINGS: usize = 14;

/// `G g Gᵀ` (6x6) of one 3x3 kernel `g`, in f64.
pub(crate) fn transform_kernel(g: &[[f64; 3]; 3]) -> [[f64; T]; T] {
    let mut gg = [[0.0; 3]; T];
    for (i, row) in gg.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = (0..3).map(|r| G[i][r] * g[r][c]).sum();
        }
    }
    let mut u = [[0.0; T]; T];
    for (i, row) in u.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..3).map(|c| gg[i][c] * G[j][c]).sum();
        }
    }
    u
}

/// The 36 packed `[C_in x C_out]` matrices `U_e`, from OIHW 3x3 weights (on rayon's threads:
/// at load, this is most of the time a full-size model takes to get ready).
pub(crate) fn pack(weight_oihw: &[f32], spec: &ConvSpec, nr: usize) -> Vec<PackedMatrix> {
    use rayon::prelude::*;

    let (cin, cout) = (spec.in_channels, spec.out_channels);
    // u[(o * E + e) * cin + c]: per output channel, its 36 rows of transformed taps, so that
    // packing reads each (o, e) row in order.
    let mut u = vec![0.0f32; cout * E * cin];
    u.par_chunks_mut(E * cin).zip(weight_oihw.par_chunks(9 * cin)).for_each(|(u, filters)| {
        for (c, w) in filters.chunks_exact(9).enumerate() {
            let g = [0, 1, 2].map(|r| [0, 1, 2].map(|s| f64::from(w[3 * r + s])));
            let t = transform_kernel(&g);
            for e in 0..E {
                u[e * cin + c] = t[e / T][e % T] as f32;
            }
        }
    });
    (0..E).into_par_iter().map(|e| PackedMatrix::pack(cin, cout, nr, |c, o| u[(o * E + e) * cin + c])).collect()
}

/// Per output channel, the largest over the tile's 16 outputs of
/// `Σ_c Σ_ij |Aᵀ_pi| |Aᵀ_qj| β_i β_j (|G||g_oc||Gᵀ|)_ij`: the error bound's scale per unit of
/// input magnitude (module header). `|G| g |Gᵀ|` is linear in `g`, so the sum over `c` is the
/// transform of `Σ_c |g_oc|`: one transform per output channel.
pub(crate) fn abs_weight_scale(weight_oihw: &[f32], spec: &ConvSpec) -> Vec<f64> {
    use rayon::prelude::*;

    let beta: [f64; T] = BT.map(|row| row.iter().map(|v| v.abs()).sum());
    weight_oihw
        .par_chunks(spec.in_channels * 9)
        .map(|filters| {
            let mut g = [[0.0f64; 3]; 3];
            for w in filters.chunks_exact(9) {
                for (t, v) in w.iter().enumerate() {
                    g[t / 3][t % 3] += f64::from(v.abs());
                }
            }
            let abs_g = abs_transform_kernel(&g);
            let mut worst = 0.0f64;
            for p in 0..M {
                for q in 0..M {
                    let mut s = 0.0;
                    for i in 0..T {
                        for j in 0..T {
                            s += AT[p][i].abs() * AT[q][j].abs() * beta[i] * beta[j] * abs_g[i][j];
                        }
                    }
                    worst = worst.max(s);
                }
            }
            worst
        })
        .collect()
}

/// `|G| g |Gᵀ|` for a non-negative `g`.
fn abs_transform_kernel(g: &[[f64; 3]; 3]) -> [[f64; T]; T] {
    let mut u = [[0.0; T]; T];
    for (i, row) in u.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..3)
                .flat_map(|r| (0..3).map(move |s| (r, s)))
                .map(|(r, s)| G[i][r].abs() * g[r][s] * G[j][s].abs())
                .sum();
        }
    }
    u
}

/// `Bᵀ x` for one column `x` of six vectors; depth 2 (module header).
#[inline(always)]
fn bt_1d<S: Simd>(simd: S, d: [S::f32s; T]) -> [S::f32s; T] {
    let c = |v: f32| simd.splat_f32s(v);
    let t1 = simd.mul_add_e_f32s(c(-4.0), d[2], d[4]);
    let t2 = simd.mul_add_e_f32s(c(-4.0), d[1], d[3]);
    let t3 = simd.sub_f32s(d[4], d[2]);
    let t4 = simd.sub_f32s(d[3], d[1]);
    [
        simd.mul_add_e_f32s(c(4.0), d[0], simd.mul_add_e_f32s(c(-5.0), d[2], d[4])),
        simd.add_f32s(t1, t2),
        simd.sub_f32s(t1, t2),
        simd.mul_add_e_f32s(c(2.0), t4, t3),
        simd.mul_add_e_f32s(c(-2.0), t4, t3),
        simd.mul_add_e_f32s(c(4.0), d[1], simd.mul_add_e_f32s(c(-5.0), d[3], d[5])),
    ]
}

/// `Aᵀ m` for one column `m` of six vectors; depth 3 (module header).
#[inline(always)]
fn at_1d<S: Simd>(simd: S, m: [S::f32s; T]) -> [S::f32s; M] {
    let c = |v: f32| simd.splat_f32s(v);
    let s1 = simd.add_f32s(m[1], m[2]);
    let s2 = simd.sub_f32s(m[1], m[2]);
    let s3 = simd.add_f32s(m[3], m[4]);
    let s4 = simd.sub_f32s(m[3], m[4]);
    [
        simd.add_f32s(simd.add_f32s(m[0], s1), s3),
        simd.mul_add_e_f32s(c(2.0), s4, s2),
        simd.mul_add_e_f32s(c(4.0), s3, s1),
        simd.add_f32s(simd.mul_add_e_f32s(c(8.0), s4, s2), m[5]),
    ]
}

/// `V = Bᵀ d B` of one tile for every channel: `taps[a * 6 + b]` points at the input pixel
/// (or a zero row) of patch position `(a, b)`; element `e` goes to `v + e * plane`.
///
/// # Safety
/// Every tap is readable at `0..cin`; `v + e * plane` is writable at
/// `0..round_up(cin, lanes)` for every `e < 36`.
#[inline(always)]
unsafe fn input_tile<S: Kernel>(simd: S, taps: &[*const f32; E], cin: usize, v: *mut f32, plane: usize) {
    let l = S::F32_LANES;
    let zero = simd.splat_f32s(0.0);
    let mut c0 = 0;
    while c0 < cin {
        let n = l.min(cin - c0);
        // Rows: t[a] = Bᵀ applied along the patch row a.
        let mut t = [[zero; T]; T];
        for (a, row) in t.iter_mut().enumerate() {
            // SAFETY: taps are readable at `c0..c0 + n`.
            let d = core::array::from_fn(|b| unsafe { load(simd, taps[a * T + b].add(c0), n) });
            *row = bt_1d(simd, d);
        }
        // Columns: V[i][j] = (Bᵀ applied along column j of t)[i].
        for j in 0..T {
            let col = bt_1d(simd, core::array::from_fn(|a| t[a][j]));
            for (i, value) in col.into_iter().enumerate() {
                // SAFETY: the planes hold whole vectors up to `round_up(cin, lanes)`.
                unsafe { store(simd, v.add((i * T + j) * plane + c0), l, value) };
            }
        }
        c0 += l;
    }
}

/// Where the output transform of one tile writes: output (and residual) pixel pointers of its
/// 16 outputs, null for those outside the output.
struct TileOutputs {
    out: [*mut f32; M * M],
    residual: [*const f32; M * M],
}

/// `Y = Aᵀ M A` of one tile, plus bias and residual, ReLU, stored at its output pixels.
///
/// # Safety
/// `m + e * plane` is readable at `0..round_up(cout, lanes)` for every `e < 36`; `bias` too;
/// every non-null output pointer is writable, and residual pointer readable, at `0..cout`.
#[inline(always)]
unsafe fn output_tile<S: Kernel>(
    simd: S,
    m: *const f32,
    plane: usize,
    cout: usize,
    bias: *const f32,
    to: &TileOutputs,
    relu: bool,
) {
    let l = S::F32_LANES;
    let zero = simd.splat_f32s(0.0);
    let mut c0 = 0;
    while c0 < cout {
        let n = l.min(cout - c0);
        // Rows: s[a] = Aᵀ applied along row a of M.
        let mut s = [[zero; M]; T];
        for (a, row) in s.iter_mut().enumerate() {
            // SAFETY: planes hold whole vectors up to `round_up(cout, lanes)`.
            let mv = core::array::from_fn(|b| unsafe { load(simd, m.add((a * T + b) * plane + c0), l) });
            *row = at_1d(simd, mv);
        }
        // SAFETY: the bias is padded to whole vectors.
        let b = unsafe { load(simd, bias.add(c0), l) };
        for q in 0..M {
            let col = at_1d(simd, core::array::from_fn(|a| s[a][q]));
            for (p, value) in col.into_iter().enumerate() {
                let dst = to.out[p * M + q];
                if dst.is_null() {
                    continue;
                }
                let mut y = simd.add_f32s(value, b);
                let r = to.residual[p * M + q];
                if !r.is_null() {
                    // SAFETY: residual pixels are readable at `0..cout`.
                    y = simd.add_f32s(y, unsafe { load(simd, r.add(c0), n) });
                }
                if relu {
                    y = simd.max_f32s(y, zero);
                }
                // SAFETY: output pixels are writable at `0..cout`, and only this tile writes them.
                unsafe { store(simd, dst.add(c0), n, y) };
            }
        }
        c0 += l;
    }
}

/// Scratch budget of a block: its transformed inputs `V` and GEMM outputs `M`
/// (`36 * tiles * (C_in + C_out)` values) take at most this many bytes, about the L3 of a small
/// server part: 113 tiles at 256 channels, 56 at 512.
const BLOCK_BYTES: usize = 8 << 20;

/// Tiles per task of the transform phases.
const TRANSFORM_TILES: usize = 8;

/// Everything the phases of a block share.
struct Conv<'a> {
    weights: &'a [PackedMatrix],
    bias: &'a AlignedBuf,
    spec: &'a ConvSpec,
    input: Grid,
    output: Grid,
    tiles: Grid,
    inp: Shared,
    out: SharedMut,
    residual: Option<Shared>,
    relu: bool,
    /// Row strides of `V` and `M`; plane strides are `block` rows.
    ldv: usize,
    ldm: usize,
    block: usize,
    /// The block's scratch: `V` (36 planes), `M` (36 planes) and a zero row.
    v: SharedMut,
    m: SharedMut,
    zeros: Shared,
}

/// Phase 1: `V` of tiles `first..first + count` of the block starting at tile `base`.
struct InputPhase<'a> {
    conv: &'a Conv<'a>,
    base: usize,
    first: usize,
    count: usize,
}

impl KernelOp for InputPhase<'_> {
    type Output = ();

    #[inline(always)]
    fn run<K: Kernel>(self, simd: K) {
        let InputPhase { conv, base, first, count } = self;
        let (cin, pad) = (conv.spec.in_channels, conv.spec.padding);
        let plane = conv.block * conv.ldv;
        for t in first..first + count {
            let (img, ty, tx) = conv.tiles.coords(base + t);
            let taps: [*const f32; E] = core::array::from_fn(|k| {
                let (y, x) = ((M * ty + k / T).wrapping_sub(pad), (M * tx + k % T).wrapping_sub(pad));
                if y < conv.input.h && x < conv.input.w {
                    // SAFETY: `(y, x)` is inside the input.
                    unsafe { conv.inp.get().add(conv.input.index(img, y, x) * cin) }
                } else {
                    conv.zeros.get()
                }
            });
            // SAFETY: taps hold `cin` values (the zero row `ldv`); row `t` of every `V` plane
            // holds `ldv >= round_up(cin, lanes)` values and only this task writes it.
            unsafe { input_tile(simd, &taps, cin, conv.v.get().add(t * conv.ldv), plane) };
        }
    }
}

/// Phase 2: `M_e = V_e U_e` for rows `first..first + count` of plane `e`.
struct GemmPhase<'a> {
    conv: &'a Conv<'a>,
    e: usize,
    first: usize,
    count: usize,
}

impl KernelOp for GemmPhase<'_> {
    type Output = ();

    #[inline(always)]
    fn run<K: Kernel>(self, simd: K) {
        let GemmPhase { conv, e, first, count } = self;
        let (v, m) = (conv.v.get(), conv.m.get());
        let rows = first..first + count;
        // SAFETY: row `t < block` of plane `e` is inside `V` and `M`.
        let a: Vec<*const f32> =
            rows.clone().map(|t| unsafe { v.add((e * conv.block + t) * conv.ldv) as *const f32 }).collect();
        let c: Vec<*mut f32> = rows.map(|t| unsafe { m.add((e * conv.block + t) * conv.ldm) }).collect();
        // SAFETY: `V` rows hold `cin = U_e.k` values, `M` rows `ldm >= U_e.n`; only this task
        // writes these rows of plane `e`; `U_e` was packed for this instruction set.
        unsafe { BlockOp::new(&conv.weights[e], &a, &c, None) }.run(simd);
    }
}

/// Phase 3: outputs of tiles `first..first + count` of the block starting at tile `base`.
struct OutputPhase<'a> {
    conv: &'a Conv<'a>,
    base: usize,
    first: usize,
    count: usize,
}

impl KernelOp for OutputPhase<'_> {
    type Output = ();

    #[inline(always)]
    fn run<K: Kernel>(self, simd: K) {
        let OutputPhase { conv, base, first, count } = self;
        let cout = conv.spec.out_channels;
        let plane = conv.block * conv.ldm;
        for t in first..first + count {
            let (img, ty, tx) = conv.tiles.coords(base + t);
            let mut to = TileOutputs { out: [core::ptr::null_mut(); M * M], residual: [core::ptr::null(); M * M] };
            for k in 0..M * M {
                let (y, x) = (M * ty + k / M, M * tx + k % M);
                if y < conv.output.h && x < conv.output.w {
                    let at = conv.output.index(img, y, x) * cout;
                    // SAFETY: `(y, x)` is inside the output; tiles do not overlap, so no other
                    // task writes this pixel.
                    to.out[k] = unsafe { conv.out.get().add(at) };
                    if let Some(r) = conv.residual {
                        // SAFETY: the residual has the output's shape.
                        to.residual[k] = unsafe { r.get().add(at) };
                    }
                }
            }
            // SAFETY: row `t` of every `M` plane holds `ldm >= round_up(cout, lanes)` values;
            // the bias is padded as far; the pointers are as `output_tile` needs.
            unsafe {
                output_tile(simd, conv.m.get().add(t * conv.ldm), plane, cout, conv.bias.as_ptr(), &to, conv.relu)
            };
        }
    }
}

/// Runs the conv, block of tiles after block; within a block each phase runs on rayon's
/// threads: input transforms by tiles, then the 36 GEMMs (each `U_e` read once per block),
/// then output transforms by tiles. The caller has checked every buffer length against the
/// shapes and `spec`, and `spec` is 3x3 stride 1. Every output value is written (each pixel by
/// the output transform of its tile), none read, so `out` may start uninitialised.
pub(crate) fn forward(call: &ConvCall<'_>, weights: &[PackedMatrix], out: SharedMut) {
    use rayon::prelude::*;

    let ConvCall { machine, mr, spec, shape, bias, input: inp, residual, relu } = *call;
    let (input, output) = (shape.input, shape.output);
    let tiles = Grid { h: output.h.div_ceil(M), w: output.w.div_ceil(M) };
    let total = shape.images * tiles.h * tiles.w;
    let ldv = round_up(spec.in_channels, LINE);
    let ldm = round_up(weights[0].padded_cols(), LINE);
    let per_tile = E * (ldv + ldm) * std::mem::size_of::<f32>();
    let block = round_up((BLOCK_BYTES / per_tile).max(1), mr).min(round_up(total, mr));
    let mut v = Scratch::take(E * block * ldv);
    let mut m = Scratch::take(E * block * ldm);
    let zeros = AlignedBuf::zeroed(ldv);
    let conv = Conv {
        weights,
        bias,
        spec,
        input,
        output,
        tiles,
        inp: Shared::new(inp),
        out,
        residual: residual.map(Shared::new),
        relu,
        ldv,
        ldm,
        block,
        v: SharedMut::new(v.as_mut_slice()),
        m: SharedMut::new(m.as_mut_slice()),
        zeros: Shared::new(zeros.as_slice()),
    };
    let threads = rayon::current_num_threads();
    for base in (0..total).step_by(block) {
        let count = block.min(total - base);
        let chunks = |n: usize, per: usize| (0..n.div_ceil(per)).map(move |i| (i * per, per.min(n - i * per)));
        let transform_chunks: Vec<(usize, usize)> = chunks(count, TRANSFORM_TILES).collect();
        transform_chunks
            .par_iter()
            .for_each(|&(first, count)| machine.run(InputPhase { conv: &conv, base, first, count }));
        // Enough GEMM tasks for four per thread: the 36 planes, split by rows if need be.
        let splits = (4 * threads).div_ceil(E).min(count.div_ceil(mr)).max(1);
        let rows_per = round_up(count.div_ceil(splits), mr);
        let gemms: Vec<(usize, usize, usize)> =
            (0..E).flat_map(|e| chunks(count, rows_per).map(move |(first, n)| (e, first, n))).collect();
        gemms.par_iter().for_each(|&(e, first, count)| machine.run(GemmPhase { conv: &conv, e, first, count }));
        transform_chunks
            .par_iter()
            .for_each(|&(first, count)| machine.run(OutputPhase { conv: &conv, base, first, count }));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `Aᵀ [(G g Gᵀ) ⊙ (Bᵀ d B)] A` equals the 3x3 correlation of `d` with `g` (exactly, up to
    /// f64 rounding of values of order 1e2: 1e-12).
    #[test]
    fn the_matrices_compute_a_4x4_correlation() {
        let g = [[0.3, -1.2, 0.7], [2.0, 0.1, -0.4], [-0.9, 0.5, 1.1]];
        let d: [[f64; T]; T] = core::array::from_fn(|a| core::array::from_fn(|b| ((a * 7 + b * 3) % 5) as f64 - 1.7));
        let u = transform_kernel(&g);
        let mut v = [[0.0; T]; T];
        for (i, row) in v.iter_mut().enumerate() {
            for (j, x) in row.iter_mut().enumerate() {
                *x = (0..T).flat_map(|a| (0..T).map(move |b| (a, b))).map(|(a, b)| BT[i][a] * d[a][b] * BT[j][b]).sum();
            }
        }
        for p in 0..M {
            for q in 0..M {
                let y: f64 = (0..T)
                    .flat_map(|i| (0..T).map(move |j| (i, j)))
                    .map(|(i, j)| AT[p][i] * u[i][j] * v[i][j] * AT[q][j])
                    .sum();
                let direct: f64 =
                    (0..3).flat_map(|r| (0..3).map(move |s| (r, s))).map(|(r, s)| g[r][s] * d[p + r][q + s]).sum();
                assert!((y - direct).abs() < 1e-12, "({p}, {q}): {y} vs {direct}");
            }
        }
    }

    /// The a-priori factors the module header states, from the matrices.
    #[test]
    fn header_amplification_factors_follow_from_the_matrices() {
        let beta: [f64; T] = BT.map(|row| row.iter().map(|v| v.abs()).sum());
        assert_eq!(beta, [10.0, 10.0, 10.0, 6.0, 6.0, 10.0]);
        let g_norm: [f64; T] = G.map(|row| row.iter().map(|v| v.abs()).sum());
        let alpha: [f64; M] = AT.map(|row| (0..T).map(|i| row[i].abs() * g_norm[i] * beta[i]).sum());
        for (got, want) in alpha.iter().zip([16.0, 17.0, 24.0, 48.0]) {
            assert!((got - want).abs() < 1e-12, "{alpha:?}");
        }
    }
}
