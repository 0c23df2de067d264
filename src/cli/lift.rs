//! `seg3d lift`: user-given masks (a label PNG or one PNG per instance) lifted to 3D, no model.

use std::path::PathBuf;
use std::time::Instant;

use crate::cli::exit_codes::EXIT_OK;
use clap::Args;
use seg3d::pipeline::{Timings, ms};
use seg3d::{Result, inputs, outputs};
use seg3d_lift::lift_frame;

use super::flags::{DepthFlags, OutFlags};
use super::output::{prepare_out, write_frame};
use super::table::{print_table, print_timings};

#[derive(Args)]
pub struct LiftArgs {
    /// Colour image, aligned with the depth image.
    #[arg(long, value_name = "FILE")]
    color: PathBuf,
    /// Depth image.
    #[arg(long, value_name = "FILE")]
    depth: PathBuf,
    /// Camera intrinsics.
    #[arg(long, value_name = "FILE")]
    camera: PathBuf,
    /// A label image: 0 = background, value i = instance i (8- or 16-bit PNG).
    #[arg(long, value_name = "PNG", required_unless_present = "mask", conflicts_with = "mask")]
    labels: Option<PathBuf>,
    /// One mask image per instance (non-zero = inside); repeat for more instances.
    #[arg(long, value_name = "PNG")]
    mask: Vec<PathBuf>,
    /// Class names of the instances, in order (default: `object`, or the mask file's name).
    #[arg(long, value_name = "a,b", value_delimiter = ',')]
    class_names: Vec<String>,
    #[command(flatten)]
    depth_flags: DepthFlags,
    #[command(flatten)]
    out: OutFlags,
}

pub fn lift(a: LiftArgs) -> Result<u8> {
    let config = a.depth_flags.lift_config()?;
    let t0 = Instant::now();
    let camera = inputs::read_camera(&a.camera)?;
    let frame = inputs::read_frame(&a.color, &a.depth, &camera, a.depth_flags.depth_scale)?;
    let instances = match &a.labels {
        Some(p) => inputs::masks_from_label_png(p, &camera, &a.class_names)?,
        None => inputs::masks_from_files(&a.mask, &camera, &a.class_names)?,
    };
    let read_ms = ms(t0);
    outputs::check_output_dir(&a.out.out, a.out.force)?;
    let t1 = Instant::now();
    let lifted = lift_frame(&frame.camera, &frame.depth, Some(frame.color.view()), instances.as_slice(), &config)?;
    let mut timings = Timings { read_ms, lift_ms: ms(t1), ..Timings::default() };
    prepare_out(&a.out.out, a.out.force)?;
    let written = write_frame(&a.out.out, &frame, &instances, &lifted, None, a.out.cloud_options(), &mut timings)?;
    print_table(&lifted, false);
    print_timings(&timings);
    eprintln!("wrote {} files to {}", written, a.out.out.display());
    Ok(EXIT_OK)
}
