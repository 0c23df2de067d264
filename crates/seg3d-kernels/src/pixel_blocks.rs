//! The GEMM convs' parallel loop: output pixels (rows of the NHWC output) in blocks, one block
//! per rayon task, each a GEMM of its `A` rows with the packed weights, epilogue fused.

use std::ops::Range;

use rayon::prelude::*;

use crate::call::ConvCall;
use crate::gemm::{BLOCK_ROWS, BlockEpilogue, BlockOp};
use crate::packed::{PackedMatrix, round_up};
use crate::threading::{Shared, SharedMut, block_size};

/// `out[p] = A[p] * weights` + the call's epilogue for every output pixel `p`, in blocks on
/// rayon's threads. `a_rows(scratch, pixels, rows)` pushes onto `rows` a pointer to `A[p]` for
/// each pixel `p` of the block, in order, using a per-task `scratch` made by `init(block)` for
/// blocks of up to `block` pixels.
///
/// # Safety
/// Every pointer `a_rows` pushes is readable at `0..weights.k` until the block's GEMM is done;
/// `weights` was packed for `call.machine`; `out` (and the call's residual) holds the output's
/// `pixels x C_out` values, `C_out = weights.n`. Every one of them is written (the first `K`
/// chunk of a tile stores without reading), so `out` may start uninitialised.
pub(crate) unsafe fn gemm_over_pixels<T>(
    call: &ConvCall<'_>,
    weights: &PackedMatrix,
    out: SharedMut,
    init: impl Fn(usize) -> T + Sync + Send,
    a_rows: impl Fn(&mut T, Range<usize>, &mut Vec<*const f32>) + Sync + Send,
) {
    let (pixels, channels) = (call.output_pixels(), weights.n);
    debug_assert!(call.residual.is_none_or(|r| r.len() >= pixels * channels));
    let (block, groups) = blocking(pixels, weights, call.mr);
    let panels = weights.panels();
    let residual = call.residual.map(Shared::new);
    let (machine, bias, relu) = (call.machine, call.bias, call.relu);
    (0..pixels.div_ceil(block) * groups).into_par_iter().for_each_init(
        || (init(block), Vec::with_capacity(block), Vec::with_capacity(block), Vec::with_capacity(block)),
        |(scratch, a, c, r), task| {
            let (b, g) = (task / groups, task % groups);
            let columns = g * panels / groups..(g + 1) * panels / groups;
            let range = b * block..((b + 1) * block).min(pixels);
            a.clear();
            c.clear();
            r.clear();
            a_rows(scratch, range.clone(), a);
            debug_assert_eq!(a.len(), range.len());
            // SAFETY: pixel `p < pixels` starts at `p * channels`, inside `out` (and `residual`);
            // tasks have disjoint pixel ranges or disjoint panels of columns, so no two tasks
            // write the same value.
            c.extend(range.clone().map(|p| unsafe { out.get().add(p * channels) }));
            if let Some(res) = residual {
                // SAFETY: as above, reads only.
                r.extend(range.clone().map(|p| unsafe { res.get().add(p * channels) }));
            }
            let epilogue = BlockEpilogue { bias, residual: residual.map(|_| r.as_slice()), relu };
            // SAFETY: `A` rows as the caller guarantees, output and residual rows of `C_out`
            // values, one per pixel of the block and disjoint from other blocks; `weights` and
            // `bias` were packed for `machine`'s panel width.
            machine.run(unsafe { BlockOp::new(weights, a, c, Some(&epilogue)) }.panels(columns));
        },
    );
}

/// Weights of more than this many bytes do not stay in a core's L2 between blocks.
const L2_WEIGHTS: usize = 1 << 20;

/// Pixels per block and groups of columns per block. Each block reads all of its columns'
/// weights once per `K` chunk; with large weights and few pixels (a fully connected layer on a
/// few dozen rows: 12544 x 1024 weights are 51 MB) blocks of a handful of rows would each stream
/// all the weights from memory, so the rows stay in as few blocks as possible and the columns are
/// split between tasks instead: the weights are then read once in all. Otherwise blocks of rows
/// only, as many as keep every thread busy ([`block_size`]).
fn blocking(pixels: usize, weights: &PackedMatrix, mr: usize) -> (usize, usize) {
    let threads = rayon::current_num_threads();
    let block = block_size(pixels, BLOCK_ROWS, mr);
    let weight_bytes = weights.k * weights.padded_cols() * std::mem::size_of::<f32>();
    if weight_bytes <= L2_WEIGHTS || block >= BLOCK_ROWS {
        return (block, 1);
    }
    let block = round_up(pixels.min(BLOCK_ROWS), mr);
    let row_blocks = pixels.div_ceil(block);
    let groups = (4 * threads).div_ceil(row_blocks).clamp(1, weights.panels());
    (block, groups)
}
