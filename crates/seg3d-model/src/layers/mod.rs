//! Building blocks (detectron2's `layers/`, torchvision's `ops/`): convolution, transposed
//! convolution and linear layers loaded from a weights file, the fused conv ops and max pooling
//! (backend extensions; flex runs them on seg3d-kernels), the frozen batch norm folded into
//! them, NMS, RoIAlign,
//! the host sampling kernels, host top-k, 2x bilinear upsampling, mask pasting and Pillow's
//! resize.

pub mod conv;
pub mod conv_transpose;
mod flex_conv;
pub mod frozen_batch_norm;
pub mod fused_conv;
pub mod host_sampling;
pub mod linear;
pub mod max_pool;
pub mod nms;
pub mod paste_masks;
pub mod pil_resize;
pub mod roi_align;
pub mod top_k;
pub mod upsample;
