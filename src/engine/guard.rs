//! Guards: a non-finite value anywhere stops the run at the stage that made it, naming the
//! particle, its body and state, with the last good state kept for inspection; and an optional
//! scene limit on the energy balance error stops a run whose energy is no longer accounted for.
//! Output written before the trip stays valid: the writers do not run after it.

use crate::energy::EnergyLedger;
use crate::integrate::Clock;
use crate::material_points::{Deformation, StressTable};
use crate::math::mat_is_finite;
use crate::points::{Bodies, Points};
use crate::stage::{EnginePlugin, PreparePhase, SimBuilder, Stage};
use bevy_ecs::prelude::*;
use glam::DVec3;
use rayon::prelude::*;

/// Why a run was stopped.
#[derive(Debug, Clone, PartialEq)]
pub struct GuardTrip {
    /// The stage whose output was bad ("gradient", "stress", "force/contact", "integration",
    /// "energy").
    pub stage: &'static str,
    pub point: Option<usize>,
    pub time: f64,
    pub step: u64,
    pub message: String,
}

/// Positions and velocities at the start of the step in progress.
#[derive(Debug, Clone, Default)]
pub struct LastGood {
    pub time: f64,
    pub step: u64,
    pub position: Vec<DVec3>,
    pub velocity: Vec<DVec3>,
}

#[derive(Resource, Debug, Clone, Default)]
pub struct Guard {
    pub trip: Option<GuardTrip>,
    pub max_balance_error: Option<f64>,
    pub last_good: LastGood,
}

/// Where the guard looks, between the stages.
#[derive(SystemSet, Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum GuardSet {
    AfterForce,
    AfterIntegration,
}

pub fn guard_ok(guard: Option<Res<Guard>>) -> bool {
    guard.is_none_or(|g| g.trip.is_none())
}

fn first_bad(n: usize, bad: impl Fn(usize) -> bool + Sync) -> Option<usize> {
    (0..n).into_par_iter().find_first(|&i| bad(i))
}

fn describe(
    i: usize,
    points: &Points,
    bodies: &Bodies,
    deformation: Option<&Deformation>,
    stress: Option<&StressTable>,
) -> String {
    let body = bodies.0.iter().find(|b| b.points.contains(&i)).map_or("?", |b| b.name.as_str());
    let mut s = format!(
        "particle {i} of body '{body}' (reference position {:?}): position {:?}, velocity {:?}, force {:?}",
        points.reference[i].x.to_array(),
        points.position[i].to_array(),
        points.velocity[i].to_array(),
        points.force[i].to_array()
    );
    if let Some(d) = deformation.filter(|d| i < d.f.len()) {
        s.push_str(&format!(", F {:?}", d.f[i].to_cols_array()));
    }
    if let Some(p) = stress.filter(|p| i < p.p.len()) {
        s.push_str(&format!(", P {:?}", p.p[i].to_cols_array()));
    }
    s
}

/// Records the first trip. `clock` is read as the stages before `Finalise` see it: the step in
/// progress ends at time + dt and is step + 1.
#[allow(clippy::too_many_arguments)]
fn trip(
    guard: &mut Guard,
    stage: &'static str,
    what: &str,
    i: usize,
    (time, step): (f64, u64),
    points: &Points,
    bodies: &Bodies,
    deformation: Option<&Deformation>,
    stress: Option<&StressTable>,
) {
    if guard.trip.is_none() {
        guard.trip = Some(GuardTrip {
            stage,
            point: Some(i),
            time,
            step,
            message: format!(
                "non-finite {what} in stage '{stage}': {}",
                describe(i, points, bodies, deformation, stress)
            ),
        });
    }
}

/// Time and step at the end of the step in progress, before `Finalise` advances the clock.
fn in_progress(clock: &Clock) -> (f64, u64) {
    (clock.time + clock.dt, clock.step + 1)
}

fn save_last_good(clock: Res<Clock>, points: Res<Points>, mut guard: ResMut<Guard>) {
    let last = &mut guard.last_good;
    last.time = clock.time;
    last.step = clock.step;
    last.position.clone_from(&points.position);
    last.velocity.clone_from(&points.velocity);
}

/// One scan of the forces per step: a non-finite value made in any stage of the step reaches
/// them. Only when one is found are F, Fdot and P scanned, to name the earliest stage that
/// produced it (a bad F at one particle makes its neighbours' forces bad too, so the culprit
/// is found in the tables, not from the first bad force).
fn check_forces(
    clock: Res<Clock>,
    points: Res<Points>,
    bodies: Res<Bodies>,
    deformation: Option<Res<Deformation>>,
    stress: Option<Res<StressTable>>,
    mut guard: ResMut<Guard>,
) {
    let Some(bad_force) = first_bad(points.len(), |i| !points.force[i].is_finite()) else { return };
    let (d, s) = (deformation.as_deref(), stress.as_deref());
    let when = in_progress(&clock);
    if let Some(d) = d
        && let Some(i) = first_bad(d.f.len(), |i| !mat_is_finite(&d.f[i]) || !mat_is_finite(&d.f_dot[i]))
    {
        trip(&mut guard, "gradient", "deformation gradient", i, when, &points, &bodies, Some(d), s);
    } else if let Some(s) = s
        && let Some(i) = first_bad(s.p.len(), |i| !mat_is_finite(&s.p[i]))
    {
        trip(&mut guard, "stress", "stress", i, when, &points, &bodies, d, Some(s));
    } else {
        trip(&mut guard, "force/contact", "force", bad_force, when, &points, &bodies, d, s);
    }
}

fn check_motion(
    clock: Res<Clock>,
    points: Res<Points>,
    bodies: Res<Bodies>,
    ledger: Res<EnergyLedger>,
    mut guard: ResMut<Guard>,
) {
    if let Some(i) = first_bad(points.len(), |i| !points.position[i].is_finite() || !points.velocity[i].is_finite()) {
        // After Finalise the clock already stands at the end of the step.
        trip(
            &mut guard,
            "integration",
            "position or velocity",
            i,
            (clock.time, clock.step),
            &points,
            &bodies,
            None,
            None,
        );
        return;
    }
    let (Some(limit), None) = (guard.max_balance_error, &guard.trip) else { return };
    let error = ledger.balance_error();
    let created = ledger.created_fraction();
    let message = if error > limit || !error.is_finite() {
        format!(
            "energy balance error {error:.3e} exceeds the scene's limit {limit:.3e} (kinetic {:.4e} J, internal {:.4e} J, external work {:.4e} J, initial {:.4e} J)",
            ledger.kinetic, ledger.internal, ledger.external_work, ledger.initial_total
        )
    } else if created > limit {
        format!(
            "the internal forces created energy: internal energy {:.4e} J is below zero by {created:.3e} of the balance scale, over the scene's limit {limit:.3e} (kinetic {:.4e} J, external work {:.4e} J)",
            ledger.internal, ledger.kinetic, ledger.external_work
        )
    } else {
        return;
    };
    guard.trip = Some(GuardTrip { stage: "energy", point: None, time: clock.time, step: clock.step, message });
}

pub struct GuardPlugin {
    pub max_balance_error: Option<f64>,
}

impl EnginePlugin for GuardPlugin {
    fn name(&self) -> &'static str {
        "guard"
    }

    fn build(&self, builder: &mut SimBuilder) {
        crate::rows::holds_no_rows(&mut builder.world, "guard");
        builder.world.insert_resource(Guard { max_balance_error: self.max_balance_error, ..Default::default() });
        let s = &mut builder.schedule;
        s.configure_sets(GuardSet::AfterForce.after(Stage::Damage).before(Stage::Integration));
        s.configure_sets(GuardSet::AfterIntegration.after(Stage::Finalise).before(Stage::Output));
        s.configure_sets(Stage::Output.run_if(guard_ok));
        s.add_systems(save_last_good.in_set(PreparePhase::SaveState));
        s.add_systems(check_forces.in_set(GuardSet::AfterForce));
        s.add_systems(check_motion.in_set(GuardSet::AfterIntegration));
    }
}
