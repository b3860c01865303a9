//! State-based peridynamics with constitutive correspondence (thesis ch. 4, eqs. 4.9, 4.17).
//!
//! Gradient stage: K_i = sum_j w xi (x) xi V_j (kept inverted; changes only when bonds break),
//! F_i = (sum_j w Y (x) xi V_j) K_i^-1, Fdot_i likewise from velocities.
//! Force stage, in the pull (gather) form of physics.md 1:
//! f_i = V_i sum_j w_ij (A_i + A_j) xi_ij V_j with A = P K^-1, so each particle writes only
//! its own force and both passes run race-free in parallel.

use crate::family::Families;
use crate::math::{CHUNK, outer};
use crate::points::Points;
use crate::stage::{EnginePlugin, SimBuilder, Stage};
use bevy_ecs::prelude::*;
use glam::{DMat3, DVec3};
use rayon::prelude::*;

/// The bond table as a resource.
#[derive(Resource, Debug, Default, Clone)]
pub struct FamilyTable(pub Families);

/// Per-particle kinematic tensors.
#[derive(Resource, Debug, Default, Clone)]
pub struct Deformation {
    pub k_inv: Vec<DMat3>,
    pub f: Vec<DMat3>,
    pub f_dot: Vec<DMat3>,
}

/// Per-particle first Piola-Kirchhoff stress, written by the material stress systems.
#[derive(Resource, Debug, Default, Clone)]
pub struct StressTable {
    pub p: Vec<DMat3>,
    /// Scratch: P K^-1, formed once per particle before the bond pass.
    pub p_k_inv: Vec<DMat3>,
}

/// Shape tensor of row i, from its intact bonds.
pub fn shape_tensor(families: &Families, points: &Points, i: usize) -> DMat3 {
    let xi0 = points.reference[i].x;
    let mut k = DMat3::ZERO;
    for b in families.row(i) {
        let j = families.neighbours[b] as usize;
        let r = points.reference[j];
        let xi = r.x - xi0;
        k += outer(xi, xi * (families.weight[b] as f64 * r.volume));
    }
    k
}

/// Inverse shape tensors for all rows; `Err(row)` for the first row whose K is singular
/// (fewer than three non-coplanar neighbours).
pub fn inverse_shape_tensors(families: &Families, points: &Points) -> Result<Vec<DMat3>, usize> {
    let k_inv: Vec<Option<DMat3>> = (0..families.rows())
        .into_par_iter()
        .map(|i| {
            let k = shape_tensor(families, points, i);
            let scale = (k.x_axis.x + k.y_axis.y + k.z_axis.z) / 3.0;
            let det = k.determinant();
            (scale > 0.0 && det > 1e-9 * scale.powi(3)).then(|| k.inverse())
        })
        .collect();
    k_inv.into_iter().enumerate().map(|(i, k)| k.ok_or(i)).collect()
}

pub fn gradient(families: Res<FamilyTable>, points: Res<Points>, mut deformation: ResMut<Deformation>) {
    let fam = &families.0;
    let pts = &*points;
    let Deformation { k_inv, f, f_dot } = &mut *deformation;
    let k_inv = &*k_inv;
    f.par_chunks_mut(CHUNK).zip(f_dot.par_chunks_mut(CHUNK)).enumerate().for_each(|(c, (fc, fdc))| {
        for k in 0..fc.len() {
            let i = c * CHUNK + k;
            let x_i = pts.reference[i].x;
            let y_i = pts.position[i];
            let v_i = pts.velocity[i];
            // Columns of sum w V_j Y (x) xi and sum w V_j (v_j - v_i) (x) xi.
            let (mut n0, mut n1, mut n2) = (DVec3::ZERO, DVec3::ZERO, DVec3::ZERO);
            let (mut d0, mut d1, mut d2) = (DVec3::ZERO, DVec3::ZERO, DVec3::ZERO);
            for b in fam.row(i) {
                let j = fam.neighbours[b] as usize;
                let r = pts.reference[j];
                let wxi = (r.x - x_i) * (fam.weight[b] as f64 * r.volume);
                let y = pts.position[j] - y_i;
                let dv = pts.velocity[j] - v_i;
                n0 += y * wxi.x;
                n1 += y * wxi.y;
                n2 += y * wxi.z;
                d0 += dv * wxi.x;
                d1 += dv * wxi.y;
                d2 += dv * wxi.z;
            }
            fc[k] = DMat3::from_cols(n0, n1, n2) * k_inv[i];
            fdc[k] = DMat3::from_cols(d0, d1, d2) * k_inv[i];
        }
    });
}

pub fn internal_force(
    families: Res<FamilyTable>,
    deformation: Res<Deformation>,
    mut stress: ResMut<StressTable>,
    mut points: ResMut<Points>,
) {
    let fam = &families.0;
    let StressTable { p, p_k_inv } = &mut *stress;
    p_k_inv.par_iter_mut().zip(p.par_iter()).zip(deformation.k_inv.par_iter()).for_each(|((a, p), k)| {
        *a = *p * *k;
    });
    let p_k_inv = &*p_k_inv;
    let Points { reference, force, .. } = &mut *points;
    let reference = &*reference;
    force[..fam.rows()].par_chunks_mut(CHUNK).enumerate().for_each(|(c, fc)| {
        for k in 0..fc.len() {
            let i = c * CHUNK + k;
            let x_i = reference[i].x;
            let mut sum_wxi = DVec3::ZERO;
            let mut sum_a_wxi = DVec3::ZERO;
            for b in fam.row(i) {
                let j = fam.neighbours[b] as usize;
                let r = reference[j];
                let wxi = (r.x - x_i) * (fam.weight[b] as f64 * r.volume);
                sum_wxi += wxi;
                sum_a_wxi += p_k_inv[j] * wxi;
            }
            fc[k] += (p_k_inv[i] * sum_wxi + sum_a_wxi) * reference[i].volume;
        }
    });
}

/// The correspondence pipeline: deformation gradient and internal force stages.
pub struct CorrespondencePlugin;

impl EnginePlugin for CorrespondencePlugin {
    fn name(&self) -> &'static str {
        "correspondence"
    }

    fn build(&self, builder: &mut SimBuilder) {
        builder.world.init_resource::<FamilyTable>();
        builder.world.init_resource::<Deformation>();
        builder.world.init_resource::<StressTable>();
        builder.schedule.add_systems(gradient.in_set(Stage::Gradient));
        builder.schedule.add_systems(internal_force.in_set(Stage::Force));
    }
}
