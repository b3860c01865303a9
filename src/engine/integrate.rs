//! Explicit time integration: velocity Verlet (Newmark beta = 0, gamma = 1/2, thesis 4.3) with
//! lumped mass, prescribed velocities, the trapezoidal work integral that feeds the energy
//! balance, and the stable time step recomputed from the current state every step.

use crate::energy::EnergyLedger;
use crate::math::{CHUNK, chunked_sum};
use crate::points::{Bodies, Constraints, Points};
use crate::stage::{EnginePlugin, FinalisePhase, IntegrationPhase, PreparePhase, SimBuilder};
use bevy_ecs::prelude::*;
use glam::DVec3;
use rayon::prelude::*;

/// Simulated time and step control.
#[derive(Resource, Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Clock {
    pub time: f64,
    /// Step used by the coming schedule run (0 on the priming pass).
    pub dt: f64,
    pub step: u64,
    pub end_time: f64,
    pub max_steps: Option<u64>,
    pub safety_factor: f64,
    /// A fixed step from the scene; the run still never exceeds safety * stable step.
    pub fixed_dt: Option<f64>,
    /// Current stable step (before the safety factor).
    pub stable_dt: f64,
    /// Stable step at the start, to notice it collapsing.
    pub initial_stable_dt: f64,
    /// The step chosen before any shortening to land on the end time.
    pub step_size: f64,
    /// True during the first schedule run, which evaluates initial forces without moving.
    pub priming: bool,
    pub finished: bool,
}

impl Clock {
    pub fn new(end_time: f64, safety_factor: f64, fixed_dt: Option<f64>, max_steps: Option<u64>) -> Self {
        Self {
            time: 0.0,
            dt: 0.0,
            step: 0,
            end_time,
            max_steps,
            safety_factor,
            fixed_dt,
            stable_dt: f64::INFINITY,
            initial_stable_dt: f64::INFINITY,
            step_size: 0.0,
            priming: true,
            finished: false,
        }
    }
}

/// Largest wave speed in each body at the current state, written by the material systems.
#[derive(Resource, Debug, Default, Clone)]
pub struct WaveSpeeds(pub Vec<f64>);

/// First half of the step: v(n+1/2) = v(n) + dt/2 a(n); y(n+1) = y(n) + dt v(n+1/2).
/// Forces of step n move to `force_prev`; `force` is cleared for the force stages to add into.
pub fn predict(clock: Res<Clock>, constraints: Res<Constraints>, mut points: ResMut<Points>) {
    let dt = clock.dt;
    let half = 0.5 * dt;
    let Points { position, velocity, force, force_prev, mass, .. } = &mut *points;
    std::mem::swap(force, force_prev);
    let mask = &constraints.mask;
    let (force_prev, mass) = (&*force_prev, &*mass);
    position
        .par_chunks_mut(CHUNK)
        .zip(velocity.par_chunks_mut(CHUNK))
        .zip(force.par_chunks_mut(CHUNK))
        .enumerate()
        .for_each(|(c, ((xc, vc), fc))| {
            for k in 0..xc.len() {
                let i = c * CHUNK + k;
                if !mask[i] {
                    vc[k] += force_prev[i] * (half / mass[i]);
                }
                xc[k] += vc[k] * dt;
                fc[k] = DVec3::ZERO;
            }
        });
}

/// Second half: v(n+1) = v(n+1/2) + dt/2 a(n+1), and the work of the forces over the step,
/// dt/2 (f(n) + f(n+1)) . v(n+1/2): all of it is taken from (or given to) the internal
/// energy; the part done on constrained points is the external work of the supports.
pub fn correct(
    clock: Res<Clock>,
    constraints: Res<Constraints>,
    mut points: ResMut<Points>,
    mut ledger: ResMut<EnergyLedger>,
) {
    let half = 0.5 * clock.dt;
    let Points { velocity, force, force_prev, mass, .. } = &mut *points;
    let mask = &constraints.mask;
    let (force, force_prev, mass) = (&*force, &*force_prev, &*mass);
    let partials: Vec<(f64, f64)> = velocity
        .par_chunks_mut(CHUNK)
        .enumerate()
        .map(|(c, vc)| {
            let (mut work, mut work_on_supports) = (0.0, 0.0);
            for k in 0..vc.len() {
                let i = c * CHUNK + k;
                let w = (force_prev[i] + force[i]).dot(vc[k]) * half;
                work += w;
                if mask[i] {
                    work_on_supports += w;
                } else {
                    vc[k] += force[i] * (half / mass[i]);
                }
            }
            (work, work_on_supports)
        })
        .collect();
    let (work, on_supports) = partials.iter().fold((0.0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1));
    ledger.internal -= work;
    // Supports hold their points against the internal force, so they do minus its work.
    ledger.external_work -= on_supports;
}

/// Growth of the stable step that is let through (see `next_step`).
pub const STEP_GROWTH: f64 = 1.05;

/// The step to take next, given the current one and the largest allowed now. Verlet conserves
/// energy over long runs only at constant step, and the stable step wobbles with every
/// vibration (it follows the smallest principal stretch), so the step is cut at once when the
/// allowed one falls below it and raised only when it could grow by more than 5 %.
pub fn next_step(current: f64, allowed: f64) -> f64 {
    if current <= 0.0 || allowed < current || allowed > STEP_GROWTH * current { allowed } else { current }
}

/// Advances the clock, forms the energies and picks the next step.
pub fn finalise(
    mut clock: ResMut<Clock>,
    points: Res<Points>,
    bodies: Res<Bodies>,
    speeds: Res<WaveSpeeds>,
    mut ledger: ResMut<EnergyLedger>,
) {
    let pts = &*points;
    ledger.kinetic = chunked_sum(pts.len(), |i| 0.5 * pts.mass[i] * pts.velocity[i].length_squared());
    if clock.priming {
        ledger.initial_total = ledger.total();
    } else {
        clock.time += clock.dt;
        clock.step += 1;
    }
    let stable = bodies
        .0
        .iter()
        .zip(&speeds.0)
        .map(|(b, c)| if *c > 0.0 { b.spacing / (c * b.stiffening) } else { f64::INFINITY })
        .fold(f64::INFINITY, f64::min);
    clock.stable_dt = stable;
    if clock.priming {
        clock.initial_stable_dt = stable;
        clock.priming = false;
    }
    let mut dt = clock.safety_factor * stable;
    if let Some(fixed) = clock.fixed_dt {
        dt = dt.min(fixed);
    }
    clock.step_size = next_step(clock.step_size, dt);
    clock.land_on_end();
}

impl Clock {
    /// Whether the run has reached its end time (not merely run out of steps): a change asked
    /// for between steps would open a step that never comes, and no frame or log would show it.
    pub fn reached_end(&self) -> bool {
        self.finished && self.end_time - self.time <= self.end_time * 1e-12
    }

    /// The coming step: `step_size`, shortened to land on the end time when that is within
    /// reach; and whether the run has finished (at its end, or out of steps).
    pub fn land_on_end(&mut self) {
        let remaining = self.end_time - self.time;
        self.dt = if remaining <= self.step_size * (1.0 + 1e-9) { remaining.max(0.0) } else { self.step_size };
        let out_of_steps = self.max_steps.is_some_and(|m| self.step >= m);
        self.finished = remaining <= self.end_time * 1e-12 || out_of_steps;
    }
}

/// Time integration, energy bookkeeping and the stable step: every scene has it.
pub struct IntegrationPlugin;

impl EnginePlugin for IntegrationPlugin {
    fn name(&self) -> &'static str {
        "integration"
    }

    fn build(&self, builder: &mut SimBuilder) {
        // Its tables (points, constraints, bodies) are the engine's own, which `topology`
        // moves itself before any plugin's.
        crate::rows::holds_no_rows(&mut builder.world, "integration");
        builder.world.init_resource::<Points>();
        builder.world.init_resource::<Constraints>();
        builder.world.init_resource::<EnergyLedger>();
        builder.world.init_resource::<WaveSpeeds>();
        builder.world.init_resource::<Bodies>();
        type Kinematics = (Vec<DVec3>, Vec<DVec3>, Vec<DVec3>, Vec<DVec3>);
        crate::checkpoint::register::<Kinematics>(
            &mut builder.world,
            "points",
            |w| {
                let p = w.resource::<Points>();
                (p.position.clone(), p.velocity.clone(), p.force.clone(), p.force_prev.clone())
            },
            |w, (x, v, f, fp)| {
                let mut p = w.resource_mut::<Points>();
                (p.position, p.velocity, p.force, p.force_prev) = (x, v, f, fp);
            },
        );
        crate::checkpoint::register::<Clock>(
            &mut builder.world,
            "clock",
            |w| w.resource::<Clock>().clone(),
            |w, c| w.insert_resource(c),
        );
        crate::checkpoint::register::<EnergyLedger>(
            &mut builder.world,
            "energy",
            |w| w.resource::<EnergyLedger>().clone(),
            |w, e| w.insert_resource(e),
        );
        builder.schedule.add_systems(predict.in_set(PreparePhase::Drift));
        builder.schedule.add_systems(correct.in_set(IntegrationPhase::Correct));
        builder.schedule.add_systems(finalise.in_set(FinalisePhase::Close));
    }
}
