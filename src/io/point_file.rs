//! Point files: a particle body given as its points with their volumes (a point cloud from a
//! CAD part or another code's discretisation, as Peridigm's text discretisation gives them).
//!
//! - CSV: a header row naming at least the columns `x`, `y`, `z` and `volume` (any order;
//!   other columns are ignored), then one point a row, in metres and cubic metres.
//! - VTU: the points of a VTK unstructured grid, with a one-component point array `volume`
//!   (meshio, ParaView or VTK write these; read by the frames' reader, `render::read`).
//!
//! Every problem is an error naming the file, and for CSV the line and column.

use glam::DVec3;
use std::path::Path;

/// The points of a body and the volume of each.
#[derive(Debug, Clone, PartialEq)]
pub struct PointCloud {
    pub positions: Vec<DVec3>,
    pub volumes: Vec<f64>,
}

/// Reads a point file: `.vtu` by its extension, anything else as CSV.
pub fn read_points(path: &Path) -> Result<PointCloud, String> {
    let cloud = if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("vtu")) {
        read_vtu_points(path)?
    } else {
        read_csv_points(path)?
    };
    if cloud.positions.is_empty() {
        return Err(format!("{}: the file holds no point", path.display()));
    }
    Ok(cloud)
}

const COLUMNS: [&str; 4] = ["x", "y", "z", "volume"];

fn read_csv_points(path: &Path) -> Result<PointCloud, String> {
    let file = path.display();
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .comment(Some(b'#'))
        .from_path(path)
        .map_err(|e| format!("{file}: cannot read the point file: {e}"))?;
    let header = reader.headers().map_err(|e| format!("{file}: line 1: {e}"))?.clone();
    let mut column = [0usize; 4];
    for (k, name) in COLUMNS.iter().enumerate() {
        column[k] = header.iter().position(|h| h.eq_ignore_ascii_case(name)).ok_or_else(|| {
            format!(
                "{file}: line 1: no column '{name}'; a point file's header names x, y, z and volume (found: {})",
                header.iter().collect::<Vec<_>>().join(", ")
            )
        })?;
    }
    let mut cloud = PointCloud { positions: Vec::new(), volumes: Vec::new() };
    for record in reader.records() {
        let record = record.map_err(|e| {
            let line = e.position().map_or(String::new(), |p| format!("line {}: ", p.line()));
            format!("{file}: {line}{e}")
        })?;
        let line = record.position().map_or(0, |p| p.line());
        let mut values = [0.0; 4];
        for (k, name) in COLUMNS.iter().enumerate() {
            let text = record.get(column[k]).unwrap_or("");
            values[k] = text
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| format!("{file}: line {line}, column '{name}': '{text}' is not a finite number"))?;
        }
        if values[3] <= 0.0 {
            return Err(format!("{file}: line {line}, column 'volume': {} is not a positive volume (m^3)", values[3]));
        }
        cloud.positions.push(DVec3::new(values[0], values[1], values[2]));
        cloud.volumes.push(values[3]);
    }
    Ok(cloud)
}

fn read_vtu_points(path: &Path) -> Result<PointCloud, String> {
    let file = path.display();
    let frame = crate::render::read_vtu(path)?;
    let names = || frame.arrays.iter().map(|a| a.name.as_str()).collect::<Vec<_>>().join(", ");
    let volume = frame
        .array("volume")
        .ok_or_else(|| format!("{file}: no point array 'volume' (the arrays here: {})", names()))?;
    if volume.components != 1 {
        return Err(format!("{file}: point array 'volume' has {} components, expected 1", volume.components));
    }
    if let Some((i, p)) = frame.positions.iter().enumerate().find(|(_, p)| !p.is_finite()) {
        return Err(format!("{file}: point {i} at {p} is not finite"));
    }
    if let Some((i, v)) = volume.values.iter().enumerate().find(|(_, v)| !(v.is_finite() && **v > 0.0)) {
        return Err(format!("{file}: point {i}: volume {v} is not a positive volume (m^3)"));
    }
    Ok(PointCloud { positions: frame.positions.clone(), volumes: volume.values.clone() })
}
