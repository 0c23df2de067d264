//! Instance colours shared by every picture of a frame.

/// Twelve saturated colours, far from each other and from grey (Sasha
/// Trubetskoy's "distinct colours"), repeating after twelve instances.
const PALETTE: [[u8; 3]; 12] = [
    [230, 25, 75],
    [60, 180, 75],
    [255, 225, 25],
    [0, 130, 200],
    [245, 130, 48],
    [145, 30, 180],
    [70, 240, 240],
    [240, 50, 230],
    [210, 245, 60],
    [250, 190, 212],
    [0, 128, 128],
    [170, 110, 40],
];

/// The colour of the instance at position `i` of a frame (sRGB bytes).
pub fn instance_color(i: usize) -> [u8; 3] {
    PALETTE[i % PALETTE.len()]
}
