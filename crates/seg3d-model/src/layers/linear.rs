//! A fully connected layer loaded from a PyTorch `nn.Linear` (weight `[out, in]`; the point
//! head builds its own from kernel-size-1 `nn.Conv1d`s). On flex it runs as a 1x1 convolution
//! over the rows on weights packed once at load for seg3d-kernels (PyTorch's `[out, in]` is the
//! OIHW layout of that conv), with the bias, a residual and the ReLU fused; elsewhere on Burn
//! tensors of its weights, transposed once at load to Burn's `[in, out]`. Either way the
//! weights are held once.

use std::sync::Arc;

use burn::module::{Module, Param};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor};
use seg3d_kernels::{ConvSpec, PackedConv2d};

use crate::error::Result;
use crate::host_device::to_device;
use crate::layers::fused_conv::packed_conv2d;
use crate::weights::WeightScope;

/// `y = x W + b`.
#[derive(Module, Debug)]
pub struct LinearLayer {
    weight: Option<Param<Tensor<2>>>,
    bias: Option<Param<Tensor<1>>>,
    #[module(skip)]
    packed: Option<Arc<PackedConv2d>>,
}

impl LinearLayer {
    /// Loads `weight` `[out, in]` and `bias` `[out]` of `w`.
    pub fn load(w: &WeightScope<'_>, inputs: usize, outputs: usize, device: &Device) -> Result<Self> {
        let weight = w.host("weight", &[outputs, inputs])?;
        Self::from_host(w, weight, inputs, outputs, device)
    }

    fn from_host(
        w: &WeightScope<'_>,
        weight: Vec<f32>,
        inputs: usize,
        outputs: usize,
        device: &Device,
    ) -> Result<Self> {
        let b = w.host("bias", &[outputs])?;
        Self::from_weights(weight, b, inputs, outputs, device)
    }

    /// The layer of host `weight` `[outputs, inputs]` (PyTorch's layout) and `b` `[outputs]`.
    pub fn from_weights(weight: Vec<f32>, b: Vec<f32>, inputs: usize, outputs: usize, device: &Device) -> Result<Self> {
        if *device == Device::flex() {
            let spec = ConvSpec::same(inputs, outputs, 1, 1);
            let packed = Arc::new(PackedConv2d::new(&weight, &b, spec)?);
            return Ok(LinearLayer { weight: None, bias: None, packed: Some(packed) });
        }
        Ok(LinearLayer {
            weight: Some(Param::from_tensor(to_device(
                transposed(&weight, outputs, inputs),
                [inputs, outputs],
                device,
            ))),
            bias: Some(Param::from_tensor(to_device(b, [outputs], device))),
            packed: None,
        })
    }

    /// `x W + b` on `[N, in]`, then `+ residual` (`[N, out]`) if given, then ReLU if `relu`.
    fn apply(&self, x: Tensor<2>, residual: Option<Tensor<2>>, relu_after: bool) -> Tensor<2> {
        match (&self.packed, &self.weight, &self.bias) {
            (Some(packed), _, _) => {
                let [n, inputs] = x.dims();
                let outputs = packed.spec().out_channels;
                let residual = residual.map(|r| r.reshape([n, outputs, 1, 1]));
                let y = packed_conv2d(x.reshape([n, inputs, 1, 1]), residual, packed, relu_after);
                y.reshape([n, outputs])
            }
            (None, Some(weight), Some(bias)) => {
                let mut y = burn::tensor::module::linear(x, weight.val(), Some(bias.val()));
                if let Some(r) = residual {
                    y = y + r;
                }
                if relu_after { relu(y) } else { y }
            }
            (None, _, _) => unreachable!("a linear layer is built with its packed weights or its weight tensors"),
        }
    }

    /// Applies the layer to `[N, in]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        self.apply(x, None, false)
    }

    /// `relu(x W + b)`, the ReLU fused on flex.
    pub fn forward_relu(&self, x: Tensor<2>) -> Tensor<2> {
        self.apply(x, None, true)
    }

    /// `x W + b + residual` (`[N, out]`), then ReLU if `relu_after`, fused on flex.
    pub fn forward_residual(&self, x: Tensor<2>, residual: Tensor<2>, relu_after: bool) -> Tensor<2> {
        self.apply(x, Some(residual), relu_after)
    }

    /// The weights packed for seg3d-kernels (flex), for a caller that runs the layer inside a
    /// kernel of its own ([`seg3d_kernels::forward_chain`]); `None` on the other backends.
    pub fn packed(&self) -> Option<&PackedConv2d> {
        self.packed.as_deref()
    }
}

/// `[rows, cols]` row-major to `[cols, rows]`, in cache-sized blocks.
fn transposed(m: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    const B: usize = 32;
    let mut t = vec![0.0f32; m.len()];
    for r0 in (0..rows).step_by(B) {
        for c0 in (0..cols).step_by(B) {
            for r in r0..(r0 + B).min(rows) {
                for c in c0..(c0 + B).min(cols) {
                    t[c * rows + r] = m[r * cols + c];
                }
            }
        }
    }
    t
}
