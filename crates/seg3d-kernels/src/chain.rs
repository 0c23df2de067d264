//! A chain of linear layers (1x1 convs of stride 1 packed for [`crate::Algorithm::Gemm1x1`]) run
//! block by block: each block of rows is made, goes through every layer and is finished by the
//! same task, while it sits in that core's cache. Between layers nothing is written to memory
//! the size of the whole input: a point MLP over 30 000 points x 256 channels otherwise writes
//! and reads back 30 MB per layer, and page-faults a fresh output buffer for each.

use rayon::prelude::*;

use crate::PackedConv2d;
use crate::error::{KernelError, Result};
use crate::gemm::{BLOCK_ROWS, BlockEpilogue, BlockOp};
use crate::packed::PackedMatrix;
use crate::spec_check::check_len;
use crate::threading::block_size;

/// A maker of rows: `fill(first, buf)` writes the `buf.len() / width` rows from row `first` on
/// into `buf`, row-major.
pub type RowSource<'a> = &'a (dyn Fn(usize, &mut [f32]) + Sync);

/// One layer of [`forward_chain`]: `y = x W + b (+ residual)`, then ReLU if `relu`.
pub struct ChainLayer<'a> {
    /// A 1x1 conv of stride 1 packed for [`crate::Algorithm::Gemm1x1`] (a linear layer), with
    /// the previous layer's output channels as its input channels; every layer of a chain is
    /// packed for the same instruction set.
    pub conv: &'a PackedConv2d,
    /// `residual(first, buf)` writes this layer's residual for the `buf.len() / C_out` rows
    /// from row `first` on, row-major; it is added before the ReLU.
    pub residual: Option<RowSource<'a>>,
    /// ReLU after the sum.
    pub relu: bool,
}

/// Runs `layers` in turn on `rows` input rows that `fill(first, buf)` makes block by block
/// (as [`PackedConv2d::forward_rows`] takes them), and hands each block of the last layer's
/// output to `finish(first, last, out_rows)`: `last` holds the block's rows of the last layer
/// (`C_out` values each), `out_rows` the same rows of `out` (`out_width` values each, to
/// write; `out` is `rows x out_width`). A plain copy makes `out` the last layer's output; a
/// finish of its own can reduce the rows further (a dot product per row, a selected column).
///
/// Every layer's values are those of [`PackedConv2d::forward_rows`] (or `forward`) of that
/// layer on the previous layer's output, bit for bit: the same GEMM over the same rows.
pub fn forward_chain(
    layers: &[ChainLayer<'_>],
    rows: usize,
    fill: impl Fn(usize, &mut [f32]) + Sync,
    out: &mut [f32],
    out_width: usize,
    finish: impl Fn(usize, &[f32], &mut [f32]) + Sync,
) -> Result<()> {
    run_chain(layers, rows, &fill, out, out_width, &finish)
}

/// The block's finish of [`forward_chain`].
type Finish<'a> = &'a (dyn Fn(usize, &[f32], &mut [f32]) + Sync);

/// [`forward_chain`] with its callbacks behind references, so that this function (and the GEMM
/// it runs) is compiled here, in this crate, whatever crate calls the chain. A generic function
/// is compiled in the crate that instantiates it, with that crate's settings: seg3d's dev
/// profile turns debug assertions off for this crate alone (`Cargo.toml`), and with them Rust's
/// UB checks, which otherwise test the alignment of every raw-pointer read of the micro-kernel;
/// instantiated in the model crate, the point head's GEMM ran with those checks.
#[inline(never)]
fn run_chain(
    layers: &[ChainLayer<'_>],
    rows: usize,
    fill: RowSource<'_>,
    out: &mut [f32],
    out_width: usize,
    finish: Finish<'_>,
) -> Result<()> {
    let first = layers.first().ok_or(KernelError::Chain { layer: 0, reason: "a chain needs a layer".into() })?;
    let (machine, isa) = (first.conv.machine(), first.conv.isa());
    let matrices = chain_matrices(layers)?;
    let expected = rows.checked_mul(out_width).ok_or(KernelError::SizeOverflow { what: "chain output" })?;
    check_len("output", out.len(), expected, || format!("[{rows}, {out_width}]"))?;
    if expected == 0 {
        return Ok(());
    }
    let cin = first.conv.spec().in_channels;
    let widest = layers.iter().map(|l| l.conv.spec().out_channels).max().unwrap_or(0);
    let last_out = layers[layers.len() - 1].conv.spec().out_channels;
    let block = block_size(rows, BLOCK_ROWS, isa.tile_rows());
    let scratch = || ChainScratch {
        input: vec![0f32; block * cin],
        ping: [vec![0f32; block * widest], vec![0f32; block * widest]],
        residual: vec![0f32; block * widest],
        a: Vec::with_capacity(block),
        c: Vec::with_capacity(block),
        r: Vec::with_capacity(block),
    };
    out.par_chunks_mut(block * out_width).enumerate().for_each_init(scratch, |s, (b, out_rows)| {
        let start = b * block;
        let n = out_rows.len() / out_width;
        fill(start, &mut s.input[..n * cin]);
        for (i, (layer, matrix)) in layers.iter().zip(&matrices).enumerate() {
            let spec = layer.conv.spec();
            let (k, cout) = (spec.in_channels, spec.out_channels);
            let [even, odd] = &mut s.ping;
            let (src, dst) = match i {
                0 => (s.input.as_ptr(), even.as_mut_ptr()),
                _ if i % 2 == 1 => (even.as_ptr(), odd.as_mut_ptr()),
                _ => (odd.as_ptr(), even.as_mut_ptr()),
            };
            s.a.clear();
            s.c.clear();
            s.r.clear();
            // SAFETY: the source holds `n` rows of `k` values (the input's `block * cin`, or
            // the previous layer's `n * k` in a buffer of `block * widest`), the destination
            // `n` rows of `cout` inside its own buffer, distinct from the source.
            s.a.extend((0..n).map(|j| unsafe { src.add(j * k) }));
            s.c.extend((0..n).map(|j| unsafe { dst.add(j * cout) }));
            if let Some(residual) = layer.residual {
                residual(start, &mut s.residual[..n * cout]);
                let base = s.residual.as_ptr();
                // SAFETY: row `j < n` of the residual starts at `j * cout`, inside its buffer.
                s.r.extend((0..n).map(|j| unsafe { base.add(j * cout) }));
            }
            let epilogue = BlockEpilogue {
                bias: layer.conv.padded_bias(),
                residual: layer.residual.map(|_| s.r.as_slice()),
                relu: layer.relu,
            };
            // SAFETY: `A` rows of `matrix.k = k` values, `C` and residual rows of `matrix.n =
            // cout` values, one per row of the block, in buffers that no other task uses; every
            // layer was packed for `machine` (checked above), its bias padded to its panels.
            machine.run(unsafe { BlockOp::new(matrix, &s.a, &s.c, Some(&epilogue)) });
        }
        let last = if layers.len() % 2 == 1 { &s.ping[0] } else { &s.ping[1] };
        finish(start, &last[..n * last_out], out_rows);
    });
    Ok(())
}

/// Each layer's rows matrix, after checking that the chain is one: every layer packed for
/// the first one's ISA, each taking the channels the layer before gives.
fn chain_matrices<'a>(layers: &'a [ChainLayer<'_>]) -> Result<Vec<&'a PackedMatrix>> {
    let isa = layers[0].conv.isa();
    let mut matrices = Vec::with_capacity(layers.len());
    for (i, layer) in layers.iter().enumerate() {
        matrices.push(layer.conv.rows_matrix()?);
        if layer.conv.isa() != isa {
            return Err(KernelError::Chain {
                layer: i,
                reason: format!("packed for {:?}, layer 0 for {isa:?}", layer.conv.isa()),
            });
        }
        if i > 0 {
            let (cin, prev) = (layer.conv.spec().in_channels, layers[i - 1].conv.spec().out_channels);
            if cin != prev {
                return Err(KernelError::Chain {
                    layer: i,
                    reason: format!("takes {cin} input channels but the layer before gives {prev}"),
                });
            }
        }
    }
    Ok(matrices)
}

/// One task's buffers: its block of input rows, the two layer outputs it alternates between,
/// a layer's residual rows, and the row pointers of a block's GEMM.
struct ChainScratch {
    input: Vec<f32>,
    ping: [Vec<f32>; 2],
    residual: Vec<f32>,
    a: Vec<*const f32>,
    c: Vec<*mut f32>,
    r: Vec<*const f32>,
}

// SAFETY: the row pointers only ever point into the same task's buffers, and are rebuilt
// before each use; rayon moves a scratch between threads only between blocks.
unsafe impl Send for ChainScratch {}
