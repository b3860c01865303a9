//! The open registry from scene names to material models.

use super::{MaterialModel, add_material_body};
use crate::stage::SimBuilder;
use std::collections::BTreeMap;
use std::ops::Range;

/// A problem with a material's parameters, naming the field where there is one.
#[derive(Debug, Clone, PartialEq)]
pub struct MaterialError {
    pub field: Option<String>,
    pub message: String,
}

impl MaterialError {
    pub fn field(field: &str, message: impl Into<String>) -> Self {
        Self { field: Some(field.to_string()), message: message.into() }
    }

    pub fn general(message: impl Into<String>) -> Self {
        Self { field: None, message: message.into() }
    }
}

/// What the scene checks need to know of a material before anything is spawned.
#[derive(Debug, Clone)]
pub struct MaterialInfo {
    pub density: f64,
    /// Wave speed in the undeformed state (for the initial stable step).
    pub wave_speed: f64,
    pub fields: &'static [&'static str],
}

/// Why the parameter text of a material was refused.
#[derive(Debug, Clone)]
pub enum ParseFailure {
    /// Not valid RON for the model (position relative to the parameter text).
    Syntax(ron::error::SpannedError),
    /// Valid RON, out-of-range values.
    Invalid(MaterialError),
}

type ParseFn = fn(&str) -> Result<serde_json::Value, ParseFailure>;
type DescribeFn = fn(&serde_json::Value) -> Result<MaterialInfo, MaterialError>;
type InstallFn = fn(&mut SimBuilder, &serde_json::Value, usize, Range<usize>) -> Result<(), MaterialError>;

/// The type-erased entry points of one registered model.
#[derive(Clone, Copy)]
pub struct MaterialKind {
    pub name: &'static str,
    /// RON parameter text (the part after the model name) into the scene's generic form.
    pub parse: ParseFn,
    pub describe: DescribeFn,
    /// Adds the model's plugin and one body's points to the simulation.
    pub install: InstallFn,
}

fn parse<M: MaterialModel>(text: &str) -> Result<serde_json::Value, ParseFailure> {
    let params: M = crate::scene::ron_options().from_str(text).map_err(ParseFailure::Syntax)?;
    // Checked before the JSON form is made, which cannot hold NaN or infinities.
    params.validate().map_err(ParseFailure::Invalid)?;
    serde_json::to_value(&params).map_err(|e| ParseFailure::Invalid(MaterialError::general(e.to_string())))
}

fn typed<M: MaterialModel>(value: &serde_json::Value) -> Result<M, MaterialError> {
    let params: M = serde_json::from_value(value.clone()).map_err(|e| MaterialError::general(e.to_string()))?;
    params.validate()?;
    Ok(params)
}

fn describe<M: MaterialModel>(value: &serde_json::Value) -> Result<MaterialInfo, MaterialError> {
    let params = typed::<M>(value)?;
    let speed = params.wave_speed(&glam::DMat3::IDENTITY, &Default::default());
    Ok(MaterialInfo { density: params.density(), wave_speed: speed, fields: params.field_names() })
}

fn install<M: MaterialModel>(
    builder: &mut SimBuilder,
    value: &serde_json::Value,
    body: usize,
    points: Range<usize>,
) -> Result<(), MaterialError> {
    let params = typed::<M>(value)?;
    add_material_body(builder, params, body, points);
    Ok(())
}

#[derive(Clone)]
pub struct MaterialRegistry {
    kinds: BTreeMap<&'static str, MaterialKind>,
}

impl Default for MaterialRegistry {
    fn default() -> Self {
        Self::with_builtin()
    }
}

impl MaterialRegistry {
    pub fn empty() -> Self {
        Self { kinds: BTreeMap::new() }
    }

    /// The models shipped with the engine.
    pub fn with_builtin() -> Self {
        let mut registry = Self::empty();
        registry.register::<super::StVenantKirchhoff>();
        registry.register::<super::NeoHookean>();
        registry.register::<super::J2Plasticity>();
        registry.register::<super::JohnsonCook>();
        registry.register::<super::ModifiedJohnsonCook>();
        registry
    }

    pub fn register<M: MaterialModel>(&mut self) -> &mut Self {
        self.kinds.insert(
            M::NAME,
            MaterialKind { name: M::NAME, parse: parse::<M>, describe: describe::<M>, install: install::<M> },
        );
        self
    }

    pub fn get(&self, name: &str) -> Option<&MaterialKind> {
        self.kinds.get(name)
    }

    /// Registered names, sorted: the list every "unknown model" error shows, taken from the
    /// registry itself so it cannot drift from the code.
    pub fn names(&self) -> Vec<&'static str> {
        self.kinds.keys().copied().collect()
    }
}
