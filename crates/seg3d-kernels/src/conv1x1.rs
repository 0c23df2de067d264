//! 1x1 convs without padding as one GEMM `[pixels x C_in] x [C_in x C_out]`, read in place:
//! output pixel `(n, y, x)` reads input pixel `(n, s*y, s*x)`, so stride 2 is a strided view of
//! the input and nothing is copied.

use std::ops::Range;

use crate::call::ConvCall;
use crate::packed::PackedMatrix;
use crate::pixel_blocks::gemm_over_pixels;
use crate::spec::ConvSpec;
use crate::threading::{Shared, SharedMut};

/// Packs OIHW 1x1 weights as the `[C_in x C_out]` matrix.
pub(crate) fn pack(weight_oihw: &[f32], spec: &ConvSpec, nr: usize) -> PackedMatrix {
    PackedMatrix::pack(spec.in_channels, spec.out_channels, nr, |c, o| weight_oihw[o * spec.in_channels + c])
}

/// Runs the conv into `out` (NHWC, its length checked by the caller), writing every value.
pub(crate) fn forward(call: &ConvCall<'_>, weights: &PackedMatrix, out: SharedMut) {
    let (shape, cin, s) = (call.shape, call.spec.in_channels, call.spec.stride);
    let inp = Shared::new(call.input);
    let a_rows = |_: &mut (), pixels: Range<usize>, rows: &mut Vec<*const f32>| {
        rows.extend(pixels.map(|p| {
            let (img, y, x) = shape.output.coords(p);
            // SAFETY: `(s*y, s*x)` is inside the input, since the output size is
            // `(h - 1) / s + 1`; its `cin` values are readable.
            unsafe { inp.get().add(shape.input.index(img, s * y, s * x) * cin) }
        }))
    };
    // SAFETY: the rows point at input pixels of `cin = weights.k` values, which live as long as
    // `call`; the weights were packed for the call's machine; `out` was checked by the caller.
    unsafe { gemm_over_pixels(call, weights, out, |_| (), a_rows) }
}
