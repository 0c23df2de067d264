//! Requests and answers of the Open Inference Protocol (KServe V2) for the server's tests and
//! benchmarks: input tensors in either encoding (JSON `data` or the binary tensor extension), a
//! request body with its header length, and an answer decoded output by output.

use std::collections::BTreeMap;

use serde_json::{Value, json};

use crate::http_client::HttpResponse;

/// An input tensor to send.
pub struct Input {
    /// Its name.
    pub name: &'static str,
    /// Its datatype.
    pub datatype: &'static str,
    /// Its shape.
    pub shape: Vec<usize>,
    /// JSON `data`, or binary bytes.
    pub data: Data,
}

/// How an input's values are sent.
pub enum Data {
    /// JSON `data`.
    Json(Value),
    /// Binary, after the JSON header.
    Binary(Vec<u8>),
}

impl Input {
    /// An input sent as JSON `data`.
    pub fn json(name: &'static str, datatype: &'static str, shape: &[usize], data: Value) -> Input {
        Input { name, datatype, shape: shape.to_vec(), data: Data::Json(data) }
    }

    /// An input sent binary.
    pub fn binary(name: &'static str, datatype: &'static str, shape: &[usize], bytes: Vec<u8>) -> Input {
        Input { name, datatype, shape: shape.to_vec(), data: Data::Binary(bytes) }
    }

    /// An RGB image, UINT8 [H, W, 3], binary.
    pub fn image_binary(rgb: &[u8], w: u32, h: u32) -> Input {
        Input::binary("image", "UINT8", &[h as usize, w as usize, 3], rgb.to_vec())
    }

    /// Raw 16-bit depth, binary.
    pub fn depth_binary(depth: &[u16], w: u32, h: u32) -> Input {
        Input::binary(
            "depth",
            "UINT16",
            &[h as usize, w as usize],
            depth.iter().flat_map(|d| d.to_le_bytes()).collect(),
        )
    }

    /// Camera intrinsics [fx, fy, cx, cy], FP64, binary.
    pub fn intrinsics(k: [f64; 4]) -> Input {
        Input::binary("intrinsics", "FP64", &[4], k.iter().flat_map(|x| x.to_le_bytes()).collect())
    }
}

/// A request body and its header length (binary requests).
pub struct Request {
    /// The body.
    pub body: Vec<u8>,
    /// The JSON header's length, when binary inputs follow it.
    pub header_length: Option<usize>,
}

/// The request with `inputs`, request `parameters` and `outputs` (`None`: every output).
pub fn request(inputs: Vec<Input>, parameters: Value, outputs: Option<Value>) -> Request {
    let mut binary = Vec::new();
    let headers: Vec<Value> = inputs
        .into_iter()
        .map(|i| match i.data {
            Data::Json(data) => json!({ "name": i.name, "datatype": i.datatype, "shape": i.shape, "data": data }),
            Data::Binary(bytes) => {
                let n = bytes.len();
                binary.extend(bytes);
                json!({ "name": i.name, "datatype": i.datatype, "shape": i.shape, "parameters": { "binary_data_size": n } })
            }
        })
        .collect();
    let mut header = json!({ "id": "test", "inputs": headers, "parameters": parameters });
    if let Some(o) = outputs {
        header["outputs"] = o;
    }
    let mut body = serde_json::to_vec(&header).unwrap();
    let header_length = (!binary.is_empty()).then_some(body.len());
    body.extend(binary);
    Request { body, header_length }
}

/// One output of an answer.
#[derive(Clone, Debug, PartialEq)]
#[allow(missing_docs)]
pub enum Tensor {
    F32(Vec<f32>),
    F64(Vec<f64>),
    I64(Vec<i64>),
    Bool(Vec<bool>),
    Text(Vec<String>),
}

impl Tensor {
    /// The values of an FP32 output.
    pub fn f32s(&self) -> &[f32] {
        match self {
            Tensor::F32(v) => v,
            other => panic!("not FP32: {other:?}"),
        }
    }
    /// The elements of a BYTES output, as text.
    pub fn texts(&self) -> &[String] {
        match self {
            Tensor::Text(v) => v,
            other => panic!("not BYTES: {other:?}"),
        }
    }
}

/// A decoded answer: the JSON header and each output by name, with its shape.
pub struct Answer {
    /// The JSON header.
    pub header: Value,
    /// Each output's shape and values.
    pub outputs: BTreeMap<String, (Vec<usize>, Tensor)>,
}

impl Answer {
    /// Decodes a 200 answer (panics on any other status, with its text).
    pub fn of(r: &HttpResponse) -> Answer {
        assert_eq!(r.status, 200, "{}", r.text());
        let split = r.header("inference-header-content-length").map_or(r.body.len(), |n| n.parse().unwrap());
        let header: Value = serde_json::from_slice(&r.body[..split]).unwrap();
        let mut binary = &r.body[split..];
        let mut outputs = BTreeMap::new();
        for o in header["outputs"].as_array().unwrap() {
            let shape: Vec<usize> = serde_json::from_value(o["shape"].clone()).unwrap();
            let dt = o["datatype"].as_str().unwrap();
            let t = match o["parameters"]["binary_data_size"].as_u64() {
                Some(n) => {
                    let (bytes, rest) = binary.split_at(n as usize);
                    binary = rest;
                    from_binary(dt, bytes)
                }
                None => from_json(dt, &o["data"]),
            };
            outputs.insert(o["name"].as_str().unwrap().to_string(), (shape, t));
        }
        assert!(binary.is_empty(), "binary bytes left over");
        Answer { header, outputs }
    }

    /// The output `name`.
    pub fn get(&self, name: &str) -> &Tensor {
        &self.outputs.get(name).unwrap_or_else(|| panic!("no output {name}: {:?}", self.outputs.keys())).1
    }
}

fn from_binary(dt: &str, b: &[u8]) -> Tensor {
    match dt {
        "FP32" => Tensor::F32(b.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect()),
        "FP64" => Tensor::F64(b.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap())).collect()),
        "INT64" => Tensor::I64(b.chunks_exact(8).map(|c| i64::from_le_bytes(c.try_into().unwrap())).collect()),
        "BOOL" => Tensor::Bool(b.iter().map(|&x| x != 0).collect()),
        "BYTES" => {
            let mut out = Vec::new();
            let mut rest = b;
            while !rest.is_empty() {
                let n = u32::from_le_bytes(rest[..4].try_into().unwrap()) as usize;
                out.push(String::from_utf8(rest[4..4 + n].to_vec()).unwrap());
                rest = &rest[4 + n..];
            }
            Tensor::Text(out)
        }
        other => panic!("datatype {other}"),
    }
}

fn from_json(dt: &str, data: &Value) -> Tensor {
    let v = data.as_array().unwrap();
    match dt {
        "FP32" => Tensor::F32(v.iter().map(|x| x.as_f64().unwrap() as f32).collect()),
        "FP64" => Tensor::F64(v.iter().map(|x| x.as_f64().unwrap()).collect()),
        "INT64" => Tensor::I64(v.iter().map(|x| x.as_i64().unwrap()).collect()),
        "BOOL" => Tensor::Bool(v.iter().map(|x| x.as_bool().unwrap()).collect()),
        "BYTES" => Tensor::Text(v.iter().map(|x| x.as_str().unwrap().to_string()).collect()),
        other => panic!("datatype {other}"),
    }
}

/// The JSON error of a refused request, checked to be one.
pub fn error_of(r: &HttpResponse) -> String {
    let v: Value = serde_json::from_slice(&r.body).unwrap_or_else(|e| panic!("not JSON ({e}): {}", r.text()));
    v["error"].as_str().unwrap_or_else(|| panic!("no error field: {v}")).to_string()
}

/// POSTs `request` to `/v2/models/{model}/infer` at `addr`.
pub fn infer(
    addr: std::net::SocketAddr,
    model: &str,
    request: &Request,
) -> Result<HttpResponse, crate::http_client::HttpError> {
    let len = request.header_length.map(|n| n.to_string());
    let mut headers = vec![("Content-Type", "application/octet-stream")];
    if let Some(n) = &len {
        headers.push(("Inference-Header-Content-Length", n.as_str()));
    }
    let path = format!("/v2/models/{model}/infer");
    crate::http_client::request(addr, "POST", &path, &headers, &request.body, std::time::Duration::from_secs(120))
}
