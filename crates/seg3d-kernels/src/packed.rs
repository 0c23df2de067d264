//! Weights packed once for the GEMM micro-kernel: a `[K x N]` matrix cut into panels of
//! `nr` columns, each panel stored `k`-major (`panel[k * nr + lane]`), columns past `N` zero.

/// Cache-line (64-byte) aligned, zero-initialised `f32` storage.
pub(crate) struct AlignedBuf {
    data: Vec<f32>,
    offset: usize,
    len: usize,
}

/// `f32`s per 64-byte cache line.
pub(crate) const LINE: usize = 16;

impl AlignedBuf {
    pub(crate) fn zeroed(len: usize) -> AlignedBuf {
        let data = vec![0.0f32; len + LINE];
        let misalign = (data.as_ptr() as usize / std::mem::size_of::<f32>()) % LINE;
        let offset = (LINE - misalign) % LINE;
        AlignedBuf { data, offset, len }
    }

    pub(crate) fn as_slice(&self) -> &[f32] {
        &self.data[self.offset..self.offset + self.len]
    }

    pub(crate) fn as_mut_slice(&mut self) -> &mut [f32] {
        &mut self.data[self.offset..self.offset + self.len]
    }

    pub(crate) fn as_ptr(&self) -> *const f32 {
        self.as_slice().as_ptr()
    }

    pub(crate) fn len(&self) -> usize {
        self.len
    }
}

impl std::fmt::Debug for AlignedBuf {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "AlignedBuf({} f32)", self.len)
    }
}

/// `n` rounded up to a multiple of `m`.
pub(crate) fn round_up(n: usize, m: usize) -> usize {
    n.div_ceil(m) * m
}

/// A `[K x N]` matrix in `nr`-column panels.
#[derive(Debug)]
pub(crate) struct PackedMatrix {
    pub(crate) k: usize,
    pub(crate) n: usize,
    pub(crate) nr: usize,
    data: AlignedBuf,
}

impl PackedMatrix {
    /// Packs the matrix whose entry `(row, col)` is `at(row, col)`, panels on rayon's threads.
    pub(crate) fn pack(k: usize, n: usize, nr: usize, at: impl Fn(usize, usize) -> f32 + Sync) -> PackedMatrix {
        use rayon::prelude::*;

        let panels = n.div_ceil(nr);
        let mut data = AlignedBuf::zeroed(panels * k * nr);
        if k > 0 {
            data.as_mut_slice().par_chunks_mut(k * nr).enumerate().for_each(|(p, panel)| {
                // Column by column: the sources (OIHW weights) hold each output channel's
                // values together, and one panel is small enough to stay in cache.
                for lane in 0..nr.min(n - p * nr) {
                    for row in 0..k {
                        panel[row * nr + lane] = at(row, p * nr + lane);
                    }
                }
            });
        }
        PackedMatrix { k, n, nr, data }
    }

    pub(crate) fn panels(&self) -> usize {
        self.n.div_ceil(self.nr)
    }

    /// Columns rounded up to whole panels: the row stride a full-panel store needs.
    pub(crate) fn padded_cols(&self) -> usize {
        self.panels() * self.nr
    }

    /// Entry `(row, col)` of the matrix.
    pub(crate) fn at(&self, row: usize, col: usize) -> f32 {
        debug_assert!(row < self.k && col < self.n);
        self.data.as_slice()[(col / self.nr * self.k + row) * self.nr + col % self.nr]
    }

    /// Start of panel `p` (`k * nr` values).
    pub(crate) fn panel_ptr(&self, p: usize) -> *const f32 {
        debug_assert!(p < self.panels());
        self.data.as_slice()[p * self.k * self.nr..].as_ptr()
    }
}

/// `values` followed by zeros up to a whole number of `nr`-wide panels, so that the
/// micro-kernel loads whole vectors of it.
pub(crate) fn padded_bias(values: &[f32], nr: usize) -> AlignedBuf {
    let mut buf = AlignedBuf::zeroed(round_up(values.len().max(1), nr));
    buf.as_mut_slice()[..values.len()].copy_from_slice(values);
    buf
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn panels_hold_the_matrix_and_zeros_past_n() {
        let (k, n, nr) = (3, 5, 4);
        let m = PackedMatrix::pack(k, n, nr, |r, c| (10 * r + c) as f32 + 1.0);
        assert_eq!(m.panels(), 2);
        assert_eq!(m.padded_cols(), 8);
        let all = m.data.as_slice();
        // Panel 0: columns 0..4 of each row in turn.
        assert_eq!(&all[..4], &[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(&all[4..8], &[11.0, 12.0, 13.0, 14.0]);
        // Panel 1: column 4, then three zero columns.
        assert_eq!(&all[12..16], &[5.0, 0.0, 0.0, 0.0]);
        assert_eq!(&all[20..24], &[25.0, 0.0, 0.0, 0.0]);
        assert_eq!(m.panel_ptr(0) as usize % 64, 0);
        assert_eq!((m.at(0, 0), m.at(2, 3), m.at(1, 4)), (1.0, 24.0, 15.0));
    }
}
