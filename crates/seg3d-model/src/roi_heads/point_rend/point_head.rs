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

use burn::module::Module;
use burn::tensor::{Device, Tensor};

use super::point_features::{FineFeatures, point_sample};
use crate::config::PointRendConfig;
use crate::error::Result;
use crate::layers::host_sampling::{HostWindow, Taps, on_host};
use crate::layers::linear::LinearLayer;
use crate::transfer::{floats, to_device};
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
    /// columns of the weight, as detectron2 concatenates them) to `outputs`.
    fn load(
        w: &WeightScope<'_>,
        inputs: usize,
        classes: usize,
        with_coarse: bool,
        outputs: usize,
        device: &Device,
    ) -> Result<Self> {
        let all = inputs + if with_coarse { classes } else { 0 };
        let weight = w.host("weight", &[outputs, all, 1])?;
        let bias = w.host("bias", &[outputs])?;
        let columns = |range: std::ops::Range<usize>| -> Vec<f32> {
            weight.chunks_exact(all).flat_map(|row| row[range.clone()].iter().copied()).collect()
        };
        let features = LinearLayer::from_weights(columns(0..inputs), bias, inputs, outputs, device)?;
        let coarse = if with_coarse {
            Some(LinearLayer::from_weights(columns(inputs..all), vec![0.0; outputs], classes, outputs, device)?)
        } else {
            None
        };
        Ok(PointLayer { features, coarse })
    }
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
        let mut inputs = channels;
        let mut with_coarse = true;
        for i in 1..=pr.point_num_fc {
            fcs.push(PointLayer::load(&w.pp(format!("fc{i}")), inputs, classes, with_coarse, pr.point_fc_dim, device)?);
            inputs = pr.point_fc_dim;
            with_coarse = pr.point_coarse_pred_each_layer;
        }
        let predictor = PointLayer::load(&w.pp("predictor"), inputs, classes, with_coarse, classes, device)?;
        Ok(StandardPointHead { fcs, predictor, classes })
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
                            Projection::Host(HostWindow::from_table(floats(y)?, out, s))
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
        self.forward_features(FineFeatures::Rows(Box::new(fine_rows)), coarse, coords, coords_host)
    }

    /// [`Self::forward`] on [`FineFeatures`]: on flex, with the map's host window and the
    /// points' taps, the first layer samples each block of points inside its product.
    pub(crate) fn forward_features(
        &self,
        fine: FineFeatures<'_>,
        coarse: &CoarseProjections,
        coords: Tensor<3>,
        coords_host: &[f32],
    ) -> Tensor<3> {
        let [d, p, _] = coords.dims();
        let device = coords.device();
        let coords = coords.reshape([d, p, 1, 2]);
        // The host taps of the points, built once for every layer that samples on the host.
        let taps = std::cell::OnceCell::new();
        let host_taps = || taps.get_or_init(|| grid_taps(coords_host, d, coarse.side));
        // The coarse term of a layer at the points, as rows `[D * P, out]`.
        let at_points = |projection: &Projection| -> Tensor<2> {
            match projection {
                Projection::Host(table) => to_device(table.apply(host_taps()), [d * p, table.channels()], &device),
                Projection::Device(t) => {
                    let out = t.dims()[1];
                    point_sample((**t).clone(), coords.clone())
                        .reshape([d, out, p])
                        .swap_dims(1, 2)
                        .reshape([d * p, out])
                }
            }
        };
        let apply = |layer: &PointLayer, projection: &Option<Projection>, x: Tensor<2>, relu: bool| match projection {
            Some(pr) => layer.features.forward_residual(x, at_points(pr), relu),
            None if relu => layer.features.forward_relu(x),
            None => layer.features.forward(x),
        };
        // Every layer with its projection and whether a ReLU follows: the fcs, then the predictor.
        let mut layers = self.fcs.iter().zip(&coarse.layers).map(|(l, pr)| (l, pr, true)).chain(std::iter::once((
            &self.predictor,
            &coarse.layers[self.fcs.len()],
            false,
        )));
        let (first, projection, relu) = layers.next().expect("the predictor at least");
        // The first layer: on flex (packed weights), the fine features sampled per block inside
        // the product; elsewhere the rows are materialised, and the coarse term computed once.
        let fused = match (&fine, projection) {
            (FineFeatures::Host { window, taps: fine_taps }, None | Some(Projection::Host(_)))
                if fine_taps.outputs() > 0 && first.features.is_packed() =>
            {
                let residual = match projection {
                    Some(Projection::Host(table)) => Some(table.apply(host_taps())),
                    _ => None,
                };
                let rows = fine_taps.outputs();
                let fill = |first_row: usize, buf: &mut [f32]| window.apply_rows(fine_taps, first_row, buf);
                first.features.forward_rows_host(rows, fill, residual.as_deref(), relu).map(|y| {
                    let out = y.len() / rows;
                    to_device(y, [rows, out], &device)
                })
            }
            _ => None,
        };
        let mut x = match fused {
            Some(x) => x,
            None => apply(first, projection, fine.into_rows(&device), relu),
        };
        for (layer, projection, relu) in layers {
            x = apply(layer, projection, x, relu);
        }
        x.reshape([d, p, self.classes]).swap_dims(1, 2)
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
        let host = HostWindow::from_table(table.clone(), c, s).apply(&grid_taps(&coords, d, s));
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

    /// On flex the first layer samples the fine features block by block inside its product;
    /// the logits are bit for bit those of the same head on the materialised rows (the same
    /// GEMM blocks over the same values), and on ndarray, which takes the rows either way.
    /// 3 x 300 points are more than one block of the product.
    #[test]
    fn fused_fine_sampling_gives_the_logits_of_the_materialised_rows() {
        let (d, p, s, k, c, hidden, side) = (3, 300, 7, 4, 24, 16, 9);
        let vals = |n: usize, seed: usize| -> Vec<f32> {
            (0..n).map(|i| (((i * 7919 + seed * 104_729) % 2003) as f32 / 1001.5 - 1.0) * 0.5).collect()
        };
        #[allow(deprecated)] // ndarray is deprecated upstream but still one of our backends
        let devices = [Device::flex(), Device::ndarray()];
        for device in devices {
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
            let head = StandardPointHead {
                fcs: vec![layer(c, hidden, 1), layer(hidden, hidden, 5)],
                predictor: layer(hidden, k, 9),
                classes: k,
            };
            let coarse = to_device(vals(d * k * s * s, 13), [d, k, s, s], &device);
            let projections = head.project_coarse(&coarse).expect("projects");
            let coords_host: Vec<f32> =
                (0..d * p).flat_map(|i| [((i * 37) % 101) as f32 / 100.0, ((i * 53) % 97) as f32 / 96.0]).collect();
            let coords = to_device(coords_host.clone(), [d, p, 2], &device);
            // The fine map: `side x side` cells of `c` channels on the host, and the points' taps.
            let window = HostWindow::from_table(vals(side * side * c, 17), c, side);
            let mut taps = Taps::new();
            for pt in coords_host.chunks_exact(2) {
                taps.push_bilinear(pt[0] * side as f32 - 0.5, pt[1] * side as f32 - 0.5, [side, side], 0);
                taps.close_output();
            }
            let rows = to_device(window.apply(&taps), [d * p, c], &device);
            let unfused = floats(head.forward(rows, &projections, coords.clone(), &coords_host)).expect("reads back");
            let fine = FineFeatures::Host { window: &window, taps };
            let fused = floats(head.forward_features(fine, &projections, coords, &coords_host)).expect("reads back");
            assert_eq!(fused.len(), d * k * p);
            assert!(fused.iter().any(|v| *v != 0.0), "{device:?}: all logits zero");
            assert_eq!(fused, unfused, "{device:?}");
        }
    }
}
