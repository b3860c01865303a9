//! The VTU series for ParaView: one unstructured-grid file per frame (particles as VTK_VERTEX
//! cells, FE bodies as VTK_TETRA / VTK_QUADRATIC_TETRA cells, data base64-encoded inline) and a PVD collection that indexes them by time.

use super::{FieldView, OutputErrors, write_atomically};
use crate::correspondence::{Deformation, StressTable};
use crate::integrate::Clock;
use crate::output::FieldTable;
use crate::points::Points;
use bevy_ecs::prelude::*;
use std::fmt::Write as _;
use std::path::PathBuf;

#[derive(Resource, Debug, Clone)]
pub struct FrameWriter {
    pub dir: PathBuf,
    pub stem: String,
    /// (time, file relative to dir) of every frame written.
    pub frames: Vec<(f64, String)>,
}

impl FrameWriter {
    pub fn new(dir: PathBuf, stem: &str) -> Self {
        Self { dir, stem: stem.to_string(), frames: Vec::new() }
    }

    pub fn pvd_path(&self) -> PathBuf {
        self.dir.join(format!("{}.pvd", self.stem))
    }

    fn pvd(&self) -> String {
        let mut s = String::from(
            "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"1.0\" byte_order=\"LittleEndian\">\n  <Collection>\n",
        );
        for (t, file) in &self.frames {
            let _ = writeln!(s, "    <DataSet timestep=\"{t:e}\" part=\"0\" file=\"{file}\"/>");
        }
        s.push_str("  </Collection>\n</VTKFile>\n");
        s
    }
}

const BASE64: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";

fn base64(bytes: &[u8], out: &mut String) {
    for chunk in bytes.chunks(3) {
        let b = [chunk[0], *chunk.get(1).unwrap_or(&0), *chunk.get(2).unwrap_or(&0)];
        let n = (b[0] as u32) << 16 | (b[1] as u32) << 8 | b[2] as u32;
        for k in 0..4 {
            if k <= chunk.len() {
                out.push(BASE64[(n >> (18 - 6 * k) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
}

/// The inverse of `base64` (whitespace is skipped, `=` padding is required only to end the
/// text): for reading our frames back, as `perimpact render` does.
pub fn decode_base64(text: &str) -> Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(text.len() / 4 * 3);
    let (mut acc, mut bits, mut padding) = (0u32, 0u32, 0usize);
    for (k, c) in text.bytes().enumerate() {
        let value = match c {
            b'A'..=b'Z' => c - b'A',
            b'a'..=b'z' => c - b'a' + 26,
            b'0'..=b'9' => c - b'0' + 52,
            b'+' => 62,
            b'/' => 63,
            b'=' => {
                padding += 1;
                continue;
            }
            b' ' | b'\n' | b'\r' | b'\t' => continue,
            other => return Err(format!("invalid base64 character {:?} at offset {k}", other as char)),
        };
        if padding > 0 {
            return Err(format!("base64 data continues after its '=' padding at offset {k}"));
        }
        acc = acc << 6 | value as u32;
        bits += 6;
        if bits >= 8 {
            bits -= 8;
            out.push((acc >> bits) as u8);
            acc &= (1 << bits) - 1;
        }
    }
    // A whole number of 4-character groups leaves 0 bits, or 2 or 4 unused bits with padding.
    if bits >= 6 || padding > 2 || (bits > 0 && acc != 0) {
        return Err("base64 data is truncated".into());
    }
    Ok(out)
}

/// A VTK "binary" inline array: base64 of a UInt64 byte count followed by the data.
fn data_array(out: &mut String, vtk_type: &str, name: &str, components: usize, bytes: &[u8]) {
    let _ = write!(
        out,
        "        <DataArray type=\"{vtk_type}\" Name=\"{name}\" NumberOfComponents=\"{components}\" format=\"binary\">"
    );
    let mut payload = (bytes.len() as u64).to_le_bytes().to_vec();
    payload.extend_from_slice(bytes);
    base64(&payload, out);
    out.push_str("</DataArray>\n");
}

fn f64_bytes(values: impl Iterator<Item = f64>) -> Vec<u8> {
    values.flat_map(f64::to_le_bytes).collect()
}

fn vec3_bytes(values: impl Iterator<Item = glam::DVec3>) -> Vec<u8> {
    values.flat_map(|v| v.to_array()).flat_map(f64::to_le_bytes).collect()
}

/// Per-point and per-cell values of one scalar field. A particle's point and cell carry its
/// own value; an element's cell carries the volume mean over its quadrature points and an FE
/// node the mean of the elements around it (ParaView's smooth nodal picture).
fn scalar_field(view: &FieldView, name: &str, cells: &CellLayout) -> (Vec<f64>, Vec<f64>) {
    let n = view.points.len();
    let mut at_points: Vec<f64> = (0..n).map(|i| view.scalar(name, i).unwrap_or(0.0)).collect();
    let mut at_cells: Vec<f64> = cells.vertices.iter().map(|&i| at_points[i as usize]).collect();
    if let Some(fe) = view.elements {
        for body in &fe.0 {
            // Without the material tables (the last good state of a tripped run) only
            // kinematics are known: element values are written as zero.
            let means = match view.deformation {
                Some(d) => body.element_means(&d.volume, |r| view.scalar(name, r).unwrap_or(0.0)),
                None => vec![0.0; body.elements()],
            };
            at_points[body.nodes.clone()].copy_from_slice(&body.nodal_means(&means));
            at_cells.extend_from_slice(&means);
        }
    }
    (at_points, at_cells)
}

/// The cells of a frame: one vertex per particle, then the elements of each FE body.
struct CellLayout {
    vertices: Vec<u32>,
    connectivity: Vec<i64>,
    offsets: Vec<i64>,
    types: Vec<u8>,
}

impl CellLayout {
    fn new(view: &FieldView) -> Self {
        let n = view.points.len();
        let fe = view.elements.map(|f| f.0.as_slice()).unwrap_or_default();
        let vertices: Vec<u32> =
            (0..n as u32).filter(|i| !fe.iter().any(|b| b.nodes.contains(&(*i as usize)))).collect();
        let mut connectivity: Vec<i64> = vertices.iter().map(|i| *i as i64).collect();
        let mut offsets: Vec<i64> = (1..=vertices.len() as i64).collect();
        let mut types = vec![1u8; vertices.len()];
        for body in fe {
            let nn = body.kind.nodes();
            for e in 0..body.elements() {
                connectivity.extend(body.connectivity[e * nn..(e + 1) * nn].iter().map(|i| *i as i64));
                offsets.push(connectivity.len() as i64);
                types.push(body.kind.vtk_cell_type());
            }
        }
        Self { vertices, connectivity, offsets, types }
    }
}

/// The VTU document of the current state.
pub fn frame_document(view: &FieldView) -> String {
    let pts = view.points;
    let n = pts.len();
    let cells = CellLayout::new(view);
    let with_elements = view.elements.is_some_and(|f| !f.0.is_empty());
    let mut s = String::with_capacity(n * 200);
    let _ = write!(
        s,
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">\n  <UnstructuredGrid>\n    <Piece NumberOfPoints=\"{n}\" NumberOfCells=\"{}\">\n      <Points>\n",
        cells.types.len()
    );
    data_array(&mut s, "Float64", "Points", 3, &vec3_bytes(pts.position.iter().copied()));
    s.push_str("      </Points>\n      <Cells>\n");
    data_array(
        &mut s,
        "Int64",
        "connectivity",
        1,
        &cells.connectivity.iter().flat_map(|i| i.to_le_bytes()).collect::<Vec<_>>(),
    );
    data_array(&mut s, "Int64", "offsets", 1, &cells.offsets.iter().flat_map(|i| i.to_le_bytes()).collect::<Vec<_>>());
    data_array(&mut s, "UInt8", "types", 1, &cells.types);
    s.push_str("      </Cells>\n      <PointData>\n");
    data_array(&mut s, "Float64", "displacement", 3, &vec3_bytes((0..n).map(|i| pts.position[i] - pts.reference[i].x)));
    data_array(&mut s, "Float64", "velocity", 3, &vec3_bytes(pts.velocity.iter().copied()));
    data_array(
        &mut s,
        "Int32",
        "body",
        1,
        &pts.body.iter().flat_map(|b| (*b as i32).to_le_bytes()).collect::<Vec<_>>(),
    );
    let mut names: Vec<String> = ["von_mises", "pressure", "volume_ratio"].map(String::from).to_vec();
    if let Some(fields) = view.fields {
        names.extend(fields.columns.keys().cloned());
    }
    let fields: Vec<(Vec<f64>, Vec<f64>)> = names.iter().map(|name| scalar_field(view, name, &cells)).collect();
    for (name, (at_points, _)) in names.iter().zip(&fields) {
        data_array(&mut s, "Float64", name, 1, &f64_bytes(at_points.iter().copied()));
    }
    s.push_str("      </PointData>\n");
    // Element values are only shown faithfully per cell; particle-only frames need no copy.
    if with_elements {
        s.push_str("      <CellData>\n");
        for (name, (_, at_cells)) in names.iter().zip(&fields) {
            data_array(&mut s, "Float64", name, 1, &f64_bytes(at_cells.iter().copied()));
        }
        s.push_str("      </CellData>\n");
    }
    s.push_str("    </Piece>\n  </UnstructuredGrid>\n</VTKFile>\n");
    s
}

#[allow(clippy::too_many_arguments)]
pub fn write_frame(
    clock: Res<Clock>,
    points: Res<Points>,
    deformation: Option<Res<Deformation>>,
    stress: Option<Res<StressTable>>,
    fields: Option<Res<FieldTable>>,
    elements: Option<Res<crate::fe::FeBodies>>,
    mut writer: ResMut<FrameWriter>,
    mut errors: ResMut<OutputErrors>,
) {
    let view = FieldView {
        points: &points,
        deformation: deformation.as_deref(),
        stress: stress.as_deref(),
        fields: fields.as_deref(),
        elements: elements.as_deref(),
    };
    let relative = format!("frames/{}_{:05}.vtu", writer.stem, writer.frames.len());
    let path = writer.dir.join(&relative);
    let result = std::fs::create_dir_all(writer.dir.join("frames"))
        .and_then(|_| write_atomically(&path, frame_document(&view).as_bytes()))
        .map(|_| writer.frames.push((clock.time, relative)))
        .and_then(|_| write_atomically(&writer.pvd_path(), writer.pvd().as_bytes()));
    if let Err(e) = result {
        errors.0.push(format!("{}: {e}", path.display()));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_decodes_what_it_encodes_for_every_tail_length() {
        let bytes: Vec<u8> = (0..=255u8).chain([0, 1, 254]).collect();
        for len in [0, 1, 2, 3, 4, 5, 100, bytes.len()] {
            let mut text = String::new();
            base64(&bytes[..len], &mut text);
            assert_eq!(decode_base64(&text).unwrap(), &bytes[..len], "length {len}");
        }
        // RFC 4648 test vector.
        assert_eq!(decode_base64("Zm9vYmE=").unwrap(), b"fooba");
        assert!(decode_base64("Zm9vY").is_err());
        assert!(decode_base64("Zm9v*mE=").is_err());
        assert!(decode_base64("Zm=9v").is_err());
    }
}
