//! Drawing one frame: particles projected on a view plane as filled discs coloured by a field
//! (far ones first, so near ones cover them), a colour bar, and its labels.

use super::colormap::{Rgb, viridis};
use super::read::FrameData;
use crate::plot::PngRenderer;
use glam::DVec3;
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use resvg::tiny_skia::{FillRule, Paint, PathBuilder, Pixmap, Rect, Transform};
use std::fmt::Write as _;
use std::num::NonZero;

/// Where the camera looks from; every view is right-handed (right × up = toward the viewer).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum View {
    /// Looking down −z: x to the right, y up.
    Top,
    /// Looking along +y: x to the right, z up.
    Front,
    /// Looking along −x: y to the right, z up.
    Side,
}

impl View {
    pub fn parse(text: &str) -> Result<Self, String> {
        match text {
            "top" => Ok(View::Top),
            "front" => Ok(View::Front),
            "side" => Ok(View::Side),
            other => Err(format!("--view '{other}': expected top, front or side")),
        }
    }

    /// (right, up, toward the viewer) in world axes.
    fn axes(self) -> (DVec3, DVec3, DVec3) {
        match self {
            View::Top => (DVec3::X, DVec3::Y, DVec3::Z),
            View::Front => (DVec3::X, DVec3::Z, DVec3::NEG_Y),
            View::Side => (DVec3::Y, DVec3::Z, DVec3::X),
        }
    }
}

/// Only the particles within `thickness / 2` of the plane `axis = value` (current positions).
#[derive(Debug, Clone, PartialEq)]
pub struct Section {
    /// 0, 1, 2 for x, y, z.
    pub axis: usize,
    pub value: f64,
    /// Default: one particle spacing (twice the disc radius where the spacing is unknown).
    pub thickness: Option<f64>,
}

impl Section {
    /// `AXIS=VALUE` or `AXIS=VALUE,thickness=T`, AXIS one of x, y, z, lengths in metres.
    pub fn parse(text: &str) -> Result<Self, String> {
        let usage = || format!("--section '{text}': expected AXIS=VALUE[,thickness=T] with AXIS x, y or z (metres)");
        let mut parts = text.split(',');
        let (axis, value) = parts.next().and_then(|p| p.split_once('=')).ok_or_else(usage)?;
        let axis = ["x", "y", "z"].iter().position(|a| *a == axis.trim()).ok_or_else(usage)?;
        let value = value.trim().parse::<f64>().ok().filter(|v| v.is_finite()).ok_or_else(usage)?;
        let thickness = match parts.next() {
            None => None,
            Some(p) => {
                let t = p.trim().strip_prefix("thickness=").ok_or_else(usage)?;
                let t = t.parse::<f64>().map_err(|_| usage())?;
                if !(t > 0.0 && t.is_finite()) {
                    return Err(format!("--section '{text}': the thickness must be a positive length, got {t}"));
                }
                Some(t)
            }
        };
        if parts.next().is_some() {
            return Err(usage());
        }
        Ok(Section { axis, value, thickness })
    }
}

/// Particles whose `field` is above (or below) `threshold`, drawn last in a colour outside the
/// map so that they show through whatever covers them (cracks, failed particles).
#[derive(Debug, Clone, PartialEq)]
pub struct Highlight {
    pub field: String,
    pub above: bool,
    pub threshold: f64,
}

/// The colour of highlighted particles: a red that viridis does not contain.
pub const HIGHLIGHT: Rgb = [0xd6, 0x27, 0x28];

impl Highlight {
    /// `FIELD>VALUE` or `FIELD<VALUE`.
    pub fn parse(text: &str) -> Result<Self, String> {
        let (k, above) = match (text.find('>'), text.find('<')) {
            (Some(k), None) => (k, true),
            (None, Some(k)) => (k, false),
            _ => return Err(format!("--highlight '{text}': expected FIELD>VALUE or FIELD<VALUE")),
        };
        let (field, threshold) = (text[..k].trim(), text[k + 1..].trim());
        let threshold =
            threshold.parse::<f64>().ok().filter(|t| t.is_finite() && !field.is_empty()).ok_or_else(|| {
                format!("--highlight '{text}': expected FIELD>VALUE or FIELD<VALUE with VALUE a number")
            })?;
        Ok(Highlight { field: field.to_string(), above, threshold })
    }

    fn selects(&self, value: f64) -> bool {
        if self.above { value > self.threshold } else { value < self.threshold }
    }
}

/// `MIN,MAX` for fixed colour limits (the same colours across frames).
pub fn parse_range(text: &str) -> Result<(f64, f64), String> {
    let parsed =
        text.split_once(',').and_then(|(a, b)| Some((a.trim().parse::<f64>().ok()?, b.trim().parse::<f64>().ok()?)));
    match parsed {
        Some((lo, hi)) if lo.is_finite() && hi.is_finite() && lo < hi => Ok((lo, hi)),
        _ => Err(format!("--range '{text}': expected MIN,MAX with MIN < MAX")),
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct RenderOptions {
    pub field: String,
    pub view: View,
    pub section: Option<Section>,
    /// Width of the whole picture (particles and colour bar), pixels.
    pub width: u32,
    /// Disc radius in metres; default h / sqrt(2), h the median nearest-neighbour distance of
    /// the reference positions: the disc that covers its cell of a cubic lattice, so intact
    /// material looks solid and a crack shows once it opens by more than about 0.4 h.
    pub radius: Option<f64>,
    pub highlight: Option<Highlight>,
    /// Colour limits; default the field's min and max over the drawn particles.
    pub range: Option<(f64, f64)>,
    /// Lines under the field name (frame and time), separated by '\n'.
    pub caption: Option<String>,
}

impl RenderOptions {
    pub fn new(field: &str) -> Self {
        Self {
            field: field.to_string(),
            view: View::Top,
            section: None,
            width: 800,
            radius: None,
            highlight: None,
            range: None,
            caption: None,
        }
    }
}

/// World to pixel: the view's (right, up) coordinates scaled and shifted into the picture.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Projection {
    right: DVec3,
    up: DVec3,
    /// Pixels per metre.
    pub scale: f64,
    /// Pixel of the world origin (y grows downward).
    x0: f64,
    y0: f64,
}

impl Projection {
    /// Pixel coordinates of `p`; the pixel holding it is (floor(x), floor(y)).
    pub fn pixel(&self, p: DVec3) -> (f64, f64) {
        (self.x0 + self.scale * p.dot(self.right), self.y0 - self.scale * p.dot(self.up))
    }
}

pub struct Picture {
    pub png: Vec<u8>,
    pub width: u32,
    pub height: u32,
    pub projection: Projection,
    /// Colour limits: `min` is the bottom colour of the map, `max` the top.
    pub range: (f64, f64),
    /// Disc radius, metres.
    pub radius: f64,
    /// Particles drawn (in the section), of which highlighted.
    pub drawn: usize,
    pub highlighted: usize,
}

/// The particle spacing: the median distance from a particle to its nearest neighbour in the
/// reference configuration (position − displacement) where the frame has one, which does not
/// change as the body deforms or breaks. A sample of particles is enough for a median.
fn estimate_spacing(frame: &FrameData) -> Option<f64> {
    let reference: Vec<[f64; 3]> = match frame.array("displacement").filter(|a| a.components == 3) {
        Some(d) => {
            frame.positions.iter().zip(d.values.chunks(3)).map(|(p, u)| [p.x - u[0], p.y - u[1], p.z - u[2]]).collect()
        }
        None => frame.positions.iter().map(|p| p.to_array()).collect(),
    };
    if reference.len() < 2 || reference.iter().flatten().any(|x| !x.is_finite()) {
        return None;
    }
    let tree: ImmutableKdTree<f64, 3> = ImmutableKdTree::new_from_slice(&reference).ok()?;
    let stride = reference.len().div_ceil(4096);
    let mut distances: Vec<f64> = reference
        .iter()
        .step_by(stride)
        .filter_map(|p| {
            let found = tree.query(p).nearest_n::<SquaredEuclidean<f64>>(NonZero::new(2)?).execute();
            // The nearest is the point itself (distance 0), or a duplicate of it.
            found.iter().map(|n| n.distance.sqrt()).find(|d| *d > 0.0)
        })
        .collect();
    if distances.is_empty() {
        return None;
    }
    distances.sort_by(f64::total_cmp);
    Some(distances[distances.len() / 2])
}

fn value_label(v: f64) -> String {
    let a = v.abs();
    if v == 0.0 {
        "0".into()
    } else if (1e-2..1e4).contains(&a) {
        let decimals = (3 - a.log10().floor() as i32).max(0) as usize;
        format!("{v:.decimals$}")
    } else {
        format!("{v:.3e}")
    }
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

fn paint(rgb: Rgb) -> Paint<'static> {
    let mut paint = Paint::default();
    paint.set_color_rgba8(rgb[0], rgb[1], rgb[2], 255);
    paint.anti_alias = true;
    paint
}

/// Colour of a value: NaN grey, otherwise viridis over `range` (the middle of the map when
/// the range is a single value).
fn colour(value: f64, (lo, hi): (f64, f64)) -> Rgb {
    if !value.is_finite() {
        return [0x99, 0x99, 0x99];
    }
    viridis(if hi > lo { (value - lo) / (hi - lo) } else { 0.5 })
}

pub fn render_frame(frame: &FrameData, options: &RenderOptions, fonts: &PngRenderer) -> Result<Picture, String> {
    let file = frame.file.display();
    let values = frame.scalar_field(&options.field)?;
    let highlight_values = match &options.highlight {
        Some(h) => Some(frame.scalar_field(&h.field)?),
        None => None,
    };
    let spacing = estimate_spacing(frame);
    let radius = match options.radius {
        Some(r) if r > 0.0 && r.is_finite() => r,
        Some(r) => return Err(format!("--radius must be a positive length in metres, got {r}")),
        None => {
            std::f64::consts::FRAC_1_SQRT_2
                * spacing.ok_or_else(|| {
                    format!(
                        "{file}: cannot estimate the particle spacing from {} particle(s); give --radius",
                        frame.positions.len()
                    )
                })?
        }
    };
    let selected: Vec<usize> = match &options.section {
        None => (0..frame.positions.len()).collect(),
        Some(s) => {
            let half = 0.5 * s.thickness.or(spacing).unwrap_or(2.0 * radius);
            (0..frame.positions.len()).filter(|i| (frame.positions[*i][s.axis] - s.value).abs() <= half).collect()
        }
    };
    if selected.is_empty() {
        let what = match &options.section {
            Some(s) => {
                let (lo, hi) = frame
                    .positions
                    .iter()
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p[s.axis]), b.max(p[s.axis])));
                format!(
                    "no particle lies in the section {}={} (particles span {lo:e} to {hi:e} m along it)",
                    ["x", "y", "z"][s.axis],
                    s.value
                )
            }
            None => "the frame has no particles".into(),
        };
        return Err(format!("{file}: {what}"));
    }
    let range = options.range.unwrap_or_else(|| {
        selected
            .iter()
            .map(|i| values[*i])
            .filter(|v| v.is_finite())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)))
    });
    let range = if range.0 <= range.1 { range } else { (f64::NAN, f64::NAN) };

    // Layout: particles on the left, the colour bar and its labels in a panel on the right.
    let width = options.width;
    let font = (width as f64 / 60.0).clamp(9.0, 20.0);
    let panel = (9.5 * font).ceil();
    let margin = font;
    if (width as f64) < panel + 2.0 * margin + 16.0 {
        return Err(format!("--width {width} is too small: at least {} pixels", (panel + 2.0 * margin + 16.0) as u32));
    }
    let (right, up, toward) = options.view.axes();
    let (mut u0, mut u1, mut v0, mut v1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for i in &selected {
        let (u, v) = (frame.positions[*i].dot(right), frame.positions[*i].dot(up));
        (u0, u1, v0, v1) = (u0.min(u), u1.max(u), v0.min(v), v1.max(v));
    }
    if ![u0, u1, v0, v1].iter().all(|x| x.is_finite()) {
        return Err(format!("{file}: particle positions are not finite"));
    }
    let (du, dv) = (u1 - u0 + 2.0 * radius, v1 - v0 + 2.0 * radius);
    let plot_width = width as f64 - panel;
    // Tall subjects are shrunk so that the picture is at most four times as high as wide.
    let max_height = 4.0 * width as f64;
    let scale = ((plot_width - 2.0 * margin) / du).min((max_height - 2.0 * margin) / dv);
    let height = (dv * scale + 2.0 * margin).max(14.0 * font).ceil().min(max_height);
    let x0 = (plot_width - du * scale) / 2.0 + (radius - u0) * scale;
    let y0 = (height - dv * scale) / 2.0 + (v1 + radius) * scale;
    let projection = Projection { right, up, scale, x0, y0 };
    let height = height as u32;

    let mut pixmap = Pixmap::new(width, height).ok_or_else(|| format!("cannot make a {width} x {height} picture"))?;
    pixmap.fill(resvg::tiny_skia::Color::WHITE);
    let (highlighted, plain): (Vec<usize>, Vec<usize>) = selected
        .iter()
        .partition(|i| matches!((&options.highlight, &highlight_values), (Some(h), Some(v)) if h.selects(v[**i])));
    let pixel_radius = (radius * scale).max(0.75) as f32;
    let mut draw = |order: &[usize], colour_of: &dyn Fn(usize) -> Rgb| {
        let mut order = order.to_vec();
        // Painter's order: far particles first (stable, so ties keep the file order).
        order.sort_by(|a, b| frame.positions[*a].dot(toward).total_cmp(&frame.positions[*b].dot(toward)));
        for i in order {
            let (x, y) = projection.pixel(frame.positions[i]);
            if let Some(circle) = PathBuilder::from_circle(x as f32, y as f32, pixel_radius) {
                pixmap.fill_path(&circle, &paint(colour_of(i)), FillRule::Winding, Transform::identity(), None);
            }
        }
    };
    draw(&plain, &|i| colour(values[i], range));
    draw(&highlighted, &|_| HIGHLIGHT);

    // Colour bar: one row of pixels per colour, top row exactly the top of the map.
    let bar_x = plot_width + margin;
    let bar_w = 1.2 * font;
    let bar_top = (margin + 3.6 * font).round();
    let legend = if options.highlight.is_some() { 2.2 * font } else { 0.0 };
    let bar_bottom = (height as f64 - margin - legend).round();
    let rows = (bar_bottom - bar_top).max(2.0);
    for k in 0..rows as u32 {
        let t = 1.0 - k as f64 / (rows - 1.0);
        if let Some(rect) = Rect::from_xywh(bar_x as f32, (bar_top + k as f64) as f32, bar_w as f32, 1.0) {
            pixmap.fill_rect(rect, &paint(viridis(t)), Transform::identity(), None);
        }
    }
    let text_x = bar_x + bar_w + 0.4 * font;
    let mut svg = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{width}\" height=\"{height}\" font-family=\"sans-serif\" font-size=\"{font:.1}\">\n"
    );
    let _ = writeln!(
        svg,
        "<rect x=\"{bar_x:.1}\" y=\"{bar_top:.1}\" width=\"{bar_w:.1}\" height=\"{rows:.1}\" fill=\"none\" stroke=\"black\" stroke-width=\"0.5\"/>"
    );
    let _ = writeln!(
        svg,
        "<text x=\"{bar_x:.1}\" y=\"{:.1}\" font-weight=\"bold\">{}</text>",
        margin + font,
        escape(&options.field)
    );
    for (k, line) in options.caption.iter().flat_map(|c| c.lines()).take(2).enumerate() {
        let y = margin + (2.1 + 0.9 * k as f64) * font;
        let _ = writeln!(
            svg,
            "<text x=\"{bar_x:.1}\" y=\"{y:.1}\" font-size=\"{:.1}\">{}</text>",
            0.8 * font,
            escape(line)
        );
    }
    let _ = writeln!(svg, "<text x=\"{text_x:.1}\" y=\"{:.1}\">{}</text>", bar_top + 0.8 * font, value_label(range.1));
    let _ = writeln!(svg, "<text x=\"{text_x:.1}\" y=\"{:.1}\">{}</text>", bar_bottom, value_label(range.0));
    if let Some(h) = &options.highlight {
        let y = height as f64 - margin - 0.6 * font;
        let [r, g, b] = HIGHLIGHT;
        let _ = writeln!(
            svg,
            "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"{:.1}\" fill=\"#{r:02x}{g:02x}{b:02x}\"/><text x=\"{text_x:.1}\" y=\"{:.1}\" font-size=\"{:.1}\">{} {} {}</text>",
            bar_x + 0.5 * bar_w,
            y - 0.3 * font,
            0.4 * font,
            y,
            0.8 * font,
            escape(&h.field),
            if h.above { "&gt;" } else { "&lt;" },
            h.threshold
        );
    }
    svg.push_str("</svg>\n");
    fonts.draw_over(&svg, &mut pixmap)?;
    let png = pixmap.encode_png().map_err(|e| format!("encoding the picture: {e}"))?;
    Ok(Picture { png, width, height, projection, range, radius, drawn: selected.len(), highlighted: highlighted.len() })
}
