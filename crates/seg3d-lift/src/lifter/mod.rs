pub(crate) mod lift;
pub(crate) mod mask_ops;
pub(crate) mod measure;
pub(crate) mod outlier_filter;
pub(crate) mod ray_table;
pub(crate) mod surface_continuity;
pub(crate) mod surface_depth;
