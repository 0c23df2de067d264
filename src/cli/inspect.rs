//! `seg3d inspect`: a weights file's config, tensors, parameters and dtypes, after checking
//! its tensor digests and that every value is finite.

use std::path::PathBuf;

use clap::Args;
use seg3d::{Result, inputs};
use seg3d_model::{DigestStatus, WeightFile};

use super::errors::{no_digests_warning, one_line};

#[derive(Args)]
pub struct InspectArgs {
    /// Weights file.
    weights: PathBuf,
    /// Also list every tensor with its dtype and shape.
    #[arg(long)]
    tensors: bool,
}

pub fn inspect(a: InspectArgs) -> Result<()> {
    inputs::exists(&a.weights, "weights file")?;
    let file = WeightFile::open(&a.weights)?;
    let size = std::fs::metadata(&a.weights).map(|m| m.len()).unwrap_or(0);
    let infos = file.tensor_infos()?;
    let digests = file.verify()?;
    let params: usize = infos.iter().map(|t| t.shape.iter().product::<usize>()).sum();
    let mut dtypes: std::collections::BTreeMap<&str, (usize, usize)> = Default::default();
    for t in &infos {
        let e = dtypes.entry(t.dtype.as_str()).or_default();
        e.0 += 1;
        e.1 += t.shape.iter().product::<usize>();
    }
    println!("file:        {} ({:.1} MB)", a.weights.display(), size as f64 / 1e6);
    println!("tensors:     {}", infos.len());
    println!("parameters:  {params} ({:.2} M)", params as f64 / 1e6);
    let d: Vec<String> = dtypes.iter().map(|(k, (n, p))| format!("{k}: {n} tensors, {p} values")).collect();
    println!("dtypes:      {}", d.join("; "));
    match digests {
        DigestStatus::Verified { tensors } => {
            println!("checked:     SHA-256 digests of {tensors} tensors and the metadata match; every value finite")
        }
        DigestStatus::NotRecorded => {
            println!(
                "checked:     every value finite; no digests recorded, so damage to the tensor data cannot be detected"
            );
            eprintln!("{}", no_digests_warning(&a.weights));
        }
    }
    match file.config() {
        Ok(c) => {
            println!("flavour:     {:?}", c.flavour);
            let named: Vec<&str> = c
                .class_names
                .iter()
                .map(String::as_str)
                .filter(|n| !n.is_empty() && *n != "N/A" && *n != "__background__")
                .collect();
            let shown = named.iter().take(8).copied().collect::<Vec<_>>().join(", ");
            println!("classes:     {} ({}{})", c.num_classes, shown, if named.len() > 8 { ", ..." } else { "" });
            println!(
                "backbone:    {:?} {:?}, FPN {} channels",
                c.backbone.block, c.backbone.layers, c.fpn.out_channels
            );
            println!(
                "input:       min_size {}, max_size {}, {:?}",
                c.input.min_size, c.input.max_size, c.input.channel_order
            );
            println!(
                "box head:    score_thresh {}, nms {}, detections_per_img {}",
                c.box_head.score_thresh, c.box_head.nms_thresh, c.box_head.detections_per_img
            );
            match &c.point_rend {
                Some(pr) => println!(
                    "mask head:   PointRend, {} subdivision steps x {} points",
                    pr.subdivision_steps, pr.subdivision_num_points
                ),
                None => println!(
                    "mask head:   {:?}, {}x{} pooled, threshold {}",
                    c.mask_head.kind,
                    c.mask_head.pooler_resolution,
                    c.mask_head.pooler_resolution,
                    c.mask_head.mask_threshold
                ),
            }
        }
        Err(e) => println!("config:      none ({})", one_line(&e.to_string())),
    }
    let meta = file.metadata()?;
    let keys: Vec<&str> = meta.keys().map(String::as_str).collect();
    println!("metadata:    {}", if keys.is_empty() { "none".into() } else { keys.join(", ") });
    if a.tensors {
        for t in &infos {
            println!("  {:<60} {:<5} {:?}", t.name, t.dtype, t.shape);
        }
    }
    Ok(())
}
