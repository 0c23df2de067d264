//! One block of the GEMM `C = A * B (+ epilogue)`: a few dozen rows of `A` given by pointers,
//! all of `B` (packed), `K` in chunks so that the chunk of `A` stays in L2 and the chunk of a
//! panel of `B` in L1 while the micro-kernel sweeps the rows. Callers split the rows of a conv
//! into such blocks and run the blocks on rayon's threads.

use std::ops::Range;

use crate::isa::KernelOp;
use crate::microkernel::{Kernel, TileArgs, TileEpilogue};
use crate::packed::{AlignedBuf, PackedMatrix};

/// `K` per chunk: 256 values of 14 rows of `A` (14 KB) and of a 32-column panel (32 KB).
pub(crate) const KC: usize = 256;

/// Rows of `A` per block for the convs that block over output pixels: 96 rows of a 256-deep
/// chunk are 96 KB, inside L2 with room for `B`'s chunk and the output rows.
pub(crate) const BLOCK_ROWS: usize = 96;

/// The epilogue of a block: padded bias, one residual row pointer per row (or none), ReLU.
pub(crate) struct BlockEpilogue<'a> {
    pub(crate) bias: &'a AlignedBuf,
    pub(crate) residual: Option<&'a [*const f32]>,
    pub(crate) relu: bool,
}

/// `c[i] = a[i] * b`, then the epilogue, for every row `i` of the block, in the columns of
/// `b`'s `panels`.
///
/// # Safety
/// `a[i]` is readable at `0..b.k`, `c[i]` writable at `0..b.n` and the rows of `c` (and of
/// `residual`) do not overlap each other or `a`; `b.nr == 2 * K::F32_LANES`; the epilogue's
/// bias holds `b.padded_cols()` values and its residual (if any) one row per row of `a`,
/// readable at `0..b.n`.
#[inline(always)]
pub(crate) unsafe fn gemm_block<K: Kernel>(
    kernel: K,
    b: &PackedMatrix,
    a: &[*const f32],
    c: &[*mut f32],
    epilogue: Option<&BlockEpilogue<'_>>,
    panels: Range<usize>,
) {
    debug_assert_eq!(b.nr, 2 * K::F32_LANES);
    debug_assert!(panels.end <= b.panels());
    debug_assert_eq!(a.len(), c.len());
    let m = a.len();
    let mut k0 = 0;
    while k0 < b.k {
        let kc = KC.min(b.k - k0);
        let last = k0 + kc == b.k;
        for p in panels.clone() {
            let col = p * b.nr;
            let n_valid = b.nr.min(b.n - col);
            // SAFETY: the panel holds `b.k * nr` values.
            let bp = unsafe { b.panel_ptr(p).add(k0 * b.nr) };
            let mut i0 = 0;
            while i0 < m {
                let rows = K::MR.min(m - i0);
                let tile_epilogue = match epilogue {
                    Some(e) if last => Some(TileEpilogue {
                        // SAFETY: the bias holds every padded column.
                        bias: unsafe { e.bias.as_ptr().add(col) },
                        residual: e.residual.map_or(core::ptr::null(), |r| r[i0..].as_ptr()),
                        relu: e.relu,
                    }),
                    _ => None,
                };
                // SAFETY: rows `i0..i0 + rows` exist in `a`, `c` (and the residual); the caller
                // guarantees what they point to.
                unsafe {
                    kernel.tile_rows(
                        rows,
                        TileArgs {
                            a: a[i0..].as_ptr(),
                            k0,
                            kc,
                            b: bp,
                            c: c[i0..].as_ptr(),
                            col,
                            n_valid,
                            load_c: k0 > 0,
                            epilogue: tile_epilogue,
                        },
                    )
                };
                i0 += rows;
            }
        }
        k0 += kc;
    }
}

/// [`gemm_block`] as a [`KernelOp`], to run inside an instruction set's `#[target_feature]`
/// context ([`crate::isa::Machine::run`]).
pub(crate) struct BlockOp<'a> {
    b: &'a PackedMatrix,
    a: &'a [*const f32],
    c: &'a [*mut f32],
    epilogue: Option<&'a BlockEpilogue<'a>>,
    panels: Range<usize>,
}

impl<'a> BlockOp<'a> {
    /// # Safety
    /// The arguments satisfy [`gemm_block`]'s contract for the instruction set it will run on.
    pub(crate) unsafe fn new(
        b: &'a PackedMatrix,
        a: &'a [*const f32],
        c: &'a [*mut f32],
        epilogue: Option<&'a BlockEpilogue<'a>>,
    ) -> Self {
        BlockOp { b, a, c, epilogue, panels: 0..b.panels() }
    }

    /// Only the columns of `panels` (a range of `b`'s panels).
    pub(crate) fn panels(self, panels: Range<usize>) -> Self {
        debug_assert!(panels.end <= self.b.panels());
        BlockOp { panels, ..self }
    }
}

impl KernelOp for BlockOp<'_> {
    type Output = ();

    #[inline(always)]
    fn run<K: Kernel>(self, kernel: K) {
        // SAFETY: `BlockOp::new`'s caller vouched for the contract.
        unsafe { gemm_block(kernel, self.b, self.a, self.c, self.epilogue, self.panels) }
    }
}
