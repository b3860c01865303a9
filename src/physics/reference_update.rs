//! `Body(reference_update: WhenSquashed(s))`: a correspondence particle body that takes the
//! configuration now as its new reference whenever a particle's lattice has squashed below the
//! smallest principal stretch s since the last one (the change itself, made between steps, is
//! `run::rereference`). The scene pays nothing unless a body asks for it.

use crate::points::{MadeAt, Points};
use crate::stage::{EnginePlugin, SimBuilder};
use bevy_ecs::prelude::*;
use glam::DVec3;
use serde::{Deserialize, Serialize};

/// When a particle body updates its reference.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum ReferenceUpdate {
    /// When some particle's smallest principal stretch since the last reference, that of
    /// F F0^-1, falls below this (0 < s < 1): its family has squashed to s of its horizon
    /// along some direction, and the stable step with it.
    WhenSquashed(f64),
}

impl ReferenceUpdate {
    pub fn min_stretch(&self) -> f64 {
        match self {
            ReferenceUpdate::WhenSquashed(s) => *s,
        }
    }

    /// What is wrong with the setting, as (field, message).
    pub fn check(&self) -> Result<(), (String, String)> {
        let s = self.min_stretch();
        if !(s > 0.0 && s < 1.0) {
            return Err(("WhenSquashed".into(), format!("is {s}; the stretch that triggers an update lies in (0, 1)")));
        }
        Ok(())
    }
}

/// A body that updates its reference, and how often it has.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UpdatingBody {
    /// Index among the bodies.
    pub body: usize,
    pub min_stretch: f64,
    pub updates: usize,
}

#[derive(Resource, Debug, Clone, Default)]
pub struct ReferenceUpdates {
    pub bodies: Vec<UpdatingBody>,
}

/// The tables of reference updates: the bodies, the carried deformation, where the points were
/// made, and all of them in checkpoints (the engine's tables that the updates change, families
/// and references, are saved from the start).
pub struct ReferenceUpdatePlugin(pub Vec<UpdatingBody>);

impl EnginePlugin for ReferenceUpdatePlugin {
    fn name(&self) -> &'static str {
        "reference_update"
    }

    fn build(&self, builder: &mut SimBuilder) {
        crate::correspondence::carry_deformation(builder);
        let world = &mut builder.world;
        let n = world.resource::<Points>().len();
        world.insert_resource(ReferenceUpdates { bodies: self.0.clone() });
        world.insert_resource(MadeAt(vec![DVec3::NAN; n]));
        crate::rows::follow(world, "reference_update", |world, change| {
            let mut made = world.resource_mut::<MadeAt>();
            change.points.table(&mut made.0, DVec3::NAN);
        });
        crate::checkpoint::register::<(Vec<UpdatingBody>, Vec<DVec3>)>(
            world,
            "reference_update",
            |w| (w.resource::<ReferenceUpdates>().bodies.clone(), w.resource::<MadeAt>().0.clone()),
            |w, (bodies, made)| {
                w.resource_mut::<ReferenceUpdates>().bodies = bodies;
                w.resource_mut::<MadeAt>().0 = made;
            },
        );
    }
}
