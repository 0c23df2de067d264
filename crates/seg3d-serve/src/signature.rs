//! What every seg3d model takes and gives over the protocol: the input and output tensors,
//! their datatypes and shapes (`-1`: any size), and when each output is there.

use crate::tensor::Datatype;

/// An input tensor.
#[derive(Clone, Copy, Debug)]
pub struct InputSpec {
    /// Its name.
    pub name: &'static str,
    /// The datatypes it is taken in; the first is the one the metadata shows.
    pub datatypes: &'static [Datatype],
    /// Its shape in the first datatype.
    pub shape: &'static [i64],
    /// True when a request may leave it out.
    pub optional: bool,
    /// What it is, in each datatype.
    pub about: &'static str,
}

/// The colour image.
pub const IMAGE: &str = "image";
/// The depth image.
pub const DEPTH: &str = "depth";
/// The camera intrinsics.
pub const INTRINSICS: &str = "intrinsics";
/// The lens distortion.
pub const DISTORTION: &str = "distortion";
/// The camera pose.
pub const POSE: &str = "pose";

/// The inputs.
pub const INPUTS: [InputSpec; 5] = [
    InputSpec {
        name: IMAGE,
        datatypes: &[Datatype::Uint8, Datatype::Bytes],
        shape: &[-1, -1, 3],
        optional: false,
        about: "the colour image: UINT8 [H, W, 3] RGB (a leading batch dimension of 1 is allowed), or BYTES [1] \
                holding a PNG, JPEG or TIFF file",
    },
    InputSpec {
        name: DEPTH,
        datatypes: &[Datatype::Uint16, Datatype::Fp32, Datatype::Bytes],
        shape: &[-1, -1],
        optional: true,
        about: "the depth image aligned with the colour image: UINT16 [H, W] in units of the request parameter \
                depth_scale per metre, FP32 [H, W] in metres, or BYTES [1] holding a 16-bit PNG; needs intrinsics",
    },
    InputSpec {
        name: INTRINSICS,
        datatypes: &[Datatype::Fp64, Datatype::Fp32],
        shape: &[4],
        optional: true,
        about: "the camera's pinhole intrinsics, pixels: [fx, fy, cx, cy], or the 3x3 matrix K; needed with depth",
    },
    InputSpec {
        name: DISTORTION,
        datatypes: &[Datatype::Fp64, Datatype::Fp32],
        shape: &[5],
        optional: true,
        about: "lens distortion in OpenCV's order [k1, k2, p1, p2, k3] (leave out for a rectified image)",
    },
    InputSpec {
        name: POSE,
        datatypes: &[Datatype::Fp64, Datatype::Fp32],
        shape: &[4, 4],
        optional: true,
        about: "the camera pose, camera to world, a rigid 4x4 row-major matrix in metres: the 3D boxes are given \
                in the world frame too",
    },
];

/// When an output is there.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Needs {
    /// Always.
    Image,
    /// When the request gives depth.
    Depth,
    /// When the request gives depth and a pose.
    Pose,
}

/// An output tensor.
#[derive(Clone, Copy, Debug)]
pub struct OutputSpec {
    /// Its name.
    pub name: &'static str,
    /// Its datatype.
    pub datatype: Datatype,
    /// Its shape (`-1`: the number of detections, N).
    pub shape: &'static [i64],
    /// When it is there.
    pub needs: Needs,
    /// What it is.
    pub about: &'static str,
}

/// The outputs, in the order responses give them.
pub const OUTPUTS: [OutputSpec; 10] = [
    OutputSpec {
        name: "boxes",
        datatype: Datatype::Fp32,
        shape: &[-1, 4],
        needs: Needs::Image,
        about: "boxes [x0, y0, x1, y1] in pixels of the image, score order",
    },
    OutputSpec { name: "scores", datatype: Datatype::Fp32, shape: &[-1], needs: Needs::Image, about: "scores" },
    OutputSpec {
        name: "labels",
        datatype: Datatype::Int64,
        shape: &[-1],
        needs: Needs::Image,
        about: "class ids as the model numbers them (its class_names in the model metadata)",
    },
    OutputSpec { name: "classes", datatype: Datatype::Bytes, shape: &[-1], needs: Needs::Image, about: "class names" },
    OutputSpec {
        name: "masks",
        datatype: Datatype::Bytes,
        shape: &[-1],
        needs: Needs::Image,
        about: "each mask as COCO compressed RLE, JSON {\"size\": [h, w], \"counts\": \"...\"} (pycocotools' \
                mask.decode reads it)",
    },
    OutputSpec {
        name: "sizes_mm",
        datatype: Datatype::Fp64,
        shape: &[-1, 3],
        needs: Needs::Depth,
        about: "each object's width, height and depth, millimetres (0 where size_measured is false)",
    },
    OutputSpec {
        name: "size_measured",
        datatype: Datatype::Bool,
        shape: &[-1],
        needs: Needs::Depth,
        about: "whether each object's size could be measured",
    },
    OutputSpec {
        name: "lift",
        datatype: Datatype::Bytes,
        shape: &[1],
        needs: Needs::Depth,
        about: "the lifting report as JSON: the `lift` of seg3d run's report.json (per object counts, \
                measurements, sizes with their uncertainty, and the background)",
    },
    OutputSpec {
        name: "detections3d",
        datatype: Datatype::Bytes,
        shape: &[1],
        needs: Needs::Depth,
        about: "3D boxes in the camera frame as JSON in the vision_msgs/Detection3DArray layout (seg3d run's \
                detections3d.json)",
    },
    OutputSpec {
        name: "detections3d_world",
        datatype: Datatype::Bytes,
        shape: &[1],
        needs: Needs::Pose,
        about: "the same boxes in the world frame of the pose (seg3d run's detections3d.world.json)",
    },
];

/// The input named `name`.
pub fn input(name: &str) -> Option<&'static InputSpec> {
    INPUTS.iter().find(|i| i.name == name)
}

/// The output named `name`.
pub fn output(name: &str) -> Option<&'static OutputSpec> {
    OUTPUTS.iter().find(|o| o.name == name)
}

/// The names in `specs`, as a list for messages.
pub fn names<'a>(specs: impl IntoIterator<Item = &'a str>) -> String {
    specs.into_iter().collect::<Vec<_>>().join(", ")
}
