//! Checkpoints: the whole evolving state of a run, so that `perimpact run --resume DIR`
//! continues bitwise identically to a run that was never stopped.
//!
//! Every plugin that owns evolving state registers a part (a name, a save and a load
//! function) in `CheckpointParts` when it is built, so a new plugin adds its own state without
//! an edit here. What a scene determines (particles, bonds, masses, K^-1) is rebuilt from the
//! scene, which the checkpoint carries. Numbers go through serde_json with exact float
//! round-trip.

use bevy_ecs::prelude::*;
use serde::{Serialize, de::DeserializeOwned};
use serde_json::Value;

type SaveFn = Box<dyn Fn(&World) -> Value + Send + Sync>;
type LoadFn = Box<dyn Fn(&mut World, Value) -> Result<(), String> + Send + Sync>;

#[derive(Resource, Default)]
pub struct CheckpointParts(pub Vec<(String, SaveFn, LoadFn)>);

impl CheckpointParts {
    pub fn add(&mut self, name: &str, save: SaveFn, load: LoadFn) {
        if !self.0.iter().any(|(n, _, _)| n == name) {
            self.0.push((name.to_string(), save, load));
        }
    }
}

/// Registers a part saved as `get(world)` and restored with `set(world, value)`.
pub fn register<T: Serialize + DeserializeOwned + 'static>(
    world: &mut World,
    name: &str,
    get: fn(&World) -> T,
    set: fn(&mut World, T),
) {
    world.init_resource::<CheckpointParts>();
    let part = name.to_string();
    world.resource_mut::<CheckpointParts>().add(
        name,
        Box::new(move |w| serde_json::to_value(get(w)).expect("checkpoint state serialises")),
        Box::new(move |w, v| {
            let value: T = serde_json::from_value(v).map_err(|e| format!("checkpoint part '{part}': {e}"))?;
            set(w, value);
            Ok(())
        }),
    );
}

/// The state of every registered part.
pub fn save(world: &World) -> Value {
    let parts = world.resource::<CheckpointParts>();
    Value::Object(parts.0.iter().map(|(name, save, _)| (name.clone(), save(world))).collect())
}

/// Restores every registered part; a part missing from `state` is an error (the checkpoint is
/// of another kind of scene or version).
pub fn load(world: &mut World, mut state: Value) -> Result<(), String> {
    let parts = world.remove_resource::<CheckpointParts>().unwrap_or_default();
    let mut result = Ok(());
    for (name, _, load) in &parts.0 {
        match state.get_mut(name).map(Value::take) {
            Some(v) => {
                if let Err(e) = load(world, v) {
                    result = Err(e);
                    break;
                }
            }
            None => {
                result = Err(format!("the checkpoint has no part '{name}'"));
                break;
            }
        }
    }
    world.insert_resource(parts);
    result
}
