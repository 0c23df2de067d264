//! An inference response: the outputs a request asked for, made from the same records
//! `seg3d detect` and `seg3d run` write (so they hold the same values), each encoded as JSON
//! `data` or as binary after the JSON header.

use seg3d::coordinate_frames::CoordinateFrame;
use seg3d::outputs;
use seg3d_core::{CocoRle, Instances};
use seg3d_io::FrameReport;
use seg3d_lift::LiftedFrame;
use serde::Serialize;
use serde_json::{Map, Value};

use crate::infer_request::InferRequest;
use crate::request_error::RequestError;
use crate::signature::{self, DEPTH, Needs, OUTPUTS, OutputSpec, POSE};

/// An output to send, and how.
#[derive(Clone, Copy, Debug)]
pub struct Selected {
    /// The output.
    pub spec: &'static OutputSpec,
    /// Sent as binary after the JSON header.
    pub binary: bool,
}

/// The outputs `request` gets, given whether it has depth and a pose: those it asks for (each
/// checked to be possible), or every one the inputs allow.
pub fn select(request: &InferRequest, has_depth: bool, has_pose: bool) -> Result<Vec<Selected>, RequestError> {
    let possible = |spec: &OutputSpec| match spec.needs {
        Needs::Image => Ok(()),
        Needs::Depth if has_depth => Ok(()),
        Needs::Pose if has_depth && has_pose => Ok(()),
        Needs::Depth => Err(format!("output `{}` needs the input `{DEPTH}` (and intrinsics)", spec.name)),
        Needs::Pose => Err(format!("output `{}` needs the inputs `{DEPTH}` and `{POSE}`", spec.name)),
    };
    match &request.outputs {
        None => Ok(OUTPUTS
            .iter()
            .filter(|s| possible(s).is_ok())
            .map(|spec| Selected { spec, binary: request.binary_output })
            .collect()),
        Some(asked) => asked
            .iter()
            .map(|o| {
                let spec = signature::output(&o.name).expect("infer_request keeps to known outputs");
                possible(spec).map_err(RequestError::bad_request)?;
                Ok(Selected { spec, binary: o.binary.unwrap_or(request.binary_output) })
            })
            .collect(),
    }
}

/// What one frame gave.
pub struct Results<'a> {
    /// The detections.
    pub instances: &'a Instances,
    /// The lifted frame, with depth.
    pub lifted: Option<&'a LiftedFrame>,
    /// The world frame, with a pose.
    pub world: Option<&'a CoordinateFrame>,
    /// The capture time, seconds.
    pub stamp: f64,
}

/// The values of one output tensor.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(untagged)]
pub enum Data {
    /// FP32.
    F32(Vec<f32>),
    /// FP64.
    F64(Vec<f64>),
    /// INT64.
    I64(Vec<i64>),
    /// BOOL.
    Bool(Vec<bool>),
    /// BYTES, each element text.
    Text(Vec<String>),
}

impl Data {
    /// The binary encoding: little-endian elements; BYTES each with a 4-byte length first.
    fn to_binary(&self) -> Vec<u8> {
        match self {
            Data::F32(v) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            Data::F64(v) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            Data::I64(v) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            Data::Bool(v) => v.iter().map(|&b| b as u8).collect(),
            Data::Text(v) => {
                v.iter().flat_map(|s| (s.len() as u32).to_le_bytes().into_iter().chain(s.bytes())).collect()
            }
        }
    }
}

/// The shape and values of output `spec` for `r`.
fn tensor(spec: &OutputSpec, r: &Results<'_>) -> Result<(Vec<usize>, Data), RequestError> {
    let n = r.instances.len();
    let lifted = || r.lifted.expect("select keeps 3D outputs to requests with depth");
    let json = |value: Result<String, serde_json::Error>| {
        value.map_err(|e| RequestError::internal(format!("cannot encode output `{}`: {e}", spec.name)))
    };
    let sizes = || lifted().instances.iter().map(|i| i.size.as_ref().and_then(|s| s.measured()));
    Ok(match spec.name {
        "boxes" => (vec![n, 4], Data::F32(r.instances.iter().flat_map(|i| i.bbox.unwrap_or_default()).collect())),
        "scores" => (vec![n], Data::F32(r.instances.iter().map(|i| i.score).collect())),
        "labels" => (vec![n], Data::I64(r.instances.iter().map(|i| i.label.map_or(-1, |l| l as i64)).collect())),
        "classes" => (vec![n], Data::Text(r.instances.iter().map(|i| i.class_name.clone()).collect())),
        "masks" => {
            let rles: Result<Vec<String>, _> =
                r.instances.iter().map(|i| json(serde_json::to_string(&CocoRle::encode(&i.mask)))).collect();
            (vec![n], Data::Text(rles?))
        }
        "sizes_mm" => (vec![n, 3], Data::F64(sizes().flat_map(|s| s.map_or([0.0; 3], |s| s.whd_mm)).collect())),
        "size_measured" => (vec![n], Data::Bool(sizes().map(|s| s.is_some()).collect())),
        "lift" => (vec![1], Data::Text(vec![json(serde_json::to_string(&FrameReport::of(lifted())))?])),
        "detections3d" | "detections3d_world" => {
            let frame = if spec.name == "detections3d" { None } else { r.world };
            let boxes = outputs::detections3d(lifted(), frame, r.stamp)
                .map_err(|e| RequestError::internal(format!("cannot make output `{}`: {e}", spec.name)))?;
            (vec![1], Data::Text(vec![json(serde_json::to_string(&boxes))?]))
        }
        other => unreachable!("output `{other}` is in OUTPUTS but has no maker"),
    })
}

#[derive(Serialize)]
struct Header<'a> {
    model_name: &'a str,
    model_version: &'a str,
    #[serde(skip_serializing_if = "Option::is_none")]
    id: Option<&'a str>,
    parameters: Map<String, Value>,
    outputs: Vec<OutputHeader<'a>>,
}

#[derive(Serialize)]
struct OutputHeader<'a> {
    name: &'static str,
    datatype: &'static str,
    shape: &'a [usize],
    #[serde(skip_serializing_if = "Option::is_none")]
    parameters: Option<Map<String, Value>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    data: Option<&'a Data>,
}

/// A response body, and the length of its JSON header when binary outputs follow it (the
/// value of `Inference-Header-Content-Length`).
pub struct Encoded {
    /// The body.
    pub body: Vec<u8>,
    /// The JSON header's length, with binary outputs.
    pub header_length: Option<usize>,
}

/// Who answers, and for which request.
pub struct Answer<'a> {
    /// The model's name.
    pub model: &'a str,
    /// The model's version.
    pub version: &'a str,
    /// The request's id.
    pub id: Option<&'a str>,
    /// Response parameters (stage times).
    pub parameters: Map<String, Value>,
}

/// The response body with `selected` outputs of `results`.
pub fn encode(answer: Answer<'_>, selected: &[Selected], results: &Results<'_>) -> Result<Encoded, RequestError> {
    let tensors: Vec<(Vec<usize>, Data)> =
        selected.iter().map(|s| tensor(s.spec, results)).collect::<Result<_, _>>()?;
    let mut binary = Vec::new();
    let outputs = selected
        .iter()
        .zip(&tensors)
        .map(|(s, (shape, data))| {
            let (parameters, data) = if s.binary {
                let bytes = data.to_binary();
                let mut p = Map::new();
                p.insert("binary_data_size".into(), bytes.len().into());
                binary.extend_from_slice(&bytes);
                (Some(p), None)
            } else {
                (None, Some(data))
            };
            OutputHeader { name: s.spec.name, datatype: s.spec.datatype.name(), shape, parameters, data }
        })
        .collect();
    let header = Header {
        model_name: answer.model,
        model_version: answer.version,
        id: answer.id,
        parameters: answer.parameters,
        outputs,
    };
    let mut body =
        serde_json::to_vec(&header).map_err(|e| RequestError::internal(format!("cannot encode the response: {e}")))?;
    let header_length = (!binary.is_empty() || selected.iter().any(|s| s.binary)).then_some(body.len());
    body.extend_from_slice(&binary);
    Ok(Encoded { body, header_length })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn binary_outputs_are_little_endian_and_bytes_are_length_prefixed() {
        assert_eq!(Data::F32(vec![1.0]).to_binary(), 1.0f32.to_le_bytes());
        assert_eq!(Data::I64(vec![-1]).to_binary(), [0xff; 8]);
        assert_eq!(Data::Bool(vec![true, false]).to_binary(), [1, 0]);
        assert_eq!(Data::Text(vec!["ab".into()]).to_binary(), [2, 0, 0, 0, b'a', b'b']);
    }

    #[test]
    fn outputs_that_need_depth_or_a_pose_are_refused_without_them() {
        let request = |outputs: &str| {
            crate::infer_request::parse(format!(r#"{{"inputs":[],"outputs":{outputs}}}"#).as_bytes(), None).unwrap()
        };
        let all = crate::infer_request::parse(br#"{"inputs":[]}"#, None).unwrap();
        let names = |s: Vec<Selected>| s.iter().map(|s| s.spec.name).collect::<Vec<_>>();
        assert_eq!(names(select(&all, false, true).unwrap()), ["boxes", "scores", "labels", "classes", "masks"]);
        assert_eq!(select(&all, true, false).unwrap().len(), 9);
        assert_eq!(select(&all, true, true).unwrap().len(), 10);
        let err = select(&request(r#"[{"name":"lift"}]"#), false, false).unwrap_err();
        assert_eq!(err.message(), "output `lift` needs the input `depth` (and intrinsics)");
        let err = select(&request(r#"[{"name":"detections3d_world"}]"#), true, false).unwrap_err();
        assert_eq!(err.message(), "output `detections3d_world` needs the inputs `depth` and `pose`");
        let one = select(&request(r#"[{"name":"masks","parameters":{"binary_data":true}}]"#), false, false).unwrap();
        assert_eq!((one.len(), one[0].binary), (1, true));
    }
}
