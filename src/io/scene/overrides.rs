//! `--set dotted.path=value`: studies change one field without editing the file.
//! The scene is edited through its JSON form, where enums keep their tags; list elements are
//! addressed by their `name` (bodies, probes) or by index, `materials.<name>.<field>`
//! reaches the material's parameters and `materials.<name>=Model(...)` replaces the material.

use super::{Scene, SceneError};
use serde_json::Value;

fn fail(assignment: &str, message: impl Into<String>) -> SceneError {
    SceneError::Override { assignment: assignment.to_string(), message: message.into() }
}

/// The value as JSON: `true`/`false`, a bare word (`material=steel`, `axis=Y`) as a string,
/// otherwise RON syntax (numbers, tuples, quoted strings), falling back to the raw text.
fn parse_value(text: &str) -> Value {
    match text {
        "true" => return Value::Bool(true),
        "false" => return Value::Bool(false),
        _ => {}
    }
    let bare_word = !text.is_empty() && text.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
    if bare_word && !text.starts_with(|c: char| c.is_ascii_digit()) {
        return Value::String(text.to_string());
    }
    match super::ron_options().from_str::<ron::Value>(&quote_unit_variants(text)) {
        Ok(v) => serde_json::to_value(v).unwrap_or_else(|_| Value::String(text.to_string())),
        Err(_) => Value::String(text.to_string()),
    }
}

/// Where a scan of RON text stands with string literals, so that brackets, commas and names
/// inside quotes are left alone.
#[derive(Default)]
struct Quotes {
    quoted: bool,
    escaped: bool,
}

impl Quotes {
    /// Takes the next character: true if it belongs to a string literal (its quotes included).
    fn inside(&mut self, ch: char) -> bool {
        if self.quoted {
            match ch {
                _ if self.escaped => self.escaped = false,
                '\\' => self.escaped = true,
                '"' => self.quoted = false,
                _ => {}
            }
            return true;
        }
        self.quoted = ch == '"';
        self.quoted
    }
}

/// Writes a field's unit-variant value (`triaxiality: FamilyAverage`) as a string: RON's
/// untyped value would read the bare name as `()` and lose it, where the scene's enum reads
/// the string as its variant. A name counts when it starts with a capital, follows a field's
/// colon and opens no parenthesis (`Some(..)`, `Uniform(..)` stay as they are), and is not
/// `None`.
fn quote_unit_variants(text: &str) -> String {
    let (mut out, mut quotes, mut after_colon) = (String::with_capacity(text.len() + 8), Quotes::default(), false);
    let mut chars = text.char_indices().peekable();
    while let Some((k, ch)) = chars.next() {
        if quotes.inside(ch) {
            out.push(ch);
            after_colon = false;
            continue;
        }
        if after_colon && ch.is_ascii_uppercase() {
            let end = text[k..].find(|c: char| !(c.is_ascii_alphanumeric() || c == '_')).map_or(text.len(), |n| k + n);
            let name = &text[k..end];
            let opens = text[end..].trim_start().starts_with('(');
            if opens || name == "None" {
                out.push_str(name);
            } else {
                out.push('"');
                out.push_str(name);
                out.push('"');
            }
            while chars.peek().is_some_and(|(n, _)| *n < end) {
                chars.next();
            }
            after_colon = false;
            continue;
        }
        match ch {
            ':' => {
                after_colon = true;
                out.push(ch);
                continue;
            }
            c if c.is_whitespace() => {
                out.push(c);
                continue;
            }
            _ => {}
        }
        after_colon = false;
        out.push(ch);
    }
    out
}

/// The `name` of a list element, looking through an enum tag (`{"Extent": {"name": ..}}`).
fn element_name(item: &Value) -> Option<&str> {
    item.get("name").and_then(Value::as_str).or_else(|| match item {
        Value::Object(map) if map.len() == 1 => map.values().next()?.get("name")?.as_str(),
        _ => None,
    })
}

fn keys(v: &Value) -> String {
    match v {
        Value::Object(map) => map.keys().cloned().collect::<Vec<_>>().join(", "),
        Value::Array(items) => {
            let names: Vec<String> = items
                .iter()
                .enumerate()
                .map(|(i, item)| element_name(item).map_or(i.to_string(), str::to_string))
                .collect();
            names.join(", ")
        }
        _ => String::new(),
    }
}

/// Finds a child by key, list element name or index; externally tagged enums
/// (`{"Box": {...}}`) are looked through, so `shape.max` works.
fn child<'a>(node: &'a mut Value, segment: &str) -> Option<&'a mut Value> {
    match node {
        Value::Object(map) => {
            if map.contains_key(segment) {
                return map.get_mut(segment);
            }
            if map.len() == 1 {
                let inner = map.values_mut().next()?;
                if inner.is_object() {
                    return child(inner, segment);
                }
            }
            None
        }
        Value::Array(items) => {
            let by_name = items.iter().position(|item| element_name(item) == Some(segment));
            let index = by_name.or_else(|| segment.parse::<usize>().ok().filter(|i| *i < items.len()))?;
            items.get_mut(index)
        }
        _ => None,
    }
}

/// `Name(...)` written as RON writes an enum variant, in the externally tagged JSON form the
/// scene's enums take (`{"Name": {...}}`, `{"Name": value}` for a one-field tuple variant): RON's
/// own value type drops the name. None for any other text.
fn tagged_variant(text: &str) -> Option<Value> {
    let open = text.find('(')?;
    let name = text[..open].trim_end();
    let is_name = name.starts_with(|c: char| c.is_ascii_uppercase())
        && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
    if !is_name || !text.ends_with(')') {
        return None;
    }
    let body = &text[open..];
    let inner = match parse_value(body) {
        Value::Null => Value::Object(Default::default()),
        Value::Array(mut items) if items.len() == 1 => items.remove(0),
        other => other,
    };
    Some(Value::Object([(name.to_string(), inner)].into_iter().collect()))
}

/// `[A(...), B(...), ...]`, a list whose elements may be enum variants (`initial_velocity`,
/// `damage`, `probes`), each element read as `tagged_variant` reads one, or plainly. None
/// for any other text.
fn tagged_list(text: &str) -> Option<Value> {
    let inner = text.strip_prefix('[')?.strip_suffix(']')?;
    let items = split_top_level(inner)?;
    let values = items.into_iter().map(|item| tagged_variant(item).unwrap_or_else(|| parse_value(item))).collect();
    Some(Value::Array(values))
}

/// The comma-separated items of a list's inside (or of `--vary`'s values), split only at its
/// own level (not inside parentheses, brackets, braces or quotes); a trailing comma is
/// allowed. None if the brackets or quotes do not balance.
pub fn split_top_level(inner: &str) -> Option<Vec<&str>> {
    let (mut items, mut depth, mut start, mut quotes) = (Vec::new(), 0i32, 0, Quotes::default());
    for (k, ch) in inner.char_indices() {
        if quotes.inside(ch) {
            continue;
        }
        match ch {
            '(' | '[' | '{' => depth += 1,
            ')' | ']' | '}' => depth -= 1,
            ',' if depth == 0 => {
                items.push(inner[start..k].trim());
                start = k + 1;
            }
            _ => {}
        }
        if depth < 0 {
            return None;
        }
    }
    if depth != 0 || quotes.quoted {
        return None;
    }
    let last = inner[start..].trim();
    if !last.is_empty() {
        items.push(last);
    }
    Some(items)
}

pub fn apply_override(scene: &Scene, assignment: &str) -> Result<Scene, SceneError> {
    let (path, value) = assignment.split_once('=').ok_or_else(|| fail(assignment, "expected dotted.path=value"))?;
    let mut segments: Vec<&str> = path.trim().split('.').collect();
    if segments.iter().any(|s| s.is_empty()) {
        return Err(fail(assignment, "empty segment in the path"));
    }
    // materials.<name>.<field> means the field of the material's parameters.
    if segments.len() >= 3 && segments[0] == "materials" && segments[2] != "params" && segments[2] != "model" {
        segments.insert(2, "params");
    }
    let mut root = serde_json::to_value(scene).map_err(|e| fail(assignment, e.to_string()))?;
    let mut node = &mut root;
    for (depth, segment) in segments.iter().enumerate() {
        let valid = keys(node);
        node = child(node, segment).ok_or_else(|| {
            fail(assignment, format!("no '{segment}' at '{}'; valid here: {valid}", segments[..depth].join(".")))
        })?;
    }
    let text = value.trim();
    // materials.<name>=Model(...) replaces the whole material, as the file writes it: its model
    // from the name, its parameters from the fields (checked against the registry later, with
    // the rest of the scene).
    if segments.len() == 2
        && segments[0] == "materials"
        && let Some(Value::Object(variant)) = tagged_variant(text)
        && let Some((model, params)) = variant.into_iter().next()
    {
        let target = locate(&mut root, &segments).expect("the path was walked above");
        *target = serde_json::json!({ "model": model, "params": params });
        return serde_json::from_value(root).map_err(|e| fail(assignment, format!("value '{text}' does not fit: {e}")));
    }
    // A `Name(...)` may be an enum variant (which needs its tag) or a named struct (which must
    // not have it), and a list may hold either: the tagged reading is tried first, the plain
    // one gives the error.
    if let Some(tagged) = tagged_variant(text).or_else(|| tagged_list(text)) {
        let mut attempt = root.clone();
        if let Some(target) = locate(&mut attempt, &segments) {
            *target = tagged;
            if let Ok(scene) = serde_json::from_value(attempt) {
                return Ok(scene);
            }
        }
    }
    let target = locate(&mut root, &segments).expect("the path was walked above");
    *target = parse_value(text);
    serde_json::from_value(root).map_err(|e| fail(assignment, format!("value '{text}' does not fit: {e}")))
}

/// The node at `segments` (which the caller has checked exists).
fn locate<'a>(root: &'a mut Value, segments: &[&str]) -> Option<&'a mut Value> {
    segments.iter().try_fold(root, |node, segment| child(node, segment))
}
