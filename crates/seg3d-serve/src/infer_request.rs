//! An inference request's body: its JSON header and, with the binary tensor extension
//! (`Inference-Header-Content-Length`), the binary tensors after it, decoded into [`Tensor`]s
//! checked against [`signature`](crate::signature).

use std::collections::BTreeSet;

use serde::Deserialize;
use serde_json::{Map, Value};

use crate::request_error::RequestError;
use crate::signature::{self, INPUTS, OUTPUTS};
use crate::tensor::{self, Encoded, JsonData, Tensor};

/// A decoded inference request.
#[derive(Debug)]
pub struct InferRequest {
    /// The request's id, echoed in the response.
    pub id: Option<String>,
    /// The request parameters other than the protocol's own.
    pub parameters: Map<String, Value>,
    /// The input tensors, in the order sent.
    pub inputs: Vec<Tensor>,
    /// The outputs asked for (`None`: every output the inputs allow).
    pub outputs: Option<Vec<RequestedOutput>>,
    /// The request parameter `binary_data_output`: send every output as binary unless it
    /// says otherwise.
    pub binary_output: bool,
}

/// One output a request asks for.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RequestedOutput {
    /// Its name.
    pub name: String,
    /// Its `binary_data` parameter, if given.
    pub binary: Option<bool>,
}

/// The request parameters of the protocol (and of Triton's clients, which send them) that
/// seg3d accepts and does not act on: scheduling hints for servers with sequence batchers.
const IGNORED_PARAMETERS: [&str; 5] = ["sequence_id", "sequence_start", "sequence_end", "priority", "timeout"];

#[derive(Deserialize)]
struct Header {
    #[serde(default)]
    id: Option<String>,
    #[serde(default)]
    parameters: Map<String, Value>,
    inputs: Vec<InputHeader>,
    #[serde(default)]
    outputs: Option<Vec<OutputHeader>>,
}

#[derive(Deserialize)]
struct InputHeader {
    name: String,
    shape: Vec<i64>,
    datatype: String,
    #[serde(default)]
    parameters: Map<String, Value>,
    #[serde(default)]
    data: Option<JsonData>,
}

#[derive(Deserialize)]
struct OutputHeader {
    name: String,
    #[serde(default)]
    parameters: Map<String, Value>,
}

/// Splits `body` at the header length the `Inference-Header-Content-Length` header gives
/// (`None`: the whole body is JSON) and decodes it.
pub fn parse(body: &[u8], header_length: Option<&str>) -> Result<InferRequest, RequestError> {
    let (json, mut binary) = match header_length {
        None => (body, &body[..0]),
        Some(text) => {
            let n: usize = text.trim().parse().map_err(|_| {
                RequestError::bad_request(format!(
                    "header Inference-Header-Content-Length is `{text}`, not a length in bytes"
                ))
            })?;
            if n > body.len() {
                return Err(RequestError::bad_request(format!(
                    "header Inference-Header-Content-Length is {n} but the body has only {} bytes",
                    body.len()
                )));
            }
            body.split_at(n)
        }
    };
    let header: Header = serde_json::from_slice(json).map_err(|e| {
        let hint = if header_length.is_none() && body.first().is_some_and(|b| !b.is_ascii_whitespace() && *b != b'{') {
            " (a binary request needs the header Inference-Header-Content-Length)"
        } else {
            ""
        };
        RequestError::bad_request(format!("request JSON: {e}{hint}"))
    })?;

    let mut names = BTreeSet::new();
    let mut inputs = Vec::with_capacity(header.inputs.len());
    for input in &header.inputs {
        let spec = signature::input(&input.name).ok_or_else(|| {
            RequestError::bad_request(format!(
                "unknown input `{}`; the inputs are {}",
                input.name,
                signature::names(INPUTS.iter().map(|i| i.name))
            ))
        })?;
        if !names.insert(input.name.as_str()) {
            return Err(RequestError::bad_request(format!("input `{}` is given twice", input.name)));
        }
        let size = binary_data_size(input)?;
        let encoded = match (size, &input.data) {
            (Some(_), Some(_)) => {
                return Err(RequestError::bad_request(format!(
                    "input `{}` has both `data` and binary_data_size; send one",
                    input.name
                )));
            }
            (Some(size), None) => {
                if header_length.is_none() {
                    return Err(RequestError::bad_request(format!(
                        "input `{}` has binary_data_size but the request has no Inference-Header-Content-Length \
                         header saying where its binary data starts",
                        input.name
                    )));
                }
                if size > binary.len() {
                    return Err(RequestError::bad_request(format!(
                        "input `{}` has binary_data_size {size} but only {} bytes of binary data remain",
                        input.name,
                        binary.len()
                    )));
                }
                let (chunk, rest) = binary.split_at(size);
                binary = rest;
                Encoded::Binary(chunk)
            }
            (None, Some(data)) => Encoded::Json(data),
            (None, None) => {
                return Err(RequestError::bad_request(format!(
                    "input `{}` has no `data` and no binary_data_size; send its values",
                    input.name
                )));
            }
        };
        inputs.push(tensor::decode(&input.name, &input.datatype, &input.shape, encoded, spec.datatypes)?);
    }
    if !binary.is_empty() {
        return Err(RequestError::bad_request(format!(
            "{} bytes of binary data follow the last binary input; each binary input's binary_data_size must \
             count its bytes",
            binary.len()
        )));
    }

    let mut parameters = header.parameters;
    let binary_output = match parameters.remove("binary_data_output") {
        None => false,
        Some(Value::Bool(b)) => b,
        Some(other) => {
            return Err(RequestError::bad_request(format!(
                "request parameter binary_data_output is {other}, not true or false"
            )));
        }
    };
    for p in IGNORED_PARAMETERS {
        parameters.remove(p);
    }
    let outputs = header.outputs.map(|o| o.iter().map(requested_output).collect::<Result<Vec<_>, _>>()).transpose()?;
    Ok(InferRequest { id: header.id, parameters, inputs, outputs, binary_output })
}

/// The input's `binary_data_size` parameter, if it has one.
fn binary_data_size(input: &InputHeader) -> Result<Option<usize>, RequestError> {
    match input.parameters.get("binary_data_size") {
        None => Ok(None),
        Some(v) => v.as_u64().and_then(|n| usize::try_from(n).ok()).map(Some).ok_or_else(|| {
            RequestError::bad_request(format!("input `{}`: binary_data_size is {v}, not a number of bytes", input.name))
        }),
    }
}

fn requested_output(o: &OutputHeader) -> Result<RequestedOutput, RequestError> {
    if signature::output(&o.name).is_none() {
        return Err(RequestError::bad_request(format!(
            "unknown output `{}`; the outputs are {}",
            o.name,
            signature::names(OUTPUTS.iter().map(|o| o.name))
        )));
    }
    if o.parameters.contains_key("classification") {
        return Err(RequestError::bad_request(format!(
            "output `{}`: the classification extension is not supported; ask for the tensor itself",
            o.name
        )));
    }
    let binary = match o.parameters.get("binary_data") {
        None => None,
        Some(Value::Bool(b)) => Some(*b),
        Some(other) => {
            return Err(RequestError::bad_request(format!(
                "output `{}`: binary_data is {other}, not true or false",
                o.name
            )));
        }
    };
    Ok(RequestedOutput { name: o.name.clone(), binary })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tensor::Values;

    /// A binary request: the JSON header, then each binary input's bytes.
    fn binary_body(header: &str, chunks: &[&[u8]]) -> (Vec<u8>, String) {
        let mut body = header.as_bytes().to_vec();
        for c in chunks {
            body.extend_from_slice(c);
        }
        (body, header.len().to_string())
    }

    #[test]
    fn binary_inputs_take_their_bytes_in_order_after_the_header() {
        let header = r#"{"id":"7","inputs":[
            {"name":"image","shape":[1,1,3],"datatype":"UINT8","parameters":{"binary_data_size":3}},
            {"name":"intrinsics","shape":[4],"datatype":"FP32","data":[1,2,3,4]},
            {"name":"depth","shape":[1,1],"datatype":"UINT16","parameters":{"binary_data_size":2}}],
            "parameters":{"binary_data_output":true,"depth_scale":1000,"priority":0},
            "outputs":[{"name":"boxes","parameters":{"binary_data":false}}]}"#;
        let (body, len) = binary_body(header, &[&[1, 2, 3], &[0xe8, 0x03]]);
        let r = parse(&body, Some(&len)).unwrap();
        assert_eq!(r.id.as_deref(), Some("7"));
        assert_eq!(r.inputs[0].values, Values::U8(vec![1, 2, 3]));
        assert_eq!(r.inputs[1].values, Values::F32(vec![1.0, 2.0, 3.0, 4.0]));
        assert_eq!(r.inputs[2].values, Values::U16(vec![1000]));
        assert!(r.binary_output);
        // The protocol's own parameters are taken out; seg3d's stay for the frame.
        assert_eq!(r.parameters.keys().collect::<Vec<_>>(), ["depth_scale"]);
        assert_eq!(r.outputs.unwrap(), [RequestedOutput { name: "boxes".into(), binary: Some(false) }]);
    }

    #[test]
    fn a_body_that_does_not_add_up_is_refused_with_what_is_wrong() {
        let header =
            r#"{"inputs":[{"name":"image","shape":[1,1,3],"datatype":"UINT8","parameters":{"binary_data_size":3}}]}"#;
        let err = |body: &[u8], len: Option<&str>| parse(body, len).unwrap_err().message().to_string();
        let (body, len) = binary_body(header, &[&[1, 2]]);
        assert!(err(&body, Some(&len)).contains("binary_data_size 3 but only 2 bytes"));
        let (body, len) = binary_body(header, &[&[1, 2, 3, 4]]);
        assert!(err(&body, Some(&len)).contains("1 bytes of binary data follow the last binary input"));
        assert!(err(&body, None).contains("request JSON"));
        assert!(err(header.as_bytes(), None).contains("no Inference-Header-Content-Length"));
        assert!(err(&body, Some("99999")).contains("is 99999 but the body has only"));
        assert!(err(&body, Some("x")).contains("`x`, not a length"));
        let unknown = r#"{"inputs":[{"name":"rgb","shape":[1],"datatype":"UINT8","data":[1]}]}"#;
        assert!(err(unknown.as_bytes(), None).contains("unknown input `rgb`; the inputs are image, depth"));
        let twice = r#"{"inputs":[{"name":"pose","shape":[1],"datatype":"FP64","data":[1]},{"name":"pose","shape":[1],"datatype":"FP64","data":[1]}]}"#;
        assert!(err(twice.as_bytes(), None).contains("input `pose` is given twice"));
        let empty = r#"{"inputs":[{"name":"pose","shape":[1],"datatype":"FP64"}]}"#;
        assert!(err(empty.as_bytes(), None).contains("has no `data` and no binary_data_size"));
        let output = r#"{"inputs":[],"outputs":[{"name":"segments"}]}"#;
        assert!(err(output.as_bytes(), None).contains("unknown output `segments`; the outputs are boxes"));
        let missing = r#"{"id":"1"}"#;
        assert!(err(missing.as_bytes(), None).contains("missing field `inputs`"));
    }
}
