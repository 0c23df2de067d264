//! A 2D convolution with bias, loaded from a weights file, optionally with a frozen batch norm
//! folded into its weights. It runs through the fused conv ops ([`super::fused_conv`]): on flex
//! on its weights packed once here, at load, for seg3d-kernels (and then only those are kept),
//! elsewhere on Burn tensors of its weights.

use std::sync::Arc;

use burn::module::{Module, Param};
use burn::tensor::ops::ConvOptions;
use burn::tensor::{Device, Tensor};
pub use seg3d_kernels::ConvSpec;
use seg3d_kernels::PackedConv2d;

use crate::error::Result;
use crate::host_device::to_device;
use crate::layers::frozen_batch_norm::FrozenBatchNorm;
use crate::layers::fused_conv::{fused_conv2d, packed_conv2d};
use crate::weights::WeightScope;

/// A 2D convolution with bias (batch norm already folded in where there was one).
///
/// Its weights are held once: packed for the CPU kernels when loaded on flex (`packed`), as
/// Burn tensors on the other backends (`weight`, `bias`).
#[derive(Module, Debug)]
pub struct Conv2dLayer {
    weight: Option<Param<Tensor<4>>>,
    bias: Option<Param<Tensor<1>>>,
    #[module(skip)]
    options: ConvOptions<2>,
    #[module(skip)]
    packed: Option<Arc<PackedConv2d>>,
}

impl Conv2dLayer {
    /// Loads the conv described by `spec` from `weight` and `bias` of `w`.
    pub fn load(w: &WeightScope<'_>, spec: ConvSpec, device: &Device) -> Result<Self> {
        let weight = w.host("weight", &spec.weight_shape())?;
        let bias = w.host("bias", &[spec.out_channels])?;
        Self::from_host(weight, bias, spec, device)
    }

    /// Loads the bias-free conv `weight` of `conv` followed by the frozen batch norm of `bn`,
    /// folded into one conv: `w' = w * scale` per output channel, bias `shift`.
    pub fn load_with_frozen_bn(
        conv: &WeightScope<'_>,
        bn: &WeightScope<'_>,
        eps: f32,
        spec: ConvSpec,
        device: &Device,
    ) -> Result<Self> {
        let mut weight = conv.host("weight", &spec.weight_shape())?;
        let bn = FrozenBatchNorm::load(bn, spec.out_channels, eps)?;
        let per_out = weight.len() / spec.out_channels;
        for (o, chunk) in weight.chunks_mut(per_out).enumerate() {
            chunk.iter_mut().for_each(|v| *v *= bn.scale[o]);
        }
        Self::from_host(weight, bn.shift, spec, device)
    }

    /// The layer on `device`: on flex its weights packed for seg3d-kernels (an unusable
    /// `SEG3D_CPU_ISA` is reported here, at load), elsewhere as Burn tensors.
    pub(crate) fn from_host(weight: Vec<f32>, bias: Vec<f32>, spec: ConvSpec, device: &Device) -> Result<Self> {
        let options = ConvOptions::new([spec.stride; 2], [spec.padding; 2], [1, 1], 1);
        if *device == Device::flex() {
            let packed = Arc::new(PackedConv2d::new(&weight, &bias, spec)?);
            return Ok(Conv2dLayer { weight: None, bias: None, options, packed: Some(packed) });
        }
        Ok(Conv2dLayer {
            weight: Some(Param::from_tensor(to_device(weight, spec.weight_shape(), device))),
            bias: Some(Param::from_tensor(to_device(bias, [spec.out_channels], device))),
            options,
            packed: None,
        })
    }

    /// `conv(x)`, then `+ residual` if given, then ReLU if `relu`, as one op.
    fn apply(&self, x: Tensor<4>, residual: Option<Tensor<4>>, relu: bool) -> Tensor<4> {
        match (&self.packed, &self.weight, &self.bias) {
            (Some(packed), _, _) => packed_conv2d(x, residual, packed, relu),
            (None, Some(weight), Some(bias)) => {
                fused_conv2d(x, weight.val(), bias.val(), residual, &self.options, relu)
            }
            (None, _, _) => unreachable!("a conv layer is built with its packed weights or its weight tensors"),
        }
    }

    /// Applies the convolution.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        self.apply(x, None, false)
    }

    /// `relu(conv(x))`, the ReLU fused into the conv.
    pub fn forward_relu(&self, x: Tensor<4>) -> Tensor<4> {
        self.apply(x, None, true)
    }

    /// `conv(x) + residual`, then ReLU if `relu`, fused into the conv (`residual` has the
    /// output's shape).
    pub fn forward_residual(&self, x: Tensor<4>, residual: Tensor<4>, relu: bool) -> Tensor<4> {
        self.apply(x, Some(residual), relu)
    }
}
