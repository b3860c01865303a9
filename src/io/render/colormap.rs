//! Viridis, the perceptually uniform map of matplotlib (van der Walt and Smith, 2015): its 11
//! samples at t = 0, 0.1, ..., 1 (the `viridis(11)` sRGB values), interpolated linearly. Coarse
//! sampling of a map that is nearly linear in sRGB between samples keeps the table readable.

pub type Rgb = [u8; 3];

const VIRIDIS: [Rgb; 11] = [
    [0x44, 0x01, 0x54],
    [0x48, 0x25, 0x76],
    [0x41, 0x44, 0x87],
    [0x35, 0x60, 0x8d],
    [0x2a, 0x78, 0x8e],
    [0x21, 0x90, 0x8c],
    [0x22, 0xa8, 0x84],
    [0x43, 0xbf, 0x71],
    [0x7a, 0xd1, 0x51],
    [0xbb, 0xdf, 0x27],
    [0xfd, 0xe7, 0x25],
];

/// The colour of the bottom (t = 0) and top (t = 1) of the map.
pub const BOTTOM: Rgb = VIRIDIS[0];
pub const TOP: Rgb = VIRIDIS[VIRIDIS.len() - 1];

/// Colour of t in [0, 1] (clamped); exactly `BOTTOM` at 0 and `TOP` at 1.
pub fn viridis(t: f64) -> Rgb {
    let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
    let x = t * (VIRIDIS.len() - 1) as f64;
    let k = (x.floor() as usize).min(VIRIDIS.len() - 2);
    let f = x - k as f64;
    let (a, b) = (VIRIDIS[k], VIRIDIS[k + 1]);
    std::array::from_fn(|c| (a[c] as f64 + f * (b[c] as f64 - a[c] as f64)).round() as u8)
}
