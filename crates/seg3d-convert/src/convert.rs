//! The conversion: read a checkpoint, normalise its names, check every tensor against what
//! the model needs, and write the seg3d safetensors file (tensors plus the config in the
//! metadata) atomically: into a temporary file in the output's folder, checked back, then
//! renamed, so that no partial output is ever left behind.

use std::collections::{BTreeMap, HashMap};
use std::fmt;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use safetensors::tensor::TensorView;
use seg3d_model::{CONFIG_METADATA_KEY, DigestStatus, Flavour, MaskRcnn, ModelConfig, WeightFile, published_name};

use crate::checkpoint::{Checkpoint, SourceFormat};
use crate::error::{ConvertError, Mismatch, ShapeMismatch};
use crate::presets::{self, Preset};
use crate::sealed::sealed_bytes;
use crate::temp_file::TempFile;
use crate::tensor::{OutDtype, RawTensor};
use crate::{pkl, pth, zip};

/// Which model the checkpoint is for.
#[derive(Debug, Clone)]
pub enum ModelChoice {
    /// Find the preset from the tensor names.
    Detect,
    /// A named preset.
    Preset(Preset),
    /// A custom config (read from `source`).
    Config {
        /// The config.
        config: Box<ModelConfig>,
        /// The file it came from.
        source: PathBuf,
    },
}

/// One conversion.
#[derive(Debug, Clone)]
pub struct Request {
    /// The checkpoint.
    pub input: PathBuf,
    /// The seg3d safetensors file to write.
    pub output: PathBuf,
    /// The model.
    pub model: ModelChoice,
    /// Stored dtype.
    pub dtype: OutDtype,
    /// Drop tensors the model does not use instead of failing.
    pub allow_extra: bool,
    /// Replace an existing output.
    pub force: bool,
}

/// What a conversion did.
#[derive(Debug, Clone)]
pub struct Summary {
    /// The input.
    pub input: PathBuf,
    /// The output.
    pub output: PathBuf,
    /// The input's format.
    pub format: SourceFormat,
    /// The preset, or `None` for a custom config.
    pub preset: Option<Preset>,
    /// Whether the preset was detected from the names (rather than named).
    pub detected: bool,
    /// The config file of a custom model.
    pub config_source: Option<PathBuf>,
    /// The config written.
    pub config: ModelConfig,
    /// Tensors written.
    pub tensors: usize,
    /// Their elements.
    pub parameters: usize,
    /// Stored dtype.
    pub dtype: OutDtype,
    /// Size of the output file.
    pub bytes: u64,
    /// Where in the file the state dict was (`model`, `state_dict`), `None` for a bare one.
    pub state_dict_key: Option<String>,
    /// Top-level entries beside the state dict, not converted (`optimizer`, ...).
    pub dropped_entries: Vec<String>,
    /// State-dict tensors not written, with the reason.
    pub dropped: Vec<(String, DropReason)>,
    /// Non-tensor values in the state dict.
    pub non_tensors: Vec<String>,
    /// Names that had a `module.` prefix.
    pub stripped_prefix: usize,
    /// Tensors stored under the name the model expects (old name, new name).
    pub renamed: Vec<(String, String)>,
    /// Things worth knowing that did not stop the conversion.
    pub warnings: Vec<String>,
    /// Wall time.
    pub elapsed: Duration,
}

/// Why a tensor of the checkpoint was not written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DropReason {
    /// A batch norm's `num_batches_tracked` counter (training only).
    BatchCounter,
    /// detectron2's `pixel_mean` / `pixel_std` buffers (the config holds the normalisation).
    PixelStats,
    /// Not used by the model, dropped because of `--allow-extra`.
    Unused,
}

impl fmt::Display for DropReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            DropReason::BatchCounter => "num_batches_tracked counters (training only)",
            DropReason::PixelStats => "pixel_mean/pixel_std buffers (the config holds the input normalisation)",
            DropReason::Unused => "tensors the model does not use (--allow-extra)",
        })
    }
}

/// Reads a checkpoint file, whatever its format.
pub fn read_checkpoint(path: &Path) -> Result<Checkpoint, ConvertError> {
    let data = fs::read(path).map_err(|error| ConvertError::Io { path: path.to_path_buf(), error })?;
    if zip::is_zip(&data) {
        return pth::read_zip(&data);
    }
    if data.first() == Some(&0x80) {
        return if pth::is_legacy(&data) { pth::read_legacy(&data) } else { pkl::read(&data) };
    }
    // Protocol 0 and 1 pickles start with a container or a global.
    if matches!(data.first(), Some(b'(' | b'}' | b']' | b'c')) {
        return pkl::read(&data);
    }
    let hint = if data.len() > 8 && data[8] == b'{' {
        "; it looks like a safetensors file, which needs no conversion if it has seg3d_config metadata \
         (add_digests records its digests)"
            .to_string()
    } else if data.is_empty() {
        "; the file is empty".to_string()
    } else {
        String::new()
    };
    Err(ConvertError::UnknownFormat { path: path.to_path_buf(), hint })
}

/// Deletes the temporary file unless the conversion got as far as renaming it.
/// The config as JSON with sorted keys (as `docs/model-config.md` describes the metadata).
fn config_json(config: &ModelConfig) -> String {
    let value = serde_json::to_value(config).expect("a ModelConfig always serialises");
    sort_keys(value).to_string()
}

fn sort_keys(v: serde_json::Value) -> serde_json::Value {
    match v {
        serde_json::Value::Object(map) => {
            let sorted: BTreeMap<String, serde_json::Value> = map.into_iter().map(|(k, v)| (k, sort_keys(v))).collect();
            serde_json::Value::Object(sorted.into_iter().collect())
        }
        serde_json::Value::Array(a) => serde_json::Value::Array(a.into_iter().map(sort_keys).collect()),
        other => other,
    }
}

/// Runs one conversion.
pub fn convert(req: &Request) -> Result<Summary, ConvertError> {
    let start = Instant::now();
    if req.output.exists() && !req.force {
        return Err(ConvertError::OutputExists(req.output.clone()));
    }
    if let (Ok(a), Ok(b)) = (fs::canonicalize(&req.input), fs::canonicalize(&req.output))
        && a == b
    {
        return Err(ConvertError::Format("the output would replace the input; choose another output path".into()));
    }
    let ck = read_checkpoint(&req.input)?;
    let (tensors, stripped_prefix) = strip_module_prefixes(ck.tensors)?;
    let ChosenModel { config, preset, detected, label: model_label, config_source } =
        choose_model(&req.model, &tensors)?;

    let expected = MaskRcnn::expected_tensors(&config)?;
    let expected_shapes: HashMap<&str, &[usize]> = expected.iter().map(|(n, s)| (n.as_str(), s.as_slice())).collect();
    let Sorted { kept, order, mut dropped, renamed, warnings } = sort_tensors(tensors, &config, &expected_shapes);
    let unexpected = check_tensors(req, model_label, &expected, &expected_shapes, &kept, &order)?;
    dropped.extend(unexpected.into_iter().map(|n| (n, DropReason::Unused)));

    // Encode in the expected order and write.
    let (encoded, parameters) = encode_tensors(req.dtype, &expected, &kept)?;
    let views = encoded
        .iter()
        .map(|(n, s, b)| TensorView::new(req.dtype.safetensors(), s.clone(), b).map(|v| (n.clone(), v)))
        .collect::<Result<Vec<_>, _>>()?;
    // The config and a SHA-256 of every tensor's bytes and of the config, so that a reader
    // notices damage that the safetensors header cannot (see seg3d_model::WeightFile::verify_digests).
    let metadata = BTreeMap::from([(CONFIG_METADATA_KEY.to_string(), config_json(&config))]);
    let bytes = write_atomically(&req.output, views, metadata, &expected)?;

    Ok(Summary {
        input: req.input.clone(),
        output: req.output.clone(),
        format: ck.format,
        preset,
        detected,
        config_source,
        config,
        tensors: expected.len(),
        parameters,
        dtype: req.dtype,
        bytes,
        state_dict_key: ck.state_dict_key,
        dropped_entries: ck.other_entries,
        dropped,
        non_tensors: ck.non_tensors,
        stripped_prefix,
        renamed,
        warnings,
        elapsed: start.elapsed(),
    })
}

/// The tensors with DataParallel's `module.` prefixes stripped, and how many
/// had one; refuses two names that become the same.
fn strip_module_prefixes(named: Vec<(String, RawTensor)>) -> Result<(Vec<(String, RawTensor)>, usize), ConvertError> {
    let mut stripped_prefix = 0;
    let mut tensors: Vec<(String, RawTensor)> = Vec::with_capacity(named.len());
    let mut seen: HashMap<String, String> = HashMap::new();
    for (name, t) in named {
        let mut short = name.as_str();
        while let Some(rest) = short.strip_prefix("module.") {
            short = rest;
        }
        if short.len() != name.len() {
            stripped_prefix += 1;
        }
        if let Some(first) = seen.insert(short.to_string(), name.clone()) {
            return Err(ConvertError::Format(format!("`{first}` and `{name}` are the same tensor `{short}`")));
        }
        tensors.push((short.to_string(), t));
    }
    Ok((tensors, stripped_prefix))
}

/// The model a conversion is for, as [`choose_model`] decided it.
struct ChosenModel {
    config: ModelConfig,
    preset: Option<Preset>,
    /// Whether the preset was detected from the names.
    detected: bool,
    /// The model, in words, for messages.
    label: String,
    config_source: Option<PathBuf>,
}

/// The model `choice` names (or the preset the tensor names give); refuses
/// one of the other flavour than the names.
fn choose_model(choice: &ModelChoice, tensors: &[(String, RawTensor)]) -> Result<ChosenModel, ConvertError> {
    let (config, preset, detected, model_label, config_source) = match choice {
        ModelChoice::Detect => {
            let names: Vec<&str> = tensors.iter().map(|(n, _)| n.as_str()).collect();
            let p = presets::detect(&names).map_err(ConvertError::NoPreset)?;
            (p.config(), Some(p), true, format!("preset {p} (detected from the tensor names)"), None)
        }
        ModelChoice::Preset(p) => (p.config(), Some(*p), false, format!("preset {p}"), None),
        ModelChoice::Config { config, source } => {
            config
                .validate()
                .map_err(|e| ConvertError::Config { path: Some(source.clone()), reason: e.to_string() })?;
            ((**config).clone(), None, false, format!("the config {}", source.display()), Some(source.clone()))
        }
    };
    if let Some(found) = presets::flavour_of(tensors.iter().map(|(n, _)| n.as_str()))
        && found != config.flavour
    {
        return Err(ConvertError::WrongModel {
            model: model_label,
            reason: format!(
                "it is a {} model (expects {}) but the checkpoint has {}",
                presets::flavour_name(config.flavour),
                presets::flavour_prefix(config.flavour),
                presets::flavour_prefix(found)
            ),
        });
    }
    Ok(ChosenModel { config, preset, detected, label: model_label, config_source })
}

/// The checkpoint's tensors sorted by [`sort_tensors`].
struct Sorted {
    /// By name (the model's, after renaming).
    kept: HashMap<String, RawTensor>,
    /// The kept names in checkpoint order.
    order: Vec<String>,
    dropped: Vec<(String, DropReason)>,
    /// `(checkpoint name, model name)`.
    renamed: Vec<(String, String)>,
    warnings: Vec<String>,
}

/// Drops batch counters and (Detectron2) pixel statistics, warning where the
/// latter disagree with the config; renames published names to the model's
/// where that fills an expected tensor; keeps the rest.
fn sort_tensors(
    tensors: Vec<(String, RawTensor)>,
    config: &ModelConfig,
    expected_shapes: &HashMap<&str, &[usize]>,
) -> Sorted {
    let mut dropped = Vec::new();
    let mut renamed = Vec::new();
    let mut warnings = Vec::new();
    let present: std::collections::HashSet<String> = tensors.iter().map(|(n, _)| n.clone()).collect();
    let mut kept: HashMap<String, RawTensor> = HashMap::new();
    let mut order: Vec<String> = Vec::new();
    for (name, t) in tensors {
        if expected_shapes.contains_key(name.as_str()) {
            order.push(name.clone());
            kept.insert(name, t);
            continue;
        }
        if name == "num_batches_tracked" || name.ends_with(".num_batches_tracked") {
            dropped.push((name, DropReason::BatchCounter));
            continue;
        }
        if config.flavour == Flavour::Detectron2 && (name == "pixel_mean" || name == "pixel_std") {
            let want = if name == "pixel_mean" { config.input.pixel_mean } else { config.input.pixel_std };
            if let Ok(v) = t.to_f32()
                && v.len() == 3
                && v.iter().zip(want).any(|(a, b)| (a - b).abs() > 1e-3 * b.abs().max(1.0))
            {
                warnings.push(format!(
                    "the checkpoint's {name} is {v:?} but the config's input.{name} is {want:?}: the config decides"
                ));
            }
            dropped.push((name, DropReason::PixelStats));
            continue;
        }
        if let Some(target) = published_name(&name)
            && expected_shapes.contains_key(target.as_str())
            && !present.contains(&target)
        {
            renamed.push((name.clone(), target.clone()));
            order.push(target.clone());
            kept.insert(target, t);
            continue;
        }
        order.push(name.clone());
        kept.insert(name, t);
    }
    Sorted { kept, order, dropped, renamed, warnings }
}

/// Checks every tensor before anything is written: each expected one
/// present with its shape, and (unless `--allow-extra`) no other. The other
/// tensors, sorted (they are dropped as unused).
fn check_tensors(
    req: &Request,
    model_label: String,
    expected: &[(String, Vec<usize>)],
    expected_shapes: &HashMap<&str, &[usize]>,
    kept: &HashMap<String, RawTensor>,
    order: &[String],
) -> Result<Vec<String>, ConvertError> {
    let mut mismatch = Mismatch::default();
    for (name, shape) in expected {
        match kept.get(name) {
            None => mismatch.missing.push((name.clone(), shape.clone())),
            Some(t) if t.shape != *shape => mismatch.shapes.push(ShapeMismatch {
                name: name.clone(),
                expected: shape.clone(),
                found: t.shape.clone(),
            }),
            Some(_) => {}
        }
    }
    let mut unexpected: Vec<String> =
        order.iter().filter(|n| !expected_shapes.contains_key(n.as_str())).cloned().collect();
    if !req.allow_extra {
        mismatch.unexpected = unexpected.clone();
    }
    if !mismatch.is_empty() {
        mismatch.missing.sort();
        mismatch.shapes.sort_by(|a, b| a.name.cmp(&b.name));
        mismatch.unexpected.sort();
        let hint = if mismatch.shapes.is_empty() && mismatch.missing.is_empty() {
            ". Pass --allow-extra to drop the unused tensors".to_string()
        } else if matches!(req.model, ModelChoice::Config { .. }) {
            ". Fix the config (docs/model-config.md) so that it describes this checkpoint".to_string()
        } else {
            ". If this is a fine-tuned or custom model (other classes, other widths), describe it in a config \
             (docs/model-config.md) and pass --config FILE"
                .to_string()
        };
        return Err(ConvertError::Mismatch { model: model_label, mismatch, hint });
    }
    unexpected.sort();
    Ok(unexpected)
}

/// A tensor's name, shape and encoded bytes.
type Encoded = (String, Vec<usize>, Vec<u8>);

/// The expected tensors encoded as `dtype`, in order, with their parameter count.
fn encode_tensors(
    dtype: OutDtype,
    expected: &[(String, Vec<usize>)],
    kept: &HashMap<String, RawTensor>,
) -> Result<(Vec<Encoded>, usize), ConvertError> {
    let mut encoded: Vec<Encoded> = Vec::with_capacity(expected.len());
    let mut parameters = 0;
    for (name, shape) in expected {
        let t = &kept[name];
        let bytes = t.encode(dtype).map_err(|reason| ConvertError::Tensor { name: name.clone(), reason })?;
        parameters += t.numel();
        encoded.push((name.clone(), shape.clone(), bytes));
    }
    Ok((encoded, parameters))
}

/// Serialises into a temporary file next to `output`, opens it again as a seg3d weights file
/// (config parses, every expected tensor present), then renames it over `output`. Returns
/// the size written.
fn write_atomically(
    output: &Path,
    views: Vec<(String, TensorView<'_>)>,
    metadata: BTreeMap<String, String>,
    expected: &[(String, Vec<usize>)],
) -> Result<u64, ConvertError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |error| ConvertError::Io { path, error }
    };
    let mut temp = TempFile::next_to(output);
    let serialized = sealed_bytes(&safetensors::serialize(views, None)?, &metadata)?;
    let mut file = fs::OpenOptions::new().write(true).create_new(true).open(&temp.path).map_err(io(&temp.path))?;
    file.write_all(&serialized).map_err(io(&temp.path))?;
    file.sync_all().map_err(io(&temp.path))?;
    drop(file);
    drop(serialized);
    let written = WeightFile::open(&temp.path)?;
    written.config()?;
    if written.verify_digests()? == DigestStatus::NotRecorded {
        return Err(ConvertError::Format("the written file lost its tensor digests".to_string()));
    }
    let infos = written.tensor_infos()?;
    if infos.len() != expected.len() {
        return Err(ConvertError::Format(format!(
            "the written file holds {} tensors instead of {}",
            infos.len(),
            expected.len()
        )));
    }
    drop(written);
    let bytes = fs::metadata(&temp.path).map_err(io(&temp.path))?.len();
    fs::rename(&temp.path, output).map_err(io(output))?;
    temp.keep = true;
    Ok(bytes)
}

fn thousands(n: u64) -> String {
    let s = n.to_string();
    let mut out = String::new();
    for (i, c) in s.chars().enumerate() {
        if i > 0 && (s.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(c);
    }
    out
}

fn short_list(names: &[String]) -> String {
    const SHOWN: usize = 3;
    let mut s = names.iter().take(SHOWN).cloned().collect::<Vec<_>>().join(", ");
    if names.len() > SHOWN {
        s.push_str(&format!(", ... ({} more)", names.len() - SHOWN));
    }
    s
}

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "converted {} ({}) -> {}", self.input.display(), self.format, self.output.display())?;
        let model = match (&self.preset, &self.config_source) {
            (Some(p), _) if self.detected => format!("preset {p} (detected from the tensor names)"),
            (Some(p), _) => format!("preset {p}"),
            (None, Some(src)) => format!("custom config {}", src.display()),
            (None, None) => "custom config".to_string(),
        };
        // torchvision lists the background and, for COCO, unused ids named N/A.
        let classes = self.config.class_names.iter().filter(|c| *c != "__background__" && *c != "N/A").count();
        writeln!(f, "  model:      {model}; {}, {classes} classes", presets::flavour_name(self.config.flavour))?;
        if let Some(key) = &self.state_dict_key {
            writeln!(f, "  state dict: the file's \"{key}\" entry")?;
        }
        writeln!(
            f,
            "  tensors:    {} ({} parameters), stored as {}",
            self.tensors,
            thousands(self.parameters as u64),
            self.dtype
        )?;
        writeln!(f, "  written:    {} bytes", thousands(self.bytes))?;
        if !self.dropped_entries.is_empty() {
            writeln!(f, "  not converted (not needed for inference): {}", self.dropped_entries.join(", "))?;
        }
        for reason in [DropReason::BatchCounter, DropReason::PixelStats, DropReason::Unused] {
            let names: Vec<String> =
                self.dropped.iter().filter(|(_, r)| *r == reason).map(|(n, _)| n.clone()).collect();
            if !names.is_empty() {
                writeln!(f, "  dropped {} {reason}: {}", names.len(), short_list(&names))?;
            }
        }
        if !self.non_tensors.is_empty() {
            writeln!(
                f,
                "  dropped {} non-tensor state dict entries: {}",
                self.non_tensors.len(),
                short_list(&self.non_tensors)
            )?;
        }
        if self.stripped_prefix > 0 {
            writeln!(f, "  stripped the `module.` prefix of {} names", self.stripped_prefix)?;
        }
        for (old, new) in &self.renamed {
            writeln!(f, "  renamed {old} -> {new}")?;
        }
        for w in &self.warnings {
            writeln!(f, "  warning: {w}")?;
        }
        write!(f, "  time:       {:.2} s", self.elapsed.as_secs_f64())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_current_pointrend_coarse_names_map_to_the_published_ones() {
        assert_eq!(
            published_name("roi_heads.mask_head.coarse_head.fc2.weight").as_deref(),
            Some("roi_heads.mask_head.coarse_head.coarse_mask_fc2.weight")
        );
        assert_eq!(published_name("roi_heads.mask_head.coarse_head.prediction.weight"), None);
        assert_eq!(published_name("roi_heads.box_head.fc1.weight"), None);
    }

    #[test]
    fn config_json_has_sorted_keys_and_round_trips() {
        let c = Preset::PointRendR50Fpn3x.config();
        let json = config_json(&c);
        assert_eq!(ModelConfig::from_json(&json).unwrap(), c);
        let a = json.find("\"anchors\"").unwrap();
        let b = json.find("\"backbone\"").unwrap();
        let z = json.find("\"rpn\"").unwrap();
        assert!(a < b && b < z, "{json}");
    }

    #[test]
    fn thousands_separators() {
        assert_eq!(thousands(0), "0");
        assert_eq!(thousands(999), "999");
        assert_eq!(thousands(1000), "1,000");
        assert_eq!(thousands(44_401_393), "44,401,393");
    }
}
