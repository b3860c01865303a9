//! Checkpoints: the whole evolving state of a run, so that `perimpact run --resume DIR`
//! continues bitwise identically to a run that was never stopped.
//!
//! Every plugin that owns evolving state registers a part (a name, a save and a load
//! function) in `CheckpointParts` when it is built, so a new plugin adds its own state without
//! an edit here. What a scene determines (particles, bonds, masses, K^-1) is rebuilt from the
//! scene, which the checkpoint carries.
//!
//! The file is binary and streamed: a header (magic, format version, the build that wrote it,
//! the scene file's name, the resolved scene as JSON), then the state, zlib-deflated: each
//! part, length-prefixed, in postcard (floats as their 8 or 4 bytes, so the round trip is
//! exact). A part is serialised straight into the compressor and the file, so writing costs no
//! copy of the whole state in memory. Postcard is
//! not self-describing: the layout follows the code, so a checkpoint is read only by the build
//! that wrote it, and any other gets a clear error rather than a misread state. Parts that
//! hold scene declarations (whose open parameters are JSON values) are stored as JSON text.

use bevy_ecs::prelude::*;
use serde::{Serialize, de::DeserializeOwned};
use serde_json::Value;
use std::io::{Read, Write};
use std::path::Path;

/// The first bytes of every checkpoint file.
const MAGIC: &[u8; 8] = b"PIMPCKPT";
/// The layout of the file around the parts; parts follow their code (see `build_identity`).
pub const FORMAT_VERSION: u32 = 1;

/// The program and revision a checkpoint must be read by: the one that wrote it.
pub fn build_identity() -> String {
    let revision = env!("PERIMPACT_GIT_REVISION");
    if revision.is_empty() {
        format!("perimpact {}", env!("CARGO_PKG_VERSION"))
    } else {
        format!("perimpact {} ({revision})", env!("CARGO_PKG_VERSION"))
    }
}

type SaveFn = Box<dyn Fn(&World, &mut dyn Write) -> std::io::Result<()> + Send + Sync>;
type LoadFn = Box<dyn Fn(&mut World, &[u8]) -> Result<(), String> + Send + Sync>;
type JsonFn = Box<dyn Fn(&[u8]) -> Result<Value, String> + Send + Sync>;

/// One part: its name, how it goes into a file, how it comes back, and how it reads as JSON
/// (for inspection).
pub struct Part {
    pub name: String,
    save: SaveFn,
    load: LoadFn,
    to_json: JsonFn,
}

#[derive(Resource, Default)]
pub struct CheckpointParts(pub Vec<Part>);

impl CheckpointParts {
    fn add(&mut self, part: Part) {
        if !self.0.iter().any(|p| p.name == part.name) {
            self.0.push(part);
        }
    }
}

/// Registers a part saved as `get(world)` and restored with `set(world, value)`, in postcard.
pub fn register<T: Serialize + DeserializeOwned + 'static>(
    world: &mut World,
    name: &str,
    get: fn(&World) -> T,
    set: fn(&mut World, T),
) {
    let decode = decode_binary::<T>;
    add_part(
        world,
        name,
        Box::new(move |w, out| {
            let value = get(w);
            let length = postcard::experimental::serialized_size(&value).map_err(std::io::Error::other)?;
            write_length(out, length)?;
            postcard::to_io(&value, &mut *out).map_err(std::io::Error::other)?;
            Ok(())
        }),
        Box::new(move |w, bytes| decode(bytes).map(|v| set(w, v))),
        Box::new(move |bytes| decode(bytes).and_then(|v| serde_json::to_value(v).map_err(|e| e.to_string()))),
    );
}

/// Registers a part stored as JSON text: for state that holds scene declarations, whose open
/// parameters (registered laws, material extensions) are JSON values a binary format cannot
/// read back.
pub fn register_json<T: Serialize + DeserializeOwned + 'static>(
    world: &mut World,
    name: &str,
    get: fn(&World) -> T,
    set: fn(&mut World, T),
) {
    let decode = decode_json::<T>;
    add_part(
        world,
        name,
        Box::new(move |w, out| write_bytes(out, &serde_json::to_vec(&get(w)).map_err(std::io::Error::other)?)),
        Box::new(move |w, bytes| decode(bytes).map(|v| set(w, v))),
        Box::new(move |bytes| serde_json::from_slice(bytes).map_err(|e| e.to_string())),
    );
}

fn decode_binary<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, String> {
    postcard::from_bytes(bytes).map_err(|e| e.to_string())
}

fn decode_json<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, String> {
    serde_json::from_slice(bytes).map_err(|e| e.to_string())
}

fn add_part(world: &mut World, name: &str, save: SaveFn, load: LoadFn, to_json: JsonFn) {
    world.init_resource::<CheckpointParts>();
    world.resource_mut::<CheckpointParts>().add(Part { name: name.to_string(), save, load, to_json });
}

/// Writes every registered part of `world` to `out`: their count, then each as its name and
/// its length-prefixed bytes.
pub fn save(world: &World, out: &mut dyn Write) -> std::io::Result<()> {
    let parts = world.resource::<CheckpointParts>();
    out.write_all(&(parts.0.len() as u32).to_le_bytes())?;
    for part in &parts.0 {
        write_text(out, &part.name)?;
        (part.save)(world, out)?;
    }
    Ok(())
}

/// The saved parts, as read back: each part's bytes by name.
#[derive(Debug, Clone, Default)]
pub struct State(Vec<(String, Vec<u8>)>);

impl State {
    /// Reads what `save` wrote.
    pub fn read(input: &mut dyn Read) -> Result<Self, String> {
        let count = read_u32(input)?;
        let mut parts = Vec::with_capacity(count.min(1024) as usize);
        for _ in 0..count {
            let name = read_text(input)?;
            let bytes = read_bytes(input).map_err(|e| format!("part '{name}': {e}"))?;
            parts.push((name, bytes));
        }
        Ok(State(parts))
    }

    /// The bytes of part `name`, if the state has it.
    pub fn part(&self, name: &str) -> Option<&[u8]> {
        self.0.iter().find(|(n, _)| n == name).map(|(_, b)| b.as_slice())
    }

    /// Part `name` read as a `T`, for a part registered with `register` (None: no such part).
    pub fn decode<T: DeserializeOwned>(&self, name: &str) -> Option<Result<T, String>> {
        self.part(name).map(decode_binary)
    }

    /// Part `name` read as a `T`, for a part registered with `register_json`.
    pub fn decode_json<T: DeserializeOwned>(&self, name: &str) -> Option<Result<T, String>> {
        self.part(name).map(decode_json)
    }

    /// The state of `world` now, through the bytes a file would hold.
    pub fn of(world: &World) -> Self {
        let mut bytes = Vec::new();
        save(world, &mut bytes).expect("writing to memory does not fail");
        State::read(&mut bytes.as_slice()).expect("a state just written reads back")
    }
}

/// Restores every registered part; a part missing from `state` is an error (the checkpoint is
/// of another kind of scene).
pub fn load(world: &mut World, state: &State) -> Result<(), String> {
    let parts = world.remove_resource::<CheckpointParts>().unwrap_or_default();
    let result = parts.0.iter().try_for_each(|part| match state.part(&part.name) {
        Some(bytes) => (part.load)(world, bytes).map_err(|e| format!("checkpoint part '{}': {e}", part.name)),
        None => Err(format!("the checkpoint has no part '{}'", part.name)),
    });
    world.insert_resource(parts);
    result
}

/// Every part of `state` that `world` registers, as JSON (for looking into a checkpoint).
pub fn to_json(world: &World, state: &State) -> Result<Value, String> {
    let parts = world.resource::<CheckpointParts>();
    let mut map = serde_json::Map::new();
    for part in &parts.0 {
        if let Some(bytes) = state.part(&part.name) {
            let value = (part.to_json)(bytes).map_err(|e| format!("checkpoint part '{}': {e}", part.name))?;
            map.insert(part.name.clone(), value);
        }
    }
    Ok(Value::Object(map))
}

/// What a checkpoint file says about itself before its state.
#[derive(Debug, Clone, PartialEq)]
pub struct Header {
    /// `build_identity()` of the program that wrote it.
    pub build: String,
    /// The scene file's name, for messages.
    pub file: String,
    /// The resolved scene, as JSON.
    pub scene: String,
}

/// Writes a checkpoint file: `header`, then the state of `world`, streamed through a buffer
/// into a temporary file that is renamed onto `path` once complete, so an interrupted write
/// never leaves a half checkpoint under the final name.
pub fn write_file(path: &Path, header: &Header, world: &World) -> std::io::Result<()> {
    crate::atomic::write_atomically_with(path, |file| {
        let mut out = std::io::BufWriter::with_capacity(1 << 20, file);
        out.write_all(MAGIC)?;
        out.write_all(&FORMAT_VERSION.to_le_bytes())?;
        for text in [&header.build, &header.file, &header.scene] {
            write_text(&mut out, text)?;
        }
        // The state deflated at the fastest level: bond weights that are still their initial
        // value and flags that never changed make most of it, and compress several times over.
        // Postcard writes a value at a time: buffered before the compressor, which is slow on
        // small writes.
        let deflated = flate2::write::ZlibEncoder::new(out, flate2::Compression::fast());
        let mut values = std::io::BufWriter::with_capacity(1 << 16, deflated);
        save(world, &mut values)?;
        values.into_inner().map_err(|e| e.into_error())?.finish()?.flush()
    })
}

/// Reads a checkpoint file written by this build; one of another format or build (or the JSON
/// checkpoints of builds before the binary format) is a clear error.
pub fn read_file(path: &Path) -> Result<(Header, State), String> {
    let at = |e: String| format!("{}: {e}", path.display());
    let file = std::fs::File::open(path).map_err(|e| at(format!("cannot read the checkpoint: {e}")))?;
    let mut input = std::io::BufReader::with_capacity(1 << 20, file);
    let mut magic = [0u8; 8];
    input.read_exact(&mut magic).map_err(|e| at(format!("not a checkpoint: {e}")))?;
    if &magic != MAGIC {
        return Err(at("not a perimpact checkpoint".into()));
    }
    let version = read_u32(&mut input).map_err(at)?;
    if version != FORMAT_VERSION {
        return Err(at(format!(
            "checkpoint format {version}, this build reads format {FORMAT_VERSION}: resume it with the build that wrote it"
        )));
    }
    let build = read_text(&mut input).map_err(at)?;
    if build != build_identity() {
        return Err(at(format!(
            "the checkpoint was written by {build}, this is {}: a checkpoint's layout follows the code that wrote \
             it, so resume it with that build",
            build_identity()
        )));
    }
    let file = read_text(&mut input).map_err(at)?;
    let scene = read_text(&mut input).map_err(at)?;
    let mut inflated = std::io::BufReader::with_capacity(1 << 16, flate2::read::ZlibDecoder::new(input));
    let state = State::read(&mut inflated).map_err(|e| at(format!("truncated or damaged checkpoint: {e}")))?;
    Ok((Header { build, file, scene }, state))
}

fn write_length(out: &mut dyn Write, length: usize) -> std::io::Result<()> {
    out.write_all(&(length as u64).to_le_bytes())
}

fn write_bytes(out: &mut dyn Write, bytes: &[u8]) -> std::io::Result<()> {
    write_length(out, bytes.len())?;
    out.write_all(bytes)
}

fn write_text(out: &mut dyn Write, text: &str) -> std::io::Result<()> {
    write_bytes(out, text.as_bytes())
}

fn read_u32(input: &mut dyn Read) -> Result<u32, String> {
    let mut word = [0u8; 4];
    input.read_exact(&mut word).map_err(|e| format!("truncated checkpoint: {e}"))?;
    Ok(u32::from_le_bytes(word))
}

fn read_bytes(input: &mut dyn Read) -> Result<Vec<u8>, String> {
    let mut word = [0u8; 8];
    input.read_exact(&mut word).map_err(|e| format!("truncated checkpoint: {e}"))?;
    let length = u64::from_le_bytes(word);
    // Read through `take` so a damaged length cannot ask for more memory than the file holds.
    let mut bytes = Vec::new();
    input.take(length).read_to_end(&mut bytes).map_err(|e| format!("truncated checkpoint: {e}"))?;
    if bytes.len() as u64 != length {
        return Err(format!("truncated checkpoint: {} of {length} bytes", bytes.len()));
    }
    Ok(bytes)
}

fn read_text(input: &mut dyn Read) -> Result<String, String> {
    String::from_utf8(read_bytes(input)?).map_err(|_| "damaged checkpoint: a name is not UTF-8".to_string())
}
