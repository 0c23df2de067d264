//! `seg3d serve` as a process: Triton's Python client (tritonclient[http], from the venv that
//! scripts/test.sh makes) against `seg3d detect` and `seg3d run` on the same frame; 200
//! requests at concurrency 8 with nothing lost and memory flat; SIGTERM during that load; bad
//! flags.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

#[path = "common/cli.rs"]
mod cli;

use cli::{bin, fails_with, ok, s, seg3d};
use seg3d_testkit::http_client::{self, HttpError, HttpResponse};
use seg3d_testkit::oip::{self, Input, Request};
use seg3d_testkit::served::Served;
use serde_json::{Value, json};

fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

/// A camera-to-world pose whose every entry is exact in binary and in text.
const POSE: [f64; 16] = [0.0, -1.0, 0.0, 0.5, 1.0, 0.0, 0.0, 0.25, 0.0, 0.0, 1.0, -1.5, 0.0, 0.0, 0.0, 1.0];
const INTRINSICS: [f64; 4] = [290.0, 290.0, 159.5, 119.5];

/// A binary RGB-D inference request of the sample frame, every output binary.
fn rgbd_request() -> Request {
    let (rgb, depth, w, h) = seg3d_testkit::frames::sample_rgbd();
    let inputs =
        vec![Input::image_binary(&rgb, w, h), Input::depth_binary(&depth, w, h), Input::intrinsics(INTRINSICS)];
    oip::request(inputs, json!({ "depth_scale": 1000.0, "binary_data_output": true }), None)
}

fn infer(addr: SocketAddr, request: &Request) -> Result<HttpResponse, HttpError> {
    oip::infer(addr, "tv_synth_r18n", request)
}

/// An answer's outputs: the JSON header without its (timing) parameters, and the binary part.
fn outputs_of(r: &HttpResponse) -> (Value, Vec<u8>) {
    assert_eq!(r.status, 200, "{}", r.text());
    let n: usize = r.header("inference-header-content-length").unwrap().parse().unwrap();
    let mut header: Value = serde_json::from_slice(&r.body[..n]).unwrap();
    header.as_object_mut().unwrap().remove("parameters");
    (header, r.body[n..].to_vec())
}

/// The Python of the client venv: `$SEG3D_CLIENT_PYTHON` (scripts/test.sh sets it), else the
/// venv scripts/test.sh makes by default.
fn client_python() -> PathBuf {
    let python = std::env::var_os("SEG3D_CLIENT_PYTHON").map(PathBuf::from).unwrap_or_else(|| {
        PathBuf::from(std::env::var("HOME").unwrap_or_default()).join(".cache/seg3d-client-venv/bin/python")
    });
    assert!(
        python.is_file(),
        "{} is missing: this test runs Triton's client from a venv; run scripts/test.sh (it makes the venv with \
         tests/clients/requirements.txt), or set SEG3D_CLIENT_PYTHON to a Python that has tritonclient[http]",
        python.display()
    );
    python
}

#[test]
fn tritonclient_gets_what_seg3d_detect_and_run_write_in_both_encodings() {
    let python = client_python();
    let tmp = tempfile::tempdir().unwrap();
    let t = tmp.path();
    let (tv, prn) = (repo("models/tv_synth_r18n.safetensors"), repo("models/d2_synth_prn_r18n.safetensors"));
    let color = repo("data/sample/color.png");
    for (weights, out) in [(&tv, "detect_tv"), (&prn, "detect_prn")] {
        ok(&seg3d(&["detect", "--color", &s(&color), "--weights", &s(weights), "--out", &s(&t.join(out))]));
    }
    let m = POSE.chunks(4).map(|r| r.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(" ")).collect::<Vec<_>>();
    std::fs::write(t.join("trajectory.log"), format!("0 0 1\n{}\n", m.join("\n"))).unwrap();
    ok(&seg3d(&[
        "run",
        "--color",
        &s(&color),
        "--depth",
        &s(&repo("data/sample/depth.png")),
        "--camera",
        &s(&repo("data/sample/camera.json")),
        "--weights",
        &s(&tv),
        "--poses",
        &s(&t.join("trajectory.log")),
        "--out",
        &s(&t.join("run")),
    ]));
    let (rgb, depth, w, h) = seg3d_testkit::frames::sample_rgbd();
    let frame = t.join("frame");
    std::fs::create_dir(&frame).unwrap();
    std::fs::write(frame.join("color.rgb"), &rgb).unwrap();
    std::fs::write(frame.join("depth.u16"), depth.iter().flat_map(|d| d.to_le_bytes()).collect::<Vec<u8>>()).unwrap();
    std::fs::copy(&color, frame.join("color.png")).unwrap();
    let shape = json!({ "width": w, "height": h, "intrinsics": INTRINSICS, "pose": POSE, "depth_scale": 1000.0 });
    std::fs::write(frame.join("shape.json"), shape.to_string()).unwrap();

    let served = Served::start(&bin(), &["--model", &format!("tv={}", s(&tv)), "--model", &format!("prn={}", s(&prn))]);
    let o = Command::new(&python)
        .arg(repo("tests/clients/tritonclient_check.py"))
        .args(["--url", &served.addr.to_string(), "--model", "tv", "--other-model", "prn"])
        .args(["--frame", &s(&frame), "--run", &s(&t.join("run"))])
        .args(["--detect", &s(&t.join("detect_tv/detections.json"))])
        .args(["--other-detect", &s(&t.join("detect_prn/detections.json"))])
        .output()
        .unwrap();
    let out = format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "{out}\nserver:\n{}", served.stderr());
    assert!(out.contains("checks passed"), "{out}");
}

#[test]
fn two_hundred_requests_at_concurrency_8_are_all_answered_alike_with_flat_memory() {
    let served = Served::start(&bin(), &["--weights", &s(&repo("models/tv_synth_r18n.safetensors"))]);
    let body = Arc::new(rgbd_request());
    let first = outputs_of(&infer(served.addr, &body).unwrap());
    assert!(first.0["outputs"].as_array().unwrap().len() == 9, "RGB-D: 2D and 3D outputs");
    let round = |requests: usize| -> Vec<(Value, Vec<u8>)> {
        let next = Arc::new(AtomicUsize::new(0));
        let threads: Vec<_> = (0..8)
            .map(|_| {
                let (next, body, addr) = (next.clone(), body.clone(), served.addr);
                std::thread::spawn(move || {
                    let mut answers = Vec::new();
                    while next.fetch_add(1, Ordering::SeqCst) < requests {
                        answers.push(outputs_of(&infer(addr, &body).expect("every request is answered")));
                    }
                    answers
                })
            })
            .collect();
        threads.into_iter().flat_map(|t| t.join().unwrap()).collect()
    };
    // A first round at the same concurrency lets every thread of the server allocate what it
    // reuses afterwards; memory is measured from there.
    assert_eq!(round(8).len(), 8);
    let before = served.rss_kib();
    let answers = round(200);
    let after = served.rss_kib();
    assert_eq!(answers.len(), 200, "nothing lost");
    assert!(answers.iter().all(|a| *a == first), "every answer equals the first, byte for byte");
    let metrics = http_client::get(served.addr, "/metrics").unwrap().text();
    assert!(metrics.contains("seg3d_requests_total{model=\"tv_synth_r18n\",status=\"200\"} 209"), "{metrics}");
    // A leak of one request's frame (0.5 MB) per request would add 100 MB; 10 % of the
    // server's ~200 MB leaves room for the allocator's own growth and nothing more.
    eprintln!("RSS before the 200 requests {before} KiB, after {after} KiB");
    assert!(after as f64 <= before as f64 * 1.10, "RSS grew from {before} KiB to {after} KiB over 200 requests");
}

/// What one request of the SIGTERM test gave.
#[derive(Debug)]
enum Outcome {
    Answered { status: u16, after_signal: bool, error: Option<String> },
    NeverSent,
    Lost { error: String },
}

#[test]
fn sigterm_during_load_answers_or_refuses_every_request_and_the_server_exits() {
    let mut served = Served::start(&bin(), &["--weights", &s(&repo("models/tv_synth_r18n.safetensors"))]);
    let body = Arc::new(rgbd_request());
    let signalled = Arc::new(AtomicBool::new(false));
    let answered = Arc::new(AtomicUsize::new(0));
    let clients: Vec<_> = (0..8)
        .map(|_| {
            let (body, addr) = (body.clone(), served.addr);
            let (signalled, answered) = (signalled.clone(), answered.clone());
            std::thread::spawn(move || {
                let mut outcomes = Vec::new();
                loop {
                    let outcome = match infer(addr, &body) {
                        Ok(r) => Outcome::Answered {
                            status: r.status,
                            after_signal: signalled.load(Ordering::SeqCst),
                            error: (r.status != 200).then(|| r.text()),
                        },
                        Err(HttpError::Connect(_)) => Outcome::NeverSent,
                        Err(e) => Outcome::Lost { error: format!("{e:?}") },
                    };
                    answered.fetch_add(1, Ordering::SeqCst);
                    let go_on = matches!(outcome, Outcome::Answered { status: 200, .. });
                    outcomes.push(outcome);
                    if !go_on {
                        return outcomes;
                    }
                }
            })
        })
        .collect();
    let t0 = Instant::now();
    while answered.load(Ordering::SeqCst) < 16 {
        assert!(t0.elapsed() < Duration::from_secs(120), "{}", served.stderr());
        std::thread::sleep(Duration::from_millis(5));
    }
    // Readiness, watched from the moment of the signal.
    let prober = {
        let addr = served.addr;
        std::thread::spawn(move || {
            let mut seen = Vec::new();
            while let Ok(r) = http_client::get(addr, "/v2/health/ready") {
                seen.push(r.status);
                std::thread::sleep(Duration::from_millis(5));
            }
            seen
        })
    };
    signalled.store(true, Ordering::SeqCst);
    // SAFETY: kill(2) on the child's pid, which this test owns and has not reaped.
    assert_eq!(unsafe { libc::kill(served.child.id() as i32, libc::SIGTERM) }, 0);
    let signalled_at = Instant::now();
    let status = loop {
        if let Some(status) = served.child.try_wait().unwrap() {
            break status;
        }
        assert!(
            signalled_at.elapsed() < Duration::from_secs(30),
            "still running 30 s after SIGTERM: {}",
            served.stderr()
        );
        std::thread::sleep(Duration::from_millis(10));
    };
    let outcomes: Vec<Outcome> = clients.into_iter().flat_map(|c| c.join().unwrap()).collect();
    let readiness = prober.join().unwrap();
    let stderr = served.stderr();
    assert!(status.success(), "exit {status} after SIGTERM:\n{stderr}");
    assert!(
        stderr.contains("shutting down: refusing new requests") && stderr.contains("every admitted request answered"),
        "{stderr}"
    );
    let lost: Vec<&str> = outcomes
        .iter()
        .filter_map(|o| match o {
            Outcome::Lost { error } => Some(error.as_str()),
            _ => None,
        })
        .collect();
    assert!(lost.is_empty(), "requests sent but never answered: {lost:?}");
    for o in &outcomes {
        if let Outcome::Answered { status, error, .. } = o {
            assert!(
                *status == 200 || (*status == 503 && error.as_deref().is_some_and(|e| e.contains("shutting down"))),
                "{o:?}"
            );
        }
    }
    let finished_after =
        outcomes.iter().filter(|o| matches!(o, Outcome::Answered { status: 200, after_signal: true, .. })).count();
    assert!(finished_after > 0, "requests admitted before the signal finish after it: {outcomes:?}");
    let refused = outcomes.iter().filter(|o| matches!(o, Outcome::Answered { status: 503, .. })).count();
    assert!(refused > 0, "requests after the signal are refused with a status: {outcomes:?}");
    assert!(readiness.contains(&503), "readiness turned 503 during the shutdown: {readiness:?}");
}

#[test]
fn bad_serve_flags_and_files_are_refused_by_flag() {
    let weights = s(&repo("models/tv_synth_r18n.safetensors"));
    fails_with(
        &["serve", "--weights", "no/such.safetensors"],
        2,
        "model `such`: weights file no/such.safetensors does not exist",
    );
    fails_with(&["serve", "--weights", &weights, "--workers", "0"], 2, "--workers (`workers` = 0) must be at least 1");
    fails_with(&["serve", "--model", "a/b=x.safetensors"], 2, "--model (`models.name` = `a/b`) must be letters");
    fails_with(&["serve", "--weights", &weights, "--listen", "localhost"], 2, "is not an address and port");
    fails_with(&["serve", "--weights", &weights, "--request-timeout-s", "x"], 2, "is not a number of seconds");
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap().to_string();
    fails_with(
        &["serve", "--weights", &weights, "--listen", &addr],
        2,
        &format!("--listen {addr}: cannot listen there"),
    );
}
