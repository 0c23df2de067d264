//! Weighted taps of a feature map applied on the host, for the CPU backends (flex, ndarray),
//! whose tensors live in host memory anyway: RoIAlign bins and PointRend's point samples are
//! both sums of a few bilinear taps per output. The part of the map the taps reach is copied
//! once, channel-last, so each tap is one contiguous multiply-add over the channels; the
//! device alternative gathers `taps x channels` values first, several times the memory traffic
//! (the GPU path keeps that gather, see `roi_align` and `point_rend`). The sums run in
//! seg3d-kernels' [`weighted_rows`], in vector registers on the instruction set the convs use.

use burn::tensor::{Device, Tensor};
use seg3d_kernels::{Epilogue, Isa, KernelError, PackedConv2d, Tap, weighted_rows};

use crate::host_device;

/// Whether `device` is one of the CPU backends, for which the host kernels are used.
pub fn on_host(device: &Device) -> bool {
    #[allow(deprecated)] // ndarray is deprecated upstream but still one of our backends
    let ndarray = Device::ndarray();
    *device == Device::flex() || *device == ndarray
}

/// Taps of `outputs` outputs: output `o` is `sum(weight[t] * map[index[t]])` over
/// `t in offsets[o]..offsets[o + 1]`, with `index = y * width + x` on the full map.
#[derive(Debug, Clone, Default)]
pub struct Taps {
    /// Flat map positions.
    pub index: Vec<usize>,
    /// Weights (zero weights are skipped, wherever they point).
    pub weight: Vec<f32>,
    /// Output boundaries into `index` / `weight`, `outputs + 1` entries starting at 0.
    pub offsets: Vec<usize>,
}

impl Taps {
    /// No outputs yet.
    pub fn new() -> Self {
        Taps { index: Vec::new(), weight: Vec::new(), offsets: vec![0] }
    }

    /// Ends the current output.
    pub fn close_output(&mut self) {
        self.offsets.push(self.index.len());
    }

    /// Adds the four bilinear taps of position `(x, y)` (in pixels of a `w` x `h` map whose
    /// first row is `row0` of the flat index space, zero outside the map; `grid_sample`'s
    /// arithmetic) to the current output.
    pub fn push_bilinear(&mut self, x: f32, y: f32, [w, h]: [usize; 2], row0: usize) {
        let (x0, y0) = (x.floor(), y.floor());
        let (lx, ly) = (x - x0, y - y0);
        for (yy, wy) in [(y0, 1.0 - ly), (y0 + 1.0, ly)] {
            for (xx, wx) in [(x0, 1.0 - lx), (x0 + 1.0, lx)] {
                let inside = yy >= 0.0 && yy < h as f32 && xx >= 0.0 && xx < w as f32;
                self.index.push(if inside { (row0 + yy as usize) * w + xx as usize } else { 0 });
                self.weight.push(if inside { wy * wx } else { 0.0 });
            }
        }
    }

    /// Number of outputs.
    pub fn outputs(&self) -> usize {
        self.offsets.len() - 1
    }
}

/// The rows `y0..y1` and columns `x0..x1` read by the non-zero taps of a `w`-wide map.
pub fn tap_window(taps: &Taps, w: usize) -> Option<[usize; 4]> {
    let mut win: Option<[usize; 4]> = None;
    for (&i, &wt) in taps.index.iter().zip(&taps.weight) {
        if wt != 0.0 {
            let (y, x) = (i / w, i % w);
            let v = win.get_or_insert([y, y + 1, x, x + 1]);
            *v = [v[0].min(y), v[1].max(y + 1), v[2].min(x), v[3].max(x + 1)];
        }
    }
    win
}

/// Rows `y0..y1`, columns `x0..x1` of a `[1, C, H, W]` map, copied to the host channel-last
/// (`[rows * cols, C]`), so that several sets of taps can read one copy.
#[derive(Debug, Clone)]
pub struct HostWindow {
    table: Vec<f32>,
    channels: usize,
    width: usize,
    window: [usize; 4],
    /// The instruction set of the sums (`SEG3D_CPU_ISA`, as for the convs).
    isa: Isa,
}

impl HostWindow {
    /// Copies `window` (`[y0, y1, x0, x1]`) of `feature`; `None` when the map cannot be read on
    /// the host, or `SEG3D_CPU_ISA` names no instruction set of this CPU (then the callers take
    /// the device path, as on the GPU; on flex the model's load has already refused that value).
    pub fn read(feature: &Tensor<4>, window: [usize; 4]) -> Option<Self> {
        let isa = Isa::from_env().ok()?;
        let [_, c, _, w] = feature.dims();
        let [y0, y1, x0, x1] = window;
        let table =
            host_device::floats(feature.clone().slice([0..1, 0..c, y0..y1, x0..x1]).permute([0, 2, 3, 1])).ok()?;
        Some(HostWindow { table, channels: c, width: w, window, isa })
    }

    /// A whole `rows x width` map already on the host, channel-last: `table` holds
    /// `rows * width` rows of `channels` values. Fails where `SEG3D_CPU_ISA` names no
    /// instruction set of this CPU.
    pub fn from_table(table: Vec<f32>, channels: usize, width: usize) -> Result<Self, KernelError> {
        let rows = table.len() / (channels * width).max(1);
        Ok(HostWindow { table, channels, width, window: [0, rows, 0, width], isa: Isa::from_env()? })
    }

    /// Values per position.
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// Whether every non-zero tap reads inside the window.
    pub fn covers(&self, taps: &Taps) -> bool {
        let [y0, y1, x0, x1] = self.window;
        tap_window(taps, self.width).is_none_or(|[a, b, c, d]| a >= y0 && b <= y1 && c >= x0 && d <= x1)
    }

    /// Applies `taps` (which the window must cover): `outputs x C` values, row-major (one row
    /// of channels per output), outputs split across threads.
    pub fn apply(&self, taps: &Taps) -> Vec<f32> {
        debug_assert!(self.covers(taps), "taps outside the host window");
        let c = self.channels;
        let n = taps.outputs();
        let mut out = vec![0f32; n * c];
        let threads = std::thread::available_parallelism().map(|t| t.get()).unwrap_or(1).clamp(1, n.max(1));
        let per_thread = n.div_ceil(threads).max(1);
        std::thread::scope(|scope| {
            for (chunk, rows) in out.chunks_mut(per_thread * c).enumerate() {
                scope.spawn(move || self.apply_rows(taps, chunk * per_thread, rows));
            }
        });
        out
    }

    /// Outputs `first..first + out.len() / C` of `taps` (which the window must cover) into
    /// `out`, row-major, overwriting it: what [`Self::apply`] computes for those rows, in the
    /// same order, so the same values. A product can call it per block of rows (a fused
    /// sampling + GEMM); the caller checks [`Self::covers`] once, for all the blocks.
    ///
    /// Each output is `0 + w_1 v_1 + w_2 v_2 + ...` over its non-zero taps in order, a multiply
    /// and an add per tap ([`weighted_rows`]), the arithmetic of [`Self::apply_channel`].
    pub fn apply_rows(&self, taps: &Taps, first: usize, out: &mut [f32]) {
        let c = self.channels;
        if c == 0 {
            return;
        }
        // The taps of up to 64 outputs at a time, as table offsets.
        const OUTPUTS: usize = 64;
        let mut rows = Vec::new();
        let mut bounds = Vec::with_capacity(OUTPUTS + 1);
        for (b, block) in out.chunks_mut(OUTPUTS * c).enumerate() {
            let start = first + b * OUTPUTS;
            rows.clear();
            bounds.clear();
            bounds.push(0);
            for o in start..start + block.len() / c {
                for t in taps.offsets[o]..taps.offsets[o + 1] {
                    let weight = taps.weight[t];
                    if weight != 0.0 {
                        rows.push(Tap { offset: self.offset(taps.index[t]), weight });
                    }
                }
                bounds.push(rows.len());
            }
            // The taps inside the window (the callers check `covers`) read inside the table.
            weighted_rows(self.isa, &self.table, c, &rows, &bounds, block)
                .unwrap_or_else(|e| panic!("host taps: {e} (taps outside their window: a bug in the wiring)"));
        }
    }

    /// The linear layer `conv` (a 1x1 conv) applied to every cell of `rect` (`[y0, y1, x0, x1]`
    /// of the map, clipped to this window): a window of the same map with `conv`'s output
    /// channels, so that taps sample the product of the features.
    pub fn project(&self, rect: [usize; 4], conv: &PackedConv2d) -> Result<HostWindow, KernelError> {
        let [wy0, wy1, wx0, wx1] = self.window;
        let rect = [rect[0].max(wy0), rect[1].min(wy1), rect[2].max(wx0), rect[3].min(wx1)];
        let [y0, y1, x0, x1] = rect;
        let (rows, cols, c) = (y1.saturating_sub(y0), x1.saturating_sub(x0), self.channels);
        let cells: std::borrow::Cow<'_, [f32]> = if rect == self.window {
            std::borrow::Cow::Borrowed(&self.table)
        } else {
            let mut cells = Vec::with_capacity(rows * cols * c);
            for y in y0..y0 + rows {
                let at = ((y - wy0) * (wx1 - wx0) + (x0 - wx0)) * c;
                cells.extend_from_slice(&self.table[at..at + cols * c]);
            }
            std::borrow::Cow::Owned(cells)
        };
        let channels = conv.spec().out_channels;
        let mut table = vec![0f32; rows * cols * channels];
        if rows * cols > 0 {
            conv.forward(&cells, [1, rows, cols], &mut table, Epilogue::bias())?;
        }
        Ok(HostWindow { table, channels, width: self.width, window: [y0, y0 + rows, x0, x0 + cols], isa: self.isa })
    }

    /// Where the values of flat map position `index` (`y * width + x`, inside the window) start
    /// in the table.
    fn offset(&self, index: usize) -> usize {
        let [y0, _, x0, x1] = self.window;
        ((index / self.width - y0) * (x1 - x0) + (index % self.width - x0)) * self.channels
    }

    /// Channel `channel` of output `o` of `taps` (which the window must cover): the value
    /// [`Self::apply_rows`] writes there, by the same operations in the same order.
    pub fn apply_channel(&self, taps: &Taps, o: usize, channel: usize) -> f32 {
        let mut a = 0f32;
        for t in taps.offsets[o]..taps.offsets[o + 1] {
            let wv = taps.weight[t];
            if wv == 0.0 {
                continue;
            }
            a += wv * self.table[self.offset(taps.index[t]) + channel];
        }
        a
    }
}

/// Applies `taps` to `feature [1, C, H, W]`, copying just the window they reach: returns
/// `outputs x C` values, row-major, or `None` when the map cannot be read on the host.
pub fn apply_taps(feature: &Tensor<4>, taps: &Taps) -> Option<Vec<f32>> {
    let [_, c, _, w] = feature.dims();
    match tap_window(taps, w) {
        None => Some(vec![0f32; taps.outputs() * c]), // every tap is zero
        Some(window) => Some(HostWindow::read(feature, window)?.apply(taps)),
    }
}
