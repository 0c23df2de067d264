//! # seg3d-kernels
//!
//! CPU convolution kernels for seg3d's detectors (ResNet + FPN, RPN, mask heads), on plain
//! `f32` slices in **channels-last (NHWC)** layout, so that a network keeps one layout from
//! the stem to the heads. Weights are **packed once** ([`PackedConv2d::new`], at model load);
//! [`PackedConv2d::forward`] runs the conv with the bias, an optional residual and an optional
//! ReLU **fused** into the store of each output tile ([`Epilogue`]: conv + bias + residual,
//! then ReLU, as a ResNet block ends).
//!
//! Algorithms ([`Algorithm::auto`]):
//! - 1x1 without padding: one GEMM read straight from the input (stride 2 reads a strided
//!   view), no im2col;
//! - 3x3 stride 1: Winograd F(4x4, 3x3), 36 GEMMs per block of tiles on weights transformed
//!   once, transforms vectorised over channels;
//! - anything else (the 7x7/2 stem, 3x3/2, 2x2/2): an im2col tile per block of output pixels.
//!
//! plus [`PackedConvTranspose2d`] for the mask head's 2x2/2 transposed conv. All of them run on
//! one register-tiled GEMM micro-kernel written once over [`pulp::Simd`] and instantiated per
//! [`Isa`]; the best instruction set is picked at run time (AVX-512 or AVX2 + FMA), or forced
//! lower with `SEG3D_CPU_ISA=avx2` (or `scalar`; see [`Isa::from_env`]). Blocks of output pixels
//! or Winograd tiles run on rayon's threads.
//!
//! Besides the convs, [`weighted_rows`] sums a few weighted rows of a table per output, in
//! vector registers: bilinear sampling of a channels-last map (RoIAlign, PointRend's points).
//!
//! ```
//! use seg3d_kernels::{ConvSpec, Epilogue, PackedConv2d};
//!
//! // A 3x3 conv, 2 -> 1 channels, on one 4x4 image of ones: every output sums the taps it sees.
//! let spec = ConvSpec { in_channels: 2, out_channels: 1, kernel: 3, stride: 1, padding: 1 };
//! let conv = PackedConv2d::new(&[1.0; 18], &[0.5], spec)?;
//! let input = vec![1.0; 4 * 4 * 2];
//! let mut out = vec![0.0; 4 * 4];
//! conv.forward(&input, [1, 4, 4], &mut out, Epilogue::relu())?;
//! assert_eq!(out[0], 2.0 * 4.0 + 0.5); // a corner sees 2x2 pixels of 2 channels
//! assert_eq!(out[5], 2.0 * 9.0 + 0.5); // an inner pixel sees 3x3
//! # Ok::<(), seg3d_kernels::KernelError>(())
//! ```
//!
//! # Error bounds
//!
//! With `u = 2⁻²⁴` and `γ_n = n u / (1 - n u)` ([`gamma`]), against the exact result of the same
//! f32 weights and inputs, every output `y` of `k*k*C_in` taps satisfies
//! - GEMM algorithms (1x1, im2col, transposed): `|ŷ - y| ≤ γ_{k²C_in + 2} (Σ|w||x| + |b| + |r|)`;
//! - Winograd F(4x4, 3x3): `|ŷ - y| ≤ γ_{C_in + 14} (S_W + |b| + |r|)` with
//!   `S_W = [|Aᵀ| (Σ_c (|G||g_c||Gᵀ|) ⊙ (|Bᵀ||d_c||B|)) |A|]` at the output's place in its 4x4
//!   tile. A-priori, with `|g| ≤ ĝ`, `|d| ≤ x̂`: `S_W ≤ C_in ĝ x̂ α_p α_q`, `α = (16, 17, 24, 48)`,
//!   where direct convolution has `Σ|w||x| ≤ 9 C_in ĝ x̂`: the worst case is about 28x the
//!   direct bound at a tile's last pixel, 3x at its first (derivation in `src/winograd.rs`).
//!
//! [`PackedConv2d::error_bound`] evaluates these for the packed weights and given input and
//! residual magnitudes, per layer. The tests check every path against an f64 reference within
//! the per-output bounds. Both hold for every input, so they are far above what happens
//! (rounding errors mostly cancel): on model-like 3x3 layers of 64-512 channels the largest
//! measured error is 4e-6..1.4e-5 of the output's largest magnitude with Winograd and
//! 8e-7..3e-6 with im2col (`examples/winograd_accuracy.rs`), where the a-priori Winograd bound
//! is 3e-2..5e-1 of it. [`PackOptions::algorithm`] runs a 3x3 stride-1 conv with
//! [`Algorithm::Im2col`] where a layer needs the smaller error.
#![warn(missing_docs)]

mod bound;
mod call;
mod chain;
mod conv1x1;
mod conv2d;
mod conv_transpose;
mod error;
mod gemm;
mod im2col;
mod isa;
mod isa_check;
mod max_pool;
mod microkernel;
mod packed;
mod pixel_blocks;
mod scratch;
mod spec;
mod spec_check;
mod threading;
mod weighted_rows;
mod winograd;

pub use bound::{F32_UNIT_ROUNDOFF, gamma};
pub use chain::{ChainLayer, RowSource, forward_chain};
pub use conv_transpose::{ConvTransposeSpec, PackedConvTranspose2d};
pub use conv2d::{PackOptions, PackedConv2d};
pub use error::{KernelError, Result};
pub use isa::{ISA_ENV_VAR, Isa};
pub use max_pool::{PoolSpec, max_pool2d};
pub use spec::{Algorithm, ConvSpec, Epilogue};
pub use weighted_rows::{Tap, weighted_rows};
