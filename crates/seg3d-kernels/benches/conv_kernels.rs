//! GFLOP/s of the kernels on the conv shapes of seg3d's models at COCO size (800x1216 input,
//! batch 1), against this machine's peak measured as a large f32 matmul with the `gemm` crate
//! (the one Burn's flex backend uses).
//!
//! ```text
//! cargo bench -p seg3d-kernels --bench conv_kernels [-- FILTER]
//! SEG3D_CPU_ISA=avx2 cargo bench -p seg3d-kernels --bench conv_kernels   # force AVX2 (our code)
//! SEG3D_BENCH_REPS=9 ...                                                 # timed runs per shape
//! ```
//!
//! GFLOP/s count the direct convolution's `2 k² C_in C_out` flops per output pixel for every
//! algorithm (Winograd does fewer multiplications; its figure is the "effective" rate). Each
//! row is the median of `SEG3D_BENCH_REPS` (default 5) runs after one warm-up run; the load
//! average is printed with the table since other work may share the cores. Two rates per row:
//! by wall-clock time, and by the CPU time the process's threads got (from
//! `/proc/self/task/*/schedstat`, in ns) divided by the thread count, i.e. the rate if every
//! thread had a core to itself: on a loaded machine the second is the one to compare (rayon's
//! spinning workers count as busy, so it errs low).

use std::time::Instant;

use seg3d_kernels::{
    Algorithm, ConvSpec, ConvTransposeSpec, Epilogue, Isa, PackOptions, PackedConv2d, PackedConvTranspose2d,
};

struct Case {
    layer: &'static str,
    n: usize,
    h: usize,
    w: usize,
    cin: usize,
    cout: usize,
    k: usize,
    stride: usize,
    /// `None`: the default ([`Algorithm::auto`]).
    algorithm: Option<Algorithm>,
}

const fn case(layer: &'static str, [n, h, w]: [usize; 3], cin: usize, cout: usize, k: usize, stride: usize) -> Case {
    Case { layer, n, h, w, cin, cout, k, stride, algorithm: None }
}

const fn im2col(c: Case) -> Case {
    Case { algorithm: Some(Algorithm::Im2col), ..c }
}

/// ResNet-50 + FPN at 800x1216 (stem output 400x608; C2..C5 at 200x304, 100x152, 50x76,
/// 25x38), the RPN head on P2, the mask head on 100 RoIs of 14x14.
fn cases() -> Vec<Case> {
    vec![
        // The peak's matmul as a 1x1 conv (2048 pixels x 2048 -> 2048): this crate's GEMM
        // against the `gemm` crate's on the same work.
        case("matmul 2048^3 as 1x1", [1, 32, 64], 2048, 2048, 1, 1),
        case("stem 7x7/2", [1, 800, 1216], 3, 64, 7, 2),
        case("res2 1x1 64->64", [1, 200, 304], 64, 64, 1, 1),
        case("res2 3x3 64", [1, 200, 304], 64, 64, 3, 1),
        im2col(case("res2 3x3 64", [1, 200, 304], 64, 64, 3, 1)),
        case("res2 1x1 64->256", [1, 200, 304], 64, 256, 1, 1),
        case("res2 1x1 256->64", [1, 200, 304], 256, 64, 1, 1),
        case("res3 3x3/2 128", [1, 200, 304], 128, 128, 3, 2),
        case("res3 3x3 128", [1, 100, 152], 128, 128, 3, 1),
        case("res3 1x1 512->128", [1, 100, 152], 512, 128, 1, 1),
        case("res3 1x1/2 256->512", [1, 200, 304], 256, 512, 1, 2),
        case("res4 3x3 256", [1, 50, 76], 256, 256, 3, 1),
        im2col(case("res4 3x3 256", [1, 50, 76], 256, 256, 3, 1)),
        case("res4 1x1 1024->256", [1, 50, 76], 1024, 256, 1, 1),
        case("res4 1x1 256->1024", [1, 50, 76], 256, 1024, 1, 1),
        case("res5 3x3 512", [1, 25, 38], 512, 512, 3, 1),
        case("res5 3x3/2 512", [1, 50, 76], 512, 512, 3, 2),
        case("res5 1x1 2048->512", [1, 25, 38], 2048, 512, 1, 1),
        case("FPN lateral 1x1 256->256", [1, 200, 304], 256, 256, 1, 1),
        case("FPN/RPN 3x3 256 P2", [1, 200, 304], 256, 256, 3, 1),
        im2col(case("FPN/RPN 3x3 256 P2", [1, 200, 304], 256, 256, 3, 1)),
        case("FPN/RPN 3x3 256 P3", [1, 100, 152], 256, 256, 3, 1),
        case("RPN 1x1 256->3 P2", [1, 200, 304], 256, 3, 1, 1),
        case("mask head 3x3 256", [100, 14, 14], 256, 256, 3, 1),
        im2col(case("mask head 3x3 256", [100, 14, 14], 256, 256, 3, 1)),
        case("mask predictor 1x1 256->80", [100, 28, 28], 256, 80, 1, 1),
        // The box head's fc6 on 1000 proposals (7x7x256 features) as a 1x1 conv.
        case("box head fc6 12544->1024", [1, 25, 40], 12544, 1024, 1, 1),
    ]
}

fn reps() -> usize {
    std::env::var("SEG3D_BENCH_REPS").ok().and_then(|v| v.parse().ok()).filter(|&r| r > 0).unwrap_or(5)
}

/// CPU time (s) all threads of this process have run, from the scheduler's statistics.
fn cpu_seconds() -> f64 {
    let Ok(tasks) = std::fs::read_dir("/proc/self/task") else { return 0.0 };
    tasks
        .filter_map(|t| std::fs::read_to_string(t.ok()?.path().join("schedstat")).ok())
        .filter_map(|s| s.split_whitespace().next()?.parse::<f64>().ok())
        .sum::<f64>()
        / 1e9
}

/// Median seconds of `reps` runs of `f` after one warm-up run: (wall clock, CPU time / threads).
fn median_seconds(reps: usize, mut f: impl FnMut()) -> (f64, f64) {
    f();
    let threads = rayon::current_num_threads() as f64;
    let (mut wall, mut cpu): (Vec<f64>, Vec<f64>) = (0..reps)
        .map(|_| {
            let (t, c) = (Instant::now(), cpu_seconds());
            f();
            (t.elapsed().as_secs_f64(), (cpu_seconds() - c) / threads)
        })
        .unzip();
    wall.sort_by(f64::total_cmp);
    cpu.sort_by(f64::total_cmp);
    (wall[wall.len() / 2], cpu[cpu.len() / 2])
}

/// `flops` per second in GFLOP/s for both clocks.
fn rates(flops: f64, (wall, cpu): (f64, f64)) -> (f64, f64) {
    (flops / wall / 1e9, flops / cpu / 1e9)
}

/// Deterministic values in [-1, 1) (the speed does not depend on them).
fn values(n: usize, seed: u32) -> Vec<f32> {
    let mut state = seed.wrapping_mul(2_654_435_761).max(1);
    (0..n)
        .map(|_| {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            (state as f32 / u32::MAX as f32) * 2.0 - 1.0
        })
        .collect()
}

/// GFLOP/s (wall, CPU) of the `gemm` crate on an `n x n x n` f32 matmul, on all of rayon's threads.
fn gemm_peak(n: usize, reps: usize) -> (f64, f64) {
    let (a, b) = (values(n * n, 1), values(n * n, 2));
    let mut c = vec![0.0f32; n * n];
    let seconds = median_seconds(reps, || {
        // SAFETY: the three buffers are n x n, row-major (row stride n, column stride 1).
        unsafe {
            gemm::gemm(
                n,
                n,
                n,
                c.as_mut_ptr(),
                1,
                n as isize,
                false,
                a.as_ptr(),
                1,
                n as isize,
                b.as_ptr(),
                1,
                n as isize,
                0.0,
                1.0,
                false,
                false,
                false,
                gemm::Parallelism::Rayon(0),
            )
        }
    });
    rates(2.0 * (n * n * n) as f64, seconds)
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_default()
}

fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown".into())
}

fn print_row(row: &str, flops: f64, seconds: (f64, f64), peak: (f64, f64)) {
    let (wall, cpu) = rates(flops, seconds);
    println!(
        "| {row} | {:.2} | {wall:.1} | {:.2} | {cpu:.1} | {:.0}% |",
        seconds.0 * 1e3,
        seconds.1 * 1e3,
        100.0 * cpu / peak.1
    );
}

fn main() {
    let filter = std::env::args().skip(1).find(|a| !a.starts_with('-'));
    let reps = reps();
    let isa = match Isa::from_env() {
        Ok(isa) => isa,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(2);
        }
    };
    println!(
        "CPU: {} ({} threads), kernels: {isa:?}, load average before: {}",
        cpu_model(),
        rayon::current_num_threads(),
        load_average()
    );
    let peak = gemm_peak(2048, reps);
    println!(
        "peak: gemm crate f32 matmul 2048^3: {:.1} GFLOP/s wall, {:.1} by CPU time (median of {reps})\n",
        peak.0, peak.1
    );
    println!(
        "| layer | input NxHxW | C_in -> C_out | k/s | algorithm | ms wall | GFLOP/s wall | ms CPU | GFLOP/s CPU | CPU % of peak |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for c in cases() {
        if filter.as_deref().is_some_and(|f| !c.layer.contains(f)) {
            continue;
        }
        let spec =
            ConvSpec { in_channels: c.cin, out_channels: c.cout, kernel: c.k, stride: c.stride, padding: c.k / 2 };
        let weight = values(c.cout * c.cin * c.k * c.k, 3);
        let bias = values(c.cout, 4);
        let conv = match PackedConv2d::with_options(
            &weight,
            &bias,
            spec,
            PackOptions { isa: Some(isa), algorithm: c.algorithm },
        ) {
            Ok(conv) => conv,
            Err(e) => {
                eprintln!("{}: {e}", c.layer);
                std::process::exit(2);
            }
        };
        let [ho, wo] = conv.output_hw([c.h, c.w]).expect("benchmark shapes are valid");
        let input = values(c.n * c.h * c.w * c.cin, 5);
        let mut out = vec![0.0f32; c.n * ho * wo * c.cout];
        let seconds = median_seconds(reps, || {
            conv.forward(&input, [c.n, c.h, c.w], &mut out, Epilogue::relu()).expect("benchmark shapes are valid")
        });
        let flops = 2.0 * (c.n * ho * wo * spec.macs_per_pixel()) as f64;
        let row = format!(
            "{} | {}x{}x{} | {} -> {} | {}/{} | {:?}",
            c.layer,
            c.n,
            c.h,
            c.w,
            c.cin,
            c.cout,
            c.k,
            c.stride,
            conv.algorithm()
        );
        print_row(&row, flops, seconds, peak);
    }
    if filter.as_deref().is_none_or(|f| "mask head deconv".contains(f)) {
        let spec = ConvTransposeSpec { in_channels: 256, out_channels: 256, kernel: 2 };
        let deconv = PackedConvTranspose2d::with_isa(&values(256 * 256 * 4, 6), &values(256, 7), spec, isa)
            .expect("benchmark shapes are valid");
        let input = values(100 * 14 * 14 * 256, 8);
        let mut out = vec![0.0f32; 100 * 28 * 28 * 256];
        let seconds = median_seconds(reps, || {
            deconv.forward(&input, [100, 14, 14], &mut out, Epilogue::relu()).expect("benchmark shapes are valid")
        });
        let flops = 2.0 * (100 * 14 * 14 * 256 * 256 * 4usize) as f64;
        print_row("mask head deconv 2x2/2 | 100x14x14 | 256 -> 256 | 2/2 | transposed", flops, seconds, peak);
    }
    println!("\nload average after: {}", load_average());
}
