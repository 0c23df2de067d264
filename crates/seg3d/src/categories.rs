//! COCO-style category ids (1-based, 0 = no object) of the class names a frame's instances
//! carry: what COCO results files, `detections.json` and `scene.ply` number classes by.

use seg3d_model::ModelConfig;
use seg3d_synth::ObjectClass;

/// How class names become category ids.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Categories {
    /// A model's classes: `class_names[label]` names label `label`; the id is the label for a
    /// model whose label 0 is the background (torchvision: the COCO ids themselves), and the
    /// label + 1 for one numbering its foreground from 0 (detectron2).
    Model {
        /// The model's class names, indexed by label.
        class_names: Vec<String>,
        /// 1 when label 0 is a foreground class, 0 when it is the background.
        offset: u32,
    },
    /// No model (user masks): seg3d's synthetic classes get seg3d-eval's ids; any other name
    /// gets `1 + ` its position among the distinct names of `names` (in order).
    Names(Vec<String>),
}

/// Names a model's class list uses for label 0 when it is the background.
const BACKGROUND_NAMES: &[&str] = &["", "__background__", "background", "__bg__"];

impl Categories {
    /// The categories of a model.
    pub fn of_model(config: &ModelConfig) -> Categories {
        let background = config.class_names.first().is_some_and(|n| BACKGROUND_NAMES.contains(&n.as_str()));
        Categories::Model { class_names: config.class_names.clone(), offset: u32::from(!background) }
    }

    /// The categories of user-named instances.
    pub fn of_names<'a>(names: impl IntoIterator<Item = &'a str>) -> Categories {
        let mut distinct: Vec<String> = Vec::new();
        for n in names {
            if !distinct.iter().any(|d| d == n) {
                distinct.push(n.to_string());
            }
        }
        Categories::Names(distinct)
    }

    /// The id of a class name (0 when unknown).
    pub fn id(&self, class_name: &str) -> u32 {
        match self {
            Categories::Model { class_names, offset } => {
                class_names.iter().position(|n| n == class_name).map_or(0, |label| label as u32 + offset)
            }
            Categories::Names(names) => match class_name.parse::<ObjectClass>() {
                Ok(class) => seg3d_eval::category_id(class),
                Err(_) => names.iter().position(|n| n == class_name).map_or(0, |k| k as u32 + 1),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn synthetic_names_keep_seg3d_evals_ids_and_others_count_from_one() {
        let c = Categories::of_names(["mug", "cup", "mug", "plant"]);
        assert_eq!(c.id("cup"), seg3d_eval::category_id(ObjectClass::Cup));
        assert_eq!(c.id("mug"), 1);
        assert_eq!(c.id("plant"), 3);
        assert_eq!(c.id("absent"), 0);
    }
}
