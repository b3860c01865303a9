//! The source layout shows the architecture and keeps it: `src/engine` names no physics,
//! `src/physics` reads no file format, `src/io` runs no simulation, `src/run` assembles them;
//! no module imports one of a layer above its own, and the modules' imports have no cycle.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

const LAYERS: [&str; 4] = ["engine", "physics", "io", "run"];

fn rust_files(path: &Path) -> Vec<PathBuf> {
    if path.is_file() {
        return vec![path.to_path_buf()];
    }
    let mut files = Vec::new();
    for entry in std::fs::read_dir(path).unwrap() {
        files.extend(rust_files(&entry.unwrap().path()));
    }
    files.retain(|f| f.extension().is_some_and(|e| e == "rs"));
    files
}

/// The `crate::name` paths a module's files use, unit tests left out.
fn imports(files: &[PathBuf]) -> BTreeSet<String> {
    let mut names = BTreeSet::new();
    for file in files {
        let text = std::fs::read_to_string(file).unwrap();
        let code = text.split("#[cfg(test)]\nmod tests").next().unwrap();
        for part in code.split("crate::").skip(1) {
            let name: String = part.chars().take_while(|c| c.is_ascii_lowercase() || *c == '_').collect();
            names.insert(name);
        }
    }
    names
}

/// Each module (a file or folder under a layer) with its layer and the modules it imports.
fn modules() -> BTreeMap<String, (usize, BTreeSet<String>)> {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut modules = BTreeMap::new();
    for (layer, name) in LAYERS.iter().enumerate() {
        for entry in std::fs::read_dir(src.join(name)).unwrap() {
            let path = entry.unwrap().path();
            let module = path.file_stem().unwrap().to_string_lossy().to_string();
            if module != "mod" {
                modules.insert(module, (layer, imports(&rust_files(&path))));
            }
        }
    }
    let known: BTreeSet<String> = modules.keys().cloned().collect();
    for (module, (_, deps)) in modules.iter_mut() {
        deps.retain(|d| known.contains(d) && d != module);
    }
    modules
}

#[test]
fn no_module_imports_from_a_layer_above_its_own() {
    let modules = modules();
    assert!(modules.len() > 30, "the layers hold the modules: {:?}", modules.keys());
    let mut upward = Vec::new();
    for (module, (layer, deps)) in &modules {
        for dep in deps {
            if modules[dep].0 > *layer {
                upward.push(format!("{}::{module} -> {}::{dep}", LAYERS[*layer], LAYERS[modules[dep].0]));
            }
        }
    }
    assert!(upward.is_empty(), "imports against the layering: {upward:?}");
}

#[test]
fn the_modules_imports_have_no_cycle() {
    let modules = modules();
    // Kahn's algorithm: a module is placed once everything it imports is; a cycle never is.
    let mut placed = BTreeSet::new();
    loop {
        let ready: Vec<String> = modules
            .iter()
            .filter(|(m, (_, deps))| !placed.contains(*m) && deps.iter().all(|d| placed.contains(d)))
            .map(|(m, _)| m.clone())
            .collect();
        if ready.is_empty() {
            break;
        }
        placed.extend(ready);
    }
    let cyclic: Vec<_> = modules.keys().filter(|m| !placed.contains(*m)).collect();
    assert!(cyclic.is_empty(), "modules in (or behind) an import cycle: {cyclic:?}");
}
