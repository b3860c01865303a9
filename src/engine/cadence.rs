//! The channel from physics to output: the table of per-point fields that plugins export
//! into, and the output cadence their export systems run at. Physics writes here and output
//! reads here, so neither depends on the other.

use crate::integrate::Clock;
use crate::stage::{EnginePlugin, OutputPhase, SimBuilder};
use bevy_ecs::prelude::*;
use std::collections::BTreeMap;

/// Scalar fields every body has.
pub const STANDARD_FIELDS: [&str; 5] = ["von_mises", "pressure", "speed", "displacement_magnitude", "volume_ratio"];

/// Per-point scalar fields exported by materials (zero where a body's law lacks the field).
#[derive(Resource, Debug, Default, Clone)]
pub struct FieldTable {
    pub len: usize,
    pub columns: BTreeMap<String, Vec<f64>>,
}

impl FieldTable {
    pub fn declare(&mut self, name: &str) {
        let len = self.len;
        self.columns.entry(name.to_string()).or_insert_with(|| vec![0.0; len]);
    }

    pub fn column_mut(&mut self, name: &str) -> &mut Vec<f64> {
        let len = self.len;
        let column = self.columns.entry(name.to_string()).or_default();
        column.resize(len, 0.0);
        column
    }

    pub fn set_len(&mut self, len: usize) {
        self.len = len;
        for column in self.columns.values_mut() {
            column.resize(len, 0.0);
        }
    }
}

/// When the next frame and history row are due.
#[derive(Resource, Debug, Clone)]
pub struct OutputClock {
    pub frame_interval: Option<f64>,
    pub next_frame: f64,
    pub history_interval: f64,
    pub next_history: f64,
    /// Output this step whatever the cadence (set by `Simulation::evaluate`).
    pub forced: bool,
}

impl OutputClock {
    pub fn new(frame_interval: Option<f64>, history_interval: f64) -> Self {
        Self { frame_interval, next_frame: 0.0, history_interval, next_history: 0.0, forced: false }
    }
}

fn reached(clock: &Clock, out: &OutputClock, next: f64) -> bool {
    out.forced || clock.step == 0 || clock.finished || clock.time >= next - 1e-9 * clock.end_time
}

pub fn frame_due(clock: Res<Clock>, out: Option<Res<OutputClock>>) -> bool {
    out.is_some_and(|o| o.frame_interval.is_some() && reached(&clock, &o, o.next_frame))
}

pub fn history_due(clock: Res<Clock>, out: Option<Res<OutputClock>>) -> bool {
    out.is_some_and(|o| reached(&clock, &o, o.next_history))
}

pub fn output_due(clock: Res<Clock>, out: Option<Res<OutputClock>>) -> bool {
    out.is_some_and(|o| {
        (o.frame_interval.is_some() && reached(&clock, &o, o.next_frame)) || reached(&clock, &o, o.next_history)
    })
}

fn advance_output_clock(clock: Res<Clock>, mut out: ResMut<OutputClock>) {
    let t = clock.time;
    if let Some(interval) = out.frame_interval
        && reached(&clock, &out, out.next_frame)
    {
        while out.next_frame <= t + 1e-9 * clock.end_time {
            out.next_frame += interval;
        }
    }
    if reached(&clock, &out, out.next_history) {
        while out.next_history <= t + 1e-9 * clock.end_time {
            out.next_history += out.history_interval;
        }
    }
    out.forced = false;
}

/// Problems met while writing output; the run loop stops on the first one.
#[derive(Resource, Debug, Default, Clone)]
pub struct OutputErrors(pub Vec<String>);

/// Cadence of output; probes and field export follow it even when no files are written.
pub struct OutputCadencePlugin {
    pub frame_interval: Option<f64>,
    pub history_interval: f64,
}

impl EnginePlugin for OutputCadencePlugin {
    fn name(&self) -> &'static str {
        "output_cadence"
    }

    fn build(&self, builder: &mut SimBuilder) {
        builder.world.insert_resource(OutputClock::new(self.frame_interval, self.history_interval));
        // The exported fields are per material row; rows added read zero until exported.
        crate::rows::follow(&mut builder.world, "output_cadence", |world, change| {
            let mut fields = world.resource_mut::<FieldTable>();
            for column in fields.columns.values_mut() {
                change.material.table(column, 0.0);
            }
            fields.set_len(change.material.new_len());
        });
        crate::checkpoint::register::<(f64, f64)>(
            &mut builder.world,
            "output_clock",
            |w| {
                let o = w.resource::<OutputClock>();
                (o.next_frame, o.next_history)
            },
            |w, (next_frame, next_history)| {
                let mut o = w.resource_mut::<OutputClock>();
                (o.next_frame, o.next_history) = (next_frame, next_history);
            },
        );
        builder.world.init_resource::<OutputErrors>();
        builder.world.init_resource::<FieldTable>();
        builder.schedule.add_systems(advance_output_clock.in_set(OutputPhase::Advance));
    }
}
