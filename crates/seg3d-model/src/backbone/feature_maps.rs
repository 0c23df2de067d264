//! Named feature maps with their strides, as detectron2's `output_shape()` describes a
//! backbone's outputs: heads ask for the levels they read by name (`p2`, ...) instead of by
//! position. torchvision names the same levels `'0'`..`'3'` and `'pool'`; both flavours use the
//! detectron2 names here.

use std::sync::OnceLock;

use burn::tensor::Tensor;

use crate::config::PYRAMID_LEVEL_COUNT;
use crate::layers::host_sampling::{HostWindow, on_host};

/// The pyramid levels the FPN outputs, with their strides (`p6` is the max-pool level above
/// `p5`).
pub const PYRAMID_LEVELS: [(&str, usize); PYRAMID_LEVEL_COUNT] =
    [("p2", 4), ("p3", 8), ("p4", 16), ("p5", 32), ("p6", 64)];

/// The ResNet stages the FPN reads, with their strides.
pub const BODY_STAGES: [(&str, usize); 4] = [("res2", 4), ("res3", 8), ("res4", 16), ("res5", 32)];

/// One feature map `[1, C, H, W]`.
#[derive(Debug, Clone)]
pub struct FeatureMap {
    /// Its name (`p2`, `res3`, ...).
    pub name: &'static str,
    /// Input pixels per feature pixel.
    pub stride: usize,
    /// The values.
    pub tensor: Tensor<4>,
    host: OnceLock<Option<HostWindow>>,
}

impl FeatureMap {
    /// On the CPU backends, the whole map copied to the host channel-last, made on first use
    /// and shared by every head that samples it (the box and mask poolers, PointRend's point
    /// features); `None` on the other backends.
    pub fn host(&self) -> Option<&HostWindow> {
        self.host
            .get_or_init(|| {
                let [_, _, h, w] = self.tensor.dims();
                on_host(&self.tensor.device()).then(|| HostWindow::read(&self.tensor, [0, h, 0, w])).flatten()
            })
            .as_ref()
    }
}

/// Feature maps in increasing stride order.
#[derive(Debug, Clone)]
pub struct FeatureMaps {
    maps: Vec<FeatureMap>,
}

impl FeatureMaps {
    /// The maps `tensors`, named and strided by `shape` in order.
    pub fn new(shape: &[(&'static str, usize)], tensors: Vec<Tensor<4>>) -> FeatureMaps {
        assert_eq!(shape.len(), tensors.len(), "one tensor per named level");
        FeatureMaps {
            maps: shape
                .iter()
                .zip(tensors)
                .map(|(&(name, stride), tensor)| FeatureMap { name, stride, tensor, host: OnceLock::new() })
                .collect(),
        }
    }

    /// Every map, in increasing stride order.
    pub fn maps(&self) -> &[FeatureMap] {
        &self.maps
    }

    /// The map `name`. Panics when there is none: the names are fixed by the architecture and
    /// checked when the model is built.
    pub fn get(&self, name: &str) -> &FeatureMap {
        self.maps
            .iter()
            .find(|m| m.name == name)
            .unwrap_or_else(|| panic!("no feature map `{name}` (have {:?})", self.names()))
    }

    /// The maps named in `names`, in that order.
    pub fn select(&self, names: &[&str]) -> Vec<&FeatureMap> {
        names.iter().map(|n| self.get(n)).collect()
    }

    /// The names, in order.
    pub fn names(&self) -> Vec<&'static str> {
        self.maps.iter().map(|m| m.name).collect()
    }
}
