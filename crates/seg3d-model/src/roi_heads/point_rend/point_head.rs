//! The point head (detectron2 `StandardPointHead`, `point_head.py`): an MLP over each point's
//! fine-grained features and the coarse prediction there, as kernel-size-1 `Conv1d`s. Names
//! below the head's scope: `fc{1..n}`, `predictor`.
//!
//! A layer that takes the coarse prediction (the first, and every one when
//! `coarse_pred_each_layer`) computes `[x, c(p)] W + b = x W_x + c(p) W_c + b`, where `c(p)` is
//! the coarse prediction bilinearly sampled at point `p`. Sampling is linear, so
//! `c(p) W_c = (c W_c)(p)`: the coarse prediction (S x S cells per detection, S = 7) is projected
//! through `W_c` once per detection set, and each point then samples the projection (four
//! taps per output) instead of multiplying its `K` coarse values by `W_c` (`K` = 80 classes:
//! about a quarter of the head's multiply-adds, at every subdivision step). The sum is then the
//! residual of `x W_x + b`, fused into that product's store on flex. One product per layer
//! covers every detection's points. On the CPU backends the projections are sampled on the
//! host (each tap one contiguous multiply-add over the channels, the taps shared by every
//! layer), on the GPU by `grid_sample`.
//!
//! On flex the whole MLP is one [`seg3d_kernels::forward_chain`]: per block of points, the
//! fine features and each layer's coarse term are sampled and every layer applied while the
//! block is in cache. The same linearity serves the first layer's features where it saves
//! work ([`StandardPointHead::project_fine`]): `x(p) W_1 = (F W_1)(p)` for the fine map `F`.

use std::sync::Arc;

use burn::module::Module;
use burn::tensor::{Device, Tensor};
use seg3d_kernels::{ChainLayer, Epilogue, PackedConv2d, RowSource, forward_chain};

use super::point_features::{FineFeatures, point_sample};
use crate::config::PointRendConfig;
use crate::error::Result;
use crate::host_device::{floats, index_tensor, to_device};
use crate::layers::host_sampling::{HostWindow, Taps, on_host};
use crate::layers::linear::LinearLayer;
use crate::weights::WeightScope;

/// One layer of the point MLP.
#[derive(Module, Debug)]
struct PointLayer {
    /// On the fine features (first layer) or the previous layer's output, with the bias.
    features: LinearLayer,
    /// On the coarse prediction, without bias; `None` for a layer that does not take it.
    coarse: Option<LinearLayer>,
}

impl PointLayer {
    /// `fc` of `inputs` features (plus `classes` coarse values when `with_coarse`, the last
    /// columns of the weight, as detectron2 concatenates them) to `outputs`; also the host
    /// weights `[outputs, inputs]` and bias of the feature part.
    fn load(
        w: &WeightScope<'_>,
        inputs: usize,
        classes: usize,
        with_coarse: bool,
        outputs: usize,
        device: &Device,
    ) -> Result<(Self, HostLinear)> {
        let all = inputs + if with_coarse { classes } else { 0 };
        let weight = w.host("weight", &[outputs, all, 1])?;
        let bias = w.host("bias", &[outputs])?;
        let columns = |range: std::ops::Range<usize>| -> Vec<f32> {
            weight.chunks_exact(all).flat_map(|row| row[range.clone()].iter().copied()).collect()
        };
        let host = HostLinear { weight: columns(0..inputs), bias };
        let features = LinearLayer::from_weights(host.weight.clone(), host.bias.clone(), inputs, outputs, device)?;
        let coarse = if with_coarse {
            Some(LinearLayer::from_weights(columns(inputs..all), vec![0.0; outputs], classes, outputs, device)?)
        } else {
            None
        };
        Ok((PointLayer { features, coarse }, host))
    }
}

/// A linear layer's weights `[out, in]` and bias on the host.
struct HostLinear {
    weight: Vec<f32>,
    bias: Vec<f32>,
}

/// On flex, the first layer's feature product without its bias, to run on the fine map's cells
/// (see [`StandardPointHead::project_fine`]), and the bias to add after the sampling.
#[derive(Debug, Clone)]
struct FineProjection {
    product: Arc<PackedConv2d>,
    bias: Vec<f32>,
}

/// One layer's projection of the coarse prediction (see the module header).
enum Projection {
    /// Rows `[D * S * S, out]` on the host, as a map `D * S` rows high and `S` wide.
    Host(HostWindow),
    /// `[D, out, S, S]` on the device (boxed: a `Tensor` is a large value).
    Device(Box<Tensor<4>>),
}

/// The coarse prediction projected through each layer's coarse weights (`None` for a layer
/// that does not take it), and the grid side `S`.
pub struct CoarseProjections {
    layers: Vec<Option<Projection>>,
    side: usize,
}

/// Bilinear taps (grid_sample, `align_corners = false`, zeros outside) of box-normalised
/// `coords` (`D * P` x-y pairs) on each detection's `side x side` grid, the grids stacked
/// vertically (detection `d` owns rows `d * side..(d + 1) * side`).
fn grid_taps(coords: &[f32], detections: usize, side: usize) -> Taps {
    let per = coords.len() / 2 / detections.max(1);
    let s = side as f32;
    let mut taps = Taps::new();
    for (i, pt) in coords.chunks_exact(2).enumerate() {
        let d = i / per.max(1);
        taps.push_bilinear(pt[0] * s - 0.5, pt[1] * s - 0.5, [side, side], d * side);
        taps.close_output();
    }
    taps
}

/// The point MLP.
#[derive(Module, Debug)]
pub struct StandardPointHead {
    fcs: Vec<PointLayer>,
    predictor: PointLayer,
    classes: usize,
    /// On flex, each class's output of the predictor's feature product as a layer of its own
    /// (bit for bit that class's column), for the logits of one class per detection.
    #[module(skip)]
    class_predictors: Vec<Arc<PackedConv2d>>,
    /// On flex, the first fc's feature product without bias, for [`Self::project_fine`].
    #[module(skip)]
    fine_projection: Option<FineProjection>,
}

/// Which logits the point head computes.
#[derive(Debug, Clone, Copy)]
pub enum PointLogits<'a> {
    /// Every class: `[D, K, P]`.
    All,
    /// The given class of each detection (a channel index per detection): `[D, 1, P]`, bit
    /// for bit those channels of [`PointLogits::All`].
    Own(&'a [usize]),
}

impl StandardPointHead {
    /// Loads the head of `w` for `channels`-wide fine features and `classes` mask classes.
    pub fn load(
        w: &WeightScope<'_>,
        pr: &PointRendConfig,
        channels: usize,
        classes: usize,
        device: &Device,
    ) -> Result<Self> {
        let mut fcs = Vec::new();
        let mut first = None;
        let mut inputs = channels;
        let mut with_coarse = true;
        for i in 1..=pr.point_num_fc {
            let (layer, host) =
                PointLayer::load(&w.pp(format!("fc{i}")), inputs, classes, with_coarse, pr.point_fc_dim, device)?;
            fcs.push(layer);
            first.get_or_insert(host);
            inputs = pr.point_fc_dim;
            with_coarse = pr.point_coarse_pred_each_layer;
        }
        let (predictor, _) = PointLayer::load(&w.pp("predictor"), inputs, classes, with_coarse, classes, device)?;
        Self::new(fcs, predictor, classes, first)
    }

    /// The head of these layers, with (on flex) each class's predictor and, given the first
    /// fc's host weights, its feature product without bias for [`Self::project_fine`].
    fn new(fcs: Vec<PointLayer>, predictor: PointLayer, classes: usize, first: Option<HostLinear>) -> Result<Self> {
        let class_predictors = match predictor.features.packed() {
            Some(packed) => {
                (0..classes).map(|k| packed.output_channel(k).map(Arc::new)).collect::<std::result::Result<_, _>>()?
            }
            None => Vec::new(),
        };
        let fine_projection = match (fcs.first().and_then(|l| l.features.packed()), first) {
            (Some(packed), Some(host)) => {
                let spec = packed.spec();
                let unbiased = vec![0.0; spec.out_channels];
                let product = Arc::new(PackedConv2d::new(&host.weight, &unbiased, spec)?);
                Some(FineProjection { product, bias: host.bias })
            }
            _ => None,
        };
        Ok(StandardPointHead { fcs, predictor, classes, class_predictors, fine_projection })
    }

    /// On flex, where more points will be sampled than the `rect` of the fine map holds cells
    /// (`points` in all), the first fc's feature product applied to every cell of `rect` once
    /// (no bias): sampling is linear, so sampling that map gives the product of the sampled
    /// features, and each point's first layer becomes four taps instead of a row of the GEMM.
    /// `None` where that would not save work, or off flex.
    pub(crate) fn project_fine(&self, map: &HostWindow, rect: [usize; 4], points: usize) -> Result<Option<HostWindow>> {
        let Some(projection) = &self.fine_projection else { return Ok(None) };
        let [y0, y1, x0, x1] = rect;
        if points <= (y1 - y0) * (x1 - x0) {
            return Ok(None);
        }
        Ok(Some(map.project(rect, &projection.product)?))
    }

    /// The projections of the coarse prediction `coarse [D, K, S, S]` that [`Self::forward`]
    /// samples, once for all subdivision steps.
    pub fn project_coarse(&self, coarse: &Tensor<4>) -> Result<CoarseProjections> {
        let [d, k, s, _] = coarse.dims();
        let host = on_host(&coarse.device());
        let rows = coarse.clone().permute([0, 2, 3, 1]).reshape([d * s * s, k]);
        let layers = self.fcs.iter().chain(std::iter::once(&self.predictor));
        let layers = layers
            .map(|l| {
                l.coarse
                    .as_ref()
                    .map(|c| {
                        let y = c.forward(rows.clone());
                        let out = y.dims()[1];
                        Ok(if host {
                            Projection::Host(HostWindow::from_table(floats(y)?, out, s)?)
                        } else {
                            Projection::Device(Box::new(y.reshape([d, s, s, out]).permute([0, 3, 1, 2])))
                        })
                    })
                    .transpose()
            })
            .collect::<Result<_>>()?;
        Ok(CoarseProjections { layers, side: s })
    }

    /// Point logits `[D, K, P]` from fine-feature rows `[D * P, C]` at the box-normalised
    /// points `coords [D, P, 2]` (`coords_host`, their host values), with the coarse
    /// prediction's projections.
    pub fn forward(
        &self,
        fine_rows: Tensor<2>,
        coarse: &CoarseProjections,
        coords: Tensor<3>,
        coords_host: &[f32],
    ) -> Tensor<3> {
        self.forward_features(
            FineFeatures::Rows(Box::new(fine_rows)),
            coarse,
            coords,
            coords_host,
            PointLogits::All,
            None,
        )
    }

    /// [`Self::forward`] on [`FineFeatures`], for all classes or one per detection. On flex,
    /// with the map's host window and the points' taps, the whole MLP runs as one chain
    /// ([`seg3d_kernels::forward_chain`]): each block of points is sampled, goes through every
    /// layer with its coarse term sampled alongside, and is reduced to its logits while it
    /// sits in cache; for one class per detection the predictor is that class's layer alone.
    pub(crate) fn forward_features(
        &self,
        fine: FineFeatures<'_>,
        coarse: &CoarseProjections,
        coords: Tensor<3>,
        coords_host: &[f32],
        which: PointLogits<'_>,
        projected: Option<&HostWindow>,
    ) -> Tensor<3> {
        let [d, p, _] = coords.dims();
        let device = coords.device();
        if let FineFeatures::Host { window, taps } = &fine
            && let Some(logits) = self.forward_chain((window, taps), projected, coarse, coords_host, d, which)
        {
            return match which {
                PointLogits::All => to_device(logits, [d, p, self.classes], &device).swap_dims(1, 2),
                PointLogits::Own(_) => to_device(logits, [d, 1, p], &device),
            };
        }
        let coords = coords.reshape([d, p, 1, 2]);
        // The coarse term of a layer at the points, as rows `[D * P, out]`.
        let taps = std::cell::OnceCell::new();
        let at_points = |projection: &Projection| -> Tensor<2> {
            match projection {
                Projection::Host(table) => {
                    let taps = taps.get_or_init(|| grid_taps(coords_host, d, coarse.side));
                    to_device(table.apply(taps), [d * p, table.channels()], &device)
                }
                Projection::Device(t) => {
                    let out = t.dims()[1];
                    point_sample((**t).clone(), coords.clone())
                        .reshape([d, out, p])
                        .swap_dims(1, 2)
                        .reshape([d * p, out])
                }
            }
        };
        let mut x = fine.into_rows(&device);
        for (layer, projection, relu) in self.layers(coarse) {
            x = match projection {
                Some(pr) => layer.features.forward_residual(x, at_points(pr), relu),
                None if relu => layer.features.forward_relu(x),
                None => layer.features.forward(x),
            };
        }
        let all = x.reshape([d, p, self.classes]).swap_dims(1, 2);
        match which {
            PointLogits::All => all,
            PointLogits::Own(labels) => own_class(all, labels),
        }
    }

    /// Every layer with its projection and whether a ReLU follows: the fcs, then the predictor.
    fn layers<'a>(
        &'a self,
        coarse: &'a CoarseProjections,
    ) -> impl Iterator<Item = (&'a PointLayer, &'a Option<Projection>, bool)> {
        let fcs = self.fcs.iter().zip(&coarse.layers).map(|(l, pr)| (l, pr, true));
        fcs.chain(std::iter::once((&self.predictor, &coarse.layers[self.fcs.len()], false)))
    }

    /// The MLP as one [`forward_chain`] on flex: host logits, `[D * P, K]` rows for
    /// [`PointLogits::All`], `[D * P]` for [`PointLogits::Own`]; `None` where a layer is not
    /// packed or a projection is not on the host (the other backends).
    fn forward_chain(
        &self,
        (window, fine_taps): (&HostWindow, &Taps),
        projected: Option<&HostWindow>,
        coarse: &CoarseProjections,
        coords_host: &[f32],
        d: usize,
        which: PointLogits<'_>,
    ) -> Option<Vec<f32>> {
        let rows = fine_taps.outputs();
        // Without fcs the one-class predictor would leave the chain no layer: the rows then
        // take the generic path.
        if rows == 0 || (self.fcs.is_empty() && matches!(which, PointLogits::Own(_))) {
            return None;
        }
        let (convs, tables) = self.packed_layers(coarse)?;
        let taps = grid_taps(coords_host, d, coarse.side);
        let residuals: Vec<_> = tables
            .iter()
            .map(|t| t.map(|table| |first: usize, buf: &mut [f32]| table.apply_rows(&taps, first, buf)))
            .collect();
        let relus = self.layers(coarse).map(|(_, _, relu)| relu);
        let mut chain: Vec<ChainLayer<'_>> = convs
            .iter()
            .zip(&residuals)
            .zip(relus)
            .map(|((conv, residual), relu)| ChainLayer {
                conv,
                residual: residual.as_ref().map(|f| f as RowSource<'_>),
                relu,
            })
            .collect();
        // With the projected fine map, the first fc is its taps there plus its epilogue, and the
        // chain starts at the second layer.
        let projected = self.projected_start(projected, fine_taps);
        let first_coarse = chain[0].residual;
        if projected.is_some() {
            chain.remove(0);
        }
        let fill = |first: usize, buf: &mut [f32]| match projected {
            Some((map, fp)) => projected_first_layer(map, fine_taps, &fp.bias, first_coarse, first, buf),
            None => window.apply_rows(fine_taps, first, buf),
        };
        match which {
            PointLogits::All => {
                let k = self.classes;
                let mut out = vec![0f32; rows * k];
                forward_chain(&chain, rows, fill, &mut out, k, |_, last, out| out.copy_from_slice(last))
                    .unwrap_or_else(wiring);
                Some(out)
            }
            PointLogits::Own(labels) => {
                // The fcs in the chain; each block's predictor is its detections' own class layers.
                chain.pop();
                let hidden = convs[convs.len() - 1].spec().in_channels;
                let table = tables[tables.len() - 1];
                let p = rows / d;
                let finish = |first: usize, last: &[f32], out: &mut [f32]| {
                    let mut j = 0;
                    while j < out.len() {
                        let det = (first + j) / p;
                        let end = ((det + 1) * p - first).min(out.len());
                        let class = labels[det];
                        let residual: Option<Vec<f32>> =
                            table.map(|t| (first + j..first + end).map(|o| t.apply_channel(&taps, o, class)).collect());
                        let epilogue = Epilogue { residual: residual.as_deref(), relu: false };
                        self.class_predictors[class]
                            .forward(&last[j * hidden..end * hidden], [1, end - j, 1], &mut out[j..end], epilogue)
                            .unwrap_or_else(wiring);
                        j = end;
                    }
                };
                let mut out = vec![0f32; rows];
                forward_chain(&chain, rows, fill, &mut out, 1, finish).unwrap_or_else(wiring);
                Some(out)
            }
        }
    }

    /// Each layer's packed conv and host projection table; `None` where a layer is not packed
    /// or a projection is on the device.
    fn packed_layers<'a>(
        &'a self,
        coarse: &'a CoarseProjections,
    ) -> Option<(Vec<&'a PackedConv2d>, Vec<Option<&'a HostWindow>>)> {
        let mut convs = Vec::new();
        let mut tables = Vec::new();
        for (layer, projection, _) in self.layers(coarse) {
            convs.push(layer.features.packed()?);
            tables.push(match projection {
                None => None,
                Some(Projection::Host(table)) => Some(table),
                Some(Projection::Device(_)) => return None,
            });
        }
        Some((convs, tables))
    }

    /// The projected fine map and the fine projection, where the chain can start at the second
    /// fc with them (two fcs or more, and the map covers the taps).
    fn projected_start<'a>(
        &'a self,
        projected: Option<&'a HostWindow>,
        fine_taps: &Taps,
    ) -> Option<(&'a HostWindow, &'a FineProjection)> {
        match (projected, &self.fine_projection) {
            (Some(map), Some(fp)) if self.fcs.len() >= 2 && map.covers(fine_taps) => Some((map, fp)),
            _ => None,
        }
    }
}

/// The rows and the residuals of the point head's chain are sized from the same taps; a
/// mismatch is a bug in this wiring, as for the conv ops (`flex_conv.rs`).
fn wiring<T>(e: seg3d_kernels::KernelError) -> T {
    panic!("point head on flex: {e} (a bug in the model's wiring)")
}

/// Of point logits `[D, K, P]`, each detection's class `labels[d]`: `[D, 1, P]`.
pub(crate) fn own_class(logits: Tensor<3>, labels: &[usize]) -> Tensor<3> {
    let [d, k, p] = logits.dims();
    let rows: Vec<i64> = labels.iter().enumerate().map(|(i, &l)| (i * k + l) as i64).collect();
    let rows = index_tensor(rows, &logits.device());
    logits.reshape([d * k, p]).select(0, rows).reshape([d, 1, p])
}

/// The first fc's output rows from row `first` on, from the projected fine `map` (its feature
/// product without bias, [`StandardPointHead::project_fine`]): each point's taps there, then
/// the bias, the coarse term (`coarse(first, buf)`, if any) and the ReLU, as the layer's
/// epilogue adds them to its product.
fn projected_first_layer(
    map: &HostWindow,
    taps: &Taps,
    bias: &[f32],
    coarse: Option<RowSource<'_>>,
    first: usize,
    buf: &mut [f32],
) {
    map.apply_rows(taps, first, buf);
    let c = bias.len();
    let mut terms = Vec::new();
    if let Some(coarse) = coarse {
        terms.resize(buf.len(), 0.0);
        coarse(first, &mut terms);
    }
    for (j, row) in buf.chunks_exact_mut(c).enumerate() {
        let term = terms.get(j * c..(j + 1) * c);
        for (i, v) in row.iter_mut().enumerate() {
            let mut y = *v + bias[i];
            if let Some(t) = term {
                y += t[i];
            }
            *v = y.max(0.0);
        }
    }
}

#[cfg(test)]
mod tests {
    use burn::tensor::Device;

    use super::*;

    /// The host taps read each detection's own grid exactly as `grid_sample` (bilinear,
    /// `align_corners = false`, zeros outside) does, at cell centres, between cells and past
    /// the edges, where half or three quarters of a point's taps fall outside the grid.
    #[test]
    fn host_taps_sample_each_grid_as_grid_sample_does() {
        let device = Device::flex();
        let (d, s, c) = (2, 7, 5);
        let table: Vec<f32> = (0..d * s * s * c).map(|i| (i * 37 % 101) as f32 / 50.0 - 1.0).collect();
        let points = [[0.0, 0.0], [1.0, 1.0], [0.03, 0.97], [0.5, 0.5], [1.0 / 14.0, 3.0 / 14.0], [0.31, 0.77]];
        let coords: Vec<f32> = (0..d).flat_map(|_| points.iter().flatten().copied()).collect();
        let p = points.len();
        let host = HostWindow::from_table(table.clone(), c, s).unwrap().apply(&grid_taps(&coords, d, s));
        let maps = to_device(table, [d, s, s, c], &device).permute([0, 3, 1, 2]);
        let sampled = floats(point_sample(maps, to_device(coords, [d, p, 1, 2], &device))).expect("reads back");
        for di in 0..d {
            for pi in 0..p {
                for ci in 0..c {
                    let (h, g) = (host[(di * p + pi) * c + ci], sampled[(di * c + ci) * p + pi]);
                    assert!(
                        (h - g).abs() <= 1e-6,
                        "detection {di}, point {pi}, channel {ci}: host {h}, grid_sample {g}"
                    );
                }
            }
        }
        // A corner point sees a quarter of its cell: a quarter of the corner value, -1.
        assert!((host[0] + 0.25).abs() <= 1e-6, "corner of detection 0, channel 0: {}", host[0]);
    }

    /// On flex the whole MLP runs as one chain, the fine features and the coarse terms sampled
    /// block by block inside it; the logits are bit for bit those of the same head layer by
    /// layer on the materialised rows (the same GEMMs over the same values), and on ndarray,
    /// which takes the rows either way. The logits of one class per detection (the predictor
    /// reduced to that class's layer on flex) are those classes' channels, bit for bit.
    /// 3 x 300 points are more than one block of the product, and a block holds points of two
    /// detections. A head without fcs (the predictor on the fine features) gives the same.
    #[test]
    fn fused_fine_sampling_gives_the_logits_of_the_materialised_rows() {
        let (d, p, s, k, c, hidden, side) = (3, 300, 7, 4, 24, 16, 9);
        let vals = |n: usize, seed: usize| -> Vec<f32> {
            (0..n).map(|i| (((i * 7919 + seed * 104_729) % 2003) as f32 / 1001.5 - 1.0) * 0.5).collect()
        };
        #[allow(deprecated)] // ndarray is deprecated upstream but still one of our backends
        let devices = [Device::flex(), Device::ndarray()];
        // Two fcs, and none (the predictor straight on the fine features).
        for (device, fcs) in devices.iter().flat_map(|d| [(d.clone(), 2), (d.clone(), 0)]) {
            let layer = |inputs: usize, outputs: usize, seed: usize| PointLayer {
                features: LinearLayer::from_weights(
                    vals(outputs * inputs, seed),
                    vals(outputs, seed + 1),
                    inputs,
                    outputs,
                    &device,
                )
                .expect("valid layer"),
                coarse: Some(
                    LinearLayer::from_weights(vals(outputs * k, seed + 2), vec![0.0; outputs], k, outputs, &device)
                        .expect("valid layer"),
                ),
            };
            let (layers, predictor_inputs) = match fcs {
                0 => (Vec::new(), c),
                _ => (vec![layer(c, hidden, 1), layer(hidden, hidden, 5)], hidden),
            };
            let head = StandardPointHead::new(layers, layer(predictor_inputs, k, 9), k, None).expect("valid head");
            let coarse = to_device(vals(d * k * s * s, 13), [d, k, s, s], &device);
            let projections = head.project_coarse(&coarse).expect("projects");
            let coords_host: Vec<f32> =
                (0..d * p).flat_map(|i| [((i * 37) % 101) as f32 / 100.0, ((i * 53) % 97) as f32 / 96.0]).collect();
            let coords = to_device(coords_host.clone(), [d, p, 2], &device);
            // The fine map: `side x side` cells of `c` channels on the host, and the points' taps.
            let window = HostWindow::from_table(vals(side * side * c, 17), c, side).unwrap();
            let mut taps = Taps::new();
            for pt in coords_host.chunks_exact(2) {
                taps.push_bilinear(pt[0] * side as f32 - 0.5, pt[1] * side as f32 - 0.5, [side, side], 0);
                taps.close_output();
            }
            let rows = to_device(window.apply(&taps), [d * p, c], &device);
            let unfused = floats(head.forward(rows, &projections, coords.clone(), &coords_host)).expect("reads back");
            let fine = FineFeatures::Host { window: &window, taps: taps.clone() };
            let all = PointLogits::All;
            let fused = head.forward_features(fine, &projections, coords.clone(), &coords_host, all, None);
            let fused = floats(fused).expect("reads back");
            assert_eq!(fused.len(), d * k * p);
            assert!(fused.iter().any(|v| *v != 0.0), "{device:?}, {fcs} fcs: all logits zero");
            assert_eq!(fused, unfused, "{device:?}, {fcs} fcs");
            // One class per detection: those channels of all the logits, bit for bit.
            let labels = [2, 0, 3];
            let fine = FineFeatures::Host { window: &window, taps };
            let own = PointLogits::Own(&labels);
            let own = head.forward_features(fine, &projections, coords, &coords_host, own, None);
            assert_eq!(own.dims(), [d, 1, p]);
            let own = floats(own).expect("reads back");
            for (di, &l) in labels.iter().enumerate() {
                let expected = &fused[(di * k + l) * p..(di * k + l + 1) * p];
                assert_eq!(&own[di * p..(di + 1) * p], expected, "{device:?}, {fcs} fcs: detection {di}, class {l}");
            }
        }
    }

    /// The first fc from the projected fine map (its product on every cell, then each point's
    /// taps, bias, coarse term and ReLU) against the layer on the sampled rows (the taps, then
    /// the product with bias and coarse term fused). Both round differently; each is within
    /// `γ_{C+8} (S + |b| + |r|)` of the exact value, `S = Σ_t |w_t| Σ_c |F_tc| |W_oc|` (C
    /// products per cell or point, up to four taps, the bias and the coarse term, with the
    /// error of the inner sum carried through the outer weights), so they differ by at most
    /// twice that, ReLU being 1-Lipschitz. The coarse term's value is the same in both. The
    /// projection covers only the cells under the points (a window copied out of the map).
    #[test]
    fn the_projected_fine_map_gives_the_first_layer_within_its_rounding_bound() {
        let (rows, c, out, side) = (500, 40, 24, 11);
        let vals = |n: usize, seed: usize| -> Vec<f32> {
            (0..n).map(|i| (((i * 7919 + seed * 104_729) % 2003) as f32 / 1001.5 - 1.0) * 0.5).collect()
        };
        let device = Device::flex();
        let (weight, bias) = (vals(out * c, 3), vals(out, 4));
        let layer = LinearLayer::from_weights(weight.clone(), bias.clone(), c, out, &device).expect("valid layer");
        let unbiased = PackedConv2d::new(&weight, &vec![0.0; out], layer.packed().expect("flex packs").spec())
            .expect("valid layer");
        let map = HostWindow::from_table(vals(side * side * c, 5), c, side).unwrap();
        // Points in the middle of the map, so their taps reach a window of it only.
        let mut taps = Taps::new();
        for i in 0..rows {
            let (x, y) = (2.0 + (i * 37 % 101) as f32 / 17.0, 3.0 + (i * 53 % 97) as f32 / 19.0);
            taps.push_bilinear(x, y, [side, side], 0);
            taps.close_output();
        }
        let rect = crate::layers::host_sampling::tap_window(&taps, side).expect("non-zero taps");
        assert!(rect[1] - rect[0] < side && rect[3] - rect[2] < side, "a window of the map: {rect:?}");
        let projected = map.project(rect, &unbiased).expect("sizes match");
        assert!(projected.covers(&taps));
        let terms = vals(rows * out, 6);
        let coarse = |first: usize, buf: &mut [f32]| buf.copy_from_slice(&terms[first * out..first * out + buf.len()]);
        let mut got = vec![f32::NAN; rows * out];
        projected_first_layer(&projected, &taps, &bias, Some(&coarse), 0, &mut got);
        let sampled = to_device(map.apply(&taps), [rows, c], &device);
        let expected = layer.forward_residual(sampled, to_device(terms.clone(), [rows, out], &device), true);
        let expected = floats(expected).expect("reads back");
        let table = vals(side * side * c, 5);
        let bound = 2.0 * seg3d_kernels::gamma(c + 8);
        let mut positive = 0;
        for j in 0..rows {
            for o in 0..out {
                let mut s = 0f64;
                for t in taps.offsets[j]..taps.offsets[j + 1] {
                    let cell = &table[taps.index[t] * c..(taps.index[t] + 1) * c];
                    let dot: f64 = cell
                        .iter()
                        .zip(&weight[o * c..(o + 1) * c])
                        .map(|(f, w)| (f64::from(*f) * f64::from(*w)).abs())
                        .sum();
                    s += f64::from(taps.weight[t]).abs() * dot;
                }
                let limit = bound * (s + f64::from(bias[o]).abs() + f64::from(terms[j * out + o]).abs());
                let (a, b) = (got[j * out + o], expected[j * out + o]);
                positive += usize::from(b > 0.0);
                assert!(f64::from(a - b).abs() <= limit, "row {j}, output {o}: {a} against {b}, bound {limit:e}");
            }
        }
        assert!(positive > rows * out / 4, "most outputs are not cut by the ReLU: {positive}");
    }
}
