//! Reading back the VTU frames and the PVD collection that `output::vtu` writes: just enough
//! XML for our own files (one `<Piece>`, inline `binary` or `ascii` arrays, no compression),
//! with every size checked, so a truncated or foreign file is an error naming the file.

use crate::output::decode_base64;
use glam::DVec3;
use std::path::{Path, PathBuf};

/// One array of `<PointData>`, converted to f64 (exact for our Float64 and Int32 arrays).
#[derive(Debug, Clone, PartialEq)]
pub struct PointArray {
    pub name: String,
    pub components: usize,
    /// Point-major: the components of point i are `values[i * components..][..components]`.
    pub values: Vec<f64>,
}

/// The points and point data of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameData {
    pub file: PathBuf,
    pub positions: Vec<DVec3>,
    pub arrays: Vec<PointArray>,
}

impl FrameData {
    pub fn array(&self, name: &str) -> Option<&PointArray> {
        self.arrays.iter().find(|a| a.name == name)
    }

    /// Every name `scalar_field` accepts: scalar arrays, and for a vector array its magnitude
    /// (`velocity`) and components (`velocity.x`, ...).
    pub fn field_names(&self) -> Vec<String> {
        let mut names = Vec::new();
        for a in &self.arrays {
            names.push(a.name.clone());
            if a.components == 3 {
                names.extend(["x", "y", "z"].iter().map(|c| format!("{}.{c}", a.name)));
            }
        }
        names
    }

    /// One value per point of the field `name` (see `field_names`).
    pub fn scalar_field(&self, name: &str) -> Result<Vec<f64>, String> {
        let (base, component) = match name.rsplit_once('.') {
            Some((base, c @ ("x" | "y" | "z"))) if self.array(name).is_none() => {
                (base, Some(["x", "y", "z"].iter().position(|k| *k == c).unwrap_or(0)))
            }
            _ => (name, None),
        };
        let unknown = || {
            format!(
                "{}: no field '{name}'; the fields here are: {}",
                self.file.display(),
                self.field_names().join(", ")
            )
        };
        let array = self.array(base).ok_or_else(unknown)?;
        let c = array.components;
        match (component, c) {
            (None, 1) => Ok(array.values.clone()),
            (None, _) => Ok(array.values.chunks(c).map(|v| v.iter().map(|x| x * x).sum::<f64>().sqrt()).collect()),
            (Some(k), 3) => Ok(array.values.chunks(3).map(|v| v[k]).collect()),
            (Some(_), _) => Err(unknown()),
        }
    }
}

/// The frames of a PVD collection, in file order, with paths resolved against its folder.
#[derive(Debug, Clone, PartialEq)]
pub struct Collection {
    pub file: PathBuf,
    pub frames: Vec<(f64, PathBuf)>,
}

pub fn read_pvd(path: &Path) -> Result<Collection, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
    let fail = |what: String| format!("{}: {what}", path.display());
    let (root, _) = element(&text, "VTKFile").ok_or_else(|| fail("not a VTK file (no <VTKFile>)".into()))?;
    let kind = attribute(root, "type").map_err(&fail)?;
    if kind.as_deref() != Some("Collection") {
        return Err(fail(format!("not a PVD collection (VTKFile type '{}')", kind.unwrap_or_default())));
    }
    if !text.trim_end().ends_with("</VTKFile>") {
        return Err(fail("no </VTKFile> at the end (truncated file?)".into()));
    }
    let dir = path.parent().unwrap_or(Path::new("."));
    let mut frames = Vec::new();
    for (k, tag) in start_tags(&text, "DataSet").enumerate() {
        let tag = tag.map_err(&fail)?;
        let time = attribute(tag, "timestep").map_err(&fail)?.unwrap_or_default();
        let time = time.parse::<f64>().map_err(|_| fail(format!("DataSet {k}: timestep '{time}' is not a number")))?;
        let file = attribute(tag, "file").map_err(&fail)?.ok_or_else(|| fail(format!("DataSet {k} has no file")))?;
        frames.push((time, dir.join(file)));
    }
    Ok(Collection { file: path.to_path_buf(), frames })
}

pub fn read_vtu(path: &Path) -> Result<FrameData, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
    let text = String::from_utf8(bytes).map_err(|_| format!("{}: not a text VTU file (not UTF-8)", path.display()))?;
    parse_vtu(path, &text).map_err(|e| format!("{}: {e}", path.display()))
}

/// The frame in `text`; errors say what is wrong, without the file name.
pub fn parse_vtu(path: &Path, text: &str) -> Result<FrameData, String> {
    let (root, _) = element(text, "VTKFile").ok_or("not a VTK file (no <VTKFile> element)")?;
    let kind = attribute(root, "type")?;
    if kind.as_deref() != Some("UnstructuredGrid") {
        return Err(format!("not a VTK unstructured grid (VTKFile type '{}')", kind.unwrap_or_default()));
    }
    // Our files are written whole or not at all; a missing end means the file was cut.
    if !text.trim_end().ends_with("</VTKFile>") {
        return Err("no </VTKFile> at the end (truncated file?)".into());
    }
    if let Some(order) = attribute(root, "byte_order")?
        && order != "LittleEndian"
    {
        return Err(format!("byte order {order} is not supported (only LittleEndian)"));
    }
    if let Some(compressor) = attribute(root, "compressor")? {
        return Err(format!("compressed data ({compressor}) is not supported"));
    }
    // VTK's default header is UInt32; our writer says UInt64.
    let header = match attribute(root, "header_type")?.as_deref() {
        None | Some("UInt32") => 4,
        Some("UInt64") => 8,
        Some(other) => return Err(format!("header_type {other} is not supported")),
    };
    if start_tags(text, "Piece").count() != 1 {
        return Err("expected exactly one <Piece>".into());
    }
    let (piece, piece_body) = element(text, "Piece").ok_or("<Piece> is not closed (truncated file?)")?;
    let n = attribute(piece, "NumberOfPoints")?.ok_or("<Piece> has no NumberOfPoints")?;
    let n: usize = n.parse().map_err(|_| format!("NumberOfPoints '{n}' is not a count"))?;
    let (_, points_body) = element(piece_body, "Points").ok_or("no <Points> element (truncated file?)")?;
    let point_arrays = data_arrays(points_body, n, header)?;
    let [points] = point_arrays.as_slice() else {
        return Err(format!("<Points> should hold one DataArray, found {}", point_arrays.len()));
    };
    if points.components != 3 {
        return Err(format!("<Points> has {} components, expected 3", points.components));
    }
    let positions = points.values.chunks(3).map(|p| DVec3::new(p[0], p[1], p[2])).collect();
    let arrays = match element(piece_body, "PointData") {
        Some((_, body)) => data_arrays(body, n, header)?,
        None => Vec::new(),
    };
    Ok(FrameData { file: path.to_path_buf(), positions, arrays })
}

/// Every `<DataArray>` in `body`, each checked to hold `points` tuples.
fn data_arrays(body: &str, points: usize, header: usize) -> Result<Vec<PointArray>, String> {
    let mut arrays = Vec::new();
    let mut rest = body;
    while let Some((attrs, content, after)) = next_element(rest, "DataArray")? {
        rest = after;
        let name = attribute(attrs, "Name")?.unwrap_or_else(|| format!("array {}", arrays.len()));
        let fail = |what: String| format!("DataArray '{name}': {what}");
        let components = match attribute(attrs, "NumberOfComponents")? {
            None => 1,
            Some(c) => c
                .parse::<usize>()
                .ok()
                .filter(|c| *c > 0)
                .ok_or_else(|| fail(format!("bad NumberOfComponents '{c}'")))?,
        };
        let vtk_type = attribute(attrs, "type")?.ok_or_else(|| fail("no type".into()))?;
        let format = attribute(attrs, "format")?.unwrap_or_else(|| "ascii".into());
        let count = points * components;
        let values = match format.as_str() {
            "binary" => decode_binary(content, &vtk_type, count, header).map_err(fail)?,
            "ascii" => decode_ascii(content, count).map_err(fail)?,
            other => return Err(fail(format!("format '{other}' is not supported (only inline binary or ascii)"))),
        };
        arrays.push(PointArray { name, components, values });
    }
    Ok(arrays)
}

fn decode_ascii(content: &str, count: usize) -> Result<Vec<f64>, String> {
    let values = content
        .split_whitespace()
        .map(|w| w.parse::<f64>().map_err(|_| format!("'{w}' is not a number")))
        .collect::<Result<Vec<_>, _>>()?;
    if values.len() != count {
        return Err(format!("holds {} values, expected {count}", values.len()));
    }
    Ok(values)
}

fn decode_binary(content: &str, vtk_type: &str, count: usize, header: usize) -> Result<Vec<f64>, String> {
    let width = match vtk_type {
        "Int8" | "UInt8" => 1,
        "Int16" | "UInt16" => 2,
        "Int32" | "UInt32" | "Float32" => 4,
        "Int64" | "UInt64" | "Float64" => 8,
        other => return Err(format!("type '{other}' is not supported")),
    };
    let bytes = decode_base64(content)?;
    if bytes.len() < header {
        return Err(format!("{} bytes of data, shorter than its {header}-byte size header", bytes.len()));
    }
    let (head, data) = bytes.split_at(header);
    let declared = head.iter().rev().fold(0u64, |acc, b| acc << 8 | *b as u64);
    if declared != data.len() as u64 {
        return Err(format!("the header declares {declared} bytes but {} follow (truncated file?)", data.len()));
    }
    if data.len() != count * width {
        return Err(format!("{} bytes of {vtk_type}, expected {} ({count} values)", data.len(), count * width));
    }
    let value = |b: &[u8]| -> f64 {
        let mut raw = [0u8; 8];
        raw[..width].copy_from_slice(b);
        match vtk_type {
            "Int8" => b[0] as i8 as f64,
            "UInt8" => b[0] as f64,
            "Int16" => i16::from_le_bytes([b[0], b[1]]) as f64,
            "UInt16" => u16::from_le_bytes([b[0], b[1]]) as f64,
            "Int32" => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            "UInt32" => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            "Float32" => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            "Int64" => i64::from_le_bytes(raw) as f64,
            "UInt64" => u64::from_le_bytes(raw) as f64,
            _ => f64::from_le_bytes(raw),
        }
    };
    Ok(data.chunks(width).map(value).collect())
}

/// Position just after the name of a `<tag` start, if the next `<tag` in `text` starts one
/// (the name is followed by white space, `>` or `/`).
fn find_start(text: &str, tag: &str) -> Option<(usize, usize)> {
    let pattern = format!("<{tag}");
    let mut from = 0;
    while let Some(k) = text[from..].find(&pattern) {
        let start = from + k;
        let after = start + pattern.len();
        match text.as_bytes().get(after) {
            Some(b' ' | b'\t' | b'\n' | b'\r' | b'>' | b'/') => return Some((start, after)),
            _ => from = after,
        }
    }
    None
}

/// The attribute text of every `<tag ...>` in `text`.
fn start_tags<'a>(text: &'a str, tag: &'a str) -> impl Iterator<Item = Result<&'a str, String>> + 'a {
    let mut rest = text;
    std::iter::from_fn(move || {
        let (_, after) = find_start(rest, tag)?;
        let Some(end) = rest[after..].find('>') else {
            rest = "";
            return Some(Err(format!("<{tag}> is not closed (truncated file?)")));
        };
        let attrs = rest[after..after + end].trim_end_matches('/');
        rest = &rest[after + end + 1..];
        Some(Ok(attrs))
    })
}

/// The next `<tag attrs>content</tag>` in `text`: (attrs, content, text after it); None when
/// there is no further `<tag`.
fn next_element<'a>(text: &'a str, tag: &str) -> Result<Option<(&'a str, &'a str, &'a str)>, String> {
    let Some((_, after)) = find_start(text, tag) else {
        return Ok(None);
    };
    let end = text[after..].find('>').ok_or(format!("<{tag}> is not closed (truncated file?)"))? + after;
    let attrs = &text[after..end];
    if let Some(attrs) = attrs.strip_suffix('/') {
        return Ok(Some((attrs, "", &text[end + 1..])));
    }
    let close = format!("</{tag}>");
    let stop = text[end + 1..].find(&close).ok_or(format!("<{tag}> has no {close} (truncated file?)"))? + end + 1;
    Ok(Some((attrs, &text[end + 1..stop], &text[stop + close.len()..])))
}

/// The first `<tag>` element of `text`: (attrs, content); content is everything up to the end
/// of the text when the element is not closed (the caller finds what is missing inside).
fn element<'a>(text: &'a str, tag: &str) -> Option<(&'a str, &'a str)> {
    let (_, after) = find_start(text, tag)?;
    let end = text[after..].find('>')? + after;
    let close = format!("</{tag}>");
    let content = &text[end + 1..];
    Some((text[after..end].trim_end_matches('/'), content.find(&close).map_or(content, |stop| &content[..stop])))
}

/// The value of attribute `name` in the attribute text of a start tag.
fn attribute(attrs: &str, name: &str) -> Result<Option<String>, String> {
    let mut rest = attrs.trim_start();
    while !rest.is_empty() {
        let eq = rest.find('=').ok_or(format!("malformed attributes '{}'", attrs.trim()))?;
        let key = rest[..eq].trim();
        let value_start = rest[eq + 1..].trim_start();
        let quote = value_start.chars().next().filter(|q| *q == '"' || *q == '\'');
        let quote = quote.ok_or(format!("attribute {key} is not quoted"))?;
        let close = value_start[1..].find(quote).ok_or(format!("attribute {key} is not closed"))?;
        if key == name {
            return Ok(Some(value_start[1..1 + close].to_string()));
        }
        rest = value_start[close + 2..].trim_start();
    }
    Ok(None)
}
