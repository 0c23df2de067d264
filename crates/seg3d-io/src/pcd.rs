//! PCD (v0.7) writer: `FIELDS x y z rgb`, the layout of PCL's
//! `PointXYZRGB`, read by PCL, Open3D and CloudCompare.

use std::io::Write;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::Result;
use seg3d_core::PointCloud;

/// PCD encoding.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PcdFormat {
    /// `DATA binary` (default): packed little-endian records. Colour is PCL's
    /// packed `rgb` (`0x00RRGGBB` in 4 bytes, declared `TYPE F` as PCL does).
    #[default]
    Binary,
    /// `DATA ascii`. Colour is the same packed value written as an unsigned
    /// integer and declared `TYPE U`: as a float, half of all colours are
    /// denormal numbers that text parsers handle unevenly.
    Ascii,
}

/// Writes `cloud` to a new PCD file. With `overwrite = false` an existing
/// file is an error and is left untouched.
pub fn write_pcd(path: impl AsRef<Path>, cloud: &PointCloud, format: PcdFormat, overwrite: bool) -> Result<()> {
    crate::output_file::write_output_with(path.as_ref(), overwrite, |w| write_pcd_to(w, cloud, format))
}

/// Writes `cloud` as PCD to any writer.
pub fn write_pcd_to(w: &mut impl Write, cloud: &PointCloud, format: PcdFormat) -> std::io::Result<()> {
    let colors = cloud.colors();
    let n = cloud.len();
    let (fields, size, ty, count) = match (colors.is_some(), format) {
        (false, _) => ("x y z", "4 4 4", "F F F", "1 1 1"),
        (true, PcdFormat::Binary) => ("x y z rgb", "4 4 4 4", "F F F F", "1 1 1 1"),
        (true, PcdFormat::Ascii) => ("x y z rgb", "4 4 4 4", "F F F U", "1 1 1 1"),
    };
    let data = match format {
        PcdFormat::Binary => "binary",
        PcdFormat::Ascii => "ascii",
    };
    write!(
        w,
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS {fields}\nSIZE {size}\n\
         TYPE {ty}\nCOUNT {count}\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {data}\n"
    )?;
    let packed = |c: [u8; 3]| ((c[0] as u32) << 16) | ((c[1] as u32) << 8) | c[2] as u32;
    let points = cloud.points();
    match format {
        PcdFormat::Binary => {
            let mut rec = [0u8; 16];
            for (i, p) in points.iter().enumerate() {
                rec[0..4].copy_from_slice(&p[0].to_le_bytes());
                rec[4..8].copy_from_slice(&p[1].to_le_bytes());
                rec[8..12].copy_from_slice(&p[2].to_le_bytes());
                match colors {
                    Some(c) => {
                        rec[12..16].copy_from_slice(&packed(c[i]).to_le_bytes());
                        w.write_all(&rec)?;
                    }
                    None => w.write_all(&rec[..12])?,
                }
            }
        }
        PcdFormat::Ascii => {
            for (i, p) in points.iter().enumerate() {
                write!(w, "{:?} {:?} {:?}", p[0], p[1], p[2])?;
                if let Some(c) = colors {
                    write!(w, " {}", packed(c[i]))?;
                }
                w.write_all(b"\n")?;
            }
        }
    }
    Ok(())
}
