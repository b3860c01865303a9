//! Scene files: parse (RON, every error located), apply `--set` overrides, validate.
//! Nothing is spawned until all of it has passed.

mod overrides;
mod spec;
mod validate;

pub use overrides::{apply_override, split_top_level};
pub use spec::*;
pub use validate::validate;

use crate::material::{MaterialError, MaterialRegistry, ParseFailure};
use ron::value::RawValue;
use std::path::Path;

/// Any problem with a scene, located in the file or named by body and field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SceneError {
    #[error("{file}: cannot read the scene: {message}")]
    Read { file: String, message: String },
    #[error("{file}:{line}:{column}: {message}")]
    Parse { file: String, line: usize, column: usize, message: String },
    #[error("{file}: {place}: {message}")]
    Invalid { file: String, place: String, message: String },
    #[error("--set {assignment}: {message}")]
    Override { assignment: String, message: String },
    /// Several independent problems, one a line.
    #[error("{}", .0.iter().map(|e| e.to_string()).collect::<Vec<_>>().join("\n"))]
    Several(Vec<SceneError>),
}

impl SceneError {
    pub fn invalid(file: &str, place: impl Into<String>, message: impl Into<String>) -> Self {
        SceneError::Invalid { file: file.to_string(), place: place.into(), message: message.into() }
    }
}

pub use crate::ron_text::ron_options;

/// 1-based line and column (in characters) of a byte offset.
fn line_col(source: &str, offset: usize) -> (usize, usize) {
    let before = &source[..offset.min(source.len())];
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |p| p + 1);
    (line, before[line_start..].chars().count() + 1)
}

fn parse_error(file: &str, e: &ron::error::SpannedError) -> SceneError {
    SceneError::Parse {
        file: file.to_string(),
        line: e.span.start.line,
        column: e.span.start.col,
        message: e.code.to_string(),
    }
}

/// A material parameter error, placed by material and field.
pub fn material_error(file: &str, material: &str, e: &MaterialError) -> SceneError {
    parameter_error(file, &format!("material '{material}'"), e)
}

/// A parameter error of a material or a registered extension, placed by `what` and field.
pub(crate) fn parameter_error(file: &str, what: &str, e: &MaterialError) -> SceneError {
    let place = match &e.field {
        Some(field) => format!("{what}, field '{field}'"),
        None => what.to_string(),
    };
    SceneError::invalid(file, place, e.message.clone())
}

/// Parses scene text; `file` is the name errors carry, and the folder `File(...)` material
/// references are resolved against.
pub fn parse_scene(file: &str, source: &str, registry: &MaterialRegistry) -> Result<Scene, SceneError> {
    let raw: SceneSpec<&RawValue, &RawValue, &RawValue, &RawValue> =
        crate::ron_text::from_str_naming_fields(source).map_err(|e| parse_error(file, &e))?;
    let mut materials = std::collections::BTreeMap::new();
    for (name, value) in &raw.materials {
        let decl = parse_material(file, source, value.get_ron(), name, registry, true)?;
        materials.insert(name.clone(), decl);
    }
    let bodies = raw
        .bodies
        .into_iter()
        .map(|body| {
            let name = body.name.clone();
            body.try_map_damage(|law| {
                let entry = Entry::of(file, source, law.get_ron());
                let place = format!("body '{name}', damage law '{}'", entry.ident);
                match registry.damage_law(entry.ident) {
                    Some(kind) => entry.registered(kind.parse, &place, &place, |params| {
                        Ok(DamageSpec::Registered { law: entry.ident.to_string(), params })
                    }),
                    None => entry.builtin(&place),
                }
            })
        })
        .collect::<Result<_, _>>()?;
    let probes = raw
        .probes
        .iter()
        .map(|probe| {
            let entry = Entry::of(file, source, probe.get_ron());
            let place = format!("probe {}", entry.ident);
            match registry.probe(entry.ident) {
                Some(kind) => entry.registered(kind.parse, &place, &place, |params| {
                    let name = (kind.label)(&params).map_err(|e| parameter_error(file, &place, &e))?;
                    Ok(ProbeSpec::Registered { kind: entry.ident.to_string(), name, params })
                }),
                None => entry.builtin(&place),
            }
        })
        .collect::<Result<_, _>>()?;
    let plugins = raw
        .plugins
        .iter()
        .map(|plugin| {
            let entry = Entry::of(file, source, plugin.get_ron());
            let place = format!("plugin {}", entry.ident);
            let Some(kind) = registry.plugin(entry.ident) else {
                return Err(entry.located(format!(
                    "unknown plugin '{}'; registered plugins: {}",
                    entry.ident,
                    registry.plugin_names().join(", ")
                )));
            };
            entry.registered(kind.parse, &place, &place, |params| {
                Ok(PluginDecl { plugin: entry.ident.to_string(), params })
            })
        })
        .collect::<Result<_, _>>()?;
    Ok(SceneSpec {
        name: raw.name,
        materials,
        bodies,
        boundaries: raw.boundaries,
        walls: raw.walls,
        projectiles: raw.projectiles,
        solver: raw.solver,
        output: raw.output,
        probes,
        contact: raw.contact,
        plugins,
    })
}

/// One `Name(...)` entry of a list, as a slice of the scene's text: its name, and where it
/// stands in the file so that every error in it is located there.
struct Entry<'a> {
    file: &'a str,
    /// The entry from its first token on.
    text: &'a str,
    ident: &'a str,
    line: usize,
    column: usize,
}

impl<'a> Entry<'a> {
    fn of(file: &'a str, source: &str, raw: &'a str) -> Self {
        let text = skip_comments(raw);
        let start = text.as_ptr() as usize - source.as_ptr() as usize;
        let ident_len = text.find(|c: char| !(c.is_ascii_alphanumeric() || c == '_')).unwrap_or(text.len());
        let (line, column) = line_col(source, start);
        Self { file, text, ident: &text[..ident_len], line, column }
    }

    fn located(&self, message: String) -> SceneError {
        SceneError::Parse { file: self.file.to_string(), line: self.line, column: self.column, message }
    }

    /// A ron error in the text starting `offset` characters into the entry's first line,
    /// moved to where it stands in the file.
    fn syntax(&self, offset: usize, e: &ron::error::SpannedError, what: &str) -> SceneError {
        let (l, c) = (e.span.start.line, e.span.start.col);
        let (line, column) = if l <= 1 { (self.line, self.column + offset + c - 1) } else { (self.line + l - 1, c) };
        SceneError::Parse { file: self.file.to_string(), line, column, message: format!("{what}: {}", e.code) }
    }

    /// A built-in type read from the whole entry.
    fn builtin<T: serde::de::DeserializeOwned>(&self, what: &str) -> Result<T, SceneError> {
        crate::ron_text::from_str_naming_fields(self.text).map_err(|e| self.syntax(0, &e, what))
    }

    /// A registered type's parameters (the text after the name), read and checked by it.
    /// `place` names it in parameter errors, `syntax_what` in syntax errors.
    fn registered<T>(
        &self,
        parse: fn(&str) -> Result<serde_json::Value, ParseFailure>,
        place: &str,
        syntax_what: &str,
        make: impl FnOnce(serde_json::Value) -> Result<T, SceneError>,
    ) -> Result<T, SceneError> {
        let params = parse(&self.text[self.ident.len()..]).map_err(|failure| match failure {
            ParseFailure::Syntax(e) => self.syntax(self.ident.len(), &e, syntax_what),
            ParseFailure::Invalid(e) => parameter_error(self.file, place, &e),
        })?;
        make(params)
    }
}

/// The keyword of a material that lives in its own file: `"alu": File("../assets/materials/x.ron")`.
pub const MATERIAL_FILE: &str = "File";

/// The text after leading whitespace and comments (a material file starts with its source).
fn skip_comments(mut text: &str) -> &str {
    loop {
        text = text.trim_start();
        if let Some(rest) = text.strip_prefix("//") {
            text = rest.find('\n').map_or("", |k| &rest[k..]);
        } else if let Some(rest) = text.strip_prefix("/*") {
            text = rest.find("*/").map_or("", |k| &rest[k + 2..]);
        } else {
            return text;
        }
    }
}

/// One material's text (`Model(params)` or `File("path")`, a slice of `source`), every error
/// located in the file it stands in.
fn parse_material(
    file: &str,
    source: &str,
    text: &str,
    name: &str,
    registry: &MaterialRegistry,
    allow_file: bool,
) -> Result<MaterialDecl, SceneError> {
    let entry = Entry::of(file, source, text);
    let model = entry.ident;
    if model == MATERIAL_FILE && allow_file {
        let path: String = ron_options()
            .from_str(&entry.text[model.len()..])
            .map(|(p,): (String,)| p)
            .map_err(|e| entry.located(format!("material '{name}': expected File(\"path.ron\"): {}", e.code)))?;
        let base = Path::new(file).parent().unwrap_or(Path::new("."));
        let material_file = base.join(&path);
        let shown = material_file.display().to_string();
        let content = std::fs::read_to_string(&material_file)
            .map_err(|e| entry.located(format!("material '{name}': cannot read material file '{shown}': {e}")))?;
        return parse_material(&shown, &content, &content, name, registry, false);
    }
    if model.is_empty() {
        return Err(entry.located(format!(
            "material '{name}': expected a model such as LinearElastic(...) or File(\"path.ron\"); registered models: {}",
            registry.names().join(", ")
        )));
    }
    let Some(kind) = registry.get(model) else {
        return Err(entry.located(format!(
            "material '{name}': unknown model '{model}'; registered models: {}",
            registry.names().join(", ")
        )));
    };
    let place = format!("material '{name}'");
    entry.registered(kind.parse, &place, &format!("{place} ({model})"), |params| {
        Ok(MaterialDecl { model: model.to_string(), params })
    })
}

/// Reads, parses, applies `assignments` (`dotted.path=value`) and validates a scene file.
pub fn load_scene(path: &Path, assignments: &[String], registry: &MaterialRegistry) -> Result<Scene, SceneError> {
    let file = path.display().to_string();
    let source =
        std::fs::read_to_string(path).map_err(|e| SceneError::Read { file: file.clone(), message: e.to_string() })?;
    let mut scene = parse_scene(&file, &source, registry)?;
    for assignment in assignments {
        scene = apply_override(&scene, assignment)?;
    }
    validate(&file, &scene, registry)?;
    Ok(scene)
}
