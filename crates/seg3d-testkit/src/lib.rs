//! Test support shared by the crates of the seg3d workspace, as a dev-dependency only:
//! - [`fixtures`]: the files `tests/reference/*.py` write under `tests/fixtures/`, and the
//!   dense comparison of a tensor with one;
//! - [`frames`]: the real RGB-D frames committed under `data/rgbd/` (or `$SEG3D_SAMPLE_DATA`);
//! - [`boxes`]: IoU and agreement of boxes;
//! - [`http_client`]: one HTTP request per connection, [`oip`]: Open Inference Protocol requests
//!   and answers, and [`served`]: a `seg3d serve` process, for the server's tests and benchmark;
//! - with the `model` feature, [`parity`]: the model's stage and end-to-end checks against the
//!   references, and [`device`]: the backends the tests run on.

pub mod boxes;
pub mod fixtures;
pub mod frames;
pub mod http_client;
pub mod oip;
#[cfg(feature = "model")]
pub mod parity;
pub mod served;

pub use boxes::{box_distance, box_iou, boxes_agree};
pub use fixtures::{Fixture, FixtureTensor, Reference, compare, fixture_path, repo_root, unpack_bits};
pub use frames::{frame_dir, frame_file, load_rgb, sample_rgbd};
pub use http_client::{HttpError, HttpResponse};

/// The backends the tests run on, by name: `flex`, `ndarray`, `wgpu`.
#[cfg(feature = "model")]
pub fn device(name: &str) -> burn::tensor::Device {
    match name {
        "flex" => burn::tensor::Device::flex(),
        #[allow(deprecated)]
        "ndarray" => burn::tensor::Device::ndarray(),
        "wgpu" => burn::tensor::Device::wgpu(burn::tensor::DeviceKind::DefaultDevice),
        other => panic!("unknown backend {other}"),
    }
}
