//! The backbone: a ResNet body and a feature pyramid on top of it, whose outputs are named
//! levels ([`FeatureMaps`]).

mod feature_maps;
mod fpn;
mod resnet;

pub use feature_maps::{BODY_STAGES, FeatureMap, FeatureMaps, PYRAMID_LEVELS};
pub use fpn::Fpn;
pub use resnet::ResNet;

use burn::module::Module;
use burn::tensor::{Device, Tensor};

use crate::config::ModelConfig;
use crate::error::Result;
use crate::weights::WeightScope;

/// ResNet + FPN: image batch in, the five pyramid levels of [`PYRAMID_LEVELS`] out.
#[derive(Module, Debug)]
pub struct Backbone {
    body: ResNet,
    fpn: Fpn,
}

impl Backbone {
    /// Loads both parts from `w` (the `backbone` scope).
    pub fn load(w: &WeightScope<'_>, config: &ModelConfig, device: &Device) -> Result<Self> {
        Ok(Backbone { body: ResNet::load(&w.pp("bottom_up"), config, device)?, fpn: Fpn::load(w, config, device)? })
    }

    /// The ResNet body.
    pub fn body(&self) -> &ResNet {
        &self.body
    }

    /// The feature pyramid.
    pub fn fpn(&self) -> &Fpn {
        &self.fpn
    }

    /// The pyramid levels of `images` `[1, 3, H, W]`.
    pub fn forward(&self, images: Tensor<4>) -> FeatureMaps {
        self.fpn.forward(self.body.forward(images))
    }
}
