//! Artificial viscosity (thesis eqs. 2.6-2.8, physics.md 3): a Newtonian deviatoric part
//! sigma_v = 2 eta dev(D) and the linear + quadratic bulk (shock) viscosity
//! q = rho l (c_q l (tr D)^2 - c_l c tr D) in compression, added to the pressure, with
//! D = sym(Fdot F^-1), rho the current density and l the current spacing dx J^(1/3).
//! P_v = J sigma_v F^-T is added to the material's stress; its dissipation is integrated as
//! the "viscous" part of the internal energy with the same trapezoid as the force work,
//! dt/2 V (P_v(n) + P_v(n+1)) : Fdot(n+1/2), which is exactly the work of the viscous forces
//! (P : Fdot(v) is work-conjugate to the correspondence force). The one-sided product
//! P_v(n+1) : Fdot would count a high-frequency oscillation as dissipating when its viscous
//! force, lagging half a step, does no net work on it. The stable step of a viscous
//! body is dx / (Q + sqrt(Q^2 + c^2)) with Q = c_q l |tr D| + c_l c (as LS-DYNA) plus the
//! shear-viscosity speed 4 eta / (3 rho l).

use crate::cadence::output_due;
use crate::correspondence::{Deformation, StressTable};
use crate::energy::EnergyLedger;
use crate::integrate::{Clock, WaveSpeeds};
use crate::math::{CHUNK, ddot, deviator, sym, trace};
use crate::stage::{EnginePlugin, OutputPhase, SimBuilder, StressPhase};
use bevy_ecs::prelude::*;
use glam::{DMat3, DVec3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::ops::Range;

fn default_linear_viscosity() -> f64 {
    0.06
}

fn default_quadratic_viscosity() -> f64 {
    1.2
}

/// Newtonian deviatoric viscosity plus linear and quadratic bulk (shock) viscosity.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename = "Viscosity", deny_unknown_fields)]
pub struct ViscositySpec {
    /// Newtonian shear viscosity eta (Pa s): sigma_v = 2 eta dev(D).
    #[serde(default)]
    pub newtonian: f64,
    /// Linear bulk coefficient c_l of q = rho l (c_q l (tr D)^2 - c_l c tr D), in compression.
    #[serde(default = "default_linear_viscosity")]
    pub linear: f64,
    /// Quadratic bulk coefficient c_q.
    #[serde(default = "default_quadratic_viscosity")]
    pub quadratic: f64,
}

impl ViscositySpec {
    pub fn check(&self) -> crate::field_check::FieldCheck {
        for (field, value) in [("newtonian", self.newtonian), ("linear", self.linear), ("quadratic", self.quadratic)] {
            if !(value >= 0.0 && value.is_finite()) {
                return crate::field_check::fail(field, format!("must be zero or positive, got {value}"));
            }
        }
        Ok(())
    }
}

#[derive(Debug, Clone)]
pub struct ViscousBody {
    pub body: usize,
    pub points: Range<usize>,
    pub spec: ViscositySpec,
    pub density: f64,
    pub spacing: f64,
    /// Dilatational wave speed of the material (the c of the linear term).
    pub sound_speed: f64,
    /// P_v of the previous step, per point of the body.
    pub previous: Vec<DMat3>,
}

#[derive(Resource, Debug, Clone, Default)]
pub struct ViscousBodies {
    pub bodies: Vec<ViscousBody>,
    /// Energy dissipated so far (J).
    pub dissipated: f64,
}

/// Viscous first Piola-Kirchhoff stress and the effective signal speed for the stable step;
/// `c` is the material's sound speed (for q), `c_step` the speed the stable step already
/// follows (grown by compression of the lattice), which the viscous speed adds to.
pub fn viscous_stress(
    spec: &ViscositySpec,
    density: f64,
    spacing: f64,
    c: f64,
    c_step: f64,
    f: &DMat3,
    f_dot: &DMat3,
) -> (DMat3, f64) {
    let j = f.determinant();
    if !(j > 0.0) {
        // An inverted point has no meaningful rate; the non-finite guard deals with it.
        return (DMat3::ZERO, c_step);
    }
    let f_inv = f.inverse();
    let d = sym(&(*f_dot * f_inv));
    let tr = trace(&d);
    let rho = density / j;
    let l = spacing * j.cbrt();
    let (q, q_speed) = if tr < 0.0 {
        (
            rho * l * (spec.quadratic * l * tr * tr - spec.linear * c * tr),
            spec.quadratic * l * tr.abs() + spec.linear * c,
        )
    } else {
        (0.0, 0.0)
    };
    let sigma = deviator(&d) * (2.0 * spec.newtonian) - DMat3::from_diagonal(DVec3::splat(q));
    let p = sigma * f_inv.transpose() * j;
    let speed_q = q_speed + 4.0 * spec.newtonian / (3.0 * rho * l);
    (p, speed_q + (speed_q * speed_q + c_step * c_step).sqrt())
}

fn add_viscous_stress(
    clock: Res<Clock>,
    deformation: Res<Deformation>,
    mut bodies: ResMut<ViscousBodies>,
    mut stress: ResMut<StressTable>,
    mut speeds: ResMut<WaveSpeeds>,
) {
    let mut dissipated = 0.0;
    for vb in bodies.bodies.iter_mut() {
        let (c, c_step) = (vb.sound_speed, speeds.0[vb.body]);
        let range = vb.points.clone();
        let (f, f_dot) = (&deformation.f[range.clone()], &deformation.f_dot[range.clone()]);
        let volume = &deformation.volume[range.clone()];
        let (spec, density, spacing) = (&vb.spec, vb.density, vb.spacing);
        let partials: Vec<(f64, f64)> = stress.p[range]
            .par_chunks_mut(CHUNK)
            .zip(vb.previous.par_chunks_mut(CHUNK))
            .enumerate()
            .map(|(chunk, (pc, prev))| {
                let (mut work, mut speed) = (0.0, 0.0f64);
                for k in 0..pc.len() {
                    let i = chunk * CHUNK + k;
                    let (p_v, s) = viscous_stress(spec, density, spacing, c, c_step, &f[i], &f_dot[i]);
                    pc[k] += p_v;
                    work += ddot(&(prev[k] + p_v), &f_dot[i]) * volume[i];
                    prev[k] = p_v;
                    speed = speed.max(s);
                }
                (work, speed)
            })
            .collect();
        dissipated += 0.5 * clock.dt * partials.iter().map(|p| p.0).sum::<f64>();
        speeds.0[vb.body] = partials.iter().map(|p| p.1).fold(c_step, f64::max);
    }
    bodies.dissipated += dissipated;
}

fn report_viscous_dissipation(bodies: Res<ViscousBodies>, mut ledger: ResMut<EnergyLedger>) {
    ledger.set_contribution("viscous", "artificial_viscosity", bodies.dissipated);
}

pub struct ViscosityPlugin(pub Vec<ViscousBody>);

/// Adds the viscosity of a body whose rows are in the tables already (a body added during a
/// run): the plugin is added with it if no body had viscosity before, else it joins them.
pub fn add_body(builder: &mut SimBuilder, body: ViscousBody) {
    match builder.world.get_resource_mut::<ViscousBodies>() {
        Some(mut bodies) => bodies.bodies.push(body),
        None => {
            builder.add_plugin(ViscosityPlugin(vec![body]));
        }
    }
}

impl EnginePlugin for ViscosityPlugin {
    fn name(&self) -> &'static str {
        "viscosity"
    }

    fn build(&self, builder: &mut SimBuilder) {
        builder.world.insert_resource(ViscousBodies { bodies: self.0.clone(), dissipated: 0.0 });
        crate::rows::follow(&mut builder.world, "viscosity", |world, change| {
            for b in world.resource_mut::<ViscousBodies>().bodies.iter_mut() {
                change.material.body_table(b.points.clone(), &mut b.previous, Default::default());
                b.points = change.material.range(b.points.clone());
            }
        });
        // The viscous stress is a function of Fdot.
        builder.world.insert_resource(crate::correspondence::DeformationRateWanted);
        crate::checkpoint::register::<(f64, Vec<Vec<DMat3>>)>(
            &mut builder.world,
            "viscosity",
            |w| {
                let v = w.resource::<ViscousBodies>();
                (v.dissipated, v.bodies.iter().map(|b| b.previous.clone()).collect())
            },
            |w, (dissipated, previous)| {
                let mut v = w.resource_mut::<ViscousBodies>();
                v.dissipated = dissipated;
                for (b, p) in v.bodies.iter_mut().zip(previous) {
                    b.previous = p;
                }
            },
        );
        builder.schedule.add_systems(add_viscous_stress.in_set(StressPhase::Augment));
        builder.schedule.add_systems(report_viscous_dissipation.in_set(OutputPhase::Export).run_if(output_due));
    }
}
