//! The material-point tables: the bond table, and F, its rate, K^-1 and the stress of every
//! material row (the rows of `Points` first, then the quadrature points of the finite
//! elements). Gradient systems (correspondence, finite elements) write F; material laws read F
//! and write the stress; viscosity, damage, guards and output read them. They are the engine's,
//! so no plugin depends on another for them.

use crate::family::Families;
use crate::points::Points;
use bevy_ecs::prelude::*;
use glam::DMat3;

/// The bond table as a resource.
#[derive(Resource, Debug, Default, Clone)]
pub struct FamilyTable(pub Families);

/// Kinematic tensors of every material point: the rows of `Points` first (a particle's row is
/// its point's; FE nodes have rows that stay F = I), then the quadrature points of the finite
/// elements. Material laws, viscosity and damage work on ranges of these rows and so serve
/// particles and elements alike.
#[derive(Resource, Debug, Default, Clone)]
pub struct Deformation {
    pub k_inv: Vec<DMat3>,
    pub f: Vec<DMat3>,
    pub f_dot: Vec<DMat3>,
    /// Reference volume of each material point (a particle's volume; a quadrature point's
    /// weight times its reference Jacobian; 0 on FE node rows), for energies and means.
    pub volume: Vec<f64>,
}

/// Number of material-point rows (points, then quadrature points); the points alone in a
/// scene without a stress from F.
pub fn material_row_count(world: &World) -> usize {
    world.get_resource::<Deformation>().map_or_else(|| world.resource::<Points>().len(), |d| d.f.len())
}

/// Moves the material-point tables with a change of rows (rows added start undeformed, with
/// K^-1 and volume zero until their body sets them); shared by particle and FE bodies.
pub fn follow_deformation_tables(world: &mut World, change: &crate::rows::RowChange) {
    let m = &change.material;
    if let Some(mut d) = world.get_resource_mut::<Deformation>() {
        m.table(&mut d.k_inv, DMat3::ZERO);
        m.table(&mut d.f, DMat3::IDENTITY);
        m.table(&mut d.f_dot, DMat3::ZERO);
        m.table(&mut d.volume, 0.0);
    }
    if let Some(mut s) = world.get_resource_mut::<StressTable>() {
        m.table(&mut s.p, DMat3::ZERO);
        m.table(&mut s.p_k_inv, DMat3::ZERO);
    }
}

/// Per-particle first Piola-Kirchhoff stress, written by the material stress systems.
#[derive(Resource, Debug, Default, Clone)]
pub struct StressTable {
    pub p: Vec<DMat3>,
    /// Scratch: P K^-1, formed once per particle before the bond pass.
    pub p_k_inv: Vec<DMat3>,
}
