//! A built simulation: the world, its step schedule and its thread pool.

use crate::energy::EnergyLedger;
use crate::family::Families;
use crate::integrate::Clock;
use crate::output::{OutputErrors, ProbeValues};
use crate::points::Points;
use crate::stage::SimBuilder;
use bevy_ecs::prelude::*;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RunError {
    #[error("output failed at t = {time:e} s (step {step}): {message}")]
    Output { time: f64, step: u64, message: String },
}

pub struct Simulation {
    pub world: World,
    pub schedule: Schedule,
    pool: rayon::ThreadPool,
    threads: usize,
    plugins: Vec<&'static str>,
}

impl Simulation {
    /// Takes the built world and schedule and runs the priming pass, which evaluates the
    /// initial forces, energies and stable step (and writes the t = 0 output) without moving.
    pub fn new(builder: SimBuilder, threads: usize) -> Self {
        let threads = threads.max(1);
        // One thread policy: every parallel loop in every system runs in this pool.
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("rayon thread pool");
        let plugins = builder.plugin_names().to_vec();
        let SimBuilder { world, schedule, .. } = builder;
        let mut sim = Self { world, schedule, pool, threads, plugins };
        sim.run_schedule();
        sim
    }

    fn run_schedule(&mut self) {
        let Self { world, schedule, pool, .. } = self;
        pool.install(|| schedule.run(world));
    }

    /// One explicit step.
    pub fn step(&mut self) {
        self.run_schedule();
    }

    /// A step of zero length: forces, stresses, energies, fields and probes of the current
    /// state (after the caller has changed positions or velocities, say) without moving.
    pub fn evaluate(&mut self) {
        if let Some(mut out) = self.world.get_resource_mut::<crate::output::OutputClock>() {
            out.forced = true;
        }
        let dt = std::mem::replace(&mut self.world.resource_mut::<Clock>().dt, 0.0);
        self.run_schedule();
        let mut clock = self.world.resource_mut::<Clock>();
        clock.step -= 1;
        clock.dt = dt;
    }

    pub fn threads(&self) -> usize {
        self.threads
    }

    pub fn plugin_names(&self) -> &[&'static str] {
        &self.plugins
    }

    pub fn clock(&self) -> &Clock {
        self.world.resource::<Clock>()
    }

    pub fn points(&self) -> &Points {
        self.world.resource::<Points>()
    }

    pub fn energy(&self) -> &EnergyLedger {
        self.world.resource::<EnergyLedger>()
    }

    pub fn directed_bonds(&self) -> usize {
        self.world.get_resource::<crate::correspondence::FamilyTable>().map_or(
            0,
            |f: &crate::correspondence::FamilyTable| {
                let families: &Families = &f.0;
                families.bonds()
            },
        )
    }

    pub fn probe(&self, name: &str) -> Option<f64> {
        self.world.get_resource::<ProbeValues>()?.0.iter().find(|(n, _)| n == name).map(|(_, v)| *v)
    }

    /// Names of the systems in the step schedule, in execution order.
    pub fn system_names(&self) -> Vec<String> {
        self.schedule.systems().map(|systems| systems.map(|(_, s)| s.name().to_string()).collect()).unwrap_or_default()
    }

    fn output_error(&self) -> Option<RunError> {
        let errors = self.world.get_resource::<OutputErrors>()?;
        let clock = self.clock();
        errors.0.first().map(|m| RunError::Output { time: clock.time, step: clock.step, message: m.clone() })
    }

    /// Steps until the end time (or max_steps); `on_step` sees the world after every step.
    pub fn run(&mut self, mut on_step: impl FnMut(&World)) -> Result<(), RunError> {
        if let Some(e) = self.output_error() {
            return Err(e);
        }
        while !self.clock().finished {
            self.step();
            if let Some(e) = self.output_error() {
                return Err(e);
            }
            on_step(&self.world);
        }
        Ok(())
    }

    /// Runs `n` steps (or to the end, whichever is first).
    pub fn run_steps(&mut self, n: u64) {
        for _ in 0..n {
            if self.clock().finished {
                break;
            }
            self.step();
        }
    }
}
