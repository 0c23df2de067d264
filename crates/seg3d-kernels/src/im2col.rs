//! Any conv (here: the 7x7/2 stem, the 3x3/2 convs, PointRend's 2x2/2): per block of output
//! pixels, an im2col tile of rows `(ky, kx, c_in)` (for a fixed `ky` the `kx, c_in` run is
//! contiguous in NHWC, so each row is `k` copies), then the GEMM with the packed weights.

use std::ops::Range;

use crate::call::{ConvCall, Shape};
use crate::packed::{LINE, PackedMatrix, round_up};
use crate::pixel_blocks::gemm_over_pixels;
use crate::scratch::Scratch;
use crate::spec::ConvSpec;
use crate::threading::SharedMut;

/// Packs OIHW weights as the `[k*k*C_in x C_out]` matrix with rows in `(ky, kx, c_in)` order.
pub(crate) fn pack(weight_oihw: &[f32], spec: &ConvSpec, nr: usize) -> PackedMatrix {
    let (k, cin) = (spec.kernel, spec.in_channels);
    PackedMatrix::pack(k * k * cin, spec.out_channels, nr, |row, o| {
        let (ky, kx, c) = (row / (k * cin), (row / cin) % k, row % cin);
        weight_oihw[((o * cin + c) * k + ky) * k + kx]
    })
}

/// Fills `row` (`k*k*C_in` values) with the input values output pixel `(img, y, x)` sees.
fn fill_row(row: &mut [f32], input: &[f32], spec: &ConvSpec, shape: &Shape, (img, y, x): (usize, usize, usize)) {
    let (k, cin, s, p) = (spec.kernel, spec.in_channels, spec.stride, spec.padding);
    let (h, w) = (shape.input.h, shape.input.w);
    // Input columns `x*s - p + kx` for kx in kx_lo..kx_hi are inside 0..w.
    let x0 = x * s;
    let kx_lo = p.saturating_sub(x0).min(k);
    let kx_hi = (w + p).saturating_sub(x0).min(k).max(kx_lo);
    for (ky, seg) in row.chunks_exact_mut(k * cin).enumerate() {
        let iy = (y * s + ky).wrapping_sub(p);
        if iy >= h {
            seg.fill(0.0);
            continue;
        }
        seg[..kx_lo * cin].fill(0.0);
        seg[kx_hi * cin..].fill(0.0);
        if kx_hi > kx_lo {
            let start = shape.input.index(img, iy, x0 + kx_lo - p) * cin;
            let len = (kx_hi - kx_lo) * cin;
            seg[kx_lo * cin..kx_hi * cin].copy_from_slice(&input[start..start + len]);
        }
    }
}

/// Runs the conv into `out` (NHWC, its length checked by the caller), writing every value.
pub(crate) fn forward(call: &ConvCall<'_>, weights: &PackedMatrix, out: SharedMut) {
    let depth = weights.k;
    // Rows start on cache lines.
    let stride = round_up(depth, LINE);
    let a_rows = |tile: &mut Scratch, pixels: Range<usize>, rows: &mut Vec<*const f32>| {
        let values = tile.as_mut_slice();
        for (i, p) in pixels.clone().enumerate() {
            let row = &mut values[i * stride..i * stride + depth];
            fill_row(row, call.input, call.spec, &call.shape, call.shape.output.coords(p));
        }
        let base = tile.as_ptr();
        // SAFETY: row `i` of the tile (`i < block`) starts at `i * stride`.
        rows.extend((0..pixels.len()).map(|i| unsafe { base.add(i * stride) }));
    };
    // SAFETY: the rows point into the task's tile, `depth = weights.k` values each, untouched
    // until the next block of the task; the weights were packed for the call's machine; `out`
    // was checked by the caller.
    unsafe { gemm_over_pixels(call, weights, out, |block| Scratch::take(block * stride), a_rows) }
}
