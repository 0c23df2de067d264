//! Weighted sums of table rows: each output row is `Σ w_t · table[row_t]` over its own few taps.
//! Bilinear sampling (RoIAlign bins, PointRend's point features and the projections its point
//! head samples) is such a sum of four or sixteen rows of a channels-last map.
//!
//! Each output is summed in vector registers, a few vectors of channels at a time, over all its
//! taps, and stored once. Every tap is a multiply and then an add, in tap order, starting from
//! zero (no fused multiply-add): lane by lane exactly the scalar loop
//! `acc = 0; for t { acc += w_t * v_t }`, so every instruction set gives the same bits.

use crate::error::{KernelError, Result};
use crate::isa::{Isa, KernelOp, Machine};
use crate::microkernel::{Kernel, load, store};

/// One tap: the table row starting at value `offset`, times `weight`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tap {
    /// Index of the row's first value in the table.
    pub offset: usize,
    /// The row's weight.
    pub weight: f32,
}

/// Writes into row `j` of `out` (`channels` values per row, row-major) the weighted sum of the
/// table rows of `taps[bounds[j]..bounds[j + 1]]`: `bounds` holds one entry per output row
/// plus one, starting anywhere, non-decreasing, within `taps`. A row without taps is zero.
///
/// Every tap reads `table[offset..offset + channels]`; a tap past the table, bounds that do not
/// fit `taps` or `out`, or an instruction set this CPU lacks are errors (nothing is written).
pub fn weighted_rows(
    isa: Isa,
    table: &[f32],
    channels: usize,
    taps: &[Tap],
    bounds: &[usize],
    out: &mut [f32],
) -> Result<()> {
    let machine = Machine::new(isa).ok_or(KernelError::IsaUnavailable { isa })?;
    let rows = bounds.len().saturating_sub(1);
    let expected = rows.checked_mul(channels).ok_or(KernelError::SizeOverflow { what: "weighted rows" })?;
    if out.len() != expected {
        return Err(KernelError::BufferLength {
            buffer: "output",
            got: out.len(),
            expected,
            layout: format!("{rows} rows ({} bounds) of {channels} channels", bounds.len()),
        });
    }
    if let Some(j) = bounds.windows(2).position(|b| b[0] > b[1]) {
        return Err(KernelError::Taps {
            reason: format!("bounds decrease at row {j}: {} > {}", bounds[j], bounds[j + 1]),
        });
    }
    if let Some(&last) = bounds.last().filter(|&&b| b > taps.len()) {
        return Err(KernelError::Taps { reason: format!("bounds reach tap {last} of {}", taps.len()) });
    }
    let used = bounds.first().zip(bounds.last()).map_or(&taps[..0], |(&a, &b)| &taps[a..b]);
    if let Some(t) = used.iter().find(|t| t.offset.checked_add(channels).is_none_or(|end| end > table.len())) {
        return Err(KernelError::Taps {
            reason: format!("a tap reads values {}..{} of a table of {}", t.offset, t.offset + channels, table.len()),
        });
    }
    if rows == 0 || channels == 0 {
        return Ok(());
    }
    machine.run(Sums { table, channels, taps, bounds, out });
    Ok(())
}

/// [`weighted_rows`] after its checks, as a [`KernelOp`].
struct Sums<'a> {
    table: &'a [f32],
    channels: usize,
    taps: &'a [Tap],
    bounds: &'a [usize],
    out: &'a mut [f32],
}

/// Vectors of channels summed together: four keep four independent add chains in flight.
const VECTORS: usize = 4;

impl KernelOp for Sums<'_> {
    type Output = ();

    #[inline(always)]
    fn run<K: Kernel>(self, simd: K) {
        let Sums { table, channels, taps, bounds, out } = self;
        let l = K::F32_LANES;
        let whole = channels / (VECTORS * l) * (VECTORS * l);
        for (j, row) in out.chunks_exact_mut(channels).enumerate() {
            let row_taps = &taps[bounds[j]..bounds[j + 1]];
            // SAFETY: `weighted_rows` checked that every tap of the row reads
            // `offset..offset + channels` inside the table; `row` holds `channels` values.
            unsafe {
                let mut c0 = 0;
                while c0 < whole {
                    let mut acc = [simd.splat_f32s(0.0); VECTORS];
                    for t in row_taps {
                        let w = simd.splat_f32s(t.weight);
                        let src = table.as_ptr().add(t.offset + c0);
                        for (u, a) in acc.iter_mut().enumerate() {
                            let v = (src.add(u * l) as *const K::f32s).read_unaligned();
                            *a = simd.add_f32s(*a, simd.mul_f32s(w, v));
                        }
                    }
                    let dst = row.as_mut_ptr().add(c0);
                    for (u, a) in acc.iter().enumerate() {
                        (dst.add(u * l) as *mut K::f32s).write_unaligned(*a);
                    }
                    c0 += VECTORS * l;
                }
                // The rest, a vector at a time (the last possibly partial).
                while c0 < channels {
                    let count = l.min(channels - c0);
                    let mut acc = simd.splat_f32s(0.0);
                    for t in row_taps {
                        let v = load(simd, table.as_ptr().add(t.offset + c0), count);
                        acc = simd.add_f32s(acc, simd.mul_f32s(simd.splat_f32s(t.weight), v));
                    }
                    store(simd, row.as_mut_ptr().add(c0), count, acc);
                    c0 += count;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scalar_reference(table: &[f32], channels: usize, taps: &[Tap], bounds: &[usize]) -> Vec<f32> {
        let mut out = vec![0f32; (bounds.len() - 1) * channels];
        for (j, row) in out.chunks_exact_mut(channels).enumerate() {
            for t in &taps[bounds[j]..bounds[j + 1]] {
                for (a, &v) in row.iter_mut().zip(&table[t.offset..t.offset + channels]) {
                    *a += t.weight * v;
                }
            }
        }
        out
    }

    /// Every instruction set gives the scalar loop's bits, for channel counts around every
    /// vector width (partial vectors, one vector, the four-vector blocks and their tails), rows
    /// without taps, unaligned offsets, signed zeros, infinities and NaNs.
    #[test]
    fn every_isa_gives_the_scalar_loops_bits() {
        let mut seed = 12345u32;
        let mut next = move || {
            seed = seed.wrapping_mul(1664525).wrapping_add(1013904223);
            (seed >> 8) as f32 / (1u32 << 24) as f32 * 2.0 - 1.0
        };
        for channels in [1, 3, 7, 8, 9, 16, 31, 32, 33, 63, 64, 65, 80, 256, 257] {
            let rows_in_table = 23;
            let mut table: Vec<f32> = (0..rows_in_table * channels + 5).map(|_| next() * 3.0).collect();
            table[0] = -0.0;
            let len = table.len();
            table[channels.min(len - 1)] = f32::INFINITY;
            table[2 * channels + 1] = f32::NAN;
            let mut taps = Vec::new();
            let mut bounds = vec![0];
            for j in 0..17 {
                for t in 0..(j % 5) {
                    let offset = ((j * 7 + t * 3) % rows_in_table) * channels + (t % 2) * (j % 3);
                    taps.push(Tap { offset, weight: next() });
                }
                bounds.push(taps.len());
            }
            let expected = scalar_reference(&table, channels, &taps, &bounds);
            for isa in Isa::available() {
                let mut out = vec![7f32; expected.len()];
                weighted_rows(isa, &table, channels, &taps, &bounds, &mut out).unwrap();
                let same = out.iter().zip(&expected).all(|(a, b)| a.to_bits() == b.to_bits());
                assert!(same, "{isa:?}, {channels} channels: {out:?} != {expected:?}");
            }
            // A sub-range of the taps (bounds starting past 0) reads only those taps.
            let mut out = vec![0f32; 3 * channels];
            weighted_rows(Isa::detect(), &table, channels, &taps, &bounds[5..9], &mut out).unwrap();
            let part = scalar_reference(&table, channels, &taps, &bounds[5..9]);
            assert!(out.iter().zip(&part).all(|(a, b)| a.to_bits() == b.to_bits()));
        }
    }

    #[test]
    fn bad_taps_and_buffers_are_errors_that_say_what() {
        let table = vec![1f32; 10];
        let isa = Isa::detect();
        let tap = |offset| Tap { offset, weight: 1.0 };
        let mut out = vec![0f32; 4];
        let err = weighted_rows(isa, &table, 4, &[tap(7)], &[0, 1], &mut out[..4]).unwrap_err();
        assert!(err.to_string().contains("values 7..11 of a table of 10"), "{err}");
        let err = weighted_rows(isa, &table, 4, &[tap(0)], &[0, 2], &mut out[..4]).unwrap_err();
        assert!(err.to_string().contains("bounds reach tap 2 of 1"), "{err}");
        let err = weighted_rows(isa, &table, 2, &[tap(0), tap(1)], &[2, 1, 2], &mut out[..4]).unwrap_err();
        assert!(err.to_string().contains("bounds decrease at row 0"), "{err}");
        let err = weighted_rows(isa, &table, 4, &[tap(0)], &[0, 1], &mut out[..3]).unwrap_err();
        assert!(err.to_string().contains("output has 3 values but 4"), "{err}");
        assert_eq!(out, [0.0; 4], "nothing is written on an error");
        weighted_rows(isa, &table, 4, &[], &[0], &mut []).unwrap();
    }
}
