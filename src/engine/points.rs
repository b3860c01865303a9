//! Points: the kinematic state shared by peridynamic particles (and, later, FE nodes).
//!
//! Every particle is an entity with a `PointId` that indexes the dense `Points` table, where
//! the state the step reads and writes lives (DESIGN.md: a random `Query::get` costs about 4x
//! an array index, so hot data is in dense resources and entities are for meaning:
//! authoring, inspection, output). Anything that is a point -- particle or FE node -- gets a
//! row here and is moved by the same integration system.

use bevy_ecs::prelude::*;
use glam::DVec3;
use std::ops::Range;

/// Row of this entity in `Points`.
#[derive(Component, Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct PointId(pub u32);

/// Body the entity belongs to (index into `Bodies`).
#[derive(Component, Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct BodyId(pub u16);

/// Marker: a peridynamic particle.
#[derive(Component, Debug, Clone, Copy, Default)]
pub struct Particle;

/// Marker: a node of a finite-element body (moved by the same integration as particles).
#[derive(Component, Debug, Clone, Copy, Default)]
pub struct FeNode;

/// The kind of tetrahedron of an FE body (its shape functions and quadrature are in
/// `fe::element`; the kind itself is part of what a body is, so it lives here).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum TetKind {
    Tet4,
    Tet10,
}

/// A finite element: its node entities (VTK order) and the material rows of its quadrature
/// points in `Deformation` / `StressTable`.
#[derive(Component, Debug, Clone)]
pub struct Element {
    pub kind: TetKind,
    pub nodes: Vec<Entity>,
    pub quadrature_rows: Range<u32>,
}

/// Reference position and volume together: the gradient and force loops read both for every
/// neighbour, so they share one 32-byte record (repr(C): the AVX2 bond sums load it as four
/// lanes, `bond_sums.rs`).
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C)]
pub struct RefPoint {
    pub x: DVec3,
    pub volume: f64,
}

/// Dense kinematic state, one row per point.
#[derive(Resource, Default, Debug, Clone)]
pub struct Points {
    pub reference: Vec<RefPoint>,
    pub position: Vec<DVec3>,
    pub velocity: Vec<DVec3>,
    /// Force at the current step (written by the force stages, read by integration).
    pub force: Vec<DVec3>,
    /// Force of the previous step, kept for the trapezoidal work integral.
    pub force_prev: Vec<DVec3>,
    pub mass: Vec<f64>,
    pub body: Vec<u16>,
}

impl Points {
    pub fn len(&self) -> usize {
        self.position.len()
    }

    pub fn is_empty(&self) -> bool {
        self.position.is_empty()
    }

    pub fn push(&mut self, x: DVec3, volume: f64, density: f64, velocity: DVec3, body: u16) -> u32 {
        let id = self.position.len() as u32;
        self.reference.push(RefPoint { x, volume });
        self.position.push(x);
        self.velocity.push(velocity);
        self.force.push(DVec3::ZERO);
        self.force_prev.push(DVec3::ZERO);
        self.mass.push(density * volume);
        self.body.push(body);
        id
    }
}

/// Where each point was made, for the rows whose reference has moved since (a particle body
/// that takes its configuration as its new reference, `Body(reference_update: ...)`): probes
/// and the displacement output measure from it, the bonds from the reference. NaN: the row's
/// reference is still where it was made (rows added later start so). Present only in scenes
/// that update references.
#[derive(Resource, Debug, Clone, Default)]
pub struct MadeAt(pub Vec<DVec3>);

impl MadeAt {
    /// Where row `i` was made.
    pub fn of(made: Option<&MadeAt>, points: &Points, i: usize) -> DVec3 {
        match made.and_then(|m| m.0.get(i)) {
            Some(x) if !x.x.is_nan() => *x,
            _ => points.reference[i].x,
        }
    }
}

/// What the engine knows of each body once it is spawned.
#[derive(Debug, Clone)]
pub struct BodyInfo {
    pub name: String,
    pub material: String,
    /// Rows of this body's points in `Points` (bodies are spawned contiguously).
    pub points: Range<usize>,
    /// Its material-point rows in `Deformation` / `StressTable`: its points for a particle
    /// body, its quadrature points for an FE body.
    pub material_rows: Range<usize>,
    /// Element kind and count of an FE body.
    pub elements: Option<(TetKind, usize)>,
    /// The length in the stable time step: the lattice spacing, or for an FE body
    /// `TetKind::stable_length_factor` x its smallest element altitude.
    pub spacing: f64,
    pub horizon: f64,
    /// How the body's families were built (bond models calibrate on it).
    pub family: crate::family::FamilySpec,
    /// Factor on the material wave speed in the stable step, for stiffness added by
    /// plugins (stabilisation); 1 without.
    pub stiffening: f64,
    /// The body this one is part of (the particles an FE body's elements became), which
    /// probes of that body include; None for a body of the scene.
    pub part_of: Option<usize>,
}

#[derive(Resource, Default, Debug, Clone)]
pub struct Bodies(pub Vec<BodyInfo>);

impl Bodies {
    /// The bodies that are part of body `index` (its particles, once its elements convert).
    pub fn parts_of(&self, index: usize) -> impl Iterator<Item = &BodyInfo> {
        self.0.iter().filter(move |b| b.part_of == Some(index))
    }

    pub fn by_name(&self, name: &str) -> Option<(usize, &BodyInfo)> {
        self.0.iter().enumerate().find(|(_, b)| b.name == name)
    }
}

/// The point rows each boundary of the scene holds (in scene order), with the velocity it
/// prescribes and its load curve: what a boundary's reaction force is summed over.
#[derive(Resource, Default, Debug, Clone)]
pub struct BoundaryRows(pub Vec<HeldRows>);

#[derive(Debug, Clone)]
pub struct HeldRows {
    pub rows: Vec<u32>,
    pub velocity: glam::DVec3,
    pub curve: Option<crate::load_curve::LoadCurve>,
}

impl HeldRows {
    /// The force the boundary exerts on the points it holds (N), from the state at the end of a
    /// step of length `dt` at time `t`: what it takes to give them their prescribed
    /// acceleration, m a, against the force the rest of the model puts on them (`force`, which
    /// the integration leaves unused on held points). A fixed or constant-velocity boundary has
    /// a = 0; one that follows a curve has a = v (c(t + dt/2) - c(t - dt/2)) / dt, the change of
    /// the mid-step velocities it sets.
    pub fn reaction(&self, points: &Points, t: f64, dt: f64) -> glam::DVec3 {
        let a = match &self.curve {
            Some(c) if dt > 0.0 => self.velocity * ((c.value(t + 0.5 * dt) - c.value(t - 0.5 * dt)) / dt),
            _ => glam::DVec3::ZERO,
        };
        self.rows.iter().map(|&i| points.mass[i as usize] * a - points.force[i as usize]).sum()
    }
}

/// Prescribed velocity on a set of points (a fixed region is velocity zero).
#[derive(Resource, Default, Debug, Clone)]
pub struct Constraints {
    pub points: Vec<u32>,
    pub velocity: Vec<DVec3>,
    /// Per point: true if constrained (for the integration loop).
    pub mask: Vec<bool>,
}
