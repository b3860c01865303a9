//! Entities that carry the fracture story: a particle that fails gets `Failed`, an element that
//! erodes gets `Eroded`, and a bond that breaks becomes an entity (`Bond` + `Broken`) at that
//! moment. Outputs (the fracture log) and library users read these marks.
//!
//! Intact bonds are not entities: the step reads and writes them in the CSR family table
//! (8 bytes per directed bond), and an entity per intact bond, never read by any system, cost
//! 160 to 180 bytes of peak memory per undirected bond (README, "Speed"). A bond's story
//! begins with its event, so only broken bonds are spawned, and only in scenes that ask for
//! the fracture log.
//!
//! The damage systems record what they broke in `FractureEvents` (present only with this
//! plugin); `mark_fracture` turns the records into marks in the output stage of every step
//! that has any. The marks carry the end-of-step time the damage decision was taken at,
//! which a crack-tip speed needs to step resolution; steps without events pay only the run
//! condition.

use crate::damage::{FractureEvents, ParticleFailure};
use crate::family::Bond;
use crate::fe::FeBodies;
use crate::integrate::Clock;
use crate::points::{PointId, Points};
use crate::stage::{EnginePlugin, OutputPhase, SimBuilder};
use bevy_ecs::prelude::*;
use glam::DVec3;
use serde::{Deserialize, Serialize};

/// A particle that failed (damage threshold or degenerate family) at `time` (s).
#[derive(Component, Debug, Clone, Copy, PartialEq)]
pub struct Failed {
    pub time: f64,
}

/// An element that eroded at `time` (s).
#[derive(Component, Debug, Clone, Copy, PartialEq)]
pub struct Eroded {
    pub time: f64,
}

/// The quadrature points of a kept element that failed (`ElementFailure::ZeroStress`): each
/// point's index in the element's rule and the time (s) it failed, in the order they failed.
#[derive(Component, Debug, Clone, Default, PartialEq)]
pub struct FailedPoints(pub Vec<(u8, f64)>);

/// A bond that broke at `time` (s); its entity also holds the `Bond` between the two points.
#[derive(Component, Debug, Clone, Copy, PartialEq)]
pub struct Broken {
    pub time: f64,
}

/// A mark on the entity of an element that became particles at `time` (s), where its centroid
/// was then, and the body it was part of (its nodes may be retired with it, so the fracture
/// log cannot find it from them).
#[derive(Component, Debug, Clone, Copy, PartialEq)]
pub struct Converted {
    pub time: f64,
    pub centroid: DVec3,
    pub body: u16,
}

/// A particle retired from the run at `time` (s) (`Simulation::retire_points`): it has left
/// the tables and lost its `PointId`; the entity keeps its story (`Failed` and the bonds).
#[derive(Component, Debug, Clone, Copy, PartialEq)]
pub struct Retired {
    pub time: f64,
}

/// The entity of every row of `Points` (particles and FE nodes), 8 bytes a point, so events
/// given as rows find their entities.
#[derive(Resource, Debug, Clone, Default)]
pub struct PointEntities(pub Vec<Entity>);

/// The element entities of every FE body, in the order of `FeBodies` and of its elements.
#[derive(Resource, Debug, Clone, Default)]
pub struct ElementEntities(pub Vec<Vec<Entity>>);

/// What has been marked: how far into `ParticleFailure::list`, and the entities marked by the
/// latest marking pass (taken by the fracture log's writer when there is one).
#[derive(Resource, Debug, Clone, Default)]
pub struct Lifecycle {
    pub marked_failures: usize,
    pub newly_marked: Vec<Entity>,
}

/// Whether the damage systems have recorded anything not yet marked.
pub fn fracture_pending(
    events: Res<FractureEvents>,
    failure: Option<Res<ParticleFailure>>,
    lifecycle: Res<Lifecycle>,
) -> bool {
    !events.bonds.is_empty() || failure.is_some_and(|f| f.list.len() > lifecycle.marked_failures)
}

/// The element of a failed material row past the points (an FE quadrature point), as (index
/// in `FeBodies`, element).
fn element_of_row(fe: &FeBodies, row: usize) -> Option<(usize, usize)> {
    fe.0.iter()
        .enumerate()
        .find(|(_, b)| b.rows.contains(&row))
        .map(|(k, b)| (k, (row - b.rows.start) / b.quadrature_per_element()))
}

/// Marks this step's broken bonds, failed particles, eroded elements and the failed points of
/// kept elements on their entities.
pub fn mark_fracture(world: &mut World) {
    let time = world.resource::<Clock>().time;
    let mut bonds = std::mem::take(&mut world.resource_mut::<FractureEvents>().bonds);
    bonds.sort_unstable();
    bonds.dedup();
    let failed: Vec<u32> = {
        let start = world.resource::<Lifecycle>().marked_failures;
        world.get_resource::<ParticleFailure>().map_or_else(Vec::new, |f| f.list[start..].to_vec())
    };
    world.resource_mut::<Lifecycle>().marked_failures += failed.len();
    let points = world.resource::<Points>().len();
    let entity_of = std::mem::take(&mut world.resource_mut::<PointEntities>().0);
    let mut marked: Vec<Entity> = world
        .spawn_batch(
            bonds
                .iter()
                .map(|&(i, j)| (Bond { a: entity_of[i as usize], b: entity_of[j as usize] }, Broken { time }))
                .collect::<Vec<_>>(),
        )
        .collect();
    for &row in &failed {
        let row = row as usize;
        if row < points {
            world.entity_mut(entity_of[row]).insert(Failed { time });
            marked.push(entity_of[row]);
            continue;
        }
        // The element and the point's place in its rule, from the FE tables (which follow the
        // rows as they move; the entity's `quadrature_rows` are those it was built with).
        let Some((body, e, q, eroded)) = world.get_resource::<FeBodies>().and_then(|fe| {
            let (body, e) = element_of_row(fe, row)?;
            let b = &fe.0[body];
            Some((body, e, (row - b.rows.start) % b.quadrature_per_element(), b.eroded[e]))
        }) else {
            continue;
        };
        let element = world.resource::<ElementEntities>().0[body][e];
        if eroded {
            // Every quadrature point of an eroded element fails in the same step: the first
            // one met marks the element.
            if !world.entity(element).contains::<Eroded>() {
                world.entity_mut(element).insert(Eroded { time });
                marked.push(element);
            }
            continue;
        }
        let mut entity = world.entity_mut(element);
        let mut points = entity.entry::<FailedPoints>().or_default().into_mut();
        // Marked once a pass however many of its points failed: the log reads them by time.
        if !points.0.iter().any(|(_, t)| *t == time) {
            marked.push(element);
        }
        points.0.push((q as u8, time));
    }
    world.resource_mut::<PointEntities>().0 = entity_of;
    world.resource_mut::<Lifecycle>().newly_marked = marked;
}

/// The marks as a checkpoint holds them: broken bonds by their rows, failed particles by row,
/// eroded elements by (FE body, element), each with its time, in the order they were made.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct SavedMarks {
    pub marked_failures: usize,
    pub bonds: Vec<(u32, u32, f64)>,
    pub points: Vec<(u32, f64)>,
    pub elements: Vec<(usize, usize, f64)>,
    /// Failed points of kept elements: (FE body, element, point, time).
    #[serde(default)]
    pub element_points: Vec<(usize, usize, u8, f64)>,
}

fn save_marks(world: &World) -> SavedMarks {
    let row = |e: Entity| world.get::<PointId>(e).expect("a bond joins two points").0;
    let bonds = world.try_query::<(&Bond, &Broken)>().map_or_else(Vec::new, |mut q| {
        q.iter(world).map(|(bond, broken)| (row(bond.a), row(bond.b), broken.time)).collect()
    });
    let points = world
        .try_query::<(&PointId, &Failed)>()
        .map_or_else(Vec::new, |mut q| q.iter(world).map(|(id, failed)| (id.0, failed.time)).collect());
    let elements = world.resource::<ElementEntities>().0.iter().enumerate().flat_map(|(body, list)| {
        list.iter().enumerate().filter_map(move |(e, entity)| world.get::<Eroded>(*entity).map(|m| (body, e, m.time)))
    });
    let element_points = world.resource::<ElementEntities>().0.iter().enumerate().flat_map(|(body, list)| {
        list.iter().enumerate().flat_map(move |(e, entity)| {
            world
                .get::<FailedPoints>(*entity)
                .into_iter()
                .flat_map(move |p| p.0.iter().map(move |&(q, t)| (body, e, q, t)))
        })
    });
    SavedMarks {
        marked_failures: world.resource::<Lifecycle>().marked_failures,
        bonds,
        points,
        elements: elements.collect(),
        element_points: element_points.collect(),
    }
}

/// Replaces the marks of the freshly built (and primed) world by the checkpoint's.
fn load_marks(world: &mut World, saved: SavedMarks) {
    let spawned: Vec<Entity> = world.query_filtered::<Entity, With<Broken>>().iter(world).collect();
    for e in spawned {
        world.despawn(e);
    }
    let failed: Vec<Entity> = world.query_filtered::<Entity, With<Failed>>().iter(world).collect();
    for e in failed {
        world.entity_mut(e).remove::<Failed>();
    }
    let eroded: Vec<Entity> = world.query_filtered::<Entity, With<Eroded>>().iter(world).collect();
    for e in eroded {
        world.entity_mut(e).remove::<Eroded>();
    }
    let partly: Vec<Entity> = world.query_filtered::<Entity, With<FailedPoints>>().iter(world).collect();
    for e in partly {
        world.entity_mut(e).remove::<FailedPoints>();
    }
    let entity_of = world.resource::<PointEntities>().0.clone();
    let bonds: Vec<_> = saved
        .bonds
        .iter()
        .map(|&(i, j, time)| (Bond { a: entity_of[i as usize], b: entity_of[j as usize] }, Broken { time }))
        .collect();
    world.spawn_batch(bonds);
    for (row, time) in saved.points {
        world.entity_mut(entity_of[row as usize]).insert(Failed { time });
    }
    for (body, e, time) in saved.elements {
        let element = world.resource::<ElementEntities>().0[body][e];
        world.entity_mut(element).insert(Eroded { time });
    }
    for (body, e, q, time) in saved.element_points {
        let element = world.resource::<ElementEntities>().0[body][e];
        world.entity_mut(element).entry::<FailedPoints>().or_default().into_mut().0.push((q, time));
    }
    world.resource_mut::<FractureEvents>().bonds.clear();
    *world.resource_mut::<Lifecycle>() = Lifecycle { marked_failures: saved.marked_failures, newly_marked: Vec::new() };
}

/// Records fracture events and marks entities; added when the scene asks for a fracture log.
pub struct LifecyclePlugin;

impl EnginePlugin for LifecyclePlugin {
    fn name(&self) -> &'static str {
        "lifecycle"
    }

    fn build(&self, builder: &mut SimBuilder) {
        // Ahead of the damage tables: the marked count is of the failure list before it moves.
        crate::rows::follow_first(&mut builder.world, "lifecycle", |world, change| {
            let gone = world.get_resource::<ParticleFailure>().map_or(0, |failure| {
                let marked = world.resource::<Lifecycle>().marked_failures.min(failure.list.len());
                failure.list[..marked].iter().filter(|&&i| !change.material.keeps(i as usize)).count()
            });
            world.resource_mut::<Lifecycle>().marked_failures -= gone;
        });
        builder.world.init_resource::<FractureEvents>();
        builder.world.init_resource::<Lifecycle>();
        builder.world.init_resource::<PointEntities>();
        builder.world.init_resource::<ElementEntities>();
        crate::checkpoint::register::<SavedMarks>(&mut builder.world, "lifecycle", save_marks, load_marks);
        builder.schedule.add_systems(mark_fracture.in_set(OutputPhase::Export).run_if(fracture_pending));
    }
}
