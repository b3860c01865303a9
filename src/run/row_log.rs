//! The log of a world's changes of rows and the engine's half of each change: the events,
//! what they brought in and took out, the engine tables a checkpoint then holds, and the move
//! of `Points`, `Constraints`, body ranges, bonds and point entities through a `RowChange`
//! (plugins move their own tables after, `rows::apply`). Spawning and retiring (`topology`)
//! and converting elements (`conversion`) make their changes with it.

use crate::correspondence::{Deformation, FamilyTable};
use crate::family::Families;
use crate::lifecycle::{PointEntities, Retired};
use crate::points::{Bodies, BodyId, Constraints, Particle, PointId, Points};
use crate::rows::RowChange;
use crate::scene::{BodySpec, MaterialDecl};
use crate::sim::Simulation;
use bevy_ecs::prelude::*;
use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};

/// One change of the world's rows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum TopologyEvent {
    /// A body added at `time`, of material `material` (its declaration kept, so the change can
    /// be replayed without the caller).
    Spawned { time: f64, step: u64, body: Box<BodySpec>, material: MaterialDecl },
    /// Points retired at `time`, by their rows at that moment.
    Retired { time: f64, step: u64, points: Vec<u32> },
    /// Elements of converting body `converting` (an index into `fe::conversion::Conversion`)
    /// that became particles at `time`, by their indices at that moment.
    Converted { time: f64, step: u64, converting: usize, elements: Vec<u32> },
}

/// The change that converts elements into particles (`conversion::convert_elements`, put
/// here by the build of a scene that converts), which a resumed run replays.
#[derive(Resource, Clone, Copy)]
pub struct ConvertElements(pub fn(&mut Simulation, usize, &[u32], f64));

/// The changes so far and what they moved in and out.
#[derive(Resource, Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Topology {
    pub events: Vec<TopologyEvent>,
    pub mass_added: f64,
    pub momentum_added: DVec3,
    pub mass_retired: f64,
    pub momentum_retired: DVec3,
}

/// The engine tables that a change alters and the scene cannot rebuild: saved in checkpoints
/// once the topology has changed.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct EngineTables {
    reference: Vec<(DVec3, f64)>,
    mass: Vec<f64>,
    body: Vec<u16>,
    offsets: Vec<u32>,
    neighbours: Vec<u32>,
    weight: Vec<f32>,
    constraints: (Vec<u32>, Vec<DVec3>, Vec<bool>),
    k_inv: Option<Vec<DMat3>>,
    volume: Option<Vec<f64>>,
    stiffening: Option<Vec<f64>>,
    /// The damage law's reference family weights and shape-tensor traces, which a change that
    /// rereferences rows sets from the configuration then (a replay sees another).
    #[serde(default)]
    bond_reference: Option<(Vec<f64>, Vec<f64>)>,
}

fn save_tables(world: &World) -> EngineTables {
    let p = world.resource::<Points>();
    let f = &world.resource::<FamilyTable>().0;
    let c = world.resource::<Constraints>();
    let d = world.get_resource::<Deformation>();
    EngineTables {
        reference: p.reference.iter().map(|r| (r.x, r.volume)).collect(),
        mass: p.mass.clone(),
        body: p.body.clone(),
        offsets: f.offsets.clone(),
        neighbours: f.neighbours.clone(),
        weight: f.weight.clone(),
        constraints: (c.points.clone(), c.velocity.clone(), c.mask.clone()),
        k_inv: d.map(|d| d.k_inv.clone()),
        volume: d.map(|d| d.volume.clone()),
        stiffening: world.get_resource::<crate::damage::FamilyStiffening>().map(|s| s.0.clone()),
        bond_reference: world
            .get_resource::<crate::damage::BondDamage>()
            .map(|b| (b.initial_weight.clone(), b.initial_shape_trace.clone())),
    }
}

fn load_tables(world: &mut World, t: EngineTables) {
    {
        let mut p = world.resource_mut::<Points>();
        p.reference = t.reference.into_iter().map(|(x, volume)| crate::points::RefPoint { x, volume }).collect();
        (p.mass, p.body) = (t.mass, t.body);
    }
    world.resource_mut::<FamilyTable>().0 = Families { offsets: t.offsets, neighbours: t.neighbours, weight: t.weight };
    {
        let mut c = world.resource_mut::<Constraints>();
        (c.points, c.velocity, c.mask) = t.constraints;
    }
    if let (Some(mut d), Some(k_inv), Some(volume)) = (world.get_resource_mut::<Deformation>(), t.k_inv, t.volume) {
        (d.k_inv, d.volume) = (k_inv, volume);
    }
    if let (Some(mut s), Some(stiffening)) = (world.get_resource_mut::<crate::damage::FamilyStiffening>(), t.stiffening)
    {
        s.0 = stiffening;
    }
    if let (Some(mut b), Some((weight, trace))) =
        (world.get_resource_mut::<crate::damage::BondDamage>(), t.bond_reference)
    {
        (b.initial_weight, b.initial_shape_trace) = (weight, trace);
    }
}

/// The topology resource and, after the first change, the checkpoint part of the engine
/// tables (a run that never changes keeps its checkpoints as small as before).
pub(crate) fn init_topology(world: &mut World) {
    if world.contains_resource::<Topology>() {
        return;
    }
    world.init_resource::<Topology>();
    // JSON: a spawned body's declaration holds open parameters (registered laws) as JSON values.
    crate::checkpoint::register_json::<Topology>(
        world,
        "topology",
        |w| w.resource::<Topology>().clone(),
        |w, t| w.insert_resource(t),
    );
    crate::checkpoint::register::<EngineTables>(world, "engine_tables", save_tables, load_tables);
}

/// The bodies' point and material ranges through `change`.
pub(crate) fn move_body_ranges(world: &mut World, change: &RowChange) {
    for b in world.resource_mut::<Bodies>().0.iter_mut() {
        b.points = change.points.range(b.points.clone());
        b.material_rows = change.material.range(b.material_rows.clone());
    }
}

/// Moves the engine's own tables through a change: points, constraints, body ranges, bonds and
/// point entities (`Retired` at `time` on the entities of the rows that go). Rows added are
/// zero, without bonds, and get fresh particle entities of body `added_body`; the caller
/// fills them.
pub(crate) fn move_engine_tables(world: &mut World, change: &RowChange, time: f64, added_body: u16) {
    let m = &change.points;
    {
        let mut p = world.resource_mut::<Points>();
        let rp = crate::points::RefPoint { x: DVec3::ZERO, volume: 0.0 };
        m.table(&mut p.reference, rp);
        m.table(&mut p.position, DVec3::ZERO);
        m.table(&mut p.velocity, DVec3::ZERO);
        m.table(&mut p.force, DVec3::ZERO);
        m.table(&mut p.force_prev, DVec3::ZERO);
        m.table(&mut p.mass, 0.0);
        m.table(&mut p.body, 0);
        let mut c = world.resource_mut::<Constraints>();
        let Constraints { points, velocity, mask } = &mut *c;
        let kept: Vec<(u32, DVec3)> = points
            .iter()
            .zip(velocity.iter())
            .filter_map(|(i, v)| m.row(*i as usize).map(|n| (n as u32, *v)))
            .collect();
        (*points, *velocity) = kept.into_iter().unzip();
        m.table(mask, false);
        if let Some(mut held) = world.get_resource_mut::<crate::points::BoundaryRows>() {
            for boundary in held.0.iter_mut() {
                m.list(&mut boundary.rows);
            }
        }
        world.resource_mut::<FamilyTable>().0.remap(m);
        let entities = std::mem::take(&mut world.resource_mut::<PointEntities>().0);
        let mut moved = vec![Entity::PLACEHOLDER; m.new_len()];
        for (i, e) in entities.into_iter().enumerate() {
            match m.row(i) {
                Some(n) => {
                    // Most rows keep their place: only the moved ones are told.
                    if n != i {
                        world.entity_mut(e).insert(PointId(n as u32));
                    }
                    moved[n] = e;
                }
                None => {
                    world.entity_mut(e).remove::<PointId>().insert(Retired { time });
                }
            }
        }
        for n in m.added() {
            moved[n] = world.spawn((Particle, PointId(n as u32), BodyId(added_body))).id();
        }
        world.resource_mut::<PointEntities>().0 = moved;
    }
    move_body_ranges(world, change);
}

/// A change of rows, the engine's tables first, then every plugin's.
pub(crate) fn apply_change(world: &mut World, change: &RowChange, time: f64) {
    move_engine_tables(world, change, time, 0);
    crate::rows::apply(world, change);
}
