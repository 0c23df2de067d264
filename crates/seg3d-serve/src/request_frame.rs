//! The RGB-D frame an inference request describes: its colour image, and optionally depth
//! with the camera, a pose and a timestamp, every inconsistency refused with the input or
//! parameter it is in.

use seg3d_core::{Camera, ColorImage, DepthImage, DepthKind, Distortion, RigidTransform};
use serde_json::{Map, Value};

use crate::infer_request::InferRequest;
use crate::request_error::RequestError;
use crate::signature::{DEPTH, DISTORTION, IMAGE, INTRINSICS, POSE};
use crate::tensor::{Tensor, Values};

/// The request parameters seg3d reads.
const PARAMETERS: [&str; 3] = ["depth_scale", "depth_kind", "stamp"];

/// A frame to detect in, and to lift when it has depth.
#[derive(Clone, Debug)]
pub struct RequestFrame {
    /// The colour image.
    pub color: ColorImage,
    /// Depth and the camera, when the request gave depth.
    pub depth: Option<(DepthImage, Camera)>,
    /// Camera to world, when the request gave a pose.
    pub pose: Option<RigidTransform>,
    /// The capture time, seconds (the request parameter `stamp`; 0 without).
    pub stamp: f64,
}

/// Reads the frame out of `request`, taking the image and depth values out of it (they are
/// not copied). `default_depth_scale` (units per metre) serves 16-bit depth sent without the
/// request parameter `depth_scale`.
pub fn frame_of(request: &mut InferRequest, default_depth_scale: Option<f64>) -> Result<RequestFrame, RequestError> {
    let params = Parameters::read(&request.parameters)?;
    let position = |name: &str| request.inputs.iter().position(|t| t.name == name);
    let (image, depth) = (position(IMAGE), position(DEPTH));
    let image = image.ok_or_else(|| {
        RequestError::bad_request(format!(
            "input `{IMAGE}` is missing: send the colour image as UINT8 [H, W, 3] or as BYTES [1] holding a PNG or JPEG"
        ))
    })?;
    let color = color_of(&mut request.inputs[image])?;
    let depth = match depth {
        None => None,
        Some(d) => {
            let scale = params.depth_scale.or(default_depth_scale);
            let metres = matches!(request.inputs[d].values, Values::F32(_));
            let depth = depth_of(&mut request.inputs[d], scale)?;
            if (depth.width(), depth.height()) != (color.width(), color.height()) {
                return Err(RequestError::bad_request(format!(
                    "input `{DEPTH}` is {}x{} (W x H) but input `{IMAGE}` is {}x{}; send depth aligned with the colour image",
                    depth.width(),
                    depth.height(),
                    color.width(),
                    color.height()
                )));
            }
            let find = |name: &str| request.inputs.iter().find(|t| t.name == name);
            let scale = if metres { None } else { scale };
            let camera = camera_of(find(INTRINSICS), find(DISTORTION), &color, scale, params.depth_kind)?;
            Some((depth, camera))
        }
    };
    let pose = request.inputs.iter().find(|t| t.name == POSE).map(pose_of).transpose()?;
    Ok(RequestFrame { color, depth, pose, stamp: params.stamp })
}

/// The values of `t`, taken out of it.
fn take(t: &mut Tensor) -> Values {
    std::mem::replace(&mut t.values, Values::U8(Vec::new()))
}

/// seg3d's request parameters, checked.
struct Parameters {
    depth_scale: Option<f64>,
    depth_kind: Option<DepthKind>,
    stamp: f64,
}

impl Parameters {
    fn read(p: &Map<String, Value>) -> Result<Parameters, RequestError> {
        if let Some(unknown) = p.keys().find(|k| !PARAMETERS.contains(&k.as_str())) {
            return Err(RequestError::bad_request(format!(
                "unknown request parameter `{unknown}`; seg3d reads {}, and the protocol's binary_data_output",
                PARAMETERS.join(", ")
            )));
        }
        let number = |name: &str| -> Result<Option<f64>, RequestError> {
            p.get(name)
                .map(|v| {
                    v.as_f64().filter(|x| x.is_finite()).ok_or_else(|| {
                        RequestError::bad_request(format!("request parameter {name} is {v}, not a finite number"))
                    })
                })
                .transpose()
        };
        let depth_scale = number("depth_scale")?;
        if let Some(s) = depth_scale
            && s <= 0.0
        {
            return Err(RequestError::bad_request(format!(
                "request parameter depth_scale is {s}; give the depth units per metre (1000 for millimetres, 5000 for TUM)"
            )));
        }
        let depth_kind = match p.get("depth_kind") {
            None => None,
            Some(v) => Some(match v.as_str() {
                Some("z") => DepthKind::Z,
                Some("ray") => DepthKind::Ray,
                _ => {
                    return Err(RequestError::bad_request(format!(
                        "request parameter depth_kind is {v}; give \"z\" (distance along the optical axis) or \
                         \"ray\" (distance from the camera centre)"
                    )));
                }
            }),
        };
        let stamp = number("stamp")?.unwrap_or(0.0);
        // vision_msgs' Time holds int32 seconds.
        if !(i32::MIN as f64..(i32::MAX as f64 + 1.0)).contains(&stamp) {
            return Err(RequestError::bad_request(format!(
                "request parameter stamp is {stamp} s, outside what a ROS Time holds (int32 seconds)"
            )));
        }
        Ok(Parameters { depth_scale, depth_kind, stamp })
    }
}

/// The image dimensions (H, W) of `t`'s shape, which may have a trailing channel dimension of
/// `channels` and a leading batch dimension of 1.
fn image_dims(t: &Tensor, channels: usize, layout: &str) -> Result<(u32, u32), RequestError> {
    let bad = |why: String| RequestError::bad_request(format!("input `{}`: shape {:?} {why}", t.name, t.shape));
    let mut dims = t.shape.as_slice();
    if dims.len() == 4 || (dims.len() == 3 && channels == 1 && dims[0] == 1 && dims[2] != 1) {
        if dims[0] != 1 {
            return Err(bad(format!(
                "is a batch of {}; send one frame per request (requests run concurrently)",
                dims[0]
            )));
        }
        dims = &dims[1..];
    }
    let (h, w) = match dims {
        [h, w] if channels == 1 => (*h, *w),
        [h, w, c] if *c == channels => (*h, *w),
        _ => return Err(bad(format!("is not {layout}"))),
    };
    if h == 0 || w == 0 {
        return Err(bad("has no pixels".into()));
    }
    let fit = |n: usize| u32::try_from(n).map_err(|_| bad("is too large".into()));
    Ok((fit(h)?, fit(w)?))
}

/// The one element of a BYTES input that holds an encoded file.
fn encoded_file<'a>(t: &Tensor, values: &'a [Vec<u8>]) -> Result<&'a [u8], RequestError> {
    match values {
        [one] if t.shape.iter().product::<usize>() == 1 => Ok(one),
        _ => Err(RequestError::bad_request(format!(
            "input `{}`: BYTES shape {:?} holds {} elements; an encoded image is one element, shape [1]",
            t.name,
            t.shape,
            values.len()
        ))),
    }
}

fn color_of(t: &mut Tensor) -> Result<ColorImage, RequestError> {
    let (h, w) = match &t.values {
        Values::U8(_) => image_dims(t, 3, "[H, W, 3] (RGB)")?,
        _ => (0, 0),
    };
    match take(t) {
        Values::U8(rgb) => {
            ColorImage::from_rgb8(w, h, rgb).map_err(|e| RequestError::bad_request(format!("input `{IMAGE}`: {e}")))
        }
        Values::Bytes(b) => seg3d_io::decode_color(encoded_file(t, &b)?, &format!("input `{IMAGE}`"))
            .map_err(|e| RequestError::bad_request(e.to_string())),
        _ => unreachable!("Datatype::parse keeps `image` to UINT8 and BYTES"),
    }
}

fn depth_of(t: &mut Tensor, scale: Option<f64>) -> Result<DepthImage, RequestError> {
    let need_scale = || {
        scale.ok_or_else(|| {
            RequestError::bad_request(format!(
                "input `{DEPTH}` is 16-bit but the request has no depth_scale parameter and the server no default; \
                 give depth_scale (units per metre: 1000 for millimetres, 5000 for TUM), or send FP32 metres"
            ))
        })
    };
    let bad = |e: String| RequestError::bad_request(format!("input `{DEPTH}`: {e}"));
    let (h, w) = match &t.values {
        Values::U16(_) | Values::F32(_) => image_dims(t, 1, "[H, W]")?,
        _ => (0, 0),
    };
    match take(t) {
        Values::U16(raw) => DepthImage::from_u16(w, h, &raw, need_scale()?).map_err(|e| bad(e.to_string())),
        Values::F32(metres) => DepthImage::from_metres(w, h, metres).map_err(|e| bad(e.to_string())),
        Values::Bytes(b) => {
            seg3d_io::decode_depth_png(encoded_file(t, &b)?, need_scale()?, &format!("input `{DEPTH}`"))
                .map_err(|e| RequestError::bad_request(e.to_string()))
        }
        _ => unreachable!("Datatype::parse keeps `depth` to UINT16, FP32 and BYTES"),
    }
}

/// Small float inputs (intrinsics, distortion, pose) as f64.
fn floats(t: &Tensor) -> Vec<f64> {
    t.values.as_f64().expect("Datatype::parse keeps these inputs to FP32 and FP64")
}

fn camera_of(
    intrinsics: Option<&Tensor>,
    distortion: Option<&Tensor>,
    color: &ColorImage,
    depth_scale: Option<f64>,
    depth_kind: Option<DepthKind>,
) -> Result<Camera, RequestError> {
    let t = intrinsics.ok_or_else(|| {
        RequestError::bad_request(format!(
            "input `{INTRINSICS}` is missing: depth is lifted through the camera; send [fx, fy, cx, cy] in pixels"
        ))
    })?;
    let bad = |why: String| RequestError::bad_request(format!("input `{INTRINSICS}`: {why}"));
    let v = floats(t);
    let [fx, fy, cx, cy] = match t.shape.as_slice() {
        [4] => [v[0], v[1], v[2], v[3]],
        [3, 3] => {
            if [v[1], v[3], v[6], v[7]] != [0.0; 4] || v[8] != 1.0 {
                return Err(bad(format!(
                    "the matrix {v:?} is not a pinhole K [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew)"
                )));
            }
            [v[0], v[4], v[2], v[5]]
        }
        other => return Err(bad(format!("shape {other:?} is neither [4] ([fx, fy, cx, cy]) nor [3, 3] (K)"))),
    };
    let mut camera = Camera::pinhole(color.width(), color.height(), fx, fy, cx, cy);
    if let Some(d) = distortion {
        let c = floats(d);
        let coefficients: [f64; 5] = c.as_slice().try_into().map_err(|_| {
            RequestError::bad_request(format!(
                "input `{DISTORTION}`: {} coefficients; give OpenCV's five [k1, k2, p1, p2, k3]",
                c.len()
            ))
        })?;
        camera.distortion = Some(Distortion::from_opencv(coefficients));
    }
    // What a camera file would say of the depth: its scale when 16-bit, its kind when given.
    camera.depth_scale = depth_scale;
    camera.depth_kind = depth_kind;
    camera.validate().map_err(|e| bad(e.to_string()))?;
    Ok(camera)
}

fn pose_of(t: &Tensor) -> Result<RigidTransform, RequestError> {
    let bad = |why: String| RequestError::bad_request(format!("input `{POSE}`: {why}"));
    if t.shape != [4, 4] {
        return Err(bad(format!("shape {:?} is not [4, 4] (a camera-to-world matrix, row-major)", t.shape)));
    }
    let v = floats(t);
    let m = [0, 1, 2, 3].map(|r| [v[4 * r], v[4 * r + 1], v[4 * r + 2], v[4 * r + 3]]);
    RigidTransform::from_matrix(m).map_err(|e| bad(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::infer_request::parse;

    fn request(json: &str) -> InferRequest {
        parse(json.as_bytes(), None).unwrap()
    }

    fn frame_err(json: &str) -> String {
        frame_of(&mut request(json), None).unwrap_err().message().to_string()
    }

    const IMAGE_2X1: &str = r#"{"name":"image","shape":[1,2,3],"datatype":"UINT8","data":[1,2,3,4,5,6]}"#;

    #[test]
    fn a_colour_image_alone_is_a_frame_without_depth() {
        let f = frame_of(&mut request(&format!(r#"{{"inputs":[{IMAGE_2X1}]}}"#)), None).unwrap();
        assert_eq!((f.color.width(), f.color.height()), (2, 1));
        assert_eq!(f.color.as_bytes(), [1, 2, 3, 4, 5, 6]);
        assert!(f.depth.is_none() && f.pose.is_none());
    }

    #[test]
    fn depth_comes_with_its_scale_and_the_camera_it_is_lifted_through() {
        let json = format!(
            r#"{{"inputs":[{IMAGE_2X1},
               {{"name":"depth","shape":[1,2],"datatype":"UINT16","data":[1000,2000]}},
               {{"name":"intrinsics","shape":[3,3],"datatype":"FP64","data":[500,0,1,0,400,0.5,0,0,1]}}],
               "parameters":{{"depth_scale":1000,"depth_kind":"ray","stamp":12.5}}}}"#
        );
        let f = frame_of(&mut request(&json), None).unwrap();
        let (depth, camera) = f.depth.unwrap();
        assert_eq!(depth.as_slice(), [1.0, 2.0]);
        assert_eq!((camera.fx, camera.fy, camera.cx, camera.cy), (500.0, 400.0, 1.0, 0.5));
        assert_eq!((camera.depth_scale, camera.depth_kind), (Some(1000.0), Some(DepthKind::Ray)));
        assert_eq!(f.stamp, 12.5);
    }

    #[test]
    fn each_inconsistency_names_the_input_or_parameter_it_is_in() {
        let depth = r#"{"name":"depth","shape":[1,2],"datatype":"UINT16","data":[1000,2000]}"#;
        let k = r#"{"name":"intrinsics","shape":[4],"datatype":"FP32","data":[500,500,1,0.5]}"#;
        let with =
            |inputs: &[&str], params: &str| format!(r#"{{"inputs":[{}],"parameters":{{{params}}}}}"#, inputs.join(","));
        assert!(frame_err(&with(&[depth], "")).contains("input `image` is missing"));
        assert!(frame_err(&with(&[IMAGE_2X1, depth, k], "")).contains("no depth_scale parameter"));
        assert!(
            frame_err(&with(&[IMAGE_2X1, depth], r#""depth_scale":1000"#)).contains("input `intrinsics` is missing")
        );
        let zero_k = r#"{"name":"intrinsics","shape":[4],"datatype":"FP64","data":[0,500,1,0.5]}"#;
        assert!(
            frame_err(&with(&[IMAGE_2X1, depth, zero_k], r#""depth_scale":1000"#)).contains("input `intrinsics`: ")
        );
        let small = r#"{"name":"depth","shape":[1,1],"datatype":"UINT16","data":[1000]}"#;
        assert!(
            frame_err(&with(&[IMAGE_2X1, small, k], r#""depth_scale":1000"#))
                .contains("input `depth` is 1x1 (W x H) but input `image` is 2x1")
        );
        assert!(frame_err(&with(&[IMAGE_2X1], r#""depth_scale":-1"#)).contains("request parameter depth_scale is -1"));
        assert!(frame_err(&with(&[IMAGE_2X1], r#""depth_scal":1"#)).contains("unknown request parameter `depth_scal`"));
        assert!(frame_err(&with(&[IMAGE_2X1], r#""depth_kind":"Z""#)).contains("depth_kind is \"Z\""));
        let batch = r#"{"name":"image","shape":[2,1,1,3],"datatype":"UINT8","data":[1,2,3,4,5,6]}"#;
        assert!(frame_err(&with(&[batch], "")).contains("is a batch of 2"));
        let grey = r#"{"name":"image","shape":[1,2],"datatype":"UINT8","data":[1,2]}"#;
        assert!(frame_err(&with(&[grey], "")).contains("is not [H, W, 3] (RGB)"));
        let png = r#"{"name":"image","shape":[1],"datatype":"BYTES","data":["not a png"]}"#;
        assert!(frame_err(&with(&[png], "")).contains("input `image`: not a readable PNG"));
        let skew = r#"{"name":"pose","shape":[4,4],"datatype":"FP64","data":[1,0,0,0, 0,2,0,0, 0,0,1,0, 0,0,0,1]}"#;
        assert!(frame_err(&with(&[IMAGE_2X1, skew], "")).contains("input `pose`: "));
    }
}
