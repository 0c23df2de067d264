//! Pillow's `Image.resize(..., BILINEAR)` on 8-bit images, bit for bit: the separable
//! triangle filter of `libImaging/Resample.c` with its support widened when downscaling
//! (antialiasing), 22-bit fixed-point coefficients, horizontal pass first, each pass rounded
//! to 8 bits. detectron2's `ResizeTransform` resizes uint8 images this way.

const PRECISION_BITS: u32 = 32 - 8 - 2;

struct Coeffs {
    /// First input index of each output.
    start: Vec<usize>,
    /// Fixed-point weights of each output (its own length).
    weights: Vec<Vec<i64>>,
}

fn precompute(in_size: usize, out_size: usize) -> Coeffs {
    let scale = in_size as f64 / out_size as f64;
    let filterscale = scale.max(1.0);
    let support = filterscale; // the bilinear filter has support 1
    let ss = 1.0 / filterscale;
    let mut start = Vec::with_capacity(out_size);
    let mut weights = Vec::with_capacity(out_size);
    for xx in 0..out_size {
        let center = (xx as f64 + 0.5) * scale;
        let xmin = ((center - support + 0.5) as i64).max(0) as usize;
        let xmax = ((center + support + 0.5) as i64).min(in_size as i64) as usize;
        let count = xmax.saturating_sub(xmin);
        let mut k: Vec<f64> = (0..count)
            .map(|x| {
                let t = ((x + xmin) as f64 - center + 0.5) * ss;
                let t = t.abs();
                if t < 1.0 { 1.0 - t } else { 0.0 }
            })
            .collect();
        let ww: f64 = k.iter().sum();
        if ww != 0.0 {
            k.iter_mut().for_each(|v| *v /= ww);
        }
        let fixed = k
            .iter()
            .map(|&v| {
                let s = v * (1u64 << PRECISION_BITS) as f64;
                if v < 0.0 { (-0.5 + s) as i64 } else { (0.5 + s) as i64 }
            })
            .collect();
        start.push(xmin);
        weights.push(fixed);
    }
    Coeffs { start, weights }
}

#[inline]
fn clip8(ss: i64) -> u8 {
    (ss >> PRECISION_BITS).clamp(0, 255) as u8
}

/// Resizes an interleaved 8-bit image with `channels` channels from `[h, w]` to `out`.
///
/// Each output value is Pillow's integer sum, `2^21 + sum_i pixel_i * weight_i`, shifted and
/// clipped; integer sums do not depend on their order, so the passes are laid out for the
/// memory: the horizontal one walks each output pixel's taps along its source row, the
/// vertical one adds whole rows, weighted, into a row of sums.
pub fn resize_bilinear_u8(src: &[u8], channels: usize, size: [usize; 2], out: [usize; 2]) -> Vec<u8> {
    let [h, w] = size;
    let [oh, ow] = out;
    // Horizontal pass (skipped when the width does not change).
    let horizontal: Vec<u8> = if ow == w {
        src.to_vec()
    } else {
        let c = precompute(w, ow);
        let mut dst = vec![0u8; h * ow * channels];
        for (row, out_row) in src.chunks_exact(w * channels).zip(dst.chunks_exact_mut(ow * channels)) {
            for ((&s, k), px) in c.start.iter().zip(&c.weights).zip(out_row.chunks_exact_mut(channels)) {
                let taps = &row[s * channels..(s + k.len()) * channels];
                for (ch, v) in px.iter_mut().enumerate() {
                    let mut ss: i64 = 1 << (PRECISION_BITS - 1);
                    for (tap, &kv) in taps.chunks_exact(channels).zip(k) {
                        ss += tap[ch] as i64 * kv;
                    }
                    *v = clip8(ss);
                }
            }
        }
        dst
    };
    if oh == h {
        return horizontal;
    }
    let c = precompute(h, oh);
    let stride = ow * channels;
    let mut dst = vec![0u8; oh * stride];
    let mut sums = vec![0i64; stride];
    for ((&s, k), out_row) in c.start.iter().zip(&c.weights).zip(dst.chunks_exact_mut(stride)) {
        sums.fill(1 << (PRECISION_BITS - 1));
        for (row, &kv) in horizontal[s * stride..(s + k.len()) * stride].chunks_exact(stride).zip(k) {
            for (sum, &v) in sums.iter_mut().zip(row) {
                *sum += v as i64 * kv;
            }
        }
        for (o, &sum) in out_row.iter_mut().zip(&sums) {
            *o = clip8(sum);
        }
    }
    dst
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The resize as first written, each output value's sum over its taps indexed through
    /// the whole image: the passes laid out for the memory must give the same bytes.
    fn plain_resize(src: &[u8], channels: usize, size: [usize; 2], out: [usize; 2]) -> Vec<u8> {
        let ([h, w], [oh, ow]) = (size, out);
        let horizontal: Vec<u8> = if ow == w {
            src.to_vec()
        } else {
            let c = precompute(w, ow);
            let mut dst = vec![0u8; h * ow * channels];
            for y in 0..h {
                for x in 0..ow {
                    for ch in 0..channels {
                        let mut ss: i64 = 1 << (PRECISION_BITS - 1);
                        for (i, &kv) in c.weights[x].iter().enumerate() {
                            ss += src[(y * w + c.start[x] + i) * channels + ch] as i64 * kv;
                        }
                        dst[(y * ow + x) * channels + ch] = clip8(ss);
                    }
                }
            }
            dst
        };
        if oh == h {
            return horizontal;
        }
        let c = precompute(h, oh);
        let mut dst = vec![0u8; oh * ow * channels];
        for y in 0..oh {
            for x in 0..ow {
                for ch in 0..channels {
                    let mut ss: i64 = 1 << (PRECISION_BITS - 1);
                    for (i, &kv) in c.weights[y].iter().enumerate() {
                        ss += horizontal[((c.start[y] + i) * ow + x) * channels + ch] as i64 * kv;
                    }
                    dst[(y * ow + x) * channels + ch] = clip8(ss);
                }
            }
        }
        dst
    }

    /// Noise and edges in 1 and 3 channels, down- and upscaled in either direction or both,
    /// by whole and odd factors (the TUM frame's 480x640 to 800x1067 and to 240x320 among them).
    #[test]
    fn the_laid_out_passes_give_the_plain_sums_bytes() {
        let mut state = 0x853C_49E6_748F_EA9Bu64;
        for (size, out) in [
            ([480, 640], [800, 1067]),
            ([480, 640], [240, 320]),
            ([37, 53], [37, 20]),
            ([37, 53], [91, 53]),
            ([5, 9], [17, 3]),
            ([1, 7], [1, 1]),
            ([64, 64], [64, 64]),
        ] {
            for channels in [1, 3] {
                let src: Vec<u8> = (0..size[0] * size[1] * channels)
                    .map(|i| {
                        state ^= state << 13;
                        state ^= state >> 7;
                        state ^= state << 17;
                        if (i / channels) % size[1] < size[1] / 3 { (state >> 56) as u8 } else { 250 }
                    })
                    .collect();
                let fast = resize_bilinear_u8(&src, channels, size, out);
                assert_eq!(fast.len(), out[0] * out[1] * channels);
                assert!(fast == plain_resize(&src, channels, size, out), "{size:?} -> {out:?}, {channels} channels");
            }
        }
    }

    #[test]
    fn same_size_is_the_identity() {
        let src: Vec<u8> = (0..4 * 3 * 3).map(|v| v as u8).collect();
        assert_eq!(resize_bilinear_u8(&src, 3, [4, 3], [4, 3]), src);
    }

    #[test]
    fn a_constant_image_stays_constant() {
        let src = vec![77u8; 10 * 7];
        assert!(resize_bilinear_u8(&src, 1, [10, 7], [23, 3]).iter().all(|&v| v == 77));
    }

    #[test]
    fn a_2x_upscale_interpolates_between_neighbours() {
        // Output pixel 1 of [0, 100] centres at source 0.75: 0.75 * 0 + 0.25 * 100 = 25.
        let out = resize_bilinear_u8(&[0, 100], 1, [1, 2], [1, 4]);
        assert_eq!(out, vec![0, 25, 75, 100]);
    }
}
