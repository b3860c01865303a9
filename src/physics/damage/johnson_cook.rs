//! Johnson-Cook ductile damage (Johnson & Cook 1985; thesis eq. 2.11 and ch. 5.2), for any
//! material that reports an equivalent plastic strain: D = sum d eps_p / eps_f, the particle
//! fails when D reaches the threshold. The law reads the material through the quantities it
//! publishes (`PointQuantities`) and the stress table, so it knows nothing of the model.

use super::{DamageSpec, ParticleFailure, PendingDamage};
use crate::cadence::{FieldTable, output_due};
use crate::correspondence::{Deformation, StressTable};
use crate::integrate::Clock;
use crate::material_points::quantity::{EQUIVALENT_PLASTIC_STRAIN, HOMOLOGOUS_TEMPERATURE};
use crate::material_points::{PointQuantities, request_quantity};
use crate::math::{CHUNK, cauchy, pressure, von_mises};
use crate::stage::{DamagePhase, OutputPhase, SimBuilder};
use bevy_ecs::prelude::*;
use rayon::prelude::*;
use std::ops::Range;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JohnsonCookDamage {
    pub d1: f64,
    pub d2: f64,
    pub d3: f64,
    pub d4: f64,
    pub d5: f64,
    pub reference_strain_rate: f64,
    pub failure_damage: f64,
}

impl JohnsonCookDamage {
    pub fn from_spec(spec: &DamageSpec) -> Option<Self> {
        match *spec {
            DamageSpec::JohnsonCook { d1, d2, d3, d4, d5, reference_strain_rate, failure_damage } => {
                Some(Self { d1, d2, d3, d4, d5, reference_strain_rate, failure_damage })
            }
            DamageSpec::CriticalStretch { .. } | DamageSpec::MaterialFailure { .. } | DamageSpec::Registered { .. } => {
                None
            }
        }
    }
}

/// Smallest failure strain used: parameter sets fitted to tests (6061-T6 with d1 < 0, say)
/// give eps_f <= 0 at high triaxiality, which means failure at the first plastic increment.
const MIN_FAILURE_STRAIN: f64 = 1e-9;

/// eps_f = [d1 + d2 exp(d3 sigma*)] [1 + d4 ln max(1, rate / rate_0)] [1 + d5 T*].
pub fn failure_strain(law: &JohnsonCookDamage, triaxiality: f64, plastic_rate: f64, thermal_star: f64) -> f64 {
    let stress = law.d1 + law.d2 * (law.d3 * triaxiality).exp();
    let rate = 1.0 + law.d4 * (plastic_rate / law.reference_strain_rate).max(1.0).ln();
    let thermal = 1.0 + law.d5 * thermal_star;
    (stress * rate * thermal).max(MIN_FAILURE_STRAIN)
}

/// The bodies with Johnson-Cook damage, and each point's damage and last plastic strain.
#[derive(Resource, Debug, Clone)]
pub struct JohnsonCookDamageBodies {
    pub bodies: Vec<(Range<usize>, JohnsonCookDamage)>,
    pub damage: Vec<f64>,
    pub previous_eps_p: Vec<f64>,
    /// The `PointQuantities` columns of the plastic strain and the homologous temperature.
    columns: (usize, usize),
}

pub(super) fn install(builder: &mut SimBuilder, bodies: Vec<(Range<usize>, JohnsonCookDamage)>) {
    let world = &mut builder.world;
    let n = crate::correspondence::material_row_count(world);
    let columns = (request_quantity(world, EQUIVALENT_PLASTIC_STRAIN), request_quantity(world, HOMOLOGOUS_TEMPERATURE));
    world.insert_resource(JohnsonCookDamageBodies {
        bodies,
        damage: vec![0.0; n],
        previous_eps_p: vec![0.0; n],
        columns,
    });
    crate::rows::follow(world, "johnson_cook_damage", |world, change| {
        let mut law = world.resource_mut::<JohnsonCookDamageBodies>();
        change.material.table(&mut law.damage, 0.0);
        change.material.table(&mut law.previous_eps_p, 0.0);
        for (range, _) in law.bodies.iter_mut() {
            *range = change.material.range(range.clone());
        }
    });
    world.resource_mut::<FieldTable>().declare("johnson_cook_damage");
    crate::checkpoint::register::<(Vec<f64>, Vec<f64>)>(
        world,
        "johnson_cook_damage",
        |w| {
            let d = w.resource::<JohnsonCookDamageBodies>();
            (d.damage.clone(), d.previous_eps_p.clone())
        },
        |w, (damage, previous)| {
            let mut d = w.resource_mut::<JohnsonCookDamageBodies>();
            (d.damage, d.previous_eps_p) = (damage, previous);
        },
    );
    builder.schedule.add_systems(accumulate_johnson_cook_damage.in_set(DamagePhase::Decide));
    builder.schedule.add_systems(export_johnson_cook_damage.in_set(OutputPhase::Export).run_if(output_due));
}

/// Adds this step's plastic strain increment over the failure strain at the current
/// triaxiality, rate and temperature; particles reaching the threshold are sent to fail.
pub fn accumulate_johnson_cook_damage(
    mut law: ResMut<JohnsonCookDamageBodies>,
    quantities: Res<PointQuantities>,
    stress: Res<StressTable>,
    deformation: Res<Deformation>,
    failure: Res<ParticleFailure>,
    clock: Res<Clock>,
    mut pending: ResMut<PendingDamage>,
) {
    let dt = clock.dt;
    if dt <= 0.0 {
        return;
    }
    let JohnsonCookDamageBodies { bodies, damage, previous_eps_p, columns } = &mut *law;
    let (eps_p, thermal_star) = (quantities.column(columns.0), quantities.column(columns.1));
    for (range, params) in bodies.iter() {
        let start = range.start;
        let failing: Vec<u32> = damage[range.clone()]
            .par_chunks_mut(CHUNK)
            .zip(previous_eps_p[range.clone()].par_chunks_mut(CHUNK))
            .enumerate()
            .flat_map_iter(|(c, (dc, ec))| {
                let mut failing = Vec::new();
                for k in 0..dc.len() {
                    let i = start + c * CHUNK + k;
                    let increment = eps_p[i] - ec[k];
                    ec[k] = eps_p[i];
                    if failure.failed[i] || increment <= 0.0 {
                        continue;
                    }
                    let sigma = cauchy(&stress.p[i], &deformation.f[i]);
                    let equivalent = von_mises(&sigma);
                    // sigma* = mean stress / von Mises, tension positive; pressure is -mean.
                    let triaxiality = if equivalent > 0.0 { -pressure(&sigma) / equivalent } else { 0.0 };
                    let eps_f = failure_strain(params, triaxiality, increment / dt, thermal_star[i]);
                    dc[k] += increment / eps_f;
                    if dc[k] >= params.failure_damage {
                        failing.push(i as u32);
                    }
                }
                failing
            })
            .collect();
        pending.failing.extend(failing);
    }
}

fn export_johnson_cook_damage(law: Res<JohnsonCookDamageBodies>, mut fields: ResMut<FieldTable>) {
    let column = fields.column_mut("johnson_cook_damage");
    column.copy_from_slice(&law.damage);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 4340 steel (Johnson & Cook 1985: d1 0.05, d2 3.44, d3 -2.12, d4 0.002, d5 0.61) at
    /// uniaxial tension (sigma* = 1/3), 1000 /s and T* = 0.2; the value is eq. 2.11 with the
    /// rate and temperature factors evaluated by hand: 1.74696 x 1.013816 x 1.122.
    #[test]
    fn failure_strain_of_4340_steel() {
        let law = JohnsonCookDamage {
            d1: 0.05,
            d2: 3.44,
            d3: -2.12,
            d4: 0.002,
            d5: 0.61,
            reference_strain_rate: 1.0,
            failure_damage: 0.99,
        };
        let eps_f = failure_strain(&law, 1.0 / 3.0, 1000.0, 0.2);
        assert!((eps_f - 1.987103875372169).abs() < 1e-12, "{eps_f}");
        // Below the reference rate the rate factor is 1 (ln max(1, .)).
        let slow = failure_strain(&law, 1.0 / 3.0, 0.5, 0.0);
        assert!((slow - (0.05 + 3.44 * (-2.12f64 / 3.0).exp())).abs() < 1e-15);
    }

    /// The 6061-T6 set (Lesuer 2000: d1 -0.77, d2 1.45, d3 -0.47) gives a negative failure
    /// strain at high triaxiality (-0.322 at sigma* = 2.5): the floor makes that fail at once.
    #[test]
    fn negative_failure_strain_is_floored() {
        let law = JohnsonCookDamage {
            d1: -0.77,
            d2: 1.45,
            d3: -0.47,
            d4: 0.0,
            d5: 0.0,
            reference_strain_rate: 1.0,
            failure_damage: 0.99,
        };
        assert_eq!(failure_strain(&law, 2.5, 0.0, 0.0), MIN_FAILURE_STRAIN);
        assert!((failure_strain(&law, 1.0 / 3.0, 0.0, 0.0) - (-0.77 + 1.45 * (-0.47f64 / 3.0).exp())).abs() < 1e-15);
    }
}
