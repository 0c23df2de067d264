//! The model's convolution ops, a Burn backend extension ([`FusedConvBackend`], generated for
//! [`Dispatch`] by `#[backend_extension]`): `conv + bias`, then an optional residual add, then
//! an optional ReLU, as one call.
//!
//! Two ops, one per way a layer holds its weights:
//! - [`FusedConvBackend::fused_conv2d`] takes Burn tensors of the weights: ndarray and wgpu
//!   (the cubecl backend) run Burn's `conv2d` followed by the add and the ReLU (the trait's
//!   default body), and so does flex wherever it is given tensors;
//! - [`FusedConvBackend::packed_conv2d`] takes only the weights packed once at load for
//!   seg3d-kernels ([`PackedConv2d`], see `flex_conv.rs`): flex's path. A layer loaded on flex
//!   keeps no other copy of its weights, so the packed weights are the only ones in memory.
//!
//! [`FusedConvBackend::packed_conv_transpose2d`] is the same for the mask head's transposed conv
//! (kernel = stride, no padding; [`PackedConvTranspose2d`]): flex runs it on seg3d-kernels,
//! the other backends never get packed weights and run Burn's `conv_transpose2d`
//! ([`crate::layers::conv_transpose`]).

// ndarray is deprecated upstream but still one of our backends; the generated dispatch names it.
#![allow(deprecated)]

use burn::backend::ops::ConvOptions;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Backend, Dispatch, backend_extension};
use burn::tensor::Tensor;
use seg3d_kernels::{PackedConv2d, PackedConvTranspose2d};

/// `conv2d(x, weight, bias)`, then `+ residual`, then ReLU, on Burn's primitives.
fn burn_conv<B: Backend>(
    x: FloatTensor<B>,
    weight: FloatTensor<B>,
    bias: FloatTensor<B>,
    residual: Option<FloatTensor<B>>,
    options: &ConvOptions<2>,
    relu: bool,
) -> FloatTensor<B> {
    let mut y = B::conv2d(x, weight, Some(bias), options.clone());
    if let Some(r) = residual {
        y = B::float_add(y, r);
    }
    if relu { B::relu(y) } else { y }
}

/// A convolution with its epilogue fused: `y = conv(x, weight) + bias`, then `y += residual`
/// (of the output's shape) if given, then `y = max(y, 0)` if `relu`. Tensors are NCHW as
/// everywhere in Burn; on flex the packed op's output memory is channels-last (a permuted
/// view), which the next conv reads without a copy.
///
/// Each op comes in two forms, without and with the residual (`_residual`), since an extension
/// op's tensor arguments cannot be optional.
#[backend_extension(Flex, NdArray, Cube)]
pub trait FusedConvBackend: Backend {
    /// The conv on Burn tensors of its OIHW `weight` and its `bias`, with `options` (stride
    /// and padding; dilation 1, groups 1).
    fn fused_conv2d(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        options: &ConvOptions<2>,
        relu: bool,
    ) -> FloatTensor<Self> {
        burn_conv::<Self>(x, weight, bias, None, options, relu)
    }

    /// [`FusedConvBackend::fused_conv2d`] with `+ residual` before the ReLU.
    fn fused_conv2d_residual(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        residual: FloatTensor<Self>,
        options: &ConvOptions<2>,
        relu: bool,
    ) -> FloatTensor<Self> {
        burn_conv::<Self>(x, weight, bias, Some(residual), options, relu)
    }

    /// The conv on the weights packed for seg3d-kernels. Only flex runs these kernels, and
    /// only layers loaded on flex pack their weights ([`crate::layers::conv`]), so no other
    /// backend is ever handed packed weights.
    fn packed_conv2d(x: FloatTensor<Self>, packed: &PackedConv2d, relu: bool) -> FloatTensor<Self> {
        let _ = (x, relu);
        not_flex(&packed.spec())
    }

    /// [`FusedConvBackend::packed_conv2d`] with `+ residual` before the ReLU.
    fn packed_conv2d_residual(
        x: FloatTensor<Self>,
        residual: FloatTensor<Self>,
        packed: &PackedConv2d,
        relu: bool,
    ) -> FloatTensor<Self> {
        let _ = (x, residual, relu);
        not_flex(&packed.spec())
    }

    /// The transposed conv on its weights packed for seg3d-kernels, `y = deconv(x) + bias`,
    /// then ReLU if `relu`; as for [`FusedConvBackend::packed_conv2d`], only flex gets here.
    fn packed_conv_transpose2d(x: FloatTensor<Self>, packed: &PackedConvTranspose2d, relu: bool) -> FloatTensor<Self> {
        let _ = (x, relu);
        not_flex(&packed.spec())
    }
}

/// The packed ops' body on the backends that never get packed weights.
fn not_flex(spec: &dyn std::fmt::Debug) -> ! {
    unreachable!("weights packed for the CPU kernels reached a backend other than flex ({spec:?})")
}

impl FusedConvBackend for burn::backend::NdArray {}

impl FusedConvBackend for burn::backend::Cube {}

/// [`FusedConvBackend::fused_conv2d`] (or `_residual`) on high-level tensors.
pub(crate) fn fused_conv2d(
    x: Tensor<4>,
    weight: Tensor<4>,
    bias: Tensor<1>,
    residual: Option<Tensor<4>>,
    options: &ConvOptions<2>,
    relu: bool,
) -> Tensor<4> {
    let (x, weight, bias) = (x.into_dispatch(), weight.into_dispatch(), bias.into_dispatch());
    Tensor::from_dispatch(match residual {
        Some(r) => {
            <Dispatch as FusedConvBackend>::fused_conv2d_residual(x, weight, bias, r.into_dispatch(), options, relu)
        }
        None => <Dispatch as FusedConvBackend>::fused_conv2d(x, weight, bias, options, relu),
    })
}

/// [`FusedConvBackend::packed_conv2d`] (or `_residual`) on high-level tensors (flex tensors only).
pub(crate) fn packed_conv2d(x: Tensor<4>, residual: Option<Tensor<4>>, packed: &PackedConv2d, relu: bool) -> Tensor<4> {
    let x = x.into_dispatch();
    Tensor::from_dispatch(match residual {
        Some(r) => <Dispatch as FusedConvBackend>::packed_conv2d_residual(x, r.into_dispatch(), packed, relu),
        None => <Dispatch as FusedConvBackend>::packed_conv2d(x, packed, relu),
    })
}

/// [`FusedConvBackend::packed_conv_transpose2d`] on high-level tensors (flex tensors only).
pub(crate) fn packed_conv_transpose2d(x: Tensor<4>, packed: &PackedConvTranspose2d, relu: bool) -> Tensor<4> {
    Tensor::from_dispatch(<Dispatch as FusedConvBackend>::packed_conv_transpose2d(x.into_dispatch(), packed, relu))
}
