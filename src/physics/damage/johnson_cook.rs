//! Johnson-Cook ductile damage (Johnson & Cook 1985; thesis eq. 2.11 and ch. 5.2), for any
//! material that reports an equivalent plastic strain: D = sum d eps_p / eps_f, the particle
//! fails when D reaches the threshold. The law reads the material through the quantities it
//! publishes (`PointQuantities`) and the stress table, so it knows nothing of the model.

use super::{DamageSpec, ParticleFailure, PendingDamage};
use crate::cadence::{FieldTable, output_due};
use crate::correspondence::{Deformation, FamilyTable, StressTable};
use crate::family::Families;
use crate::integrate::Clock;
use crate::material_points::quantity::{EQUIVALENT_PLASTIC_STRAIN, HOMOLOGOUS_TEMPERATURE};
use crate::material_points::{PointQuantities, request_quantity};
use crate::math::{CHUNK, cauchy, pressure, von_mises};
use crate::stage::{OutputPhase, SimBuilder, StressPhase};
use bevy_ecs::prelude::*;
use glam::DMat3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::ops::Range;

/// Which stress the triaxiality sigma* = sigma_m / sigma_vm of the damage law is taken from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum TriaxialityMeasure {
    /// The point's own equilibrium stress (the thesis' rule).
    #[default]
    Local,
    /// The Cauchy stress averaged over the point and its intact family, weighted by influence
    /// and volume, before sigma* is formed: a correspondence stress carries a short-wave noise
    /// (the zero-energy modes) that a ratio of two of its invariants amplifies, and the mean
    /// over a horizon removes it while leaving a field smooth on that scale unchanged.
    /// Points without a family (finite-element quadrature points) use their own stress.
    FamilyAverage,
}

/// What a failure strain eps_f <= 0 (a fitted set extrapolated past the triaxialities it was
/// fitted on) means.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum NonpositiveFailureStrain {
    /// eps_f is floored at a tiny strain, so the first plastic increment fails the point
    /// (LS-DYNA MAT_015 with its EFMIN floor; the engine's rule before issue 16).
    #[default]
    FailAtOnce,
    /// No damage accrues while eps_f <= 0 (OpenRadioss /FAIL/JOHNSON accrues only where
    /// EPSF > 0): the fit says nothing there.
    NoDamage,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JohnsonCookDamage {
    pub d1: f64,
    pub d2: f64,
    pub d3: f64,
    pub d4: f64,
    pub d5: f64,
    pub reference_strain_rate: f64,
    pub failure_damage: f64,
    pub triaxiality: TriaxialityMeasure,
    pub nonpositive_failure_strain: NonpositiveFailureStrain,
    /// Fracture energy per unit crack area G_f (J/m^2): when set, D reaching the threshold
    /// starts failure rather than ending it, and the point fails once it has dissipated the
    /// plastic work G_f / band_width per unit volume since (Hillerborg's crack band, as
    /// Abaqus' energy-based damage evolution): the energy a crack costs per unit area is then
    /// G_f whatever the resolution, where the thesis' rule makes it shrink with the spacing.
    pub fracture_energy: Option<f64>,
    /// Width of the band a crack takes (m): the horizon of a particle body, the spacing of a
    /// finite-element one; set when the law is installed on a body.
    pub band_width: f64,
}

impl JohnsonCookDamage {
    pub fn from_spec(spec: &DamageSpec) -> Option<Self> {
        match *spec {
            DamageSpec::JohnsonCook {
                d1,
                d2,
                d3,
                d4,
                d5,
                reference_strain_rate,
                failure_damage,
                triaxiality,
                nonpositive_failure_strain,
                fracture_energy,
            } => Some(Self {
                d1,
                d2,
                d3,
                d4,
                d5,
                reference_strain_rate,
                failure_damage,
                triaxiality,
                nonpositive_failure_strain,
                fracture_energy,
                band_width: 0.0,
            }),
            DamageSpec::CriticalStretch { .. } | DamageSpec::MaterialFailure { .. } | DamageSpec::Registered { .. } => {
                None
            }
        }
    }
}

/// Smallest failure strain used under `FailAtOnce`.
const MIN_FAILURE_STRAIN: f64 = 1e-9;

/// eps_f = [d1 + d2 exp(d3 sigma*)] [1 + d4 ln max(1, rate / rate_0)] [1 + d5 T*], as fitted:
/// zero or negative past the fitted range for some sets (`damage_increment` says what then).
pub fn fitted_failure_strain(law: &JohnsonCookDamage, triaxiality: f64, plastic_rate: f64, thermal_star: f64) -> f64 {
    let stress = law.d1 + law.d2 * (law.d3 * triaxiality).exp();
    let rate = 1.0 + law.d4 * (plastic_rate / law.reference_strain_rate).max(1.0).ln();
    let thermal = 1.0 + law.d5 * thermal_star;
    stress * rate * thermal
}

/// The failure strain of the `FailAtOnce` rule: the fitted one, floored.
pub fn failure_strain(law: &JohnsonCookDamage, triaxiality: f64, plastic_rate: f64, thermal_star: f64) -> f64 {
    fitted_failure_strain(law, triaxiality, plastic_rate, thermal_star).max(MIN_FAILURE_STRAIN)
}

/// The damage a plastic strain increment adds at this triaxiality, rate and temperature.
pub fn damage_increment(
    law: &JohnsonCookDamage,
    increment: f64,
    triaxiality: f64,
    plastic_rate: f64,
    thermal_star: f64,
) -> f64 {
    match law.nonpositive_failure_strain {
        NonpositiveFailureStrain::FailAtOnce => {
            increment / failure_strain(law, triaxiality, plastic_rate, thermal_star)
        }
        NonpositiveFailureStrain::NoDamage => {
            let eps_f = fitted_failure_strain(law, triaxiality, plastic_rate, thermal_star);
            if eps_f > 0.0 { increment / eps_f } else { 0.0 }
        }
    }
}

/// sigma* = mean stress / von Mises stress of a Cauchy stress, tension positive (0 unstressed).
pub fn triaxiality_of(sigma: &DMat3) -> f64 {
    let equivalent = von_mises(sigma);
    // The pressure is minus the mean stress.
    if equivalent > 0.0 { -pressure(sigma) / equivalent } else { 0.0 }
}

/// The Cauchy stress of row i averaged over i and its intact family within `range`, weighted by
/// influence and volume (`TriaxialityMeasure::FamilyAverage`); `local` holds the rows of `range`.
pub fn family_average_stress(
    families: &Families,
    local: &[DMat3],
    volume: &[f64],
    range: &Range<usize>,
    i: usize,
) -> DMat3 {
    let (mut sum, mut weight) = (local[i - range.start] * volume[i], volume[i]);
    for b in families.row(i) {
        let j = families.neighbours[b] as usize;
        let w = families.weight[b] as f64;
        if w > 0.0 && range.contains(&j) {
            sum += local[j - range.start] * (w * volume[j]);
            weight += w * volume[j];
        }
    }
    sum * (1.0 / weight)
}

/// The bodies with Johnson-Cook damage, and each point's damage and last plastic strain.
#[derive(Resource, Debug, Clone)]
pub struct JohnsonCookDamageBodies {
    pub bodies: Vec<(Range<usize>, JohnsonCookDamage)>,
    pub damage: Vec<f64>,
    pub previous_eps_p: Vec<f64>,
    /// Plastic work per unit volume dissipated since D reached the threshold (laws with a
    /// fracture energy).
    pub work_since_initiation: Vec<f64>,
    /// The `PointQuantities` columns of the plastic strain and the homologous temperature.
    columns: (usize, usize),
}

/// The law for `bodies`: installed with them, or joined by them where another body has it
/// already (a body added during a run: its rows, added undamaged, are in the tables).
pub(super) fn add(builder: &mut SimBuilder, bodies: Vec<(Range<usize>, JohnsonCookDamage)>) {
    if let Some(mut law) = builder.world.get_resource_mut::<JohnsonCookDamageBodies>() {
        law.bodies.extend(bodies);
        return;
    }
    install(builder, bodies);
}

fn install(builder: &mut SimBuilder, bodies: Vec<(Range<usize>, JohnsonCookDamage)>) {
    let world = &mut builder.world;
    let n = crate::correspondence::material_row_count(world);
    let columns = (request_quantity(world, EQUIVALENT_PLASTIC_STRAIN), request_quantity(world, HOMOLOGOUS_TEMPERATURE));
    world.insert_resource(JohnsonCookDamageBodies {
        bodies,
        damage: vec![0.0; n],
        previous_eps_p: vec![0.0; n],
        work_since_initiation: vec![0.0; n],
        columns,
    });
    crate::rows::follow(world, "johnson_cook_damage", |world, change| {
        let mut law = world.resource_mut::<JohnsonCookDamageBodies>();
        change.material.table(&mut law.damage, 0.0);
        change.material.table(&mut law.previous_eps_p, 0.0);
        change.material.table(&mut law.work_since_initiation, 0.0);
        for (range, _) in law.bodies.iter_mut() {
            *range = change.material.range(range.clone());
        }
    });
    world.resource_mut::<FieldTable>().declare("johnson_cook_damage");
    crate::checkpoint::register::<(Vec<f64>, Vec<f64>, Vec<f64>)>(
        world,
        "johnson_cook_damage",
        |w| {
            let d = w.resource::<JohnsonCookDamageBodies>();
            (d.damage.clone(), d.previous_eps_p.clone(), d.work_since_initiation.clone())
        },
        |w, (damage, previous, work)| {
            let mut d = w.resource_mut::<JohnsonCookDamageBodies>();
            (d.damage, d.previous_eps_p, d.work_since_initiation) = (damage, previous, work);
        },
    );
    // Read in Observe, where the stress is the materials' alone: the triaxiality is that of the
    // equilibrium stress, not of the stress plus artificial viscosity (thesis eq. 2.6).
    builder.schedule.add_systems(accumulate_johnson_cook_damage.in_set(StressPhase::Observe));
    builder.schedule.add_systems(export_johnson_cook_damage.in_set(OutputPhase::Export).run_if(output_due));
}

/// Adds this step's plastic strain increment over the failure strain at the current
/// triaxiality, rate and temperature; particles reaching the threshold are sent to fail.
#[allow(clippy::too_many_arguments)]
pub fn accumulate_johnson_cook_damage(
    mut law: ResMut<JohnsonCookDamageBodies>,
    quantities: Res<PointQuantities>,
    stress: Res<StressTable>,
    deformation: Res<Deformation>,
    families: Option<Res<FamilyTable>>,
    failure: Res<ParticleFailure>,
    clock: Res<Clock>,
    mut pending: ResMut<PendingDamage>,
) {
    let dt = clock.dt;
    if dt <= 0.0 {
        return;
    }
    let JohnsonCookDamageBodies { bodies, damage, previous_eps_p, work_since_initiation, columns } = &mut *law;
    let (eps_p, thermal_star) = (quantities.column(columns.0), quantities.column(columns.1));
    for (range, params) in bodies.iter() {
        let start = range.start;
        // Every row's Cauchy stress first when the law averages it over families.
        let averaged = match (params.triaxiality, families.as_deref()) {
            (TriaxialityMeasure::FamilyAverage, Some(families)) => {
                let local: Vec<DMat3> =
                    range.clone().into_par_iter().map(|i| cauchy(&stress.p[i], &deformation.f[i])).collect();
                Some((&families.0, local))
            }
            _ => None,
        };
        let failing: Vec<u32> = damage[range.clone()]
            .par_chunks_mut(CHUNK)
            .zip(previous_eps_p[range.clone()].par_chunks_mut(CHUNK))
            .zip(work_since_initiation[range.clone()].par_chunks_mut(CHUNK))
            .enumerate()
            .flat_map_iter(|(c, ((dc, ec), wc))| {
                let mut failing = Vec::new();
                for k in 0..dc.len() {
                    let i = start + c * CHUNK + k;
                    let increment = eps_p[i] - ec[k];
                    ec[k] = eps_p[i];
                    if failure.failed[i] || increment <= 0.0 {
                        continue;
                    }
                    // The point's own Cauchy stress (already formed when the law averages it),
                    // and the one sigma* is taken from.
                    let own = match &averaged {
                        Some((_, local)) => local[i - start],
                        None => cauchy(&stress.p[i], &deformation.f[i]),
                    };
                    let sigma = match &averaged {
                        Some((families, local)) if i < families.rows() => {
                            family_average_stress(families, local, &deformation.volume, range, i)
                        }
                        _ => own,
                    };
                    let initiated = dc[k] >= params.failure_damage;
                    dc[k] +=
                        damage_increment(params, increment, triaxiality_of(&sigma), increment / dt, thermal_star[i]);
                    if dc[k] < params.failure_damage {
                        continue;
                    }
                    match params.fracture_energy {
                        None => failing.push(i as u32),
                        Some(energy) => {
                            // The J2 plastic work of the increment, sigma_vm d eps_p, counted from
                            // the step after the one that initiated failure.
                            if initiated {
                                wc[k] += von_mises(&own) * increment;
                            }
                            if wc[k] >= energy / params.band_width {
                                failing.push(i as u32);
                            }
                        }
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

    /// A law with these constants, a reference rate of 1 /s and the thesis' rule otherwise.
    fn law(d1: f64, d2: f64, d3: f64, d4: f64, d5: f64) -> JohnsonCookDamage {
        JohnsonCookDamage {
            d1,
            d2,
            d3,
            d4,
            d5,
            reference_strain_rate: 1.0,
            failure_damage: 0.99,
            triaxiality: TriaxialityMeasure::Local,
            nonpositive_failure_strain: NonpositiveFailureStrain::FailAtOnce,
            fracture_energy: None,
            band_width: 0.0,
        }
    }

    /// 4340 steel (Johnson & Cook 1985: d1 0.05, d2 3.44, d3 -2.12, d4 0.002, d5 0.61) at
    /// uniaxial tension (sigma* = 1/3), 1000 /s and T* = 0.2; the value is eq. 2.11 with the
    /// rate and temperature factors evaluated by hand: 1.74696 x 1.013816 x 1.122.
    #[test]
    fn failure_strain_of_4340_steel() {
        let law = law(0.05, 3.44, -2.12, 0.002, 0.61);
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
        let law = law(-0.77, 1.45, -0.47, 0.0, 0.0);
        assert_eq!(failure_strain(&law, 2.5, 0.0, 0.0), MIN_FAILURE_STRAIN);
        assert!((failure_strain(&law, 1.0 / 3.0, 0.0, 0.0) - (-0.77 + 1.45 * (-0.47f64 / 3.0).exp())).abs() < 1e-15);
    }

    /// `NoDamage`: where the fitted eps_f is zero or negative (6061-T6 of Lesuer 2000 above
    /// sigma* = ln(0.77 / 1.45) / -0.47 = 1.3467) an increment adds nothing; below, both rules
    /// add increment / eps_f; above, `FailAtOnce` adds increment / 1e-9.
    #[test]
    fn nonpositive_failure_strain_rules() {
        let mut law = law(-0.77, 1.45, -0.47, 0.0, 0.0);
        let zero = (0.77f64 / 1.45).ln() / -0.47;
        assert!((zero - 1.3467).abs() < 1e-4, "{zero}");
        assert!(fitted_failure_strain(&law, zero - 1e-3, 0.0, 0.0) > 0.0);
        assert!(fitted_failure_strain(&law, zero + 1e-3, 0.0, 0.0) < 0.0);
        let eps_f = -0.77 + 1.45 * (-0.47f64 / 3.0).exp();
        assert!((damage_increment(&law, 0.01, 1.0 / 3.0, 0.0, 0.0) - 0.01 / eps_f).abs() < 1e-15);
        assert_eq!(damage_increment(&law, 0.01, 2.0, 0.0, 0.0), 0.01 / MIN_FAILURE_STRAIN);
        law.nonpositive_failure_strain = NonpositiveFailureStrain::NoDamage;
        assert!((damage_increment(&law, 0.01, 1.0 / 3.0, 0.0, 0.0) - 0.01 / eps_f).abs() < 1e-15);
        assert_eq!(damage_increment(&law, 0.01, 2.0, 0.0, 0.0), 0.0);
        assert_eq!(damage_increment(&law, 0.01, zero + 1e-9, 0.0, 0.0), 0.0);
    }

    /// A chain of unit volumes, each bonded to its two neighbours with weight w, carrying the
    /// checkerboard stress s0 + (-1)^i a: the family average of an inner row is
    /// s0 + (-1)^i a (1 - 2w) / (1 + 2w) (the short wave is damped, the mean kept); an end row
    /// (one neighbour) gets s0 + (-1)^i a (1 - w) / (1 + w).
    #[test]
    fn family_average_damps_a_checkerboard_and_keeps_the_mean() {
        let n = 6;
        let w = 0.4f32;
        let mut offsets = vec![0u32];
        let (mut neighbours, mut weight) = (Vec::new(), Vec::new());
        for i in 0..n {
            for j in [i as i64 - 1, i as i64 + 1] {
                if j >= 0 && j < n as i64 {
                    neighbours.push(j as u32);
                    weight.push(w);
                }
            }
            offsets.push(neighbours.len() as u32);
        }
        let families = Families { offsets, neighbours, weight };
        let (s0, a) =
            (DMat3::from_diagonal(glam::DVec3::new(1.0, 2.0, 3.0)), DMat3::from_diagonal(glam::DVec3::splat(0.5)));
        let sign = |i: usize| if i.is_multiple_of(2) { 1.0 } else { -1.0 };
        let local: Vec<DMat3> = (0..n).map(|i| s0 + a * sign(i)).collect();
        let volume = vec![1.0; n];
        let w = w as f64;
        for i in 0..n {
            let avg = family_average_stress(&families, &local, &volume, &(0..n), i);
            let factor = if i == 0 || i == n - 1 { (1.0 - w) / (1.0 + w) } else { (1.0 - 2.0 * w) / (1.0 + 2.0 * w) };
            let expected = s0 + a * (sign(i) * factor);
            let err = (avg - expected).to_cols_array().iter().map(|x| x.abs()).fold(0.0, f64::max);
            assert!(err < 1e-15, "row {i}: {avg:?} vs {expected:?}");
        }
        // A neighbour outside the body's range is not averaged in.
        let avg = family_average_stress(&families, &local[1..], &volume, &(1..n), 1);
        let expected = s0 + a * (sign(1) * (1.0 - w) / (1.0 + w));
        assert!((avg - expected).to_cols_array().iter().all(|x| x.abs() < 1e-15));
    }
}
