//! Every conv path against an f64 reference, on every instruction set this CPU runs, within the
//! derived per-output bounds (no tuned tolerances):
//! - GEMM paths (1x1, im2col, transposed): `|ŷ - y| ≤ γ_{K+2} (Σ|w||x| + |b| + |r|)`, `K` the
//!   taps times `C_in` (sum of `K` products, then bias and residual, one rounding each);
//! - Winograd F(4x4, 3x3): `|ŷ - y| ≤ γ_{C_in+14} S_W` with `S_W` computed per output by
//!   `common::winograd_scale` (the crate's module header derives the 14 roundings);
//!
//! plus the reference's own f64 error, `γ⁽⁶⁴⁾_{K+2} (Σ|w||x| + |b| + |r|)`. Shapes cover odd
//! sizes, channels that are not multiples of any vector width, `C_in` above the GEMM's 256-deep
//! chunk, stride 2, padding 0..2, batches, and more pixels than one block.

mod common;

use common::{Reference, Rng, Shape, compare, conv_reference, gamma_f64, winograd_scale};
use seg3d_kernels::{
    Algorithm, ChainLayer, ConvSpec, ConvTransposeSpec, Epilogue, Isa, PackOptions, PackedConv2d,
    PackedConvTranspose2d, forward_chain, gamma,
};

/// The bit patterns of `v` (NaN compares equal to itself here).
fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[derive(Debug, Clone, Copy)]
enum Ending {
    Bias,
    Relu,
    ResidualRelu,
}

const ENDINGS: [Ending; 3] = [Ending::Bias, Ending::Relu, Ending::ResidualRelu];

/// Runs `shape` with `algorithm` on `isa` against the reference; returns (max error / bound,
/// max bound / max |y| before the ReLU).
fn check(shape: Shape, algorithm: Algorithm, isa: Isa, ending: Ending, seed: u64) -> (f64, f64) {
    let mut rng = Rng::new(seed);
    let s = shape;
    let (ho, wo) = s.out_hw();
    let input = rng.normals(s.n * s.h * s.w * s.cin, 1.0);
    let weight = rng.normals(s.cout * s.cin * s.k * s.k, (2.0 / (s.cin * s.k * s.k) as f64).sqrt());
    let bias = rng.normals(s.cout, 0.1);
    let residual = rng.normals(s.n * ho * wo * s.cout, 1.0);
    let (residual, relu) = match ending {
        Ending::Bias => (None, false),
        Ending::Relu => (None, true),
        Ending::ResidualRelu => (Some(residual.as_slice()), true),
    };
    let spec = ConvSpec { in_channels: s.cin, out_channels: s.cout, kernel: s.k, stride: s.stride, padding: s.pad };
    let conv =
        PackedConv2d::with_options(&weight, &bias, spec, PackOptions { isa: Some(isa), algorithm: Some(algorithm) })
            .expect("valid spec");
    assert_eq!(conv.algorithm(), algorithm);
    // NaN first: a value the kernel failed to write would stay NaN and fail the comparison.
    let mut out = vec![f32::NAN; s.n * ho * wo * s.cout];
    conv.forward(&input, [s.n, s.h, s.w], &mut out, Epilogue { residual, relu }).expect("sizes match");
    // The unzeroed buffer of `forward_vec` gets the same writes: every value, the same bits.
    let fresh = conv.forward_vec(&input, [s.n, s.h, s.w], Epilogue { residual, relu }).expect("sizes match");
    assert_eq!(bits(&fresh), bits(&out), "{isa:?} {algorithm:?} {s:?} {ending:?}: forward_vec differs from forward");

    let Reference { y, abs_scale, max_abs_pre_relu } = conv_reference(&s, &input, &weight, &bias, residual, relu);
    let taps = s.k * s.k * s.cin;
    let reference_error: Vec<f64> = abs_scale.iter().map(|a| gamma_f64(taps + 2) * a).collect();
    let bound: Vec<f64> = match algorithm {
        Algorithm::Winograd4x4 => winograd_scale(&s, &input, &weight, &bias, residual)
            .iter()
            .zip(&reference_error)
            .map(|(w, r)| gamma(s.cin + 14) * w + r)
            .collect(),
        _ => abs_scale.iter().zip(&reference_error).map(|(a, r)| gamma(taps + 2) * a + r).collect(),
    };
    let c = compare(&out, &y, &bound);
    // The a-priori bound the crate reports for the layer covers every per-output bound.
    let max_abs = |v: &[f32]| v.iter().fold(0.0f64, |m, x| m.max(f64::from(*x).abs()));
    let a_priori = conv.error_bound(max_abs(&input), residual.map_or(0.0, max_abs));
    let largest_reference_error = reference_error.iter().fold(0.0f64, |m, r| m.max(*r));
    assert!(
        c.max_bound <= a_priori + largest_reference_error,
        "{isa:?} {algorithm:?} {s:?}: per-output bound {} above error_bound {a_priori}",
        c.max_bound
    );
    assert!(
        c.max_error_over_bound <= 1.0,
        "{isa:?} {algorithm:?} {s:?} {ending:?}: error {} is {} times its bound at output {} (got {}, want {})",
        c.max_error,
        c.max_error_over_bound,
        c.worst_index,
        out[c.worst_index],
        y[c.worst_index]
    );
    (c.max_error_over_bound, c.max_bound / max_abs_pre_relu)
}

/// The bounds must be tight enough to catch a mistake in the smallest piece the kernels treat
/// on its own: a channel tail (`C_in mod lanes`, at least 4 of 300 channels in these shapes),
/// one row of taps, one 256-deep chunk of `K`, one tile. With random signs such a piece
/// carries about `sqrt(piece / whole)` of an output's magnitude, at least `sqrt(4 / 300)` =
/// 0.115 here, so the largest bound must stay below a tenth of `max |y|` (before the ReLU,
/// which hides every error of the outputs it clamps).
const DISCRIMINATES: f64 = 0.1;

fn shape(cin: usize, cout: usize, k: usize, stride: usize, pad: usize, [n, h, w]: [usize; 3]) -> Shape {
    Shape { cin, cout, k, stride, pad, n, h, w }
}

/// Runs every shape with every ending on every instruction set.
fn check_all(algorithm: Algorithm, shapes: &[Shape]) {
    let mut seed = 1;
    for isa in Isa::available() {
        for s in shapes {
            for ending in ENDINGS {
                seed += 1;
                let (ratio, rel_bound) = check(*s, algorithm, isa, ending, seed);
                assert!(
                    rel_bound < DISCRIMINATES,
                    "{isa:?} {algorithm:?} {s:?}: bound {rel_bound} of max|y| is too loose"
                );
                eprintln!(
                    "{isa:?} {algorithm:?} {s:?} {ending:?}: max error / bound {ratio:.2e}, bound / max|y| {rel_bound:.1e}"
                );
            }
        }
    }
}

#[test]
fn gemm_1x1_matches_the_reference() {
    check_all(
        Algorithm::Gemm1x1,
        &[
            shape(3, 5, 1, 1, 0, [1, 1, 1]),
            shape(17, 33, 1, 1, 0, [2, 7, 9]),
            shape(17, 33, 1, 2, 0, [2, 7, 9]),
            shape(300, 20, 1, 2, 0, [1, 6, 5]),
            shape(8, 16, 1, 1, 0, [2, 13, 11]),
            // Weights of 1.7 MB (past a core's L2) on 13 rows: a fully connected layer on a few
            // detections, its columns split between tasks.
            shape(2048, 200, 1, 1, 0, [13, 1, 1]),
        ],
    );
}

#[test]
fn winograd_matches_the_reference() {
    check_all(
        Algorithm::Winograd4x4,
        &[
            shape(1, 1, 3, 1, 1, [1, 1, 1]),
            shape(5, 19, 3, 1, 1, [2, 5, 7]),
            shape(16, 32, 3, 1, 1, [1, 9, 13]),
            shape(33, 17, 3, 1, 0, [1, 14, 14]),
            shape(7, 9, 3, 1, 2, [3, 6, 4]),
            shape(300, 6, 3, 1, 1, [1, 6, 5]),
            shape(4, 8, 3, 1, 1, [1, 30, 34]),
            // 196 tiles of 46 KB of V + M: more than one 8 MB block (182 tiles).
            shape(300, 6, 3, 1, 1, [1, 56, 56]),
        ],
    );
}

#[test]
fn im2col_matches_the_reference() {
    check_all(
        Algorithm::Im2col,
        &[
            // The stem's shape: 7x7/2, padding 3, 3 channels.
            shape(3, 8, 7, 2, 3, [1, 19, 23]),
            shape(9, 20, 3, 2, 1, [2, 11, 10]),
            shape(40, 7, 3, 2, 1, [1, 7, 6]),
            // PointRend's 2x2/2 without padding.
            shape(5, 7, 2, 2, 0, [1, 8, 6]),
            // 4096 x 100 weights (1.6 MB) on 4 output pixels: columns split between tasks, each
            // building its own copy of the rows.
            shape(1024, 100, 2, 2, 0, [1, 4, 4]),
            shape(6, 5, 3, 1, 1, [1, 9, 7]),
            shape(4, 3, 1, 1, 1, [1, 3, 4]),
        ],
    );
}

#[test]
fn transposed_conv_matches_the_reference() {
    let mut seed = 100;
    for isa in Isa::available() {
        for (cin, cout, k, [n, h, w]) in [(7, 19, 2, [2, 5, 3]), (3, 4, 3, [1, 2, 3]), (300, 9, 2, [1, 3, 4])] {
            for ending in ENDINGS {
                seed += 1;
                let mut rng = Rng::new(seed);
                let (ho, wo) = (k * h, k * w);
                let input = rng.normals(n * h * w * cin, 1.0);
                let weight = rng.normals(cin * cout * k * k, (1.0 / cin as f64).sqrt());
                let bias = rng.normals(cout, 0.1);
                let residual = rng.normals(n * ho * wo * cout, 1.0);
                let (residual, relu) = match ending {
                    Ending::Bias => (None, false),
                    Ending::Relu => (None, true),
                    Ending::ResidualRelu => (Some(residual.as_slice()), true),
                };
                let spec = ConvTransposeSpec { in_channels: cin, out_channels: cout, kernel: k };
                let conv = PackedConvTranspose2d::with_isa(&weight, &bias, spec, isa).expect("valid spec");
                let mut out = vec![f32::NAN; n * ho * wo * cout];
                conv.forward(&input, [n, h, w], &mut out, Epilogue { residual, relu }).expect("sizes match");
                let fresh = conv.forward_vec(&input, [n, h, w], Epilogue { residual, relu }).expect("sizes match");
                assert_eq!(bits(&fresh), bits(&out), "{isa:?} k{k} {cin}->{cout} {ending:?}: forward_vec differs");
                // Reference: out[k*y + ky, k*x + kx, o] = b[o] + Σ_c in[y, x, c] w[c, o, ky, kx].
                let mut bound = vec![0.0; out.len()];
                let mut y_ref = vec![0.0; out.len()];
                let mut max_abs_pre_relu = 0.0f64;
                for img in 0..n {
                    for oy in 0..ho {
                        for ox in 0..wo {
                            for o in 0..cout {
                                let (y, x, ky, kx) = (oy / k, ox / k, oy % k, ox % k);
                                let at = ((img * ho + oy) * wo + ox) * cout + o;
                                let (mut sum, mut abs) = (f64::from(bias[o]), f64::from(bias[o]).abs());
                                for c in 0..cin {
                                    let xv = f64::from(input[((img * h + y) * w + x) * cin + c]);
                                    let wv = f64::from(weight[((c * cout + o) * k + ky) * k + kx]);
                                    sum += xv * wv;
                                    abs += (xv * wv).abs();
                                }
                                if let Some(r) = residual {
                                    sum += f64::from(r[at]);
                                    abs += f64::from(r[at]).abs();
                                }
                                max_abs_pre_relu = max_abs_pre_relu.max(sum.abs());
                                y_ref[at] = if relu { sum.max(0.0) } else { sum };
                                bound[at] = (gamma(cin + 2) + gamma_f64(cin + 2)) * abs;
                            }
                        }
                    }
                }
                let c = compare(&out, &y_ref, &bound);
                assert!(c.max_error_over_bound <= 1.0, "{isa:?} k{k} {cin}->{cout} {ending:?}: {c:?}");
                assert!(c.max_bound / max_abs_pre_relu < DISCRIMINATES, "{c:?}");
            }
        }
    }
}

/// Every instruction set computes the same function: on a conv whose values are small
/// integers all sums are exact in f32 whatever their order, so every set must agree with the
/// reference bit for bit.
#[test]
fn exact_integer_convs_agree_bit_for_bit() {
    let mut rng = Rng::new(7);
    let s = shape(19, 21, 3, 1, 1, [2, 9, 11]);
    let ints =
        |rng: &mut Rng, n: usize| -> Vec<f32> { (0..n).map(|_| (rng.uniform() * 7.0).floor() as f32 - 3.0).collect() };
    let input = ints(&mut rng, s.n * s.h * s.w * s.cin);
    // GEMM paths only: every product and partial sum is an integer below 2^24, so exact.
    // (Winograd's transformed weights, with 1/6, 1/12, 1/24, are not exact in f32.)
    let weight = ints(&mut rng, s.cout * s.cin * 9);
    let bias = ints(&mut rng, s.cout);
    let expected: Vec<f32> =
        conv_reference(&s, &input, &weight, &bias, None, false).y.iter().map(|v| *v as f32).collect();
    let spec = ConvSpec { in_channels: s.cin, out_channels: s.cout, kernel: 3, stride: 1, padding: 1 };
    for isa in Isa::available() {
        let conv = PackedConv2d::with_options(
            &weight,
            &bias,
            spec,
            PackOptions { isa: Some(isa), algorithm: Some(Algorithm::Im2col) },
        )
        .expect("valid spec");
        let mut out = vec![0.0; expected.len()];
        conv.forward(&input, [s.n, s.h, s.w], &mut out, Epilogue::bias()).expect("sizes match");
        assert_eq!(out, expected, "{isa:?}");
    }
}

/// A linear layer's test data: `rows` input rows of `cin`, weights and bias for `cout` outputs,
/// a residual, and the 1x1 spec.
struct LinearCase {
    input: Vec<f32>,
    weight: Vec<f32>,
    bias: Vec<f32>,
    residual: Vec<f32>,
    spec: ConvSpec,
}

impl LinearCase {
    fn new(seed: u64, rows: usize, cin: usize, cout: usize) -> Self {
        let mut rng = Rng::new(seed);
        LinearCase {
            input: rng.normals(rows * cin, 1.0),
            weight: rng.normals(cout * cin, (2.0 / cin as f64).sqrt()),
            bias: rng.normals(cout, 0.1),
            residual: rng.normals(rows * cout, 1.0),
            spec: ConvSpec { in_channels: cin, out_channels: cout, kernel: 1, stride: 1, padding: 0 },
        }
    }

    /// The layer packed for `isa`.
    fn conv(&self, isa: Isa) -> PackedConv2d {
        let options = PackOptions { isa: Some(isa), algorithm: None };
        PackedConv2d::with_options(&self.weight, &self.bias, self.spec, options).expect("valid spec")
    }
}

/// `forward_rows` (input rows made block by block by a callback) gives the same outputs, bit
/// for bit, as `forward` on the materialised rows, on every instruction set, with a residual and
/// ReLU, `C_in` above the 256-deep chunk and more rows than one block; every row is made once.
/// A conv it cannot run, and a wrong output length, are errors.
#[test]
fn rows_made_on_the_fly_equal_the_materialised_rows() {
    let (rows, cin, cout) = (1001, 300, 37);
    let case = LinearCase::new(11, rows, cin, cout);
    let (input, residual) = (&case.input, &case.residual);
    for isa in Isa::available() {
        let conv = case.conv(isa);
        let epilogue = Epilogue { residual: Some(residual), relu: true };
        let mut expected = vec![0.0; rows * cout];
        conv.forward(input, [1, rows, 1], &mut expected, epilogue).expect("sizes match");
        let made = std::sync::atomic::AtomicUsize::new(0);
        let fill = |first: usize, buf: &mut [f32]| {
            made.fetch_add(buf.len() / cin, std::sync::atomic::Ordering::Relaxed);
            buf.copy_from_slice(&input[first * cin..first * cin + buf.len()]);
        };
        let mut got = vec![f32::NAN; rows * cout];
        conv.forward_rows(rows, fill, &mut got, epilogue).expect("sizes match");
        assert_eq!(got, expected, "{isa:?}");
        assert_eq!(made.into_inner(), rows, "{isa:?}: rows made");
        let mut short = vec![0.0; rows * cout - 1];
        let err = conv.forward_rows(rows, |_, _| {}, &mut short, Epilogue::bias()).expect_err("short output");
        assert!(err.to_string().contains("output"), "{err}");
    }
    let spec3 = ConvSpec { in_channels: 4, out_channels: 4, kernel: 3, stride: 1, padding: 1 };
    let conv3 = PackedConv2d::new(&[0.5; 144], &[0.0; 4], spec3).expect("valid spec");
    let err = conv3.forward_rows(2, |_, _| {}, &mut [0.0; 8], Epilogue::bias()).expect_err("not a 1x1");
    assert!(err.to_string().contains("1x1"), "{err}");
}

/// A chain of linear layers run block by block gives every layer's values of the layers run
/// one after the other on whole buffers, bit for bit, on every instruction set: three layers
/// with residuals made per block (one `C_in` above the 256-deep chunk, one output width that
/// is no multiple of a panel), ReLUs, more rows than one block. The finish sees the last
/// layer's rows of its block; a finish that reduces them writes only its own width. Layers
/// that do not fit, a conv that is not a 1x1, a wrong output length and no layers are errors.
#[test]
fn a_chain_of_layers_equals_the_layers_one_after_the_other() {
    let mut rng = Rng::new(23);
    let rows = 1001;
    let widths = [300, 64, 45, 7];
    let input = rng.normals(rows * widths[0], 1.0);
    for isa in Isa::available() {
        let options = PackOptions { isa: Some(isa), algorithm: None };
        let mut convs = Vec::new();
        let mut residuals = Vec::new();
        for w in widths.windows(2) {
            let (cin, cout) = (w[0], w[1]);
            let weight = rng.normals(cout * cin, (2.0 / cin as f64).sqrt());
            let bias = rng.normals(cout, 0.1);
            let spec = ConvSpec { in_channels: cin, out_channels: cout, kernel: 1, stride: 1, padding: 0 };
            convs.push(PackedConv2d::with_options(&weight, &bias, spec, options).expect("valid spec"));
            residuals.push(rng.normals(rows * cout, 1.0));
        }
        // The layers one after the other on whole buffers; the middle one without a residual.
        let mut x = input.clone();
        for (i, conv) in convs.iter().enumerate() {
            let cout = conv.spec().out_channels;
            let mut y = vec![f32::NAN; rows * cout];
            let residual = (i != 1).then_some(residuals[i].as_slice());
            let epilogue = Epilogue { residual, relu: i + 1 < convs.len() };
            conv.forward(&x, [1, rows, 1], &mut y, epilogue).expect("sizes match");
            x = y;
        }
        let fill = |first: usize, buf: &mut [f32]| {
            buf.copy_from_slice(&input[first * widths[0]..first * widths[0] + buf.len()]);
        };
        let residual_of = |i: usize| {
            let (r, cout) = (&residuals[i], widths[i + 1]);
            move |first: usize, buf: &mut [f32]| buf.copy_from_slice(&r[first * cout..first * cout + buf.len()])
        };
        let (r0, r2) = (residual_of(0), residual_of(2));
        let layers = [
            ChainLayer { conv: &convs[0], residual: Some(&r0), relu: true },
            ChainLayer { conv: &convs[1], residual: None, relu: true },
            ChainLayer { conv: &convs[2], residual: Some(&r2), relu: false },
        ];
        let last = widths[3];
        let mut got = vec![f32::NAN; rows * last];
        forward_chain(&layers, rows, fill, &mut got, last, |_, rows, out| out.copy_from_slice(rows))
            .expect("the layers fit");
        assert_eq!(got, x, "{isa:?}");
        // A finish of its own: the sum of each row's values, one per row.
        let mut sums = vec![f32::NAN; rows];
        let sum_rows = |_: usize, rows: &[f32], out: &mut [f32]| {
            for (row, o) in rows.chunks_exact(last).zip(out) {
                *o = row.iter().sum();
            }
        };
        forward_chain(&layers, rows, fill, &mut sums, 1, sum_rows).expect("the layers fit");
        let expected: Vec<f32> = x.chunks_exact(last).map(|r| r.iter().sum()).collect();
        assert_eq!(sums, expected, "{isa:?}");

        let err = forward_chain(&layers, rows, fill, &mut vec![0.0; rows * last - 1], last, |_, _, _| {})
            .expect_err("short output");
        assert!(err.to_string().contains("output"), "{err}");
        let swapped = [
            ChainLayer { conv: &convs[0], residual: None, relu: true },
            ChainLayer { conv: &convs[2], residual: None, relu: true },
        ];
        let err = forward_chain(&swapped, rows, fill, &mut got, last, |_, _, _| {}).expect_err("64 into 45");
        assert!(err.to_string().contains("layer 1") && err.to_string().contains("64"), "{err}");
    }
    let none: [ChainLayer<'_>; 0] = [];
    let err = forward_chain(&none, 1, |_, _| {}, &mut [0.0], 1, |_, _, _| {}).expect_err("no layers");
    assert!(err.to_string().contains("needs a layer"), "{err}");
    let spec3 = ConvSpec { in_channels: 4, out_channels: 4, kernel: 3, stride: 1, padding: 1 };
    let conv3 = PackedConv2d::new(&[0.5; 144], &[0.0; 4], spec3).expect("valid spec");
    let layers = [ChainLayer { conv: &conv3, residual: None, relu: false }];
    let err = forward_chain(&layers, 2, |_, _| {}, &mut [0.0; 8], 4, |_, _, _| {}).expect_err("not a 1x1");
    assert!(err.to_string().contains("1x1"), "{err}");
}

/// One output channel of a linear layer, packed as a layer of its own, gives that channel of
/// the whole layer's output bit for bit (bias, residual and ReLU included), on every
/// instruction set, for channels in the first, a middle and the last (partial) panel; a
/// channel past the last one is an error.
#[test]
fn one_output_channel_is_that_channel_of_the_layer() {
    let (rows, cin, cout) = (203, 300, 37);
    let case = LinearCase::new(29, rows, cin, cout);
    let (input, residual) = (&case.input, &case.residual);
    for isa in Isa::available() {
        let conv = case.conv(isa);
        let mut all = vec![f32::NAN; rows * cout];
        conv.forward(input, [1, rows, 1], &mut all, Epilogue { residual: Some(residual), relu: true })
            .expect("sizes match");
        for o in [0, 17, cout - 1] {
            let one = conv.output_channel(o).expect("a channel of the layer");
            assert_eq!(one.spec().out_channels, 1);
            let column_residual: Vec<f32> = residual.chunks_exact(cout).map(|r| r[o]).collect();
            let mut got = vec![f32::NAN; rows];
            let epilogue = Epilogue { residual: Some(&column_residual), relu: true };
            one.forward(input, [1, rows, 1], &mut got, epilogue).expect("sizes match");
            let expected: Vec<f32> = all.chunks_exact(cout).map(|r| r[o]).collect();
            assert_eq!(got, expected, "{isa:?}, channel {o}");
        }
        let err = conv.output_channel(cout).expect_err("past the last channel");
        assert!(err.to_string().contains("out_channels"), "{err}");
    }
}
