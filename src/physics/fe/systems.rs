//! The finite-element stages: deformation gradients at the quadrature points (`Stage::Gradient`),
//! internal nodal forces from the materials' stresses (`Stage::Force`), and element erosion
//! (`Stage::Damage`, only with damage laws). Added only to scenes with an FE body.

use super::body::FeBodies;
use crate::cadence::{FieldTable, output_due};
use crate::correspondence::{Deformation, StressTable};
use crate::damage::{ParticleFailure, PendingDamage, VOLUME_RATIO_LIMITS};
use crate::energy::EnergyLedger;
use crate::integrate::Clock;
use crate::math::ddot;
use crate::points::Points;
use crate::stage::{DamagePhase, EnginePlugin, ForcePhase, GradientPhase, OutputPhase, SimBuilder};
use bevy_ecs::prelude::*;
use glam::{DMat3, DVec3};
use rayon::prelude::*;

/// Elements per parallel work item.
const ELEMENT_CHUNK: usize = 256;

/// F = sum_a (y_a - y_0) (x) dN_a/dX and its rate from the mid-step velocities, at every
/// quadrature point (the shape gradients sum to zero, so y_0 drops out of F and only keeps the
/// sums small). Eroded elements keep F = I and no rate.
pub fn fe_gradient(fe: Res<FeBodies>, points: Res<Points>, mut deformation: ResMut<Deformation>) {
    let Deformation { f, f_dot, .. } = &mut *deformation;
    let (position, velocity) = (&points.position, &points.velocity);
    for body in &fe.0 {
        let (nn, nq) = (body.kind.nodes(), body.quadrature_per_element());
        let rows = body.rows.clone();
        f[rows.clone()]
            .par_chunks_mut(nq * ELEMENT_CHUNK)
            .zip(f_dot[rows].par_chunks_mut(nq * ELEMENT_CHUNK))
            .enumerate()
            .for_each(|(c, (fc, fdc))| {
                for k in 0..fc.len() / nq {
                    let e = c * ELEMENT_CHUNK + k;
                    let nodes = &body.connectivity[e * nn..(e + 1) * nn];
                    if body.eroded[e] {
                        fc[k * nq..(k + 1) * nq].fill(DMat3::IDENTITY);
                        fdc[k * nq..(k + 1) * nq].fill(DMat3::ZERO);
                        continue;
                    }
                    let (y0, v0) = (position[nodes[0] as usize], velocity[nodes[0] as usize]);
                    for q in 0..nq {
                        let g = &body.gradients[(e * nq + q) * nn..(e * nq + q + 1) * nn];
                        let (mut n0, mut n1, mut n2) = (DVec3::ZERO, DVec3::ZERO, DVec3::ZERO);
                        let (mut d0, mut d1, mut d2) = (DVec3::ZERO, DVec3::ZERO, DVec3::ZERO);
                        for (a, ga) in nodes.iter().zip(g) {
                            let y = position[*a as usize] - y0;
                            let v = velocity[*a as usize] - v0;
                            n0 += y * ga.x;
                            n1 += y * ga.y;
                            n2 += y * ga.z;
                            d0 += v * ga.x;
                            d1 += v * ga.y;
                            d2 += v * ga.z;
                        }
                        fc[k * nq + q] = DMat3::from_cols(n0, n1, n2);
                        fdc[k * nq + q] = DMat3::from_cols(d0, d1, d2);
                    }
                }
            });
    }
}

/// Nodal forces f_a = -sum_q w_q |J_q| P_q dN_a/dX per element (into its scratch slots), then
/// gathered by every node from its elements in a fixed order. Also integrates each element's
/// stress power, the internal energy it carries off if it erodes.
pub fn fe_internal_force(
    mut fe: ResMut<FeBodies>,
    stress: Res<StressTable>,
    deformation: Res<Deformation>,
    clock: Res<Clock>,
    mut points: ResMut<Points>,
) {
    let dt = clock.dt;
    let (p, volume, f_dot) = (&stress.p, &deformation.volume, &deformation.f_dot);
    for body in fe.0.iter_mut() {
        let (nn, nq) = (body.kind.nodes(), body.quadrature_per_element());
        let first = body.rows.start;
        let gradients = &body.gradients;
        let eroded = &body.eroded;
        body.element_force
            .par_chunks_mut(nn * ELEMENT_CHUNK)
            .zip(body.element_energy.par_chunks_mut(ELEMENT_CHUNK))
            .enumerate()
            .for_each(|(c, (fc, ec))| {
                for k in 0..ec.len() {
                    let e = c * ELEMENT_CHUNK + k;
                    let forces = &mut fc[k * nn..(k + 1) * nn];
                    forces.fill(DVec3::ZERO);
                    if eroded[e] {
                        continue;
                    }
                    let mut power = 0.0;
                    for q in 0..nq {
                        let row = first + e * nq + q;
                        let pv = p[row] * volume[row];
                        power += ddot(&pv, &f_dot[row]);
                        let g = &gradients[(e * nq + q) * nn..(e * nq + q + 1) * nn];
                        for (f, ga) in forces.iter_mut().zip(g) {
                            *f -= pv * *ga;
                        }
                    }
                    ec[k] += dt * power;
                }
            });
        let (offsets, incidence, element_force) = (&body.incidence_offsets, &body.incidence, &body.element_force);
        points.force[body.nodes.clone()].par_iter_mut().enumerate().for_each(|(k, f)| {
            let slots = &incidence[offsets[k] as usize..offsets[k + 1] as usize];
            *f += slots.iter().fold(DVec3::ZERO, |s, slot| s + element_force[*slot as usize]);
        });
    }
}

/// Quadrature points whose volume ratio left `VOLUME_RATIO_LIMITS` fail, as particles do: an
/// element squashed to a fifth or inverted has lost its meaning (LS-DYNA erodes on it too).
pub fn fail_distorted_quadrature_points(
    fe: Res<FeBodies>,
    failure: Res<ParticleFailure>,
    deformation: Res<Deformation>,
    mut pending: ResMut<PendingDamage>,
) {
    let (lo, hi) = VOLUME_RATIO_LIMITS;
    for body in &fe.0 {
        let distorted: Vec<u32> = body
            .rows
            .clone()
            .into_par_iter()
            .filter(|&r| {
                let j = deformation.f[r].determinant();
                // Written so that a non-finite J fails too.
                #[allow(clippy::nonminimal_bool)]
                let outside = !(j > lo && j < hi);
                !failure.failed[r] && outside
            })
            .map(|r| r as u32)
            .collect();
        pending.failing.extend(distorted);
    }
}

/// What an FE body does with a quadrature point that fails (a damage law's decision, or a
/// volume ratio out of bounds).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum ElementFailure {
    /// The whole element goes (`erode_failed_elements`).
    #[default]
    Erode,
    /// The point carries its material's failed stress (zero unless the law keeps some, as a
    /// comminuted ceramic keeps its pressure) and the element stays, its other points still
    /// loaded: the thesis' rule (ch. 5.2, "the stress at a material point is set to zero").
    ZeroStress,
}

/// The FE bodies (scene body indices) whose failed points do not erode their elements.
#[derive(Resource, Debug, Clone, Default)]
pub struct KeptFailedElements(pub Vec<usize>);

/// Erodes every element with a failed quadrature point (LS-DYNA's single-point rule for
/// solids): all its points stop carrying stress, so a partly failed element cannot keep the
/// zero-energy modes a reduced set of points would leave it. Its nodes keep their mass, move
/// and collide; the element's mass and the internal energy it held are reported. Bodies with
/// `ElementFailure::ZeroStress` keep their elements, and converting bodies turn theirs into
/// particles at the end of the step instead (`fe::conversion`).
pub fn erode_failed_elements(
    mut fe: ResMut<FeBodies>,
    mut failure: ResMut<ParticleFailure>,
    mut ledger: ResMut<EnergyLedger>,
    kept: Res<KeptFailedElements>,
    conversion: Option<Res<super::conversion::Conversion>>,
) {
    let converts = |body: usize| conversion.as_deref().is_some_and(|c| c.bodies.iter().any(|b| b.body == body));
    let mut any = false;
    for body in fe.0.iter_mut().filter(|b| !kept.0.contains(&b.body) && !converts(b.body)) {
        let nq = body.quadrature_per_element();
        for e in 0..body.elements() {
            if body.eroded[e] {
                continue;
            }
            let rows = body.rows.start + e * nq..body.rows.start + (e + 1) * nq;
            if !rows.clone().any(|r| failure.failed[r]) {
                continue;
            }
            body.eroded[e] = true;
            body.eroded_mass += body.element_mass[e];
            body.eroded_energy += body.element_energy[e];
            for r in rows {
                if !failure.failed[r] {
                    failure.failed[r] = true;
                    failure.list.push(r as u32);
                }
            }
            any = true;
        }
    }
    if any {
        // The eroded elements' stored energy leaves the materials' breakdown unbooked by them.
        ledger.breakdown_incomplete = true;
    }
    let eroded: f64 = fe.0.iter().map(|b| b.eroded_energy).sum();
    if eroded > 0.0 {
        ledger.set_contribution("eroded", "finite_elements", eroded);
    }
}

/// The damage field of FE quadrature points: 1 where the element eroded or the point failed
/// (only points of kept elements fail alone).
fn export_erosion(fe: Res<FeBodies>, failure: Res<ParticleFailure>, mut fields: ResMut<FieldTable>) {
    let column = fields.column_mut("damage");
    for body in &fe.0 {
        let nq = body.quadrature_per_element();
        for (e, eroded) in body.eroded.iter().enumerate() {
            for r in body.rows.start + e * nq..body.rows.start + (e + 1) * nq {
                column[r] = if *eroded || failure.failed[r] { 1.0 } else { 0.0 };
            }
        }
    }
}

/// The FE tables through a change of rows. The quadrature rows and nodes move past particles
/// added or retired before them; an element whose quadrature points are retired goes (it
/// became particles), and so do the nodes that only such elements used (the change retires
/// no other node).
fn follow_fe_rows(world: &mut World, change: &crate::rows::RowChange) {
    for b in world.resource_mut::<FeBodies>().0.iter_mut() {
        let nq = b.quadrature_per_element();
        let keep: Vec<bool> = (0..b.elements()).map(|e| change.material.keeps(b.rows.start + e * nq)).collect();
        let nodes_go = b.nodes.clone().any(|n| !change.points.keeps(n));
        b.retain_elements(&keep, |n| change.points.row(n).expect("a node of an element that stays stays"));
        b.nodes = change.points.range(b.nodes.clone());
        b.rows = change.material.range(b.rows.clone());
        if nodes_go || keep.contains(&false) {
            b.rebuild_incidence();
        }
    }
}

/// The FE stages; erosion is added by `FiniteElementErosionPlugin` when damage laws exist.
pub struct FiniteElementPlugin;

impl EnginePlugin for FiniteElementPlugin {
    fn name(&self) -> &'static str {
        "finite_elements"
    }

    fn build(&self, builder: &mut SimBuilder) {
        builder.world.init_resource::<FeBodies>();
        crate::rows::follow(&mut builder.world, "finite_elements", follow_fe_rows);
        crate::rows::follow(&mut builder.world, "deformation_tables", crate::correspondence::follow_deformation_tables);
        type ErosionState = Vec<(Vec<bool>, Vec<f64>, f64, f64)>;
        crate::checkpoint::register::<ErosionState>(
            &mut builder.world,
            "finite_elements",
            |w| {
                w.resource::<FeBodies>()
                    .0
                    .iter()
                    .map(|b| (b.eroded.clone(), b.element_energy.clone(), b.eroded_mass, b.eroded_energy))
                    .collect()
            },
            |w, state| {
                for (b, (eroded, energy, mass, eroded_energy)) in w.resource_mut::<FeBodies>().0.iter_mut().zip(state) {
                    (b.eroded, b.element_energy, b.eroded_mass, b.eroded_energy) =
                        (eroded, energy, mass, eroded_energy);
                }
            },
        );
        builder.schedule.add_systems(fe_gradient.in_set(GradientPhase::Compute));
        builder.schedule.add_systems(fe_internal_force.in_set(ForcePhase::Internal));
    }
}

/// Failure of quadrature points (by distortion and by the damage laws) and element erosion,
/// for scenes with damage laws on an FE body; `kept` are the bodies whose elements stay
/// (`ElementFailure::ZeroStress`).
pub struct FiniteElementErosionPlugin {
    pub kept: Vec<usize>,
}

impl EnginePlugin for FiniteElementErosionPlugin {
    fn name(&self) -> &'static str {
        "finite_element_erosion"
    }

    fn build(&self, builder: &mut SimBuilder) {
        crate::rows::holds_no_rows(&mut builder.world, "finite_element_erosion");
        builder.world.insert_resource(KeptFailedElements(self.kept.clone()));
        builder.schedule.add_systems(fail_distorted_quadrature_points.in_set(DamagePhase::Decide));
        builder.schedule.add_systems(erode_failed_elements.in_set(DamagePhase::Erode));
        builder.schedule.add_systems(export_erosion.in_set(OutputPhase::Overlay).run_if(output_due));
    }
}
