//! Max pooling as a Burn backend extension ([`MaxPoolBackend`], generated for [`Dispatch`] by
//! `#[backend_extension]`): PyTorch's `max_pool2d` with a square window, no dilation,
//! `ceil_mode = False`.
//!
//! ndarray and wgpu (the cubecl backend) run Burn's `max_pool2d` (the trait's default body).
//! Flex runs [`seg3d_kernels::max_pool2d`] on the channels-last memory its convs write: Burn's
//! flex pooling read the stem's permuted 64 x 400 x 544 output across its strides (110 ms of a
//! 1 s backbone) and returned NCHW memory, which both first convs of `res2` then copied back to
//! channels-last. The kernel's output is channels-last too, handed back as the NCHW view Burn's
//! ops see. Max is exact, so on finite values both give the same bits (tested); on NaN the
//! kernel follows PyTorch (a NaN in the window wins).

// ndarray is deprecated upstream but still one of our backends; the generated dispatch names it.
#![allow(deprecated)]

use burn::backend::flex::{Flex, FlexTensor};
use burn::backend::tensor::FloatTensor;
use burn::backend::{Backend, Dispatch, backend_extension};
use burn::tensor::Tensor;
use seg3d_kernels::PoolSpec;

use super::flex_conv::{channels_last, check_f32, dims4, nchw_view_of_nhwc, values};

/// `max_pool2d` of an NCHW tensor with a `kernel x kernel` window, `stride` and `padding`.
#[backend_extension(Flex, NdArray, Cube)]
pub trait MaxPoolBackend: Backend {
    /// The pooling; Burn's op by default.
    fn square_max_pool2d(x: FloatTensor<Self>, kernel: usize, stride: usize, padding: usize) -> FloatTensor<Self> {
        Self::max_pool2d(x, [kernel; 2], [stride; 2], [padding; 2], [1, 1], false)
    }
}

impl MaxPoolBackend for burn::backend::NdArray {}

impl MaxPoolBackend for burn::backend::Cube {}

/// Pools `x` on seg3d-kernels, or says why it does not fit.
fn pool_on_flex(x: &FlexTensor, spec: PoolSpec) -> Result<FlexTensor, String> {
    check_f32("input", x)?;
    let [n, c, h, w] = dims4("input", x)?;
    let input = channels_last(x);
    let (out, [ho, wo]) =
        seg3d_kernels::max_pool2d(values("input", &input)?, [n, h, w, c], spec).map_err(|e| e.to_string())?;
    Ok(nchw_view_of_nhwc(out, [n, ho, wo, c]))
}

impl MaxPoolBackend for Flex {
    fn square_max_pool2d(x: FloatTensor<Self>, kernel: usize, stride: usize, padding: usize) -> FloatTensor<Self> {
        let spec = PoolSpec { kernel, stride, padding };
        // The model pools its own f32 feature maps with fixed windows; anything else is a bug
        // in that wiring.
        pool_on_flex(&x, spec)
            .unwrap_or_else(|why| panic!("max pool {spec:?} on flex: {why} (a bug in the model's wiring)"))
    }
}

/// [`MaxPoolBackend::square_max_pool2d`] on a high-level tensor, on any backend.
pub fn max_pool2d(x: Tensor<4>, kernel: usize, stride: usize, padding: usize) -> Tensor<4> {
    Tensor::from_dispatch(<Dispatch as MaxPoolBackend>::square_max_pool2d(x.into_dispatch(), kernel, stride, padding))
}

#[cfg(test)]
mod tests {
    use burn::backend::flex::Flex;
    use burn::tensor::module::max_pool2d as burn_max_pool2d;
    use burn::tensor::ops::MaxPoolOptions;
    use burn::tensor::{Device, TensorData};

    use super::*;
    use crate::test_values::values;

    /// Seeded values with every 7th one the same, so that windows hold ties.
    fn input(device: &Device, dims: [usize; 4]) -> Tensor<4> {
        let mut v = values(dims.iter().product(), 99);
        v.iter_mut().step_by(7).for_each(|x| *x = 0.25);
        Tensor::from_data(TensorData::new(v, dims), device)
    }

    fn bits(t: Tensor<4>) -> Vec<u32> {
        t.into_data().to_vec::<f32>().unwrap().iter().map(|v| v.to_bits()).collect()
    }

    /// On flex the op (seg3d-kernels) gives the bits of Burn's pooling on ndarray, on NCHW memory
    /// and on the channels-last view a conv writes, and its output memory is channels-last; on
    /// ndarray the op is Burn's pooling itself. The stem's 3x3/2 window and FPN's 1x1/2.
    #[test]
    fn the_op_is_burns_max_pool_and_writes_channels_last_on_flex() {
        #[allow(deprecated)] // ndarray is deprecated upstream but still one of our backends
        let reference_device = Device::ndarray();
        let flex = Device::flex();
        for (k, s, p, dims) in [(3, 2, 1, [2, 19, 13, 11]), (1, 2, 0, [1, 8, 7, 6]), (3, 2, 1, [1, 64, 10, 12])] {
            let options = MaxPoolOptions::new([k, k]).with_stride([s, s]).with_padding([p, p]);
            let want = burn_max_pool2d(input(&reference_device, dims), options);
            let want_dims = want.dims();
            let want = bits(want);
            assert_eq!(bits(max_pool2d(input(&reference_device, dims), k, s, p)), want, "ndarray k{k} s{s} p{p}");
            let x = input(&flex, dims);
            // The same values in channels-last memory, seen as NCHW.
            let [n, c, h, w] = dims;
            let nhwc = x.clone().permute([0, 2, 3, 1]).reshape([n, h, w, c]);
            let view = Tensor::from_data(nhwc.into_data(), &flex).permute([0, 3, 1, 2]);
            for (memory, x) in [("NCHW", x), ("channels-last", view)] {
                let got = max_pool2d(x, k, s, p);
                assert_eq!(got.dims(), want_dims, "flex k{k} s{s} p{p} {memory}");
                let primitive = got.clone().try_into_primitive::<Flex>().expect("a flex tensor");
                assert!(primitive.permute(&[0, 2, 3, 1]).is_contiguous(), "{memory}: output memory is not NHWC");
                assert_eq!(bits(got), want, "flex k{k} s{s} p{p} {dims:?}, {memory} input");
            }
        }
    }
}
