//! Output: point fields, probes, the CSV history, the VTU/PVD series and summary.json.
//!
//! Files are written whole-or-not-at-all: frames, the PVD index and the summary go through a
//! temporary file and a rename; the history (and the fracture log and fragments) is
//! `history.csv.partial` until the run ends and is renamed to `history.csv` only then;
//! `summary.json` exists only for a finished run.

mod atomic;
pub mod csv;
mod fields;
mod fracture;
mod fragments;
mod history;
mod probes;
mod summary;
mod vtu;

pub use atomic::write_atomically;
pub use fields::{FieldTable, FieldView, STANDARD_FIELDS};
pub use fracture::{FRACTURE_HEADER, FractureLogPlugin, FractureLogWriter, write_fracture_log};
pub use fragments::{
    FRAGMENTS_HEADER, Fragment, FragmentTable, FragmentsPlugin, FragmentsWriter, analyse_fragments, find_fragments,
    write_fragments,
};
pub use history::{HistoryWriter, write_history_row};
pub use probes::{ProbePlugin, ProbeValues, RegisteredProbes, evaluate_probes};
pub use summary::{BodySummary, EnergySummary, Summary};
pub use vtu::{FrameWriter, decode_base64, frame_document, write_frame};

use crate::integrate::Clock;
use crate::stage::{EnginePlugin, OutputPhase, SimBuilder};
use bevy_ecs::prelude::*;
use std::path::PathBuf;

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

/// Writes the files of a run into `dir`.
pub struct FileOutputPlugin {
    pub dir: PathBuf,
    pub scene_name: String,
    pub vtu: bool,
}

impl EnginePlugin for FileOutputPlugin {
    fn name(&self) -> &'static str {
        "file_output"
    }

    fn build(&self, builder: &mut SimBuilder) {
        builder.world.insert_resource(HistoryWriter::new(self.dir.clone()));
        csv::register_checkpoint::<HistoryWriter>(&mut builder.world, "history");
        builder.schedule.add_systems(write_history_row.in_set(OutputPhase::Write).run_if(history_due));
        if self.vtu {
            builder.world.insert_resource(FrameWriter::new(self.dir.clone(), &self.scene_name));
            crate::checkpoint::register::<Vec<(f64, String)>>(
                &mut builder.world,
                "frames",
                |w| w.resource::<FrameWriter>().frames.clone(),
                |w, frames| w.resource_mut::<FrameWriter>().frames = frames,
            );
            builder.schedule.add_systems(write_frame.in_set(OutputPhase::Write).run_if(frame_due));
        }
    }
}

/// The growing CSV files a run may write, by their final names.
pub const PARTIAL_FILES: [&str; 3] = ["history.csv", "fracture.csv", "fragments.csv"];

/// Gives every growing CSV file of the run its final name (at the end of a run).
pub fn finish_files(world: &mut World) -> std::io::Result<()> {
    if let Some(mut w) = world.get_resource_mut::<HistoryWriter>() {
        w.finish()?;
    }
    if let Some(mut w) = world.get_resource_mut::<FractureLogWriter>() {
        w.finish()?;
    }
    if let Some(mut w) = world.get_resource_mut::<FragmentsWriter>() {
        w.finish()?;
    }
    Ok(())
}
