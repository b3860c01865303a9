//! Extension points beside materials: damage laws, probes and whole stage plugins, each a
//! type outside the engine registered by the name a scene uses, with no edit to the engine.
//!
//! A scene writes them as it writes the built-in ones:
//! `damage: [CriticalStretch(critical_stretch: 1e-3), MyLaw(limit: 0.2)]` in a body,
//! `probes: [MyProbe(name: "x", ...)]`, and a top-level `plugins: [MyStage(...)]`. The parser
//! asks the registry for each entry's name first (so an extension's parameters are parsed and
//! checked by its own type, with errors located in the file) and reads the built-in types
//! otherwise. What a damage law may read and write is the engine's open per-point tables
//! (`Points`, `Deformation`, `StressTable`, `FieldTable`), the quantities materials publish
//! (`PointQuantities`, for the names the law declares it reads) and the damage channel
//! (`PendingDamage`: it proposes failures, `DamagePhase::Apply` applies them with the
//! built-in laws' proposals).

use crate::ron_text::{MaterialError, ParseFailure, parse_with, typed_with};
use crate::stage::SimBuilder;
use bevy_ecs::world::World;
use serde::{Serialize, de::DeserializeOwned};
use std::ops::Range;

/// A damage law: decides, from the state at the end of the step, which points of its body
/// fail (by pushing them to `PendingDamage::failing` in `DamagePhase::Decide`).
pub trait DamageLaw: Serialize + DeserializeOwned + Send + Sync + 'static {
    /// The name scene files use: `MyLaw` in `damage: [MyLaw(...)]`.
    const NAME: &'static str;

    /// Checks the parameters; an error names the field.
    fn validate(&self) -> Result<(), MaterialError> {
        Ok(())
    }

    /// The per-point quantities the law reads (`PointQuantities`), which the material of
    /// every body that lists it must publish (`Constitutive::published`): the scene check
    /// refuses a body whose material does not, and the engine asks for the columns before
    /// `install`, so the law finds them with `PointQuantities::index`.
    fn reads(&self) -> &'static [&'static str] {
        &[]
    }

    /// Adds the law for one body: `rows` are its material rows (particles, or the quadrature
    /// points of an FE body). Called once per body that lists the law, after the damage
    /// machinery (`ParticleFailure`, `PendingDamage`) is in the world.
    fn install(&self, builder: &mut SimBuilder, body: usize, rows: Range<usize>);
}

/// A probe: one named number of the state, sampled with the history and reported in the
/// summary.
pub trait Probe: Serialize + DeserializeOwned + Send + Sync + 'static {
    const NAME: &'static str;

    /// The column name in history.csv and summary.json.
    fn name(&self) -> &str;

    fn validate(&self) -> Result<(), MaterialError> {
        Ok(())
    }

    /// The value now (NaN when it has none), read at output cadence after the built-in
    /// probes, from the whole world.
    fn evaluate(&self, world: &World) -> f64;
}

/// A stage plugin: systems and resources of its own, in the stages and phases it names
/// (`crate::stage`), asked for by a scene's `plugins: [...]`.
pub trait StagePlugin: Serialize + DeserializeOwned + Send + Sync + 'static {
    const NAME: &'static str;

    fn validate(&self) -> Result<(), MaterialError> {
        Ok(())
    }

    fn install(&self, builder: &mut SimBuilder);
}

type ParseFn = fn(&str) -> Result<serde_json::Value, ParseFailure>;

/// The type-erased entry points of a registered damage law.
#[derive(Clone, Copy)]
pub struct DamageLawKind {
    pub name: &'static str,
    pub parse: ParseFn,
    pub install: fn(&mut SimBuilder, &serde_json::Value, usize, Range<usize>) -> Result<(), MaterialError>,
    /// The quantities the law reads, from its parameters (none if they do not parse: the parse
    /// reports that).
    pub reads: fn(&serde_json::Value) -> Vec<&'static str>,
}

impl DamageLawKind {
    pub fn of<L: DamageLaw>() -> Self {
        Self {
            name: L::NAME,
            parse: |text| parse_with::<L>(text, L::validate),
            install: |builder, value, body, rows| {
                let law = typed_with::<L>(value, L::validate)?;
                for name in law.reads() {
                    crate::material_points::request_quantity(&mut builder.world, name);
                }
                law.install(builder, body, rows);
                Ok(())
            },
            reads: |value| typed_with::<L>(value, L::validate).map_or_else(|_| Vec::new(), |law| law.reads().to_vec()),
        }
    }
}

/// A probe as the step holds it once built.
pub trait ErasedProbe: Send + Sync {
    fn evaluate(&self, world: &World) -> f64;
}

impl<P: Probe> ErasedProbe for P {
    fn evaluate(&self, world: &World) -> f64 {
        Probe::evaluate(self, world)
    }
}

#[derive(Clone, Copy)]
pub struct ProbeKind {
    pub name: &'static str,
    pub parse: ParseFn,
    /// The probe's column name, from its parameters.
    pub label: fn(&serde_json::Value) -> Result<String, MaterialError>,
    pub make: fn(&serde_json::Value) -> Result<Box<dyn ErasedProbe>, MaterialError>,
}

impl ProbeKind {
    pub fn of<P: Probe>() -> Self {
        Self {
            name: P::NAME,
            parse: |text| parse_with::<P>(text, P::validate),
            label: |value| Ok(typed_with::<P>(value, P::validate)?.name().to_string()),
            make: |value| Ok(Box::new(typed_with::<P>(value, P::validate)?)),
        }
    }
}

#[derive(Clone, Copy)]
pub struct StagePluginKind {
    pub name: &'static str,
    pub parse: ParseFn,
    pub install: fn(&mut SimBuilder, &serde_json::Value) -> Result<(), MaterialError>,
}

impl StagePluginKind {
    pub fn of<S: StagePlugin>() -> Self {
        Self {
            name: S::NAME,
            parse: |text| parse_with::<S>(text, S::validate),
            install: |builder, value| {
                typed_with::<S>(value, S::validate)?.install(builder);
                Ok(())
            },
        }
    }
}

/// A stage plugin as a scene declares it: the registered name and its parameters.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PluginDecl {
    pub plugin: String,
    pub params: serde_json::Value,
}
