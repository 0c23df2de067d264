//! `seg3d serve` under load: what the server adds to in-process inference, throughput and
//! latency at concurrency 1, 2 and 8, and resident memory across 200 requests. Prints a
//! markdown table (docs/benchmarks.md, "The server").
//!
//! Run: `cargo bench --workspace --bench serve` (`-- --rounds N` for the overhead rounds).
//!
//! - Overhead: the same RGB-D frame (the sample, 320x240, binary tensors) detected and lifted
//!   in this process by `Pipeline::process`, and sent to the server over loopback, in turn, so
//!   that the machine's drift falls on both sides alike. Both run on every core (the server's
//!   one worker, and this process's pipeline, each use the backend's whole thread pool).
//! - Concurrency: C client threads each send requests back to back; latency is per request,
//!   from the client's first byte to the last byte of the answer.
//! - Memory: the server's VmRSS after a first round of 8 concurrent requests, and after 200 more.

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use seg3d::Pipeline;
use seg3d::pipeline::{ModelOptions, load_model};
use seg3d_lift::LiftConfig;
use seg3d_testkit::oip::{self, Input, Request};
use seg3d_testkit::served::Served;
use serde_json::json;

const MODEL: &str = "tv_synth_r18n";
const INTRINSICS: [f64; 4] = [290.0, 290.0, 159.5, 119.5];

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// Sends `request` and checks the answer is a 200; milliseconds.
fn timed(served: &Served, request: &Request) -> f64 {
    let t = Instant::now();
    let r = oip::infer(served.addr, MODEL, request).expect("an answer");
    assert_eq!(r.status, 200, "{}", r.text());
    ms_since(t)
}

/// `n` requests from `c` threads: per-request latencies (ms) and the wall time (s).
fn load(served: &Served, request: &Arc<Request>, c: usize, n: usize) -> (Vec<f64>, f64) {
    let next = Arc::new(AtomicUsize::new(0));
    let t0 = Instant::now();
    let latencies: Vec<f64> = std::thread::scope(|scope| {
        let threads: Vec<_> = (0..c)
            .map(|_| {
                let (next, request) = (next.clone(), request.clone());
                scope.spawn(move || {
                    let mut l = Vec::new();
                    while next.fetch_add(1, Ordering::SeqCst) < n {
                        l.push(timed(served, &request));
                    }
                    l
                })
            })
            .collect();
        threads.into_iter().flat_map(|t| t.join().unwrap()).collect()
    });
    (latencies, t0.elapsed().as_secs_f64())
}

fn main() {
    seg3d::allocator::tune_for_inference();
    let rounds: usize =
        std::env::args().skip_while(|a| a != "--rounds").nth(1).map_or(30, |n| n.parse().expect("--rounds N"));
    let root = seg3d_testkit::repo_root();
    let weights = root.join("models").join(format!("{MODEL}.safetensors"));
    let served = Served::start(env!("CARGO_BIN_EXE_seg3d"), &["--weights", weights.to_str().unwrap()]);

    let device = seg3d::backend::device(seg3d::Backend::Flex, None).unwrap();
    let pipeline =
        Pipeline::new(load_model(&weights, &device, &ModelOptions::default()).unwrap(), LiftConfig::default()).unwrap();
    let sample = |f: &str| root.join("data/sample").join(f);
    let camera = seg3d::inputs::read_camera(&sample("camera.json")).unwrap();
    let frame = seg3d::inputs::read_frame(&sample("color.png"), &sample("depth.png"), &camera, None).unwrap();

    let (rgb, depth, w, h) = seg3d_testkit::sample_rgbd();
    let inputs =
        vec![Input::image_binary(&rgb, w, h), Input::depth_binary(&depth, w, h), Input::intrinsics(INTRINSICS)];
    let rgbd = Arc::new(oip::request(inputs, json!({ "depth_scale": 1000.0, "binary_data_output": true }), None));
    let image =
        Arc::new(oip::request(vec![Input::image_binary(&rgb, w, h)], json!({ "binary_data_output": true }), None));

    // Warm both sides.
    for _ in 0..5 {
        pipeline.process(&frame).unwrap();
        timed(&served, &rgbd);
    }
    let (mut local, mut remote, mut local_2d, mut remote_2d) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for i in 0..rounds {
        // Alternate which side goes first.
        for side in [i % 2, 1 - i % 2] {
            if side == 0 {
                let t = Instant::now();
                pipeline.process(&frame).unwrap();
                local.push(ms_since(t));
                let t = Instant::now();
                pipeline.detect(&frame).unwrap();
                local_2d.push(ms_since(t));
            } else {
                remote.push(timed(&served, &rgbd));
                remote_2d.push(timed(&served, &image));
            }
        }
    }
    let (l, r) = (median(&mut local), median(&mut remote));
    let (l2, r2) = (median(&mut local_2d), median(&mut remote_2d));
    println!("## Server overhead ({rounds} rounds, sides in turn; medians)\n");
    println!("| request | in process, ms | over HTTP, ms | overhead |");
    println!("|---|---:|---:|---:|");
    println!("| RGB-D 320x240, binary, all 9 outputs | {l:.1} | {r:.1} | {:+.1} % |", (r / l - 1.0) * 100.0);
    println!("| colour 320x240, binary, 5 outputs | {l2:.1} | {r2:.1} | {:+.1} % |", (r2 / l2 - 1.0) * 100.0);
    drop(pipeline);

    load(&served, &rgbd, 8, 8);
    let before = served.rss_kib();
    println!("\n## Concurrency (RGB-D 320x240, binary; one worker)\n");
    println!("| concurrency | requests | throughput, frames/s | p50, ms | p99, ms |");
    println!("|---:|---:|---:|---:|---:|");
    for (c, n) in [(1, 40), (2, 80), (8, 200)] {
        let (mut lat, wall) = load(&served, &rgbd, c, n);
        let (p50, p99) = (quantile(&mut lat, 0.5), quantile(&mut lat, 0.99));
        println!("| {c} | {n} | {:.1} | {p50:.0} | {p99:.0} |", n as f64 / wall);
    }
    let after_all = served.rss_kib();
    let mut rounds_rss = Vec::new();
    for _ in 0..5 {
        load(&served, &rgbd, 8, 200);
        rounds_rss.push(served.rss_kib());
    }
    let mib = |kib: u64| format!("{:.1}", kib as f64 / 1024.0);
    println!("\n## Server memory (VmRSS, MiB)\n");
    println!(
        "| after 8 requests at c=8 | after 320 more (c = 1, 2, 8) | after each of 5 rounds of 200 at c=8 | last round against the first |"
    );
    println!("|---:|---:|---|---:|");
    println!(
        "| {} | {} | {} | {:+.1} % |",
        mib(before),
        mib(after_all),
        rounds_rss.iter().map(|&k| mib(k)).collect::<Vec<_>>().join(", "),
        (rounds_rss[4] as f64 / rounds_rss[0] as f64 - 1.0) * 100.0
    );
}
