pub(crate) mod framed;
pub(crate) mod oriented_box;
