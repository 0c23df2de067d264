//! `seg3d map --sequences` by units: every sequence is a unit, mapped whole into
//! --out/<sequence>/ (written under a temporary name, then renamed, with a done marker), its
//! line in the shard's manifest. A shard does its block of the sorted sequences; --resume
//! skips the done ones; `seg3d merge` says what is missing.

use std::time::Instant;

use seg3d::error::OptionField;
use seg3d::manifest::{self, ManifestWriter, Plan, UnitStatus, Versions};
use seg3d::sharding::Shard;
use seg3d::unit_outputs::{Digests, UnitDir};
use seg3d::{Error, Result, message};
use seg3d_model::sha256_hex;

use super::errors::describe;
use super::map::{MapArgs, MapInput, map_sequence};
use super::run_units::file_digest;
use super::shards::{ShardReport, named_sequences};

/// The digest of everything a map of `input` reads.
fn input_digest(input: &MapInput) -> Result<String> {
    let mut all = file_digest(&input.camera)? + &file_digest(&input.poses)?;
    for f in &input.frames {
        all += &file_digest(&f.color)?;
        all += &file_digest(&f.depth)?;
        if let Some(labels) = &input.labels {
            let name = f.color.file_stem().unwrap_or_default().to_string_lossy().into_owned() + ".png";
            all += &file_digest(&labels.join(name))?;
        }
    }
    Ok(sha256_hex(all.as_bytes()))
}

/// `seg3d map`: many sequences by units with `--sequences`, else the map of one sequence.
pub fn map(a: MapArgs) -> Result<u8> {
    if a.sequences.is_some() {
        return map_units(&a);
    }
    if a.shards.asked() {
        return Err(Error::invalid_option(message![
            "a map shards whole sequences: give ",
            OptionField::Sequences,
            " with ",
            OptionField::ShardIndex,
            " or ",
            OptionField::Resume
        ]));
    }
    super::map::map(a)
}

fn map_units(a: &MapArgs) -> Result<u8> {
    let shard = a.shard()?.unwrap_or(Shard::WHOLE);
    let (resume, force) = a.resume_force();
    let out = a.out();
    let units = named_sequences(a.sequence_list()?)?;
    let model_digest = match a.weights() {
        Some(w) => file_digest(w)?,
        None => "labels".to_string(),
    };
    let options_digest = sha256_hex(a.options_text()?.as_bytes());
    let plan = Plan {
        command: "map".into(),
        model: model_digest.clone(),
        options: options_digest.clone(),
        units: units.iter().map(|u| u.0.clone()).collect(),
    };
    manifest::settle_plan(out, &plan, force)?;
    let mine = &units[shard.range(units.len())];
    let mut work = Vec::with_capacity(mine.len());
    for (name, dir) in mine {
        let input = a.input_of(dir)?;
        let digests =
            Digests { input: input_digest(&input)?, model: model_digest.clone(), options: options_digest.clone() };
        let unit = UnitDir::new(out, name);
        let needed = unit.needs_work(&digests, resume, force)?;
        work.push((name, input, unit, digests, needed));
    }
    let mut writer = ManifestWriter::open(out, shard)?;
    let todo = work.iter().filter(|w| w.4).count();
    let report =
        ShardReport { shard, versions: Versions { seg3d: seg3d::VERSION.into(), model: model_digest.clone() } };
    report.started("sequences", units.len(), todo, writer.path());
    let pipeline = if todo > 0 { a.pipeline()? } else { None };
    let mut failed: Vec<(String, Error)> = Vec::new();
    for (name, input, unit, digests, needed) in &work {
        let t0 = Instant::now();
        if !needed {
            writer.record(&report.record(name, UnitStatus::Skipped, input.frames.len(), 0, 0.0, None))?;
            continue;
        }
        let step = || -> Result<usize> {
            let temp = unit.begin()?;
            let summary = map_sequence(a, pipeline.as_ref(), input, temp, true)?;
            unit.commit(digests)?;
            Ok(summary.objects.len())
        };
        match step() {
            Ok(objects) => {
                let s = t0.elapsed().as_secs_f64();
                writer.record(&report.record(name, UnitStatus::Done, input.frames.len(), objects, s, None))?;
                eprintln!("sequence {name}: {} frames, {objects} objects", input.frames.len());
            }
            Err(e) => {
                unit.abandon()?;
                writer.record(&report.record(name, UnitStatus::Failed, 0, 0, t0.elapsed().as_secs_f64(), Some(&e)))?;
                eprintln!("sequence {name} FAILED, skipped: {}", describe(&e));
                failed.push((name.to_string(), e));
            }
        }
    }
    super::shards::finish(shard, ("sequences", "mapped"), mine.len(), todo, failed, out)
}
