//! A transposed convolution whose kernel equals its stride, without padding (the mask head's
//! 2x2/2 deconv), loaded from a weights file in PyTorch's `ConvTranspose2d` layout `[C_in,
//! C_out, k, k]`. On flex its weights are packed once, at load, for seg3d-kernels (then only
//! those are kept) and it runs as `k` GEMMs on channels-last memory with the bias and ReLU fused
//! ([`crate::layers::fused_conv`]); elsewhere it is Burn's `conv_transpose2d` on tensors of its
//! weights.

use std::sync::Arc;

use burn::module::{Module, Param};
use burn::tensor::activation::relu;
use burn::tensor::module::conv_transpose2d;
use burn::tensor::ops::ConvTransposeOptions;
use burn::tensor::{Device, Tensor};
pub use seg3d_kernels::ConvTransposeSpec;
use seg3d_kernels::PackedConvTranspose2d;

use crate::error::Result;
use crate::host_device::to_device;
use crate::layers::fused_conv::packed_conv_transpose2d;
use crate::weights::WeightScope;

/// A transposed conv with bias, kernel = stride, no padding. Its weights are held once: packed
/// for the CPU kernels when loaded on flex (`packed`), as Burn tensors on the other backends.
#[derive(Module, Debug)]
pub struct ConvTranspose2dLayer {
    weight: Option<Param<Tensor<4>>>,
    bias: Option<Param<Tensor<1>>>,
    #[module(skip)]
    packed: Option<Arc<PackedConvTranspose2d>>,
}

/// The weight shape `[C_in, C_out, k, k]` of `spec`.
fn weight_shape(spec: ConvTransposeSpec) -> [usize; 4] {
    [spec.in_channels, spec.out_channels, spec.kernel, spec.kernel]
}

impl ConvTranspose2dLayer {
    /// Loads the transposed conv described by `spec` from `weight` and `bias` of `w`.
    pub fn load(w: &WeightScope<'_>, spec: ConvTransposeSpec, device: &Device) -> Result<Self> {
        let weight = w.host("weight", &weight_shape(spec))?;
        let bias = w.host("bias", &[spec.out_channels])?;
        Self::from_host(weight, bias, spec, device)
    }

    /// The layer on `device`: on flex its weights packed for seg3d-kernels (an unusable
    /// `SEG3D_CPU_ISA` is reported here, at load), elsewhere as Burn tensors.
    pub(crate) fn from_host(
        weight: Vec<f32>,
        bias: Vec<f32>,
        spec: ConvTransposeSpec,
        device: &Device,
    ) -> Result<Self> {
        if *device == Device::flex() {
            let packed = Arc::new(PackedConvTranspose2d::new(&weight, &bias, spec)?);
            return Ok(ConvTranspose2dLayer { weight: None, bias: None, packed: Some(packed) });
        }
        Ok(ConvTranspose2dLayer {
            weight: Some(Param::from_tensor(to_device(weight, weight_shape(spec), device))),
            bias: Some(Param::from_tensor(to_device(bias, [spec.out_channels], device))),
            packed: None,
        })
    }

    /// `relu(deconv(x) + bias)`: `[n, C_in, h, w]` to `[n, C_out, k*h, k*w]`, the ReLU fused on
    /// flex.
    pub fn forward_relu(&self, x: Tensor<4>) -> Tensor<4> {
        match (&self.packed, &self.weight, &self.bias) {
            (Some(packed), _, _) => packed_conv_transpose2d(x, packed, true),
            (None, Some(weight), Some(bias)) => {
                let k = weight.dims()[2];
                let options = ConvTransposeOptions::new([k, k], [0, 0], [0, 0], [1, 1], 1);
                relu(conv_transpose2d(x, weight.val(), Some(bias.val()), options))
            }
            (None, _, _) => unreachable!("a transposed conv layer is built with its packed weights or its tensors"),
        }
    }
}

#[cfg(test)]
mod tests {
    use burn::backend::flex::Flex;
    use burn::tensor::{Device, Tensor};
    use seg3d_kernels::{ConvTransposeSpec, PackedConvTranspose2d};

    use super::ConvTranspose2dLayer;
    use crate::host_device::{floats, to_device};
    use crate::test_values::values;

    /// NCHW values `x` of shape `[n, c, h, w]` in NHWC order.
    fn nhwc(x: &[f32], [_, c, h, w]: [usize; 4]) -> Vec<f32> {
        let mut out = vec![0.0f32; x.len()];
        for (i, v) in x.iter().enumerate() {
            let (img, ch, y, xx) = (i / (c * h * w), i / (h * w) % c, i / w % h, i % w);
            out[((img * h + y) * w + xx) * c + ch] = *v;
        }
        out
    }

    /// `relu(deconv(x) + b)` in f64, NCHW in and out: the exact result of the f32 inputs.
    /// Output pixel `(k*y + ky, k*x + kx)` is `b[o] + Σ_c x[c, y, x] w[c, o, ky, kx]`.
    fn reference(x: &[f32], [n, h, w]: [usize; 3], wt: &[f32], b: &[f32], s: ConvTransposeSpec) -> Vec<f64> {
        let (ci, co, k) = (s.in_channels, s.out_channels, s.kernel);
        let (ho, wo) = (k * h, k * w);
        let mut out = vec![0.0f64; n * co * ho * wo];
        for img in 0..n {
            for o in 0..co {
                for oy in 0..ho {
                    for ox in 0..wo {
                        let (y, ky, xi, kx) = (oy / k, oy % k, ox / k, ox % k);
                        let mut acc = f64::from(b[o]);
                        for c in 0..ci {
                            let v = x[((img * ci + c) * h + y) * w + xi];
                            acc += f64::from(v) * f64::from(wt[((c * co + o) * k + ky) * k + kx]);
                        }
                        out[((img * co + o) * ho + oy) * wo + ox] = acc.max(0.0);
                    }
                }
            }
        }
        out
    }

    /// On flex (the packed kernels) and on ndarray (Burn's `conv_transpose2d`), the layer gives
    /// `relu(deconv(x) + b)` within `γ_{C_in+2} (Σ_c |w| x̂ + |b|)` of the exact value, a bound
    /// that holds for any order of the sum (so for Burn's too); on flex its output memory is
    /// channels-last, for the predictor to read in place. Channel counts off the tile widths,
    /// two images, an input that is itself channels-last memory (a conv's output) and one that
    /// is plain NCHW.
    #[test]
    fn the_transposed_conv_is_the_exact_deconv_within_its_bound() {
        let (n, h, w) = (2, 5, 3);
        for spec in [
            ConvTransposeSpec { in_channels: 19, out_channels: 21, kernel: 2 },
            ConvTransposeSpec { in_channels: 8, out_channels: 5, kernel: 3 },
        ] {
            let (ci, co, k) = (spec.in_channels, spec.out_channels, spec.kernel);
            let weight = values(ci * co * k * k, 3);
            let bias = values(co, 4);
            let x_host = values(n * ci * h * w, 5);
            let exact = reference(&x_host, [n, h, w], &weight, &bias, spec);
            let x_max = x_host.iter().fold(0.0f64, |m, v| m.max(f64::from(v.abs())));
            let bound = PackedConvTranspose2d::new(&weight, &bias, spec).expect("packs").error_bound(x_max, 0.0);
            #[allow(deprecated)] // ndarray is deprecated upstream but still one of our backends
            for device in [Device::flex(), Device::ndarray()] {
                let layer =
                    ConvTranspose2dLayer::from_host(weight.clone(), bias.clone(), spec, &device).expect("loads");
                assert_eq!(layer.packed.is_some(), device == Device::flex(), "{device:?}: packed on flex only");
                let nchw = to_device(x_host.clone(), [n, ci, h, w], &device);
                // The same values with channels-last memory, as a conv's output on flex has them.
                let nhwc_memory: Tensor<4> =
                    to_device(nhwc(&x_host, [n, ci, h, w]), [n, h, w, ci], &device).permute([0, 3, 1, 2]);
                for (what, x) in [("NCHW input", nchw), ("channels-last input", nhwc_memory)] {
                    let y = layer.forward_relu(x);
                    assert_eq!(y.dims(), [n, co, k * h, k * w], "{device:?} {what}: shape");
                    if device == Device::flex() {
                        let memory = y.clone().try_into_primitive::<Flex>().expect("a flex tensor");
                        assert!(memory.permute(&[0, 2, 3, 1]).is_contiguous(), "{what}: output memory is not NHWC");
                    }
                    let got = floats(y).expect("reads back");
                    let err = got.iter().zip(&exact).fold(0.0f64, |m, (g, e)| m.max((f64::from(*g) - e).abs()));
                    assert!(err <= bound, "{device:?} {spec:?} {what}: error {err:.3e} above the bound {bound:.3e}");
                    assert!(got.iter().all(|v| *v >= 0.0), "{device:?} {what}: ReLU");
                }
            }
        }
    }
}
