//! The 3D box `detections3d.json` reports for an instance: aligned with the plane the object
//! stands on where its gravity-aligned size was measured, its PCA box otherwise.

use seg3d_lift::{LiftedInstance, ObjectSize, OrientedBox};

/// The instance's box in the camera frame: [`support_box`] when its size was measured, the PCA
/// box of its points otherwise; `None` for an empty instance.
pub fn instance_box(inst: &LiftedInstance) -> Option<OrientedBox> {
    inst.size
        .as_ref()
        .and_then(support_box)
        .or_else(|| inst.measurements.as_ref().and_then(|m| OrientedBox::from_obb(&m.obb).ok()))
}

/// The box standing on the support plane ([`ObjectSize::support_box`], the one the viewer
/// draws), as a pose and sizes: axes length, width, up.
pub fn support_box(size: &ObjectSize) -> Option<OrientedBox> {
    OrientedBox::from_obb(&size.support_box()?).ok()
}
