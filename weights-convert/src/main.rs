//! `weights-convert`: a torchvision or detectron2 checkpoint in, a seg3d safetensors file out.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, ValueEnum};
use seg3d_convert::{ModelChoice, OutDtype, Preset, Request, SealRequest};
use seg3d_model::ModelConfig;

#[derive(Debug, Clone, Copy, ValueEnum)]
enum DtypeArg {
    F32,
    F16,
    Bf16,
}

fn preset_help() -> String {
    let names: Vec<&str> = Preset::ALL.iter().map(|p| p.name()).collect();
    format!("The published model the checkpoint is (default: detected from the tensor names): {}", names.join(", "))
}

/// Convert a torchvision .pth or detectron2 .pkl/.pth checkpoint into a seg3d weights file
/// (safetensors with the model config and class names in its metadata, and the SHA-256 of
/// every tensor). Nothing is downloaded and no pickle code is executed.
///
/// Given a .safetensors file instead (one written before seg3d recorded digests), it writes a
/// copy that records them, tensors unchanged byte for byte; `weights-convert F F --force`
/// adds them in place.
#[derive(Debug, Parser)]
#[command(name = "weights-convert", version)]
struct Cli {
    /// The checkpoint: torch.save .pth/.pt (ZIP or legacy) or a detectron2 .pkl; or a
    /// .safetensors file to add digests to.
    input: PathBuf,
    /// The seg3d .safetensors file to write.
    output: PathBuf,
    #[arg(long, value_name = "NAME", help = preset_help(), conflicts_with = "config")]
    preset: Option<String>,
    /// A seg3d model config (JSON, see docs/model-config.md) for a custom or fine-tuned model.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Stored dtype of the weights (default f32).
    #[arg(long, value_enum)]
    dtype: Option<DtypeArg>,
    /// Drop tensors the model does not use instead of failing (they are listed).
    #[arg(long)]
    allow_extra: bool,
    /// Replace the output if it exists.
    #[arg(long)]
    force: bool,
}

fn run(cli: Cli) -> anyhow::Result<()> {
    if seg3d_convert::is_safetensors(&cli.input)? {
        return add_digests(cli);
    }
    let model = if let Some(name) = &cli.preset {
        let p = Preset::from_name(name).with_context(|| {
            let names: Vec<&str> = Preset::ALL.iter().map(|p| p.name()).collect();
            format!("unknown preset `{name}`; the presets are {}", names.join(", "))
        })?;
        ModelChoice::Preset(p)
    } else if let Some(path) = &cli.config {
        let json =
            std::fs::read_to_string(path).with_context(|| format!("cannot read the config {}", path.display()))?;
        let config = ModelConfig::from_json(&json).with_context(|| {
            format!("{} is not a valid seg3d model config (see docs/model-config.md)", path.display())
        })?;
        ModelChoice::Config { config: Box::new(config), source: path.clone() }
    } else {
        ModelChoice::Detect
    };
    let dtype = match cli.dtype.unwrap_or(DtypeArg::F32) {
        DtypeArg::F32 => OutDtype::F32,
        DtypeArg::F16 => OutDtype::F16,
        DtypeArg::Bf16 => OutDtype::BF16,
    };
    let request =
        Request { input: cli.input, output: cli.output, model, dtype, allow_extra: cli.allow_extra, force: cli.force };
    let summary =
        seg3d_convert::convert(&request).with_context(|| format!("cannot convert {}", request.input.display()))?;
    println!("{summary}");
    Ok(())
}

/// A .safetensors input: record its digests, nothing else.
fn add_digests(cli: Cli) -> anyhow::Result<()> {
    let given: Vec<&str> = [
        ("--preset", cli.preset.is_some()),
        ("--config", cli.config.is_some()),
        ("--dtype", cli.dtype.is_some()),
        ("--allow-extra", cli.allow_extra),
    ]
    .into_iter()
    .filter_map(|(flag, set)| set.then_some(flag))
    .collect();
    if !given.is_empty() {
        anyhow::bail!(
            "{} is already a safetensors file: weights-convert only adds digests to it, so {} {} no meaning \
             here; leave {} out",
            cli.input.display(),
            given.join(", "),
            if given.len() == 1 { "has" } else { "have" },
            if given.len() == 1 { "it" } else { "them" }
        );
    }
    let request = SealRequest { input: cli.input, output: cli.output, force: cli.force };
    let summary = seg3d_convert::add_digests(&request)
        .with_context(|| format!("cannot add digests to {}", request.input.display()))?;
    println!("{summary}");
    Ok(())
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("weights-convert: {e:#}");
            ExitCode::FAILURE
        }
    }
}
