//! Moving data between the host and the device: uploads of host values and read-backs of
//! (small) tensors.

use burn::tensor::{Device, Int, Tensor, TensorData};

use crate::error::{ModelError, Result};

/// Uploads f32 host data as a float tensor of rank `D`.
pub fn to_device<const D: usize>(values: Vec<f32>, shape: [usize; D], device: &Device) -> Tensor<D> {
    Tensor::from_data(TensorData::new(values, shape), device)
}

/// Uploads indices as a 1-D int tensor (converted to the device's int type).
pub fn index_tensor(indices: Vec<i64>, device: &Device) -> Tensor<1, Int> {
    let n = indices.len();
    Tensor::from_data(TensorData::new(indices, [n]), device)
}

/// The values of a float tensor, row-major.
pub fn floats<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>> {
    t.try_into_vec_as::<f32>().map_err(|e| ModelError::Device(format!("{e:?}")))
}

/// The values of an int tensor, row-major.
pub fn ints<const D: usize>(t: Tensor<D, Int>) -> Result<Vec<i64>> {
    t.try_into_vec_as::<i64>().map_err(|e| ModelError::Device(format!("{e:?}")))
}

/// Rows of 4 floats.
pub fn boxes(values: &[f32]) -> Vec<[f32; 4]> {
    values.chunks_exact(4).map(|c| [c[0], c[1], c[2], c[3]]).collect()
}
