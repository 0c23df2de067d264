//! What the server's tests share: the sample frame, a server started on an ephemeral port,
//! requests in both encodings and their decoded answers.

#![allow(dead_code)]

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use seg3d_serve::{RunningServer, ServeConfig, ServerEvent, StopOn};
use seg3d_testkit::http_client::{self, HttpResponse};
pub use seg3d_testkit::oip::{Answer, Input, Request, Tensor, error_of, request};
use seg3d_testkit::repo_root;

/// The shipped Mask R-CNN.
pub fn weights() -> PathBuf {
    repo_root().join("models/tv_synth_r18n.safetensors")
}

/// A file of the sample frame (`data/sample`).
pub fn sample(name: &str) -> PathBuf {
    repo_root().join("data/sample").join(name)
}

/// The sample camera's intrinsics [fx, fy, cx, cy] (data/sample/camera.json).
pub const SAMPLE_INTRINSICS: [f64; 4] = [290.0, 290.0, 159.5, 119.5];

/// A server of the shipped model, started with `configure` applied, and ready.
pub struct Server {
    pub server: RunningServer,
    pub events: Arc<Mutex<Vec<ServerEvent>>>,
}

impl Server {
    pub fn start(configure: impl FnOnce(&mut ServeConfig)) -> Server {
        let source = seg3d_serve::ModelSource { name: "tv".into(), weights: weights() };
        let mut config = ServeConfig::new("127.0.0.1:0".parse().unwrap(), vec![source]);
        configure(&mut config);
        let events = Arc::new(Mutex::new(Vec::new()));
        let sink = events.clone();
        let server = seg3d_serve::start(
            config,
            Arc::new(move |e: &ServerEvent| sink.lock().unwrap().push(e.clone())),
            StopOn::Call,
        )
        .expect("the server starts");
        let s = Server { server, events };
        s.wait_ready();
        s
    }

    pub fn addr(&self) -> SocketAddr {
        self.server.addr()
    }

    fn wait_ready(&self) {
        let t0 = Instant::now();
        loop {
            if let Ok(r) = http_client::get(self.addr(), "/v2/health/ready")
                && r.status == 200
            {
                return;
            }
            assert!(
                t0.elapsed() < Duration::from_secs(120),
                "not ready after 120 s: {:?}",
                self.events.lock().unwrap()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    pub fn get(&self, path: &str) -> HttpResponse {
        http_client::get(self.addr(), path).expect("an answer")
    }

    pub fn infer(&self, request: &Request) -> HttpResponse {
        seg3d_testkit::oip::infer(self.addr(), "tv", request).expect("an answer")
    }

    pub fn metrics(&self) -> String {
        self.get("/metrics").text()
    }
}
