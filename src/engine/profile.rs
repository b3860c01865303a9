//! Where the step's time goes: wall time per stage, measured by marker systems placed between
//! the stage sets (the stages are strictly chained, so a system ordered after one set and
//! before the next runs exactly between them). Every run has it; it costs ten clock reads a
//! step, and it is what lets a summary show what each piece of physics costs, and that a stage
//! a scene does not use costs nothing.

use crate::guard::GuardSet;
use crate::stage::{EnginePlugin, SimBuilder, Stage};
use bevy_ecs::prelude::*;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Buckets: the stages in `Stage::ALL` order, then the guards' scans between stages.
const GUARDS: usize = Stage::ALL.len();
const BUCKETS: usize = GUARDS + 1;
/// "No bucket": before the first stage or after the last.
const NONE: usize = BUCKETS;

/// Accumulated wall time of each stage (in `Stage::ALL` order) and of the guards over the
/// steps run so far, and of the changes of topology made between steps (elements converted
/// into particles, bodies entering), which run outside the schedule.
#[derive(Resource, Debug, Clone, Default)]
pub struct StageProfile {
    last: Option<Instant>,
    pub seconds: [f64; BUCKETS],
    pub between_steps: f64,
}

/// One row of the per-stage breakdown in summary.json.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageTime {
    pub stage: String,
    pub seconds: f64,
    /// Share of the time of all stages.
    pub share: f64,
}

impl StageProfile {
    pub fn total(&self) -> f64 {
        self.seconds.iter().sum::<f64>() + self.between_steps
    }

    pub fn of(&self, stage: Stage) -> f64 {
        Stage::ALL.iter().position(|s| *s == stage).map_or(0.0, |k| self.seconds[k])
    }

    /// Time of the guards' scans for non-finite values (`save_last_good` runs inside Prepare
    /// and is counted there).
    pub fn guards(&self) -> f64 {
        self.seconds[GUARDS]
    }

    pub fn rows(&self) -> Vec<StageTime> {
        let total = self.total();
        let names = Stage::ALL
            .iter()
            .map(|s| format!("{s:?}").to_lowercase())
            .chain(["guards".to_string(), "between_steps".to_string()]);
        names
            .zip(self.seconds.into_iter().chain([self.between_steps]))
            .map(|(stage, seconds)| StageTime {
                stage,
                seconds,
                share: if total > 0.0 { seconds / total } else { 0.0 },
            })
            .collect()
    }
}

/// Closes bucket CLOSE (unless NONE) and opens bucket OPEN (unless NONE).
fn mark<const CLOSE: usize, const OPEN: usize>(mut profile: ResMut<StageProfile>) {
    let now = Instant::now();
    if CLOSE < BUCKETS
        && let Some(last) = profile.last
    {
        profile.seconds[CLOSE] += (now - last).as_secs_f64();
    }
    profile.last = (OPEN < BUCKETS).then_some(now);
}

pub struct StageProfilePlugin;

impl EnginePlugin for StageProfilePlugin {
    fn name(&self) -> &'static str {
        "stage_profile"
    }

    fn build(&self, builder: &mut SimBuilder) {
        crate::rows::holds_no_rows(&mut builder.world, "stage_profile");
        use Stage::*;
        builder.world.init_resource::<StageProfile>();
        let s = &mut builder.schedule;
        let (after_force, after_integration) = (GuardSet::AfterForce, GuardSet::AfterIntegration);
        s.add_systems(mark::<NONE, 0>.before(Prepare));
        s.add_systems(mark::<0, 1>.after(Prepare).before(Gradient));
        s.add_systems(mark::<1, 2>.after(Gradient).before(Stress));
        s.add_systems(mark::<2, 3>.after(Stress).before(Force));
        s.add_systems(mark::<3, 4>.after(Force).before(Contact));
        s.add_systems(mark::<4, 5>.after(Contact).before(Damage));
        s.add_systems(mark::<5, GUARDS>.after(Damage).before(after_force));
        s.add_systems(mark::<GUARDS, 6>.after(after_force).before(Integration));
        s.add_systems(mark::<6, 7>.after(Integration).before(Finalise));
        s.add_systems(mark::<7, GUARDS>.after(Finalise).before(after_integration));
        s.add_systems(mark::<GUARDS, 8>.after(after_integration).before(Output));
        s.add_systems(mark::<8, NONE>.after(Output));
    }
}
