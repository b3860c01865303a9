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

/// Per-point quantities that materials publish for the laws that read them: an open set of
/// names (an equivalent plastic strain, a homologous temperature, a crack density, a failure
/// state), one column over the material rows each. A column exists only once a law asks for
/// it (`request_quantity`), and a material writes only the columns that exist, so a scene
/// whose laws read nothing pays nothing. A row whose material does not publish a quantity
/// keeps 0 in its column.
#[derive(Resource, Debug, Default, Clone)]
pub struct PointQuantities {
    columns: Vec<(String, Vec<f64>)>,
}

impl PointQuantities {
    /// The column of `name`, if some law asked for it.
    pub fn get(&self, name: &str) -> Option<&[f64]> {
        self.index(name).map(|k| self.columns[k].1.as_slice())
    }

    pub fn index(&self, name: &str) -> Option<usize> {
        self.columns.iter().position(|(n, _)| n == name)
    }

    pub fn column(&self, index: usize) -> &[f64] {
        &self.columns[index].1
    }

    pub fn column_mut(&mut self, index: usize) -> &mut [f64] {
        &mut self.columns[index].1
    }

    /// The names asked for, in the order they were.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.columns.iter().map(|(n, _)| n.as_str())
    }
}

/// Asks for the quantity `name` at every material row (a law that reads it calls this when it
/// is installed); returns the index of its column. Asking twice gives the same column.
pub fn request_quantity(world: &mut World, name: &str) -> usize {
    if !world.contains_resource::<PointQuantities>() {
        world.init_resource::<PointQuantities>();
        crate::rows::follow(world, "point_quantities", |world, change| {
            for (_, column) in world.resource_mut::<PointQuantities>().columns.iter_mut() {
                change.material.table(column, 0.0);
            }
        });
    }
    let rows = material_row_count(world);
    let mut quantities = world.resource_mut::<PointQuantities>();
    if let Some(k) = quantities.index(name) {
        return k;
    }
    quantities.columns.push((name.to_string(), vec![0.0; rows]));
    quantities.columns.len() - 1
}

/// The names of the per-point quantities that several laws publish or read.
pub mod quantity {
    /// Equivalent plastic strain, which ductile damage laws accumulate (J2 family).
    pub const EQUIVALENT_PLASTIC_STRAIN: &str = "equivalent_plastic_strain";
    /// Homologous temperature T* = (T - T_room) / (T_melt - T_room) in [0, 1], for damage laws
    /// with thermal softening of the failure strain.
    pub const HOMOLOGOUS_TEMPERATURE: &str = "homologous_temperature";
    /// A material's own failure state in [0, 1] (1: failed as the material defines it), read
    /// by the `MaterialFailure` damage law.
    pub const FAILURE_STATE: &str = "failure_state";
}
