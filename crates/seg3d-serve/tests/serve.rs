//! The server in this process, on an ephemeral port of 127.0.0.1, with the shipped Mask R-CNN:
//! its answers against the pipeline's own on the same frame, every kind of bad request, the
//! bounded queue, the timeout, the metrics and a stop.

mod common;

use std::sync::{Arc, Barrier};
use std::time::Duration;

use common::{Answer, Input, SAMPLE_INTRINSICS, Server, error_of, request, sample, weights};
use seg3d::Pipeline;
use seg3d::coordinate_frames::CoordinateFrame;
use seg3d::pipeline::{ModelOptions, load_model};
use seg3d_core::{CocoRle, RigidTransform};
use seg3d_io::FrameReport;
use seg3d_lift::LiftConfig;
use seg3d_testkit::http_client;
use serde_json::{Value, json};

/// The pipeline the server wraps, loaded here, and the sample frame read as `seg3d run` reads it.
fn reference() -> (Pipeline, seg3d::Frame) {
    let device = seg3d::backend::device(seg3d::Backend::Flex, None).unwrap();
    let model = load_model(&weights(), &device, &ModelOptions::default()).unwrap();
    let pipeline = Pipeline::new(model, LiftConfig::default()).unwrap();
    let camera = seg3d::inputs::read_camera(&sample("camera.json")).unwrap();
    let frame = seg3d::inputs::read_frame(&sample("color.png"), &sample("depth.png"), &camera, None).unwrap();
    (pipeline, frame)
}

/// A camera-to-world pose whose every entry is exact in binary and in text.
const POSE: [f64; 16] = [0.0, -1.0, 0.0, 0.5, 1.0, 0.0, 0.0, 0.25, 0.0, 0.0, 1.0, -1.5, 0.0, 0.0, 0.0, 1.0];

#[test]
fn answers_in_both_encodings_are_the_pipelines_own_value_for_value() {
    let server = Server::start(|_| {});
    let (pipeline, frame) = reference();
    let expected = pipeline.process(&frame).unwrap();
    let (rgb, depth, w, h) = seg3d_testkit::frames::sample_rgbd();
    assert!(!expected.instances.is_empty(), "the sample frame has detections");

    // Health and metadata.
    assert_eq!(server.get("/v2/health/live").status, 200);
    let meta: Value = serde_json::from_slice(&server.get("/v2").body).unwrap();
    assert_eq!(meta["extensions"], json!(["binary_tensor_data"]));
    let model: Value = serde_json::from_slice(&server.get("/v2/models/tv").body).unwrap();
    let inputs: Vec<&str> = model["inputs"].as_array().unwrap().iter().map(|i| i["name"].as_str().unwrap()).collect();
    assert_eq!(inputs, ["image", "depth", "intrinsics", "distortion", "pose"]);
    assert_eq!(model["parameters"]["class_names"], json!(pipeline.model().config().class_names));
    assert_eq!(server.get("/v2/models/tv/versions/1").status, 200);
    assert_eq!(server.get("/v2/models/tv/ready").status, 200);
    assert_eq!(server.get("/v2/models/tv/versions/1/ready").status, 200);

    let check_2d = |a: &Answer| {
        let boxes: Vec<f32> = expected.instances.iter().flat_map(|i| i.bbox.unwrap()).collect();
        assert_eq!(a.get("boxes").f32s(), boxes.as_slice());
        assert_eq!(a.outputs["boxes"].0, [expected.instances.len(), 4]);
        let scores: Vec<f32> = expected.instances.iter().map(|i| i.score).collect();
        assert_eq!(a.get("scores").f32s(), scores.as_slice());
        let names: Vec<String> = expected.instances.iter().map(|i| i.class_name.clone()).collect();
        assert_eq!(a.get("classes").texts(), names.as_slice());
        let labels: Vec<i64> = expected.instances.iter().map(|i| i.label.unwrap() as i64).collect();
        assert_eq!(a.get("labels"), &common::Tensor::I64(labels));
        let masks: Vec<String> =
            expected.instances.iter().map(|i| serde_json::to_string(&CocoRle::encode(&i.mask)).unwrap()).collect();
        assert_eq!(a.get("masks").texts(), masks.as_slice());
    };

    // JSON: the colour image as numbers, every output as JSON data.
    let image = Input::json("image", "UINT8", &[h as usize, w as usize, 3], json!(rgb));
    let r = server.infer(&request(vec![image], json!({}), None));
    assert_eq!(r.header("content-type"), Some("application/json"));
    let a = Answer::of(&r);
    assert_eq!(a.header["model_name"], "tv");
    assert_eq!(a.header["id"], "test");
    assert_eq!(a.outputs.len(), 5, "without depth only the 2D outputs");
    check_2d(&a);

    // The image as a PNG file, BYTES.
    let png = std::fs::read(sample("color.png")).unwrap();
    let mut bytes = (png.len() as u32).to_le_bytes().to_vec();
    bytes.extend(png);
    let a = Answer::of(&server.infer(&request(vec![Input::binary("image", "BYTES", &[1], bytes)], json!({}), None)));
    check_2d(&a);

    // Binary, with depth, intrinsics and a pose: the 3D outputs too, all binary.
    let pose = Input::binary("pose", "FP64", &[4, 4], POSE.iter().flat_map(|x| x.to_le_bytes()).collect());
    let inputs = vec![
        Input::image_binary(&rgb, w, h),
        Input::depth_binary(&depth, w, h),
        Input::intrinsics(SAMPLE_INTRINSICS),
        pose,
    ];
    let params = json!({ "depth_scale": 1000.0, "depth_kind": "z", "binary_data_output": true });
    let r = server.infer(&request(inputs, params, None));
    assert_eq!(r.header("content-type"), Some("application/octet-stream"));
    let a = Answer::of(&r);
    assert_eq!(a.outputs.len(), 10);
    check_2d(&a);
    let report = serde_json::to_string(&FrameReport::of(&expected.lifted)).unwrap();
    assert_eq!(a.get("lift").texts(), [report]);
    let boxes = seg3d::outputs::detections3d(&expected.lifted, None, 0.0).unwrap();
    assert_eq!(a.get("detections3d").texts(), [serde_json::to_string(&boxes).unwrap()]);
    let m = [0, 1, 2, 3].map(|r| [POSE[4 * r], POSE[4 * r + 1], POSE[4 * r + 2], POSE[4 * r + 3]]);
    let world = CoordinateFrame { frame_id: "world".into(), camera_to_frame: RigidTransform::from_matrix(m).unwrap() };
    let boxes = seg3d::outputs::detections3d(&expected.lifted, Some(&world), 0.0).unwrap();
    assert_eq!(a.get("detections3d_world").texts(), [serde_json::to_string(&boxes).unwrap()]);
    let sizes: Vec<f64> = expected
        .lifted
        .instances
        .iter()
        .flat_map(|i| i.size.as_ref().and_then(|s| s.measured()).map_or([0.0; 3], |s| s.whd_mm))
        .collect();
    assert_eq!(a.get("sizes_mm"), &common::Tensor::F64(sizes));
    assert!(a.header["parameters"]["detect_ms"].as_f64().unwrap() > 0.0);

    // Chosen outputs, one as JSON and one binary.
    let outputs = json!([{ "name": "scores", "parameters": { "binary_data": false } }, { "name": "boxes" }]);
    let r = server.infer(&request(
        vec![Input::image_binary(&rgb, w, h)],
        json!({ "binary_data_output": true }),
        Some(outputs),
    ));
    let a = Answer::of(&r);
    assert_eq!(a.outputs.keys().collect::<Vec<_>>(), ["boxes", "scores"]);
    assert!(
        a.header["outputs"][0]["data"].is_array() && a.header["outputs"][1]["parameters"]["binary_data_size"].is_u64()
    );

    let text = server.metrics();
    assert!(text.contains("seg3d_requests_total{model=\"tv\",status=\"200\"} 4"), "{text}");
    assert!(text.contains("seg3d_inference_duration_seconds_count{model=\"tv\"} 4"), "{text}");
    assert!(text.contains("seg3d_lift_duration_seconds_count{model=\"tv\"} 1"), "{text}");
    assert!(text.contains("seg3d_queue_duration_seconds_count{model=\"tv\"} 4"), "{text}");
    assert!(text.contains("seg3d_requests_in_flight{model=\"tv\"} 0"), "{text}");
    assert!(text.contains("seg3d_queue_depth{model=\"tv\"} 0"), "{text}");
    assert!(text.contains("seg3d_model_load_seconds{model=\"tv\"}"), "{text}");
    server.server.stop();
    server.server.wait().unwrap();
}

#[test]
fn every_bad_request_gets_a_4xx_that_names_what_is_wrong_and_the_server_goes_on() {
    let server = Server::start(|c| c.max_body_bytes = 1 << 20);
    let (rgb, depth, w, h) = seg3d_testkit::frames::sample_rgbd();
    let refused = |req: common::Request, status: u16, needle: &str| {
        let r = server.infer(&req);
        assert_eq!(r.status, status, "{}", r.text());
        let e = error_of(&r);
        assert!(e.contains(needle), "{needle:?} not in {e:?}");
    };
    let image = || Input::image_binary(&rgb, w, h);
    let scale = json!({ "depth_scale": 1000 });
    // A wrong dtype, a wrong shape, a missing input.
    let fp32 = Input::binary("image", "FP32", &[1, 1, 3], vec![0; 12]);
    refused(request(vec![fp32], json!({}), None), 400, "input `image`: datatype FP32 is not taken here");
    let grey = Input::binary("image", "UINT8", &[h as usize, w as usize], rgb[..(w * h) as usize].to_vec());
    refused(request(vec![grey], json!({}), None), 400, "is not [H, W, 3] (RGB)");
    refused(request(vec![Input::intrinsics(SAMPLE_INTRINSICS)], json!({}), None), 400, "input `image` is missing");
    // A corrupt PNG.
    let mut png = std::fs::read(sample("color.png")).unwrap();
    png.truncate(png.len() / 2);
    let mut bytes = (png.len() as u32).to_le_bytes().to_vec();
    bytes.extend(png);
    refused(
        request(vec![Input::binary("image", "BYTES", &[1], bytes)], json!({}), None),
        400,
        "input `image`: not a readable PNG",
    );
    // Depth of another size, depth without intrinsics, NaN intrinsics.
    let half = Input::depth_binary(&depth[..(w * h / 2) as usize], w, h / 2);
    refused(
        request(vec![image(), half, Input::intrinsics(SAMPLE_INTRINSICS)], scale.clone(), None),
        400,
        &format!("input `depth` is {w}x{} (W x H) but input `image` is {w}x{h}", h / 2),
    );
    refused(
        request(vec![image(), Input::depth_binary(&depth, w, h)], scale.clone(), None),
        400,
        "input `intrinsics` is missing",
    );
    let nan = Input::intrinsics([290.0, f64::NAN, 159.5, 119.5]);
    refused(
        request(vec![image(), Input::depth_binary(&depth, w, h), nan], scale.clone(), None),
        400,
        "input `intrinsics`: invalid camera intrinsics: fy = NaN must be a finite positive focal length",
    );
    refused(
        request(
            vec![image(), Input::depth_binary(&depth, w, h), Input::intrinsics(SAMPLE_INTRINSICS)],
            json!({}),
            None,
        ),
        400,
        "no depth_scale parameter",
    );
    // Outputs the inputs do not allow, unknown parameters.
    refused(
        request(vec![image()], json!({}), Some(json!([{ "name": "lift" }]))),
        400,
        "output `lift` needs the input `depth`",
    );
    refused(request(vec![image()], json!({ "scale": 1 }), None), 400, "unknown request parameter `scale`");
    // Bodies that do not add up.
    let mut req = request(vec![image()], json!({}), None);
    req.body.truncate(req.body.len() - 1);
    refused(req, 400, "binary_data_size 230400 but only 230399 bytes");
    refused(common::Request { body: b"{\"inputs\": [".to_vec(), header_length: None }, 400, "request JSON: ");
    // A body over the limit.
    let big = vec![0u8; 3 * 1000 * 1000];
    refused(
        request(vec![Input::binary("image", "UINT8", &[1000, 1000, 3], big)], json!({}), None),
        413,
        "larger than this server takes",
    );

    // Unknown models, versions and endpoints; the wrong method; a compressed body.
    let r = http_client::post_json(server.addr(), "/v2/models/nope/infer", "{}").unwrap();
    assert_eq!((r.status, error_of(&r).as_str()), (404, "unknown model `nope`; this server serves `tv`"));
    let r = server.get("/v2/models/tv/versions/2");
    assert_eq!((r.status, error_of(&r).as_str()), (404, "model `tv` has no version `2`; its one version is 1"));
    let r = server.get("/v2/nothing");
    assert!(r.status == 404 && error_of(&r).contains("no endpoint GET /v2/nothing"), "{}", r.text());
    let r = server.get("/v2/models/tv/infer");
    assert!(r.status == 405 && error_of(&r).contains("use POST"), "{}", r.text());
    let gzip = [("Content-Encoding", "gzip")];
    let r = http_client::request(server.addr(), "POST", "/v2/models/tv/infer", &gzip, b"x", Duration::from_secs(10))
        .unwrap();
    assert!(r.status == 415 && error_of(&r).contains("Content-Encoding"), "{}", r.text());

    // It still serves, and it counted every refusal.
    let a = Answer::of(&server.infer(&request(vec![image()], json!({}), None)));
    assert!(!a.get("scores").f32s().is_empty());
    let text = server.metrics();
    assert!(text.contains("seg3d_requests_total{model=\"tv\",status=\"400\"} 12"), "{text}");
    assert!(text.contains("seg3d_requests_total{model=\"unknown\",status=\"404\"} 1"), "{text}");
    server.server.stop();
    server.server.wait().unwrap();
}

#[test]
fn a_full_queue_refuses_at_once_with_retry_after_and_a_late_request_gets_504() {
    let server = Arc::new(Server::start(|c| c.queue = 0));
    let (rgb, _, w, h) = seg3d_testkit::frames::sample_rgbd();
    let body = Arc::new(request(vec![Input::image_binary(&rgb, w, h)], json!({}), None));
    let start = Arc::new(Barrier::new(8));
    let threads: Vec<_> = (0..8)
        .map(|_| {
            let (server, body, start) = (server.clone(), body.clone(), start.clone());
            std::thread::spawn(move || {
                start.wait();
                server.infer(&body)
            })
        })
        .collect();
    let answers: Vec<_> = threads.into_iter().map(|t| t.join().unwrap()).collect();
    let busy: Vec<_> = answers.iter().filter(|r| r.status == 503).collect();
    assert!(answers.iter().all(|r| r.status == 200 || r.status == 503));
    assert!(!busy.is_empty() && busy.len() < 8, "one worker and no queue: some of 8 at once are refused, not all");
    for r in busy {
        assert!(r.header("retry-after").is_some_and(|s| s.parse::<u64>().unwrap() >= 1), "{:?}", r.headers);
        assert!(error_of(r).contains("model `tv` is busy"));
    }
    let server = Arc::into_inner(server).unwrap();
    server.server.stop();
    server.server.wait().unwrap();

    // One millisecond is too short for any frame.
    let server = Server::start(|c| c.request_timeout = Duration::from_millis(1));
    let r = server.infer(&request(vec![Input::image_binary(&rgb, w, h)], json!({}), None));
    assert_eq!(r.status, 504);
    assert!(error_of(&r).contains("request timeout (0.001 s)"));
    server.server.stop();
    server.server.wait().unwrap();
}

#[test]
fn a_stop_turns_readiness_off_refuses_new_requests_and_answers_admitted_ones() {
    let server = Arc::new(Server::start(|_| {}));
    let (rgb, _, w, h) = seg3d_testkit::frames::sample_rgbd();
    let body = Arc::new(request(vec![Input::image_binary(&rgb, w, h)], json!({}), None));
    let threads: Vec<_> = (0..6)
        .map(|_| {
            let (server, body) = (server.clone(), body.clone());
            std::thread::spawn(move || server.infer(&body))
        })
        .collect();
    // Stop once requests are admitted.
    let t0 = std::time::Instant::now();
    while !server
        .metrics()
        .lines()
        .any(|l| l.starts_with("seg3d_requests_in_flight{model=\"tv\"}") && !l.ends_with(" 0"))
    {
        assert!(t0.elapsed() < Duration::from_secs(60), "{}", server.metrics());
    }
    server.server.stop();
    let t0 = std::time::Instant::now();
    let ready = loop {
        let r = server.get("/v2/health/ready");
        if r.status != 200 || t0.elapsed() > Duration::from_secs(10) {
            break r;
        }
    };
    assert_eq!(ready.status, 503);
    assert!(error_of(&ready).contains("shutting down"));
    let r = server.infer(&body);
    assert_eq!(r.status, 503);
    assert_eq!(r.header("connection"), Some("close"));
    assert!(error_of(&r).contains("the server is shutting down"));
    let statuses: Vec<u16> = threads.into_iter().map(|t| t.join().unwrap().status).collect();
    assert!(statuses.iter().all(|&s| s == 200 || s == 503), "{statuses:?}");
    let server = Arc::into_inner(server).unwrap();
    server.server.wait().unwrap();
    let events = server.events.lock().unwrap();
    let admitted = events.iter().find_map(|e| match e {
        seg3d_serve::ServerEvent::Draining { in_flight } => Some(*in_flight),
        _ => None,
    });
    // Every request admitted when the stop came was answered.
    let answered = statuses.iter().filter(|&&s| s == 200).count();
    assert!(admitted.is_some_and(|n| n > 0 && answered >= n), "{admitted:?} admitted, {statuses:?}: {events:?}");
    assert_eq!(events.last(), Some(&seg3d_serve::ServerEvent::Drained));
}
