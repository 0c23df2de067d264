//! 2D max pooling on NHWC tensors, PyTorch's `max_pool2d` (no dilation, `ceil_mode = False`):
//! output pixel `(y, x)` of each channel is the largest input value of the window of rows
//! `s*y - p .. s*y - p + k` and columns likewise, clipped to the input (padding is never a
//! candidate), scanned row by row. A NaN in the window gives NaN, as in PyTorch (a value
//! replaces the running maximum when it is larger or NaN). Every value is one of the inputs,
//! so the result is exact: the same bits as PyTorch's and Burn's pooling on finite inputs.

use std::mem::MaybeUninit;

use rayon::prelude::*;

use crate::error::{KernelError, Result};
use crate::spec_check::{check_len, checked_product};
use crate::threading::filled_vec;

/// The window: `kernel x kernel`, moved by `stride`, the input padded by `padding` on each side.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PoolSpec {
    /// Window side, at least 1.
    pub kernel: usize,
    /// Step between windows, at least 1.
    pub stride: usize,
    /// Padding on each side, at most `kernel / 2` (as PyTorch requires).
    pub padding: usize,
}

impl PoolSpec {
    /// Checks the fields; the output size `[(h + 2p - k) / s + 1, (w + 2p - k) / s + 1]`.
    pub fn output_hw(&self, [h, w]: [usize; 2]) -> Result<[usize; 2]> {
        let invalid = |field, value, reason| Err(KernelError::InvalidPool { field, value, reason });
        if self.kernel == 0 {
            return invalid("kernel", self.kernel, "must be at least 1");
        }
        if self.stride == 0 {
            return invalid("stride", self.stride, "must be at least 1");
        }
        if self.padding > self.kernel / 2 {
            return invalid("padding", self.padding, "must be at most half the kernel");
        }
        let (k, p) = (self.kernel, self.padding);
        if h + 2 * p < k || w + 2 * p < k {
            return Err(KernelError::InputTooSmall { height: h, width: w, kernel: k, padding: p });
        }
        Ok([(h + 2 * p - k) / self.stride + 1, (w + 2 * p - k) / self.stride + 1])
    }
}

/// Max pooling of NHWC `input` (`[n, h, w, c]`, dense, row-major) into a new NHWC buffer
/// `[n, ho, wo, c]`, returned with `[ho, wo]`; output rows on rayon's threads.
pub fn max_pool2d(input: &[f32], [n, h, w, c]: [usize; 4], spec: PoolSpec) -> Result<(Vec<f32>, [usize; 2])> {
    let [ho, wo] = spec.output_hw([h, w])?;
    let expected = checked_product("input", &[n, h, w, c])?;
    check_len("input", input.len(), expected, || format!("NHWC [{n}, {h}, {w}, {c}]"))?;
    let len = checked_product("output", &[n, ho, wo, c])?;
    let (k, s, p) = (spec.kernel, spec.stride, spec.padding);
    // The window's input range along one axis of `size`, clipped.
    let span = |o: usize, size: usize| (o * s).saturating_sub(p)..(o * s + k - p).min(size);
    let pool = |out: &mut [MaybeUninit<f32>]| -> Result<()> {
        if len == 0 {
            return Ok(());
        }
        out.par_chunks_mut(wo * c).enumerate().for_each_init(
            || vec![0.0f32; c],
            |acc, (row, dst)| {
                let (img, oy) = (row / ho, row % ho);
                for ox in 0..wo {
                    acc.fill(f32::NEG_INFINITY);
                    for y in span(oy, h) {
                        for x in span(ox, w) {
                            let at = ((img * h + y) * w + x) * c;
                            for (m, &v) in acc.iter_mut().zip(&input[at..at + c]) {
                                if v > *m || v.is_nan() {
                                    *m = v;
                                }
                            }
                        }
                    }
                    let px: &mut [MaybeUninit<f32>] = &mut dst[ox * c..(ox + 1) * c];
                    for (o, &m) in px.iter_mut().zip(acc.iter()) {
                        o.write(m);
                    }
                }
            },
        );
        Ok(())
    };
    // SAFETY: the chunks cover the `len` values (rows of `wo * c`) and `pool` writes each:
    // every output pixel `ox < wo` of every row, all `c` channels.
    let out = unsafe { filled_vec(len, pool) }?;
    Ok((out, [ho, wo]))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// PyTorch's definition on one channel plane, window by window.
    fn reference(plane: &[f32], [h, w]: [usize; 2], spec: PoolSpec) -> Vec<f32> {
        let [ho, wo] = spec.output_hw([h, w]).unwrap();
        let mut out = Vec::new();
        for oy in 0..ho {
            for ox in 0..wo {
                let mut m = f32::NEG_INFINITY;
                for ky in 0..spec.kernel {
                    for kx in 0..spec.kernel {
                        let (y, x) = (
                            (oy * spec.stride + ky) as isize - spec.padding as isize,
                            (ox * spec.stride + kx) as isize - spec.padding as isize,
                        );
                        if y < 0 || x < 0 || y >= h as isize || x >= w as isize {
                            continue;
                        }
                        let v = plane[y as usize * w + x as usize];
                        if v > m || v.is_nan() {
                            m = v;
                        }
                    }
                }
                out.push(m);
            }
        }
        out
    }

    #[test]
    fn pools_as_the_definition_on_every_channel() {
        let mut state = 12345u32;
        for (spec, [n, h, w, c]) in [
            (PoolSpec { kernel: 3, stride: 2, padding: 1 }, [2, 9, 12, 19]),
            (PoolSpec { kernel: 3, stride: 2, padding: 1 }, [1, 8, 7, 64]),
            (PoolSpec { kernel: 1, stride: 2, padding: 0 }, [1, 7, 6, 5]),
            (PoolSpec { kernel: 2, stride: 2, padding: 1 }, [1, 5, 5, 3]),
            (PoolSpec { kernel: 3, stride: 1, padding: 0 }, [1, 3, 4, 1]),
        ] {
            let input: Vec<f32> = (0..n * h * w * c)
                .map(|_| {
                    state = state.wrapping_mul(1_103_515_245).wrapping_add(12_345);
                    (state >> 8) as f32 / (1 << 24) as f32 - 0.5
                })
                .collect();
            let (out, [ho, wo]) = max_pool2d(&input, [n, h, w, c], spec).unwrap();
            assert_eq!(out.len(), n * ho * wo * c);
            for img in 0..n {
                for ch in 0..c {
                    let plane: Vec<f32> = (0..h * w).map(|i| input[(img * h * w + i) * c + ch]).collect();
                    let want = reference(&plane, [h, w], spec);
                    let got: Vec<f32> = (0..ho * wo).map(|i| out[(img * ho * wo + i) * c + ch]).collect();
                    assert_eq!(got, want, "{spec:?} image {img} channel {ch}");
                }
            }
        }
    }

    #[test]
    fn nan_wins_its_windows_and_infinities_are_values() {
        // One channel, 4x4, 2x2 windows of stride 2: NaN in the first window, -inf alone in the
        // second, +inf in the third.
        let mut input = vec![0.0f32; 16];
        input[5] = f32::NAN;
        input[2..4].copy_from_slice(&[f32::NEG_INFINITY; 2]);
        input[6..8].copy_from_slice(&[f32::NEG_INFINITY; 2]);
        input[8] = f32::INFINITY;
        let (out, hw) = max_pool2d(&input, [1, 4, 4, 1], PoolSpec { kernel: 2, stride: 2, padding: 0 }).unwrap();
        assert_eq!(hw, [2, 2]);
        assert!(out[0].is_nan(), "{out:?}");
        assert_eq!(out[1], f32::NEG_INFINITY);
        assert_eq!(out[2], f32::INFINITY);
        assert_eq!(out[3], 0.0);
    }

    #[test]
    fn bad_specs_and_buffers_are_errors_that_say_what() {
        let spec = PoolSpec { kernel: 3, stride: 2, padding: 1 };
        let err = max_pool2d(&[0.0; 10], [1, 3, 3, 1], spec).unwrap_err();
        assert!(matches!(err, KernelError::BufferLength { buffer: "input", expected: 9, .. }), "{err}");
        assert!(err.to_string().contains("NHWC [1, 3, 3, 1]"), "{err}");
        let err = max_pool2d(&[0.0; 9], [1, 3, 3, 1], PoolSpec { padding: 2, ..spec }).unwrap_err();
        assert!(matches!(err, KernelError::InvalidPool { field: "padding", value: 2, .. }), "{err}");
        let err = max_pool2d(&[0.0; 9], [1, 3, 3, 1], PoolSpec { stride: 0, ..spec }).unwrap_err();
        assert!(err.to_string().contains("PoolSpec.stride = 0"), "{err}");
        let err = max_pool2d(&[], [1, 0, 3, 1], PoolSpec { kernel: 3, stride: 1, padding: 0 }).unwrap_err();
        assert!(matches!(err, KernelError::InputTooSmall { height: 0, .. }), "{err}");
        let (empty, _) = max_pool2d(&[], [0, 3, 3, 4], spec).unwrap();
        assert!(empty.is_empty());
    }
}
