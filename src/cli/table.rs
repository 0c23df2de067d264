//! What the commands that lift a frame print: the table of its instances and the timings line.

use seg3d::pipeline::Timings;
use seg3d_lift::LiftedFrame;

/// The table of lifted instances (scores when a model ran: `scored`): each one's measured size
/// (`ObjectSize::measured`, as the viewer, `report.json` and `detections3d.json` give it), or
/// the PCA box of its visible surface, named so, where no size was measured.
pub fn print_table(lifted: &LiftedFrame, scored: bool) {
    println!(
        "{:>3}  {:<16} {:>6} {:>8}  size W x H x D (mm) on the support plane ± stated",
        "#", "class", "score", "points"
    );
    for inst in &lifted.instances {
        let score = if scored { format!("{:.3}", inst.score) } else { "-".into() };
        let size = match (inst.size.as_ref().and_then(|s| s.measured()), &inst.measurements, inst.empty) {
            (Some(m), _, _) => {
                let ([w, h, d], [uw, uh, ud]) = (m.whd_mm, m.uncertainty_mm);
                let lower = if m.lower_bound { ", lower bound" } else { "" };
                format!("{w:.0} x {h:.0} x {d:.0} ± {uw:.0} {uh:.0} {ud:.0}{lower}")
            }
            (None, Some(m), _) => {
                let e = m.obb.extents;
                format!("visible PCA box {:.0} x {:.0} x {:.0}", e[0] * 1e3, e[1] * 1e3, e[2] * 1e3)
            }
            (None, None, Some(r)) => format!("empty: {r:?}"),
            (None, None, None) => "empty".into(),
        };
        println!("{:>3}  {:<16} {:>6} {:>8}  {size}", inst.index, inst.class_name, score, inst.cloud.len());
    }
    println!("background: {} points", lifted.background.len());
}

/// The timings line.
pub fn print_timings(t: &Timings) {
    println!(
        "timings: read {:.0} ms, detect {:.0} ms, lift {:.1} ms, write {:.0} ms",
        t.read_ms, t.detect_ms, t.lift_ms, t.write_ms
    );
}
