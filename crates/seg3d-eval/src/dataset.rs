//! The evaluation data: ground truth read from a folder of `seg3d synth` scenes (labels.png +
//! ground_truth.json) and predictions read from a COCO results file ([`crate::results`]).
//! `image_id` is the scene's `index` (its ground truth's), `category_id` the class's position
//! in [`ObjectClass::ALL`] plus one.

use std::path::{Path, PathBuf};

use crate::boundary::BoundaryCache;
use crate::error::{EvalError, Result};
use crate::masks::CroppedMask;
use crate::results::{CocoResult, read_results};
use seg3d_synth::{GroundTruth, ObjectClass};

/// One ground-truth object (never crowd).
#[derive(Clone, Debug)]
pub struct GroundTruthObject {
    /// Unique over the dataset, from 1.
    pub id: u64,
    /// Category id.
    pub category: u32,
    /// Area for the area ranges: the visible mask's pixels (COCO's `area`).
    pub area: f64,
    /// `[x, y, w, h]` of the visible mask, pixel edges.
    pub bbox: [f64; 4],
    /// Visible mask.
    pub mask: CroppedMask,
    /// Its boundary, made on first use.
    boundary: BoundaryCache,
}

impl GroundTruthObject {
    /// A ground-truth object (its boundary is computed when first asked for).
    pub fn new(id: u64, category: u32, area: f64, bbox: [f64; 4], mask: CroppedMask) -> GroundTruthObject {
        GroundTruthObject { id, category, area, bbox, mask, boundary: BoundaryCache::default() }
    }

    /// The mask's boundary ([`BoundaryCache`]): the boundary-iou-api's `ann["boundary"]`.
    pub fn boundary(&self) -> &CroppedMask {
        self.boundary.get(&self.mask)
    }
}

/// One prediction.
#[derive(Clone, Debug)]
pub struct Detection {
    /// Category id.
    pub category: u32,
    /// Confidence.
    pub score: f64,
    /// `[x, y, w, h]`.
    pub bbox: [f64; 4],
    /// The mask (needed for mask and boundary AP).
    pub mask: Option<CroppedMask>,
    /// Its mask's boundary, made on first use.
    boundary: BoundaryCache,
}

impl Detection {
    /// A detection (its mask's boundary is computed when first asked for).
    pub fn new(category: u32, score: f64, bbox: [f64; 4], mask: Option<CroppedMask>) -> Detection {
        Detection { category, score, bbox, mask, boundary: BoundaryCache::default() }
    }

    /// The mask's boundary ([`BoundaryCache`]); `None` without a mask.
    pub fn boundary(&self) -> Option<&CroppedMask> {
        Some(self.boundary.get(self.mask.as_ref()?))
    }
}

/// One image (scene).
#[derive(Clone, Debug)]
pub struct EvalImage {
    /// Image id: the scene's index.
    pub id: u64,
    /// Scene folder name.
    pub name: String,
    /// Its ground truth.
    pub gts: Vec<GroundTruthObject>,
    /// Its predictions, in file order.
    pub dts: Vec<Detection>,
}

/// Images sorted by id, and the categories.
#[derive(Clone, Debug)]
pub struct Dataset {
    /// `(id, name)`, sorted by id.
    pub categories: Vec<(u32, String)>,
    /// Sorted by id.
    pub images: Vec<EvalImage>,
}

/// The category id of a class.
pub fn category_id(class: ObjectClass) -> u32 {
    ObjectClass::ALL.iter().position(|&c| c == class).unwrap() as u32 + 1
}

fn read_err(path: &Path, e: impl std::fmt::Display) -> EvalError {
    EvalError::Read { path: path.to_path_buf(), message: e.to_string() }
}

fn invalid(path: &Path, message: String) -> EvalError {
    EvalError::Invalid { path: path.to_path_buf(), message }
}

/// Reads every scene folder (a folder holding `ground_truth.json`) directly under `dir`.
pub fn load_scenes(dir: &Path) -> Result<Dataset> {
    let entries = std::fs::read_dir(dir).map_err(|e| read_err(dir, e))?;
    let mut folders: Vec<PathBuf> =
        entries.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.join("ground_truth.json").is_file()).collect();
    folders.sort();
    if folders.is_empty() {
        return Err(invalid(
            dir,
            "holds no scene folders (sub-folders with ground_truth.json, as seg3d synth writes)".into(),
        ));
    }
    let mut images = Vec::new();
    let mut next_id = 1;
    for f in folders {
        let gt_path = f.join("ground_truth.json");
        let text = std::fs::read_to_string(&gt_path).map_err(|e| read_err(&gt_path, e))?;
        let gt = GroundTruth::from_json(&text).map_err(|e| invalid(&gt_path, e.to_string()))?;
        let labels_path = f.join(&gt.files.labels);
        let img = image::open(&labels_path).map_err(|e| read_err(&labels_path, e))?;
        let (w, h) = (img.width(), img.height());
        let labels = img.to_luma16().into_raw();
        let mut gts = Vec::new();
        for o in &gt.objects {
            let mask = CroppedMask::from_fn(w, h, |x, y| labels[(y * w + x) as usize] == o.id);
            if mask.area() as usize != o.visible_px {
                return Err(invalid(
                    &labels_path,
                    format!("object {} has {} pixels but the ground truth says {}", o.id, mask.area(), o.visible_px),
                ));
            }
            let b = o.bbox_px;
            gts.push(GroundTruthObject::new(
                next_id,
                category_id(o.class),
                o.visible_px as f64,
                [b[0] as f64, b[1] as f64, (b[2] - b[0]) as f64, (b[3] - b[1]) as f64],
                mask,
            ));
            next_id += 1;
        }
        let name = f.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        images.push(EvalImage { id: gt.index, name, gts, dts: Vec::new() });
    }
    images.sort_by_key(|i| i.id);
    if images.windows(2).any(|w| w[0].id == w[1].id) {
        return Err(invalid(dir, "two scenes have the same index; evaluate one seed's scenes at a time".into()));
    }
    let categories = ObjectClass::ALL.iter().map(|&c| (category_id(c), c.name().to_string())).collect();
    Ok(Dataset { categories, images })
}

impl Dataset {
    /// Measures every boundary (ground truth and the predictions added so far) at this
    /// dilation ratio instead of [`crate::DILATION_RATIO`]: a smaller ratio looks at the outline
    /// alone where, on small images, the standard band covers most of an object.
    pub fn set_dilation_ratio(&mut self, dilation_ratio: f64) {
        for img in &mut self.images {
            img.gts.iter_mut().for_each(|g| g.boundary.set_dilation_ratio(dilation_ratio));
            img.dts.iter_mut().for_each(|d| d.boundary.set_dilation_ratio(dilation_ratio));
        }
    }

    /// Adds predictions; each must name a known image and category and carry a mask of the
    /// image's size.
    pub fn add_predictions(&mut self, results: &[CocoResult], source: &Path) -> Result<()> {
        for (n, r) in results.iter().enumerate() {
            let Some(img) = self.images.iter_mut().find(|i| i.id == r.image_id) else {
                return Err(invalid(source, format!("prediction {n}: no scene has index {}", r.image_id)));
            };
            if !self.categories.iter().any(|c| c.0 == r.category_id) {
                return Err(invalid(source, format!("prediction {n}: unknown category_id {}", r.category_id)));
            }
            let mask = r.segmentation.as_ref().map(CroppedMask::from);
            if let (Some(m), Some(g)) = (&mask, img.gts.first())
                && (m.width, m.height) != (g.mask.width, g.mask.height)
            {
                return Err(invalid(source, format!("prediction {n}: mask size differs from scene {}", img.name)));
            }
            let bbox = match (r.bbox, &mask) {
                (Some(b), _) => b,
                (None, Some(m)) => m.bbox_xywh(),
                (None, None) => {
                    return Err(invalid(source, format!("prediction {n} has neither bbox nor segmentation")));
                }
            };
            img.dts.push(Detection::new(r.category_id, r.score, bbox, mask));
        }
        Ok(())
    }

    /// Reads a COCO results file ([`read_results`]) into the dataset.
    pub fn load_predictions(&mut self, path: &Path) -> Result<()> {
        self.add_predictions(&read_results(path)?, path)
    }
}
