//! PLY writer: x, y, z as `float` and colour as `uchar red green blue`, the
//! layout Open3D, PCL and CloudCompare read.

use std::io::Write;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::Result;
use seg3d_core::PointCloud;

/// PLY encoding.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlyFormat {
    /// `binary_little_endian 1.0` (default): 15 bytes per coloured point.
    #[default]
    BinaryLittleEndian,
    /// `ascii 1.0`: one text line per point, floats printed so that they
    /// read back to the same `f32`.
    Ascii,
}

/// Writes `cloud` to a new PLY file. With `overwrite = false` an existing
/// file is an error and is left untouched.
pub fn write_ply(path: impl AsRef<Path>, cloud: &PointCloud, format: PlyFormat, overwrite: bool) -> Result<()> {
    crate::output_file::write_output_with(path.as_ref(), overwrite, |w| write_ply_to(w, cloud, format))
}

/// Writes `cloud` as PLY to any writer.
pub fn write_ply_to(w: &mut impl Write, cloud: &PointCloud, format: PlyFormat) -> std::io::Result<()> {
    write_header(w, format, &[], cloud.len(), cloud.colors().is_some(), &[])?;
    write_vertices(w, format, cloud, &[])
}

/// Like [`write_ply`] for a cloud that is not in the camera frame: the
/// header says which frame with a `comment frame_id <frame_id>` line
/// (readers skip comments).
pub fn write_ply_in_frame(
    path: impl AsRef<Path>,
    cloud: &PointCloud,
    format: PlyFormat,
    frame_id: &str,
    overwrite: bool,
) -> Result<()> {
    crate::output_file::write_output_with(path.as_ref(), overwrite, |w| {
        write_header(w, format, &[frame_comment(frame_id)], cloud.len(), cloud.colors().is_some(), &[])?;
        write_vertices(w, format, cloud, &[])
    })
}

/// The header comment naming a cloud's frame (one line: newlines become spaces).
pub(crate) fn frame_comment(frame_id: &str) -> String {
    format!("frame_id {}", frame_id.replace(['\n', '\r'], " "))
}

/// The header: x, y, z as `float`, `uchar red green blue` when `colored`,
/// then one `int` property per name in `int_properties`.
pub(crate) fn write_header(
    w: &mut impl Write,
    format: PlyFormat,
    comments: &[String],
    vertices: usize,
    colored: bool,
    int_properties: &[&str],
) -> std::io::Result<()> {
    let fmt = match format {
        PlyFormat::BinaryLittleEndian => "binary_little_endian",
        PlyFormat::Ascii => "ascii",
    };
    write!(w, "ply\nformat {fmt} 1.0\ncomment written by seg3d-lift\n")?;
    for c in comments {
        writeln!(w, "comment {c}")?;
    }
    write!(w, "element vertex {vertices}\nproperty float x\nproperty float y\nproperty float z\n")?;
    if colored {
        w.write_all(b"property uchar red\nproperty uchar green\nproperty uchar blue\n")?;
    }
    for p in int_properties {
        writeln!(w, "property int {p}")?;
    }
    w.write_all(b"end_header\n")
}

/// The vertices of `cloud`, each followed by the `ints` (the same values
/// for every point of the cloud), in the layout [`write_header`] announced.
pub(crate) fn write_vertices(
    w: &mut impl Write,
    format: PlyFormat,
    cloud: &PointCloud,
    ints: &[i32],
) -> std::io::Result<()> {
    let points = cloud.points();
    let colors = cloud.colors();
    match format {
        PlyFormat::BinaryLittleEndian => {
            // Records go out a few thousand at a time: one small `write_all` per point cost
            // more than the encoding.
            const RECORDS: usize = 4096;
            let mut buf = Vec::with_capacity(RECORDS * (15 + 4 * ints.len()));
            for (start, chunk) in (0..).step_by(RECORDS).zip(points.chunks(RECORDS)) {
                buf.clear();
                for (i, p) in (start..).zip(chunk) {
                    for c in p {
                        buf.extend_from_slice(&c.to_le_bytes());
                    }
                    if let Some(c) = colors {
                        buf.extend_from_slice(&c[i]);
                    }
                    for v in ints {
                        buf.extend_from_slice(&v.to_le_bytes());
                    }
                }
                w.write_all(&buf)?;
            }
        }
        PlyFormat::Ascii => {
            for (i, p) in points.iter().enumerate() {
                // `{:?}` prints the shortest decimal that reads back to the same f32.
                write!(w, "{:?} {:?} {:?}", p[0], p[1], p[2])?;
                if let Some(c) = colors {
                    write!(w, " {} {} {}", c[i][0], c[i][1], c[i][2])?;
                }
                for v in ints {
                    write!(w, " {v}")?;
                }
                w.write_all(b"\n")?;
            }
        }
    }
    Ok(())
}
