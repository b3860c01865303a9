//! Gmsh MSH 4.1 files: reading tetrahedral meshes made with Gmsh (body-fitted surfaces the
//! built-in voxel mesher cannot give) and writing the built-in mesher's meshes so they can be
//! shipped, inspected in Gmsh and read back unchanged.
//!
//! # What the reader takes
//!
//! - MSH **4.1** only, ASCII (`4.1 0 8`) and binary (`4.1 1 8`: size_t of 8 bytes, the
//!   little-endian check integer `1` after the header line; the data-size of ASCII files is
//!   not used). Big-endian binary files, MSH 2.x, 3.x and 4.0 are refused with a message
//!   saying how to re-export (`Mesh.MshFileVersion = 4.1`, or `gmsh -3 -format msh41`).
//! - `$MeshFormat` must come first. `$PhysicalNames` (optional) gives `physical_names`.
//!   `$Entities` (optional) is parsed to keep each volume's first physical tag.
//!   `$PartitionedEntities` is refused (partitioned meshes are not supported: export before
//!   partitioning). `$Nodes` and `$Elements` (repeated sections are merged); every other
//!   section (`$Comments`, `$NodeData`, `$Periodic`, ...) is skipped to its `$End` line.
//! - Nodes: entity blocks in any order, tags sparse and unordered, parametric coordinates
//!   skipped. Only nodes used by tetrahedra are kept, renumbered densely in **ascending tag
//!   order** (so a file written by [`write_msh`] reads back with the same node indices).
//! - Elements: 4-node (type 4) and 10-node (type 11) tetrahedra are kept, in file order;
//!   points, lines, triangles, quadrangles and their higher-order forms are skipped (binary
//!   files: the types listed in `element_type`, whose node counts are known; ASCII files:
//!   any lower-dimensional type, line by line). Any other 3D type (hexahedra, prisms,
//!   pyramids, tet20, ...) is an error naming the type, as is a file mixing tet4 and tet10,
//!   an element whose Jacobian is not positive at a quadrature point (inverted or flat:
//!   named by its element tag), and a file with no tets.
//! - Node order becomes VTK's (see `element.rs`): Gmsh numbers the mid-edge nodes of the
//!   10-node tet on edges (0,1), (1,2), (2,0), (3,0), (3,2), (3,1) (Gmsh reference manual,
//!   "Node ordering"; `MTetrahedron::edges_tetra` in Gmsh's source), VTK on (0,1), (1,2),
//!   (0,2), (0,3), (1,3), (2,3): the same edges except that nodes 8 and 9 trade places (the
//!   permutation meshio applies, `_gmsh_to_meshio_order["tetra10"] = [0..7, 9, 8]`).
//!   Orientation (0,2) vs (2,0) does not matter for a mid-edge node.
//! - Physical tags: each element gets the first physical tag of its volume entity from
//!   `$Entities`, 0 if the file has none for it.
//!
//! Every problem is a [`MeshError`] naming the file, the line (ASCII) or byte offset
//! (binary), the section, the field and what is wrong; no input panics, and no count read
//! from the file allocates more than the rest of the file could hold.
//!
//! # What the writer gives
//!
//! [`write_msh`] writes MSH 4.1, ASCII or binary, with one volume entity (tag 1) in the
//! physical group 1 named "body", node tags 1..=n in mesh order, element tags 1..=m, tet10
//! nodes in Gmsh order. Coordinates are written exactly (shortest round-trip decimal in
//! ASCII), so writing and reading back gives bit-identical nodes.

use super::element::{TetKind, quadrature_data};
use super::mesh::TetMesh;
use glam::DVec3;
use std::collections::HashMap;
use std::fmt;
use std::path::Path;

/// A tetrahedral mesh read from a Gmsh file.
#[derive(Debug, Clone)]
pub struct GmshMesh {
    /// Nodes used by the tets, in ascending Gmsh tag order; elements in VTK node order.
    pub mesh: TetMesh,
    pub kind: TetKind,
    /// Per element: the first physical tag of its volume entity, 0 if none.
    pub physical: Vec<i32>,
    /// `$PhysicalNames` entries: (dimension, physical tag, name).
    pub physical_names: Vec<(i32, i32, String)>,
}

/// Where in the file a problem is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Location {
    /// 1-based line of an ASCII file.
    Line(usize),
    /// Byte offset into a binary file (lines mean nothing once binary data has started).
    Byte(usize),
    /// The file as a whole (cannot be read, a section is missing, no tets).
    File,
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Location::Line(line) => write!(f, ":{line}: "),
            Location::Byte(offset) => write!(f, ": byte {offset}: "),
            Location::File => write!(f, ": "),
        }
    }
}

/// Any problem with a mesh file, located by file, line or byte, section and field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file}{location}{}{message}", place(.section, .field))]
pub struct MeshError {
    pub file: String,
    pub location: Location,
    /// `$Nodes`, `$Elements`, ...; empty when the problem is not inside a section.
    pub section: String,
    pub field: String,
    pub message: String,
}

fn place(section: &str, field: &str) -> String {
    match (section.is_empty(), field.is_empty()) {
        (true, _) => String::new(),
        (false, true) => format!("{section}: "),
        (false, false) => format!("{section}, {field}: "),
    }
}

/// Reads a tetrahedral mesh from a Gmsh MSH 4.1 file (ASCII or binary).
pub fn read_msh(path: &Path) -> Result<GmshMesh, MeshError> {
    let file = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| MeshError {
        file: file.clone(),
        location: Location::File,
        section: String::new(),
        field: String::new(),
        message: format!("cannot read the mesh: {e}"),
    })?;
    parse_msh(&file, &bytes)
}

/// Parses the bytes of an MSH 4.1 file; `file` names it in errors.
pub fn parse_msh(file: &str, bytes: &[u8]) -> Result<GmshMesh, MeshError> {
    let mut parser = Parser { file, bytes, pos: 0, binary: false, section: String::new() };
    let raw = parser.read_sections()?;
    parser.assemble(raw)
}

/// Writes `mesh` as an MSH 4.1 file, atomically (a reader never sees half a file).
pub fn write_msh(path: &Path, mesh: &TetMesh, kind: TetKind, binary: bool) -> std::io::Result<()> {
    crate::atomic::write_atomically(path, &encode_msh(mesh, kind, binary)?)
}

/// VTK slot k of a 10-node tet holds Gmsh's node `TET10_GMSH_TO_VTK[k]`. The permutation is
/// its own inverse (one swap), so the writer uses it the other way too. Sources in the
/// module comment.
const TET10_GMSH_TO_VTK: [usize; 10] = [0, 1, 2, 3, 4, 5, 6, 7, 9, 8];

const GMSH_TET4: i32 = 4;
const GMSH_TET10: i32 = 11;

/// What the reader does with an element type.
enum ElementType {
    Tet(TetKind),
    /// A 0-2D element (or the volume of another kind) with this many nodes, skipped.
    Skip(usize),
    /// A 3D element other than tet4/tet10.
    Unsupported(&'static str),
    Unknown,
}

/// Gmsh element types (reference manual, "MSH file format", elementType list), as far as the
/// reader needs them: node counts to skip the lower-dimensional ones in binary files.
fn element_type(code: i32) -> ElementType {
    use ElementType::*;
    match code {
        GMSH_TET4 => Tet(TetKind::Tet4),
        GMSH_TET10 => Tet(TetKind::Tet10),
        15 => Skip(1),  // point
        1 => Skip(2),   // 2-node line
        8 => Skip(3),   // 3-node line
        26 => Skip(4),  // 4-node line
        27 => Skip(5),  // 5-node line
        28 => Skip(6),  // 6-node line
        2 => Skip(3),   // 3-node triangle
        9 => Skip(6),   // 6-node triangle
        20 => Skip(9),  // 9-node triangle
        21 => Skip(10), // 10-node triangle
        22 => Skip(12), // 12-node triangle
        23 => Skip(15), // 15-node triangle
        24 => Skip(15), // 15-node incomplete triangle
        25 => Skip(21), // 21-node triangle
        3 => Skip(4),   // 4-node quadrangle
        16 => Skip(8),  // 8-node quadrangle
        10 => Skip(9),  // 9-node quadrangle
        5 => Unsupported("8-node hexahedron"),
        17 => Unsupported("20-node hexahedron"),
        12 => Unsupported("27-node hexahedron"),
        92 => Unsupported("64-node hexahedron"),
        93 => Unsupported("125-node hexahedron"),
        6 => Unsupported("6-node prism"),
        18 => Unsupported("15-node prism"),
        13 => Unsupported("18-node prism"),
        7 => Unsupported("5-node pyramid"),
        19 => Unsupported("13-node pyramid"),
        14 => Unsupported("14-node pyramid"),
        29 => Unsupported("20-node tetrahedron"),
        30 => Unsupported("35-node tetrahedron"),
        31 => Unsupported("56-node tetrahedron"),
        _ => Unknown,
    }
}

/// A node as listed in `$Nodes`.
struct RawNode {
    tag: u64,
    at: usize,
    position: DVec3,
}

/// A tet as listed in `$Elements`, node tags in Gmsh order.
struct RawElement {
    tag: u64,
    at: usize,
    entity: i32,
    kind: TetKind,
    nodes: [u64; 10],
}

#[derive(Default)]
struct RawFile {
    physical_names: Vec<(i32, i32, String)>,
    /// Volume entity tag -> its first physical tag.
    volume_physical: HashMap<i32, i32>,
    nodes: Vec<RawNode>,
    elements: Vec<RawElement>,
    saw_nodes: bool,
    saw_elements: bool,
}

struct Parser<'a> {
    file: &'a str,
    bytes: &'a [u8],
    pos: usize,
    binary: bool,
    section: String,
}

type Parsed<T> = Result<T, MeshError>;

fn is_space(b: u8) -> bool {
    matches!(b, b' ' | b'\t' | b'\r' | b'\n')
}

/// A token as it may be quoted in a message: lossy, and short.
fn shown(token: &[u8]) -> String {
    let text = String::from_utf8_lossy(token);
    if text.chars().count() > 40 {
        format!("{}...", text.chars().take(40).collect::<String>())
    } else {
        text.into_owned()
    }
}

impl<'a> Parser<'a> {
    fn location(&self, at: usize) -> Location {
        if self.binary {
            Location::Byte(at)
        } else {
            let at = at.min(self.bytes.len());
            Location::Line(self.bytes[..at].iter().filter(|b| **b == b'\n').count() + 1)
        }
    }

    fn error_at(&self, at: usize, field: &str, message: impl Into<String>) -> MeshError {
        MeshError {
            file: self.file.to_string(),
            location: self.location(at),
            section: self.section.clone(),
            field: field.to_string(),
            message: message.into(),
        }
    }

    fn file_error(&self, message: impl Into<String>) -> MeshError {
        MeshError {
            file: self.file.to_string(),
            location: Location::File,
            section: String::new(),
            field: String::new(),
            message: message.into(),
        }
    }

    fn remaining(&self) -> usize {
        self.bytes.len().saturating_sub(self.pos)
    }

    /// Where the next field starts (ASCII: after the whitespace before it), for errors.
    fn mark(&mut self) -> usize {
        if !self.binary {
            self.skip_space();
        }
        self.pos
    }

    fn skip_space(&mut self) {
        while self.pos < self.bytes.len() && is_space(self.bytes[self.pos]) {
            self.pos += 1;
        }
    }

    /// Moves past the next newline (or to the end of the file).
    fn skip_line(&mut self) {
        match self.bytes[self.pos.min(self.bytes.len())..].iter().position(|b| *b == b'\n') {
            Some(n) => self.pos += n + 1,
            None => self.pos = self.bytes.len(),
        }
    }

    /// The next whitespace-separated token and where it starts; None at the end of the file.
    fn token(&mut self) -> Option<(usize, &'a [u8])> {
        self.skip_space();
        let start = self.pos;
        while self.pos < self.bytes.len() && !is_space(self.bytes[self.pos]) {
            self.pos += 1;
        }
        (self.pos > start).then(|| (start, &self.bytes[start..self.pos]))
    }

    fn truncated(&self, field: &str) -> MeshError {
        self.error_at(self.pos, field, format!("the file ends inside {} (truncated?)", self.section))
    }

    fn ascii<T: std::str::FromStr>(&mut self, field: &str, what: &str) -> Parsed<T> {
        let Some((at, token)) = self.token() else {
            return Err(self.truncated(field));
        };
        std::str::from_utf8(token)
            .ok()
            .and_then(|t| t.parse().ok())
            .ok_or_else(|| self.error_at(at, field, format!("expected {what}, found '{}'", shown(token))))
    }

    fn take(&mut self, n: usize, field: &str) -> Parsed<&'a [u8]> {
        if self.remaining() < n {
            return Err(self.truncated(field));
        }
        let slice = &self.bytes[self.pos..self.pos + n];
        self.pos += n;
        Ok(slice)
    }

    /// An `int` field: 4 little-endian bytes in binary files.
    fn int(&mut self, field: &str) -> Parsed<i32> {
        if self.binary {
            Ok(i32::from_le_bytes(self.take(4, field)?.try_into().unwrap_or([0; 4])))
        } else {
            self.ascii(field, "an integer")
        }
    }

    /// A `size_t` field: 8 little-endian bytes in binary files.
    fn size(&mut self, field: &str) -> Parsed<u64> {
        if self.binary {
            Ok(u64::from_le_bytes(self.take(8, field)?.try_into().unwrap_or([0; 8])))
        } else {
            self.ascii(field, "a non-negative integer")
        }
    }

    fn double(&mut self, field: &str) -> Parsed<f64> {
        if self.binary {
            Ok(f64::from_le_bytes(self.take(8, field)?.try_into().unwrap_or([0; 8])))
        } else {
            self.ascii(field, "a number")
        }
    }

    /// A count of items that each take at least `ascii_min` / `binary_min` bytes: refused if
    /// the rest of the file cannot hold that many, so no count allocates or loops beyond the
    /// file's size.
    fn count(&mut self, field: &str, ascii_min: usize, binary_min: usize) -> Parsed<usize> {
        let at = self.mark();
        let n = self.size(field)?;
        let min = if self.binary { binary_min } else { ascii_min };
        let fits = usize::try_from(n).ok().filter(|n| n.saturating_mul(min) <= self.remaining());
        fits.ok_or_else(|| {
            self.error_at(
                at,
                field,
                format!(
                    "a count of {n} cannot fit in the {} bytes left in the file (truncated, or a wrong count?)",
                    self.remaining()
                ),
            )
        })
    }

    /// A section header line `$Name`; returns its position and `Name`, and leaves the
    /// parser at the first byte after the line (where binary data starts).
    fn header(&mut self) -> Parsed<(usize, String)> {
        let (at, token) = self.token().unwrap_or((self.pos, &b""[..]));
        if token.first() != Some(&b'$') || token.len() < 2 {
            return Err(self.error_at(
                at,
                "",
                format!("expected a section header such as $Nodes, found '{}'", shown(token)),
            ));
        }
        // Binary data starts after the newline; nothing but '\r' may sit before it.
        while self.pos < self.bytes.len() && matches!(self.bytes[self.pos], b' ' | b'\t' | b'\r') {
            self.pos += 1;
        }
        if self.pos < self.bytes.len() && self.bytes[self.pos] == b'\n' {
            self.pos += 1;
        }
        Ok((at, String::from_utf8_lossy(&token[1..]).into_owned()))
    }

    fn expect_end(&mut self, name: &str) -> Parsed<()> {
        let end = format!("$End{name}");
        match self.token() {
            Some((_, token)) if token == end.as_bytes() => Ok(()),
            Some((at, token)) => Err(self.error_at(
                at,
                "",
                format!(
                    "expected {end}, found '{}' (the section holds more or other data than its counts say)",
                    shown(token)
                ),
            )),
            None => Err(self.error_at(self.pos, "", format!("the file ends before {end} (truncated?)"))),
        }
    }

    fn read_sections(&mut self) -> Parsed<RawFile> {
        let mut raw = RawFile::default();
        self.skip_space();
        if self.pos >= self.bytes.len() {
            return Err(self.file_error("the file is empty"));
        }
        let (at, first) = self.header()?;
        if first != "MeshFormat" {
            return Err(self.error_at(
                at,
                "",
                format!("not a Gmsh MSH file: it must begin with $MeshFormat, not ${first}"),
            ));
        }
        self.section = "$MeshFormat".into();
        self.mesh_format()?;
        loop {
            self.section.clear();
            self.skip_space();
            if self.pos >= self.bytes.len() {
                break;
            }
            let (at, name) = self.header()?;
            self.section = format!("${name}");
            match name.as_str() {
                "MeshFormat" => return Err(self.error_at(at, "", "a second $MeshFormat section")),
                "PhysicalNames" => self.physical_names(&mut raw)?,
                "Entities" => self.entities(&mut raw)?,
                "PartitionedEntities" => {
                    return Err(self.error_at(
                        at,
                        "",
                        "partitioned meshes are not supported: save the mesh before partitioning it",
                    ));
                }
                "Nodes" => self.nodes(&mut raw)?,
                "Elements" => self.elements(&mut raw)?,
                other if other.starts_with("End") => {
                    return Err(self.error_at(at, "", format!("${other} without its opening section")));
                }
                other => self.skip_section(at, other)?,
            }
        }
        if !raw.saw_nodes {
            return Err(self.file_error("no $Nodes section"));
        }
        if !raw.saw_elements {
            return Err(self.file_error("no $Elements section"));
        }
        Ok(raw)
    }

    fn skip_section(&mut self, at: usize, name: &str) -> Parsed<()> {
        let end = format!("$End{name}");
        let found = self.bytes[self.pos..].windows(end.len()).position(|w| w == end.as_bytes());
        match found {
            Some(n) => {
                self.pos += n + end.len();
                Ok(())
            }
            None => Err(self.error_at(at, "", format!("no {end} closes the section (truncated?)"))),
        }
    }

    /// `version file-type data-size`, then in binary files the integer 1 in binary.
    fn mesh_format(&mut self) -> Parsed<()> {
        let (at, version) = self.token().unwrap_or((self.pos, &b""[..]));
        let text = String::from_utf8_lossy(version).into_owned();
        let Ok(number) = text.parse::<f64>() else {
            return Err(self.error_at(
                at,
                "version",
                format!("expected a version number such as 4.1, found '{}'", shown(version)),
            ));
        };
        if number != 4.1 {
            return Err(self.error_at(
                at,
                "version",
                format!(
                    "MSH {text} is not supported, only MSH 4.1: re-export with Mesh.MshFileVersion = 4.1 \
                     (or gmsh -3 -format msh41)"
                ),
            ));
        }
        let at = self.mark();
        let binary = match self.ascii::<i32>("file-type", "0 (ASCII) or 1 (binary)")? {
            0 => false,
            1 => true,
            other => {
                return Err(self.error_at(at, "file-type", format!("expected 0 (ASCII) or 1 (binary), found {other}")));
            }
        };
        let at = self.mark();
        let data_size = self.ascii::<i32>("data-size", "an integer")?;
        if binary && data_size != 8 {
            return Err(self.error_at(
                at,
                "data-size",
                format!("binary files with {data_size}-byte size_t are not supported, only 8 (64-bit Gmsh)"),
            ));
        }
        if binary {
            self.skip_line();
            self.binary = true;
            let at = self.pos;
            let one = self.take(4, "endianness check")?;
            match one {
                [1, 0, 0, 0] => {}
                [0, 0, 0, 1] => {
                    return Err(self.error_at(
                        at,
                        "endianness check",
                        "big-endian binary files are not supported: re-export in ASCII or on a little-endian machine",
                    ));
                }
                other => {
                    return Err(self.error_at(
                        at,
                        "endianness check",
                        format!("expected the integer 1, found bytes {other:?}"),
                    ));
                }
            }
        }
        self.expect_end("MeshFormat")
    }

    /// Always ASCII, even in binary files: `count`, then `dim tag "name"` per line.
    fn physical_names(&mut self, raw: &mut RawFile) -> Parsed<()> {
        let binary = std::mem::replace(&mut self.binary, false);
        let result = self.physical_names_ascii(raw);
        self.binary = binary;
        result?;
        self.expect_end("PhysicalNames")
    }

    fn physical_names_ascii(&mut self, raw: &mut RawFile) -> Parsed<()> {
        let n = self.count("number of names", 6, 6)?;
        for _ in 0..n {
            let dim = self.ascii::<i32>("dimension", "an integer")?;
            let tag = self.ascii::<i32>("physical tag", "an integer")?;
            let at = self.mark();
            let rest = &self.bytes[self.pos..];
            let line = &rest[..rest.iter().position(|b| *b == b'\n').unwrap_or(rest.len())];
            let closing = line.iter().skip(1).position(|b| *b == b'"');
            let (Some(b'"'), Some(close)) = (line.first(), closing) else {
                return Err(self.error_at(at, "name", "expected a name in double quotes on the same line"));
            };
            raw.physical_names.push((dim, tag, String::from_utf8_lossy(&line[1..1 + close]).into_owned()));
            self.pos += close + 2;
        }
        Ok(())
    }

    /// Points, curves, surfaces, volumes; keeps each volume's first physical tag.
    fn entities(&mut self, raw: &mut RawFile) -> Parsed<()> {
        // Least bytes an entity takes: ASCII "t x y z n" (points) or with a bounding box and
        // a boundary count; binary int + doubles + size_t counts.
        let counts = [
            self.count("numPoints", 10, 4 + 24 + 8)?,
            self.count("numCurves", 18, 4 + 48 + 16)?,
            self.count("numSurfaces", 18, 4 + 48 + 16)?,
            self.count("numVolumes", 18, 4 + 48 + 16)?,
        ];
        for (dim, count) in counts.into_iter().enumerate() {
            for _ in 0..count {
                let tag = self.int("entity tag")?;
                for _ in 0..if dim == 0 { 3 } else { 6 } {
                    self.double(if dim == 0 { "coordinates" } else { "bounding box" })?;
                }
                let n = self.count("numPhysicalTags", 2, 4)?;
                let mut first = 0;
                for k in 0..n {
                    let physical = self.int("physical tag")?;
                    if k == 0 {
                        first = physical;
                    }
                }
                if dim > 0 {
                    for _ in 0..self.count("number of bounding entities", 2, 4)? {
                        self.int("bounding entity tag")?;
                    }
                }
                if dim == 3 {
                    raw.volume_physical.entry(tag).or_insert(first);
                }
            }
        }
        self.expect_end("Entities")
    }

    fn nodes(&mut self, raw: &mut RawFile) -> Parsed<()> {
        raw.saw_nodes = true;
        let blocks = self.count("numEntityBlocks", 8, 20)?;
        let at = self.mark();
        let total = self.size("numNodes")?;
        self.size("minNodeTag")?;
        self.size("maxNodeTag")?;
        let mut listed: u64 = 0;
        for _ in 0..blocks {
            let dim = self.int("entityDim")?;
            self.int("entityTag")?;
            let parametric_at = self.mark();
            let parametric = self.int("parametric")?;
            if !(0..=1).contains(&parametric) || !(0..=3).contains(&dim) {
                return Err(self.error_at(
                    parametric_at,
                    "entityDim/parametric",
                    format!("expected a dimension 0-3 and parametric 0 or 1, found {dim} and {parametric}"),
                ));
            }
            let extra = if parametric == 1 { dim as usize } else { 0 };
            // Each node: a tag and 3 (+ extra) coordinates.
            let n = self.count("numNodesInBlock", 8 + 2 * extra, 32 + 8 * extra)?;
            listed = listed.saturating_add(n as u64);
            let first = raw.nodes.len();
            for _ in 0..n {
                let at = self.mark();
                let tag = self.size("node tag")?;
                raw.nodes.push(RawNode { tag, at, position: DVec3::ZERO });
            }
            for k in 0..n {
                let at = self.mark();
                let p = DVec3::new(self.double("x")?, self.double("y")?, self.double("z")?);
                if !p.is_finite() {
                    return Err(self.error_at(
                        at,
                        "coordinates",
                        format!("node {} is not at a finite position", raw.nodes[first + k].tag),
                    ));
                }
                for _ in 0..extra {
                    self.double("parametric coordinate")?;
                }
                raw.nodes[first + k].position = p;
            }
        }
        if listed != total {
            return Err(self.error_at(
                at,
                "numNodes",
                format!("the header says {total} nodes but the blocks list {listed}"),
            ));
        }
        self.expect_end("Nodes")
    }

    fn elements(&mut self, raw: &mut RawFile) -> Parsed<()> {
        raw.saw_elements = true;
        let blocks = self.count("numEntityBlocks", 8, 20)?;
        let at = self.mark();
        let total = self.size("numElements")?;
        self.size("minElementTag")?;
        self.size("maxElementTag")?;
        let mut listed: u64 = 0;
        for _ in 0..blocks {
            let dim = self.int("entityDim")?;
            let entity = self.int("entityTag")?;
            let type_at = self.mark();
            let code = self.int("elementType")?;
            let per_element = match element_type(code) {
                ElementType::Tet(kind) => kind.nodes(),
                ElementType::Skip(nodes) => nodes,
                ElementType::Unsupported(name) => {
                    return Err(self.error_at(
                        type_at,
                        "elementType",
                        format!(
                            "element type {code} ({name}) is not supported: only 4-node (4) and 10-node (11) \
                             tetrahedra; re-mesh the volume with tetrahedra"
                        ),
                    ));
                }
                ElementType::Unknown if !self.binary && dim < 3 => 0,
                ElementType::Unknown => {
                    return Err(self.error_at(
                        type_at,
                        "elementType",
                        format!("unknown element type {code} in a {dim}D block"),
                    ));
                }
            };
            // Each element: its tag and its node tags (an unknown ASCII type: at least a tag).
            let n = self.count("numElementsInBlock", 2 * (1 + per_element), 8 * (1 + per_element))?;
            listed = listed.saturating_add(n as u64);
            match element_type(code) {
                ElementType::Tet(kind) => {
                    for _ in 0..n {
                        let at = self.mark();
                        let tag = self.size("element tag")?;
                        let mut nodes = [0; 10];
                        for node in nodes.iter_mut().take(kind.nodes()) {
                            *node = self.size("node tag")?;
                        }
                        raw.elements.push(RawElement { tag, at, entity, kind, nodes });
                    }
                }
                ElementType::Skip(nodes) if self.binary => {
                    self.take(n * 8 * (1 + nodes), "elements")?;
                }
                ElementType::Skip(nodes) => {
                    for _ in 0..n * (1 + nodes) {
                        self.size("element or node tag")?;
                    }
                }
                _ => {
                    // Unknown lower-dimensional type in ASCII: one element per line.
                    self.skip_line();
                    for _ in 0..n {
                        self.skip_line();
                    }
                }
            }
        }
        if listed != total {
            return Err(self.error_at(
                at,
                "numElements",
                format!("the header says {total} elements but the blocks list {listed}"),
            ));
        }
        self.expect_end("Elements")
    }

    /// Dense nodes in tag order, VTK-ordered elements, orientation and kind checks.
    fn assemble(&mut self, mut raw: RawFile) -> Parsed<GmshMesh> {
        self.section = "$Elements".into();
        let Some(first) = raw.elements.first() else {
            return Err(self.file_error(
                "no tetrahedra (element types 4 or 11) in the file: mesh the volume (gmsh -3), not only its surface",
            ));
        };
        let kind = first.kind;
        if let Some(other) = raw.elements.iter().find(|e| e.kind != kind) {
            return Err(self.error_at(
                other.at,
                "elementType",
                format!(
                    "element {} is a {:?} but element {} is a {:?}: a mesh must be all tet4 or all tet10",
                    other.tag, other.kind, first.tag, kind
                ),
            ));
        }
        // Stable: of two nodes with one tag, the later-listed one is the duplicate.
        raw.nodes.sort_by_key(|n| n.tag);
        self.section = "$Nodes".into();
        if let Some(w) = raw.nodes.windows(2).find(|w| w[0].tag == w[1].tag) {
            return Err(self.error_at(w[1].at, "node tag", format!("node tag {} is defined twice", w[1].tag)));
        }
        self.section = "$Elements".into();
        const UNUSED: u32 = u32::MAX;
        let mut dense = vec![UNUSED; raw.nodes.len()];
        let mut slots: Vec<[usize; 10]> = Vec::with_capacity(raw.elements.len());
        for e in &raw.elements {
            let mut slot = [0; 10];
            for (k, tag) in e.nodes.iter().take(kind.nodes()).enumerate() {
                slot[k] = raw.nodes.binary_search_by_key(tag, |n| n.tag).map_err(|_| {
                    self.error_at(
                        e.at,
                        "node tag",
                        format!("element {} refers to node {tag}, which no $Nodes block defines", e.tag),
                    )
                })?;
                dense[slot[k]] = 0;
            }
            slots.push(slot);
        }
        let mut mesh = TetMesh::default();
        for (index, node) in raw.nodes.iter().enumerate() {
            if dense[index] != UNUSED {
                if mesh.nodes.len() >= UNUSED as usize {
                    return Err(self.file_error("more than 2^32 - 1 nodes"));
                }
                dense[index] = mesh.nodes.len() as u32;
                mesh.nodes.push(node.position);
            }
        }
        let mut physical = Vec::with_capacity(raw.elements.len());
        for (e, slot) in raw.elements.iter().zip(&slots) {
            let nodes: Vec<u32> = match kind {
                TetKind::Tet4 => slot[..4].iter().map(|s| dense[*s]).collect(),
                TetKind::Tet10 => TET10_GMSH_TO_VTK.iter().map(|g| dense[slot[*g]]).collect(),
            };
            let positions: Vec<DVec3> = nodes.iter().map(|n| mesh.nodes[*n as usize]).collect();
            if let Err(why) = quadrature_data(kind, &positions) {
                return Err(self.error_at(e.at, "node tags", format!("element {}: {why}", e.tag)));
            }
            mesh.elements.push(nodes);
            physical.push(raw.volume_physical.get(&e.entity).copied().unwrap_or(0));
        }
        Ok(GmshMesh { mesh, kind, physical, physical_names: raw.physical_names })
    }
}

/// The bytes of an MSH 4.1 file holding `mesh` (see the module comment for its layout).
pub fn encode_msh(mesh: &TetMesh, kind: TetKind, binary: bool) -> std::io::Result<Vec<u8>> {
    let invalid = |message: String| std::io::Error::new(std::io::ErrorKind::InvalidInput, message);
    for (i, e) in mesh.elements.iter().enumerate() {
        if e.len() != kind.nodes() {
            return Err(invalid(format!("element {i} has {} nodes, a {kind:?} has {}", e.len(), kind.nodes())));
        }
        if let Some(n) = e.iter().find(|n| **n as usize >= mesh.nodes.len()) {
            return Err(invalid(format!("element {i} refers to node {n} of {}", mesh.nodes.len())));
        }
    }
    let (lo, hi) = if mesh.nodes.is_empty() {
        (DVec3::ZERO, DVec3::ZERO)
    } else {
        mesh.nodes.iter().fold((DVec3::INFINITY, DVec3::NEG_INFINITY), |(lo, hi), p| (lo.min(*p), hi.max(*p)))
    };
    let (n, m) = (mesh.nodes.len() as u64, mesh.elements.len() as u64);
    let code = match kind {
        TetKind::Tet4 => GMSH_TET4,
        TetKind::Tet10 => GMSH_TET10,
    };
    let gmsh_order = |e: &Vec<u32>| -> Vec<u64> {
        match kind {
            TetKind::Tet4 => e.iter().map(|v| *v as u64 + 1).collect(),
            TetKind::Tet10 => TET10_GMSH_TO_VTK.iter().map(|k| e[*k] as u64 + 1).collect(),
        }
    };
    let mut out = Vec::new();
    let text = |out: &mut Vec<u8>, s: &str| out.extend_from_slice(s.as_bytes());
    text(&mut out, &format!("$MeshFormat\n4.1 {} 8\n", u8::from(binary)));
    if binary {
        out.extend_from_slice(&1i32.to_le_bytes());
        text(&mut out, "\n");
    }
    text(&mut out, "$EndMeshFormat\n$PhysicalNames\n1\n3 1 \"body\"\n$EndPhysicalNames\n$Entities\n");
    let (min_tag, max_tag) = if n == 0 { (0, 0) } else { (1, n) };
    let (min_element, max_element) = if m == 0 { (0, 0) } else { (1, m) };
    if binary {
        let size = |out: &mut Vec<u8>, v: u64| out.extend_from_slice(&v.to_le_bytes());
        let int = |out: &mut Vec<u8>, v: i32| out.extend_from_slice(&v.to_le_bytes());
        let double = |out: &mut Vec<u8>, v: f64| out.extend_from_slice(&v.to_le_bytes());
        for v in [0, 0, 0, 1] {
            size(&mut out, v);
        }
        int(&mut out, 1);
        for v in lo.to_array().into_iter().chain(hi.to_array()) {
            double(&mut out, v);
        }
        size(&mut out, 1);
        int(&mut out, 1);
        size(&mut out, 0);
        text(&mut out, "\n$EndEntities\n$Nodes\n");
        for v in [1, n, min_tag, max_tag] {
            size(&mut out, v);
        }
        for v in [3, 1, 0] {
            int(&mut out, v);
        }
        size(&mut out, n);
        for tag in 1..=n {
            size(&mut out, tag);
        }
        for p in &mesh.nodes {
            for v in p.to_array() {
                double(&mut out, v);
            }
        }
        text(&mut out, "\n$EndNodes\n$Elements\n");
        for v in [1, m, min_element, max_element] {
            size(&mut out, v);
        }
        for v in [3, 1, code] {
            int(&mut out, v);
        }
        size(&mut out, m);
        for (tag, e) in (1..).zip(&mesh.elements) {
            size(&mut out, tag);
            for v in gmsh_order(e) {
                size(&mut out, v);
            }
        }
        text(&mut out, "\n$EndElements\n");
    } else {
        // `{:?}` is the shortest decimal that reads back to the same bits.
        text(
            &mut out,
            &format!("0 0 0 1\n1 {:?} {:?} {:?} {:?} {:?} {:?} 1 1 0\n", lo.x, lo.y, lo.z, hi.x, hi.y, hi.z),
        );
        text(&mut out, &format!("$EndEntities\n$Nodes\n1 {n} {min_tag} {max_tag}\n3 1 0 {n}\n"));
        for tag in 1..=n {
            text(&mut out, &format!("{tag}\n"));
        }
        for p in &mesh.nodes {
            text(&mut out, &format!("{:?} {:?} {:?}\n", p.x, p.y, p.z));
        }
        text(&mut out, &format!("$EndNodes\n$Elements\n1 {m} {min_element} {max_element}\n3 1 {code} {m}\n"));
        for (tag, e) in (1..).zip(&mesh.elements) {
            let nodes: Vec<String> = gmsh_order(e).iter().map(u64::to_string).collect();
            text(&mut out, &format!("{tag} {}\n", nodes.join(" ")));
        }
        text(&mut out, "$EndElements\n");
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fe::element::TET10_EDGES;

    /// Gmsh's edge list for the 10-node tet (`MTetrahedron::edges_tetra`): mid-edge node
    /// 4 + i lies on edge i. Mapped through the permutation it must give VTK's edge list,
    /// which is what the element kernels assume.
    #[test]
    fn the_tet10_permutation_maps_gmsh_edges_onto_vtk_edges() {
        const GMSH_EDGES: [[usize; 2]; 6] = [[0, 1], [1, 2], [2, 0], [3, 0], [3, 2], [3, 1]];
        for (k, vtk) in TET10_EDGES.iter().enumerate() {
            let gmsh = GMSH_EDGES[TET10_GMSH_TO_VTK[4 + k] - 4];
            let mut a = gmsh;
            a.sort_unstable();
            assert_eq!(a, *vtk, "VTK mid-edge slot {}", 4 + k);
        }
        for k in 0..10 {
            assert_eq!(TET10_GMSH_TO_VTK[TET10_GMSH_TO_VTK[k]], k, "the permutation is its own inverse");
        }
    }

    /// Lines are 1-based and count the newlines before the offending token.
    #[test]
    fn ascii_errors_carry_the_line_of_the_token() {
        let text = b"$MeshFormat\n4.1 0 8\n$EndMeshFormat\n$Nodes\n1 1 1 1\n3 1 0 1\n1\n0 zero 0\n$EndNodes\n";
        let e = parse_msh("t.msh", text).unwrap_err();
        assert_eq!(e.location, Location::Line(8), "{e}");
        assert_eq!((e.section.as_str(), e.field.as_str()), ("$Nodes", "y"), "{e}");
        assert_eq!(e.to_string(), "t.msh:8: $Nodes, y: expected a number, found 'zero'");
    }
}
