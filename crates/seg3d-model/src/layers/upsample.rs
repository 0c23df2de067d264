//! 2x bilinear upsampling on the host (PyTorch's `F.interpolate(x, scale_factor=2,
//! mode="bilinear", align_corners=False)`, as PointRend's subdivision calls it), for the CPU
//! backends, whose maps live in host memory anyway: one pass over each map, maps split across
//! rayon's threads.

use rayon::prelude::*;

/// Source index pairs and the weight of the second, per output index along an axis of `n`
/// inputs upsampled to `2n`: PyTorch's `src = (dst + 0.5) / 2 - 0.5`, clamped at 0, the second
/// index clamped to the last input.
fn axis(n: usize) -> Vec<(usize, usize, f32)> {
    (0..2 * n)
        .map(|dst| {
            let src = ((dst as f32 + 0.5) * 0.5 - 0.5).max(0.0);
            let i0 = src as usize;
            let i1 = if i0 + 1 < n { i0 + 1 } else { i0 };
            (i0, i1, src - i0 as f32)
        })
        .collect()
}

/// `maps` row-major `side x side` maps in `values`, each upsampled to `2 side x 2 side`:
/// `out = h0 (w0 x00 + w1 x01) + h1 (w0 x10 + w1 x11)` with PyTorch's weights and order.
pub fn upsample_2x_bilinear(values: &[f32], maps: usize, side: usize) -> Vec<f32> {
    debug_assert_eq!(values.len(), maps * side * side);
    let out_side = 2 * side;
    let taps = axis(side);
    let mut out = vec![0f32; maps * out_side * out_side];
    if side == 0 {
        return out;
    }
    out.par_chunks_mut(out_side * out_side).zip(values.par_chunks(side * side)).for_each(|(dst, src)| {
        for (row, &(y0, y1, ly)) in dst.chunks_exact_mut(out_side).zip(&taps) {
            let (r0, r1) = (&src[y0 * side..(y0 + 1) * side], &src[y1 * side..(y1 + 1) * side]);
            let (h0, h1) = (1.0 - ly, ly);
            for (o, &(x0, x1, lx)) in row.iter_mut().zip(&taps) {
                let (w0, w1) = (1.0 - lx, lx);
                *o = h0 * (w0 * r0[x0] + w1 * r0[x1]) + h1 * (w0 * r1[x0] + w1 * r1[x1]);
            }
        }
    });
    out
}

#[cfg(test)]
mod tests {
    use burn::tensor::Device;
    use burn::tensor::module::interpolate;
    use burn::tensor::ops::{InterpolateMode, InterpolateOptions};

    use super::*;
    use crate::host_device::{floats, to_device};

    /// The weights of PyTorch's formula at the borders and inside: the first and last outputs
    /// copy the edge input, the others mix neighbours 3:1.
    #[test]
    fn weights_are_pytorchs() {
        let out = upsample_2x_bilinear(&[0.0, 4.0, 8.0, 12.0], 1, 2);
        // Rows: [0, 4] and [8, 12]; output row 0 reads row 0 only, row 1 mixes 3:1.
        assert_eq!(&out[..4], &[0.0, 1.0, 3.0, 4.0]);
        assert_eq!(&out[4..8], &[2.0, 3.0, 5.0, 6.0]);
        assert_eq!(&out[12..], &[8.0, 9.0, 11.0, 12.0]);
    }

    /// Against Burn's bilinear interpolate (align_corners false) on flex, for several maps of
    /// odd and even sides: each output is a convex combination of four inputs, computed with at
    /// most 6 roundings either way, so the two differ by at most `2 γ_6 max|x|` of the four.
    #[test]
    fn matches_burns_interpolate_within_rounding() {
        let device = Device::flex();
        for (maps, side) in [(3, 7), (2, 28), (1, 1)] {
            let values: Vec<f32> = (0..maps * side * side).map(|i| ((i * 7919 % 1009) as f32 / 100.0) - 5.0).collect();
            let ours = upsample_2x_bilinear(&values, maps, side);
            let t = to_device(values.clone(), [maps, 1, side, side], &device);
            let options = InterpolateOptions::new(InterpolateMode::Bilinear)
                .with_align_corners(false)
                .with_output_size([2 * side, 2 * side]);
            let burn = floats(interpolate(t, options)).expect("reads back");
            let max_abs = values.iter().fold(0f32, |m, v| m.max(v.abs()));
            let bound = 2.0 * seg3d_kernels::gamma(6) * f64::from(max_abs);
            for (i, (a, b)) in ours.iter().zip(&burn).enumerate() {
                assert!(f64::from((a - b).abs()) <= bound, "{maps} maps of {side}: output {i}: {a} against {b}");
            }
        }
    }
}
