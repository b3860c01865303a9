//! The step as a strict sequence of stages, the plugin trait, and the schedule builder.
//!
//! One schedule run is one explicit step (velocity Verlet):
//! `Prepare` (half kick, drift, prescribed motion) -> `Gradient` (K, F, Fdot) -> `Stress`
//! (materials) -> `Force` (internal forces) -> `Contact` -> `Damage` -> `Integration` (closing
//! half kick, work bookkeeping) -> `Finalise` (clock, energies, next stable step) -> `Output`.
//! Plugins put their systems `in_set(Stage::...)`; a scene builds only the plugins it needs,
//! so a stage with no plugin has no system and costs nothing.

use bevy_ecs::prelude::*;
use bevy_ecs::schedule::{ScheduleLabel, SingleThreadedExecutor};

#[derive(SystemSet, Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Stage {
    Prepare,
    Gradient,
    Stress,
    Force,
    Contact,
    Damage,
    Integration,
    Finalise,
    Output,
}

impl Stage {
    /// Every stage, in execution order.
    pub const ALL: [Stage; 9] = [
        Stage::Prepare,
        Stage::Gradient,
        Stage::Stress,
        Stage::Force,
        Stage::Contact,
        Stage::Damage,
        Stage::Integration,
        Stage::Finalise,
        Stage::Output,
    ];
}

/// Stress is split so that additions to the material stress (viscosity) follow the materials.
#[derive(SystemSet, Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum StressPhase {
    Material,
    Augment,
}

/// Contact is split so that the projectiles' velocity response (decomposition) sees the
/// particle contact forces of the step, whatever else the schedule holds: left to the
/// schedule's sort, the two could swap when an unrelated system is added and change results.
#[derive(SystemSet, Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ContactPhase {
    Particles,
    Projectiles,
}

/// Output is split so that materials export their fields before probes and writers read them.
#[derive(SystemSet, Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum OutputPhase {
    Export,
    Probe,
    Write,
}

#[derive(ScheduleLabel, Debug, Clone, PartialEq, Eq, Hash)]
pub struct StepSchedule;

/// A piece of physics or bookkeeping that adds systems and resources to a simulation.
/// Shaped like bevy_app's `Plugin`; the card has bevy_ecs only.
pub trait EnginePlugin: Send + Sync + 'static {
    fn name(&self) -> &'static str;
    fn build(&self, builder: &mut SimBuilder);
}

/// Holds the world and the step schedule while plugins are added.
pub struct SimBuilder {
    pub world: World,
    pub schedule: Schedule,
    plugins: Vec<&'static str>,
}

impl Default for SimBuilder {
    fn default() -> Self {
        Self::new()
    }
}

impl SimBuilder {
    pub fn new() -> Self {
        let mut schedule = Schedule::new(StepSchedule);
        // Parallelism lives inside systems (rayon over dense tables); stages are strictly
        // ordered, so a multi-threaded executor would only add overhead and nondeterminism.
        schedule.set_executor(SingleThreadedExecutor::new());
        // Each stage strictly after the one before it (what `.chain()` on the tuple does).
        for pair in Stage::ALL.windows(2) {
            schedule.configure_sets(pair[1].after(pair[0]));
        }
        schedule.configure_sets((StressPhase::Material, StressPhase::Augment).chain().in_set(Stage::Stress));
        schedule.configure_sets((ContactPhase::Particles, ContactPhase::Projectiles).chain().in_set(Stage::Contact));
        schedule.configure_sets(
            (OutputPhase::Export, OutputPhase::Probe, OutputPhase::Write).chain().in_set(Stage::Output),
        );
        Self { world: World::new(), schedule, plugins: Vec::new() }
    }

    /// Adds a plugin once; a second plugin of the same name is ignored, so material plugins
    /// shared by several bodies register their systems a single time.
    pub fn add_plugin(&mut self, plugin: impl EnginePlugin) -> &mut Self {
        if !self.plugins.contains(&plugin.name()) {
            self.plugins.push(plugin.name());
            plugin.build(self);
        }
        self
    }

    pub fn has_plugin(&self, name: &str) -> bool {
        self.plugins.contains(&name)
    }

    pub fn plugin_names(&self) -> &[&'static str] {
        &self.plugins
    }
}
