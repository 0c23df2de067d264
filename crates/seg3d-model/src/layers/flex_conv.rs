//! [`FusedConvBackend::packed_conv2d`] on flex: seg3d-kernels' channels-last kernels on the
//! weights packed at load, with the bias, residual and ReLU fused into the store of each output
//! tile. (Flex's [`FusedConvBackend::fused_conv2d`], on weight tensors, is the trait's: Burn's.)
//! [`FusedConvBackend::packed_conv_transpose2d`] likewise, for the mask head's transposed conv.
//!
//! Burn's tensors stay NCHW to every other op; only their memory changes. The output is written
//! NHWC and handed back as the permuted view `[n, h, w, c] -> [n, c, h, w]` of that buffer, so
//! the next conv (or the residual of a block) finds its input already channels-last and reads it
//! in place. Any other layout is copied to NHWC once, here.

use burn::backend::flex::{Flex, FlexTensor, Layout};
use burn::backend::tensor::FloatTensor;
use burn::backend::{Bytes, DType, Shape};
use seg3d_kernels::{Epilogue, PackedConv2d, PackedConvTranspose2d};

use super::fused_conv::FusedConvBackend;

/// `x` (logically NCHW) with its memory channels-last and dense: `x` itself when it already is
/// (the output of a previous conv), else a copy.
pub(super) fn channels_last(x: &FlexTensor) -> FlexTensor {
    let nhwc = x.permute(&[0, 2, 3, 1]);
    if nhwc.is_contiguous() { nhwc } else { nhwc.to_contiguous() }
}

/// The shape of a rank-4 tensor.
pub(super) fn dims4(what: &str, x: &FlexTensor) -> Result<[usize; 4], String> {
    let dims = x.layout().shape().to_vec();
    dims.try_into().map_err(|d: Vec<usize>| format!("{what} has rank {}, not 4", d.len()))
}

/// The f32 values of a dense tensor.
pub(super) fn values<'a>(what: &str, x: &'a FlexTensor) -> Result<&'a [f32], String> {
    x.as_slice::<f32>().ok_or_else(|| format!("{what} is {:?}, not dense f32", x.dtype()))
}

/// That `t` holds f32, which is all the kernels take.
pub(super) fn check_f32(what: &str, t: &FlexTensor) -> Result<(), String> {
    if t.dtype() == DType::F32 { Ok(()) } else { Err(format!("{what} is {:?}; the kernels take f32", t.dtype())) }
}

/// The NHWC buffer `out` of shape `nhwc` as the logically NCHW tensor Burn's ops see: a
/// permuted view, its memory channels-last.
pub(super) fn nchw_view_of_nhwc(out: Vec<f32>, nhwc: [usize; 4]) -> FlexTensor {
    let layout = Layout::contiguous(Shape::from(nhwc.to_vec()));
    FlexTensor::new(Bytes::from_elems(out), layout, DType::F32).permute(&[0, 3, 1, 2])
}

/// Runs `packed` on `x` with the epilogue, or says why the input does not fit the layer.
fn run(packed: &PackedConv2d, x: &FlexTensor, residual: Option<&FlexTensor>, relu: bool) -> Result<FlexTensor, String> {
    check_f32("input", x)?;
    if let Some(r) = residual {
        check_f32("residual", r)?;
    }
    let [n, c, h, w] = dims4("input", x)?;
    let spec = packed.spec();
    if c != spec.in_channels {
        return Err(format!("input has {c} channels"));
    }
    let [ho, wo] = packed.output_hw([h, w]).map_err(|e| e.to_string())?;
    let cout = spec.out_channels;
    let input = channels_last(x);
    let residual = match residual {
        Some(r) if dims4("residual", r)? != [n, cout, ho, wo] => {
            return Err(format!("residual is {:?}, the output {:?}", r.layout().shape(), [n, cout, ho, wo]));
        }
        Some(r) => Some(channels_last(r)),
        None => None,
    };
    let residual = residual.as_ref().map(|r| values("residual", r)).transpose()?;
    let epilogue = Epilogue { residual, relu };
    // A new buffer that the kernel fills without zeroing it first.
    let out = packed.forward_vec(values("input", &input)?, [n, h, w], epilogue).map_err(|e| e.to_string())?;
    Ok(nchw_view_of_nhwc(out, [n, ho, wo, cout]))
}

/// Runs the transposed conv `packed` on `x`, then ReLU if `relu`, or says why the input does
/// not fit the layer.
fn run_transpose(packed: &PackedConvTranspose2d, x: &FlexTensor, relu: bool) -> Result<FlexTensor, String> {
    check_f32("input", x)?;
    let [n, c, h, w] = dims4("input", x)?;
    let spec = packed.spec();
    if c != spec.in_channels {
        return Err(format!("input has {c} channels"));
    }
    let [ho, wo] = packed.output_hw([h, w]);
    let input = channels_last(x);
    let epilogue = Epilogue { residual: None, relu };
    let out = packed.forward_vec(values("input", &input)?, [n, h, w], epilogue).map_err(|e| e.to_string())?;
    Ok(nchw_view_of_nhwc(out, [n, ho, wo, spec.out_channels]))
}

/// The model's layers are wired so that each conv gets f32 NCHW input of its channel count and
/// a residual of its output's shape; anything else is a bug in that wiring, reported as such.
fn run_or_panic(packed: &PackedConv2d, x: &FlexTensor, residual: Option<&FlexTensor>, relu: bool) -> FlexTensor {
    run(packed, x, residual, relu)
        .unwrap_or_else(|why| panic!("conv {:?} on flex: {why} (a bug in the model's wiring)", packed.spec()))
}

impl FusedConvBackend for Flex {
    fn packed_conv2d(x: FloatTensor<Self>, packed: &PackedConv2d, relu: bool) -> FloatTensor<Self> {
        run_or_panic(packed, &x, None, relu)
    }

    fn packed_conv2d_residual(
        x: FloatTensor<Self>,
        residual: FloatTensor<Self>,
        packed: &PackedConv2d,
        relu: bool,
    ) -> FloatTensor<Self> {
        run_or_panic(packed, &x, Some(&residual), relu)
    }

    fn packed_conv_transpose2d(x: FloatTensor<Self>, packed: &PackedConvTranspose2d, relu: bool) -> FloatTensor<Self> {
        run_transpose(packed, &x, relu).unwrap_or_else(|why| {
            panic!("transposed conv {:?} on flex: {why} (a bug in the model's wiring)", packed.spec())
        })
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use burn::backend::flex::Flex;
    use burn::tensor::ops::ConvOptions;
    use burn::tensor::{Device, Tensor};
    use seg3d_kernels::{Algorithm, ConvSpec, PackOptions, PackedConv2d};

    use crate::host_device::{floats, to_device};
    use crate::layers::fused_conv::{fused_conv2d, packed_conv2d};
    use crate::test_values::values;

    /// The conv in f64, NCHW, then `+ residual`, then ReLU: the exact result of the f32 inputs.
    fn reference(
        x: &[f32],
        [n, h, w]: [usize; 3],
        wt: &[f32],
        b: &[f32],
        s: ConvSpec,
        r: Option<&[f32]>,
        relu: bool,
    ) -> Vec<f64> {
        let [ho, wo] = s.output_hw([h, w]).expect("valid test shape");
        let (ci, co, k) = (s.in_channels, s.out_channels, s.kernel);
        let mut out = vec![0.0f64; n * co * ho * wo];
        for img in 0..n {
            for o in 0..co {
                for y in 0..ho {
                    for xo in 0..wo {
                        let mut acc = f64::from(b[o]);
                        for c in 0..ci {
                            for ky in 0..k {
                                for kx in 0..k {
                                    let iy = (s.stride * y + ky) as isize - s.padding as isize;
                                    let ix = (s.stride * xo + kx) as isize - s.padding as isize;
                                    if iy < 0 || ix < 0 || iy >= h as isize || ix >= w as isize {
                                        continue;
                                    }
                                    let xi = x[((img * ci + c) * h + iy as usize) * w + ix as usize];
                                    acc += f64::from(xi) * f64::from(wt[((o * ci + c) * k + ky) * k + kx]);
                                }
                            }
                        }
                        let at = ((img * co + o) * ho + y) * wo + xo;
                        if let Some(r) = r {
                            acc += f64::from(r[at]);
                        }
                        out[at] = if relu { acc.max(0.0) } else { acc };
                    }
                }
            }
        }
        out
    }

    struct Layer {
        spec: ConvSpec,
        weight: Vec<f32>,
        bias: Vec<f32>,
        packed: Arc<PackedConv2d>,
    }

    fn layer(spec: ConvSpec, seed: u32) -> Layer {
        let weight = values(spec.out_channels * spec.in_channels * spec.kernel * spec.kernel, seed);
        let bias = values(spec.out_channels, seed + 1);
        let packed = Arc::new(PackedConv2d::new(&weight, &bias, spec).expect("packs"));
        Layer { spec, weight, bias, packed }
    }

    /// The layer through the packed op (`packed`, flex only) or through Burn's weight tensors.
    fn run(l: &Layer, x: Tensor<4>, r: Option<Tensor<4>>, relu: bool, packed: bool, device: &Device) -> Tensor<4> {
        if packed {
            return packed_conv2d(x, r, &l.packed, relu);
        }
        let s = l.spec;
        let weight = to_device(l.weight.clone(), s.weight_shape(), device);
        let bias = to_device(l.bias.clone(), [s.out_channels], device);
        let options = ConvOptions::new([s.stride; 2], [s.padding; 2], [1, 1], 1);
        fused_conv2d(x, weight, bias, r, &options, relu)
    }

    fn max_abs(v: &[f32]) -> f64 {
        v.iter().fold(0.0f64, |m, x| m.max(f64::from(x.abs())))
    }

    /// The largest `|got - exact|`, and that it is within `bound`.
    fn check(what: &str, got: &[f32], exact: &[f64], bound: f64) {
        assert_eq!(got.len(), exact.len(), "{what}: length");
        let err = got.iter().zip(exact).fold(0.0f64, |m, (g, e)| m.max((f64::from(*g) - e).abs()));
        assert!(err <= bound, "{what}: error {err:.3e} above the bound {bound:.3e}");
    }

    /// A bound for any summation order of the same taps (Burn's conv): the kernel crate's GEMM
    /// bound `γ_{k²C_in+2} (Σ|w||x| + |b| + |r|)`, evaluated by an im2col packing.
    fn gemm_bound(l: &Layer, x_max: f64, r_max: f64) -> f64 {
        let options = PackOptions { isa: None, algorithm: Some(Algorithm::Im2col) };
        PackedConv2d::with_options(&l.weight, &l.bias, l.spec, options).expect("packs").error_bound(x_max, r_max)
    }

    /// Every algorithm of the kernels through the extension op on flex, chained as in the
    /// model (each conv reads the previous one's channels-last output in place), with the
    /// residual and ReLU epilogues; each layer is within its documented error bound of the
    /// exact conv of its actual f32 input, and Burn's path (ndarray, and flex on weight
    /// tensors) within the bound of any summation order.
    #[test]
    fn fused_convs_match_the_exact_conv_within_their_bounds() {
        let (n, h, w) = (2, 13, 10);
        let specs = [
            ConvSpec { in_channels: 3, out_channels: 16, kernel: 7, stride: 2, padding: 3 }, // im2col
            ConvSpec { in_channels: 16, out_channels: 24, kernel: 3, stride: 1, padding: 1 }, // Winograd
            ConvSpec { in_channels: 24, out_channels: 24, kernel: 1, stride: 1, padding: 0 }, // GEMM, + residual
            ConvSpec { in_channels: 24, out_channels: 8, kernel: 3, stride: 2, padding: 1 }, // im2col stride 2
            ConvSpec { in_channels: 8, out_channels: 8, kernel: 1, stride: 2, padding: 0 },  // strided GEMM
        ];
        #[allow(deprecated)] // ndarray is deprecated upstream but still one of our backends
        let backends = [Device::flex(), Device::ndarray()];
        for device in backends {
            let packed = device == Device::flex();
            let mut x_host = values(n * 3 * h * w, 7);
            let mut dims = [n, h, w];
            let mut x = to_device(x_host.clone(), [n, 3, h, w], &device);
            for (i, &spec) in specs.iter().enumerate() {
                let l = layer(spec, 100 + i as u32);
                let [ho, wo] = spec.output_hw([dims[1], dims[2]]).expect("valid");
                let residual = (i == 2).then(|| values(n * spec.out_channels * ho * wo, 55));
                let r_tensor = residual.clone().map(|r| to_device(r, [n, spec.out_channels, ho, wo], &device));
                let relu = i != 4;
                let y = run(&l, x, r_tensor, relu, packed, &device);
                assert_eq!(y.dims(), [n, spec.out_channels, ho, wo], "layer {i}: shape");
                if packed {
                    // The output's memory is channels-last, so the next conv reads it in place.
                    let memory = y.clone().try_into_primitive::<Flex>().expect("a flex tensor");
                    assert!(memory.permute(&[0, 2, 3, 1]).is_contiguous(), "layer {i}: output memory is not NHWC");
                }
                let y_host = floats(y.clone()).expect("reads back");
                let exact = reference(&x_host, dims, &l.weight, &l.bias, spec, residual.as_deref(), relu);
                let (x_max, r_max) = (max_abs(&x_host), residual.as_deref().map_or(0.0, max_abs));
                let bound = if packed { l.packed.error_bound(x_max, r_max) } else { gemm_bound(&l, x_max, r_max) };
                check(&format!("{device:?} layer {i} ({:?})", l.packed.algorithm()), &y_host, &exact, bound);
                if packed {
                    // Burn's own conv on flex, on weight tensors, on the same input.
                    let x_again = to_device(x_host.clone(), [n, spec.in_channels, dims[1], dims[2]], &device);
                    let r_again = residual.clone().map(|r| to_device(r, [n, spec.out_channels, ho, wo], &device));
                    let burn = floats(run(&l, x_again, r_again, relu, false, &device)).expect("reads back");
                    check(&format!("flex Burn conv layer {i}"), &burn, &exact, gemm_bound(&l, x_max, r_max));
                }
                x_host = y_host;
                dims = [n, ho, wo];
                x = y;
            }
        }
    }
}
