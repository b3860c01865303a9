//! One complete run into an output folder: what `perimpact run` does and each run of a sweep.

use crate::build::{RunOptions, build};
use crate::energy::EnergyLedger;
use crate::integrate::Clock;
use crate::material::MaterialRegistry;
use crate::output::{BodySummary, EnergySummary, FrameWriter, HistoryWriter, ProbeValues, Summary, write_atomically};
use crate::points::Bodies;
use crate::scene::Scene;
use std::path::Path;
use std::time::Instant;

/// What a finished run reports beyond summary.json.
pub struct RunReport {
    pub summary: Summary,
    pub frames: usize,
    pub setup_seconds: f64,
}

/// Removes what an earlier run in this folder left, so nothing stale passes for this run's.
pub fn clear_previous_run(dir: &Path, scene_name: &str) -> std::io::Result<()> {
    for name in ["summary.json", "history.csv", "history.csv.partial", "last_good.vtu", &format!("{scene_name}.pvd")] {
        match std::fs::remove_file(dir.join(name)) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(e),
            _ => {}
        }
    }
    let frames = dir.join("frames");
    if frames.is_dir() {
        for entry in std::fs::read_dir(&frames)? {
            let path = entry?.path();
            let ours = path
                .file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with(&format!("{scene_name}_")) && n.ends_with(".vtu"));
            if ours {
                std::fs::remove_file(path)?;
            }
        }
    }
    Ok(())
}

/// Builds and runs a validated scene into `dir`; `on_step` sees the clock after every step.
/// summary.json is written last, and only for a run that finished.
pub fn run_scene(
    file: &str,
    scene: &Scene,
    registry: &MaterialRegistry,
    dir: &Path,
    threads: usize,
    mut on_step: impl FnMut(&Clock),
) -> Result<RunReport, String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    clear_previous_run(dir, &scene.name)
        .map_err(|e| format!("{}: cannot clear the previous run: {e}", dir.display()))?;
    let start = Instant::now();
    let mut sim = build(file, scene, registry, &RunOptions { output_dir: Some(dir.to_path_buf()), threads })
        .map_err(|e| e.to_string())?;
    let setup_seconds = start.elapsed().as_secs_f64();
    sim.run(|world| on_step(world.resource::<Clock>()))
        .map_err(|e| format!("{e} (output so far is in {})", dir.display()))?;
    let wall_seconds = start.elapsed().as_secs_f64();
    let particles = sim.points().len();
    let bonds = sim.directed_bonds();
    let threads = sim.threads();
    let world = &mut sim.world;
    if let Some(mut history) = world.get_resource_mut::<HistoryWriter>() {
        history.finish().map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    let clock = world.resource::<Clock>().clone();
    let ledger = world.resource::<EnergyLedger>().clone();
    let probes = world.get_resource::<ProbeValues>().map(|p| p.0.iter().cloned().collect()).unwrap_or_default();
    let bodies = world
        .resource::<Bodies>()
        .0
        .iter()
        .map(|b| BodySummary {
            name: b.name.clone(),
            particles: b.points.len(),
            spacing: b.spacing,
            horizon: b.horizon,
        })
        .collect();
    let summary = Summary {
        scene: scene.name.clone(),
        particles,
        bonds,
        steps: clock.step,
        sim_time: clock.time,
        wall_seconds,
        threads,
        probes,
        energy: EnergySummary {
            kinetic: ledger.kinetic,
            internal: ledger.internal,
            external_work: ledger.external_work,
            balance_error: ledger.balance_error(),
            parts: ledger.parts().into_iter().map(|(k, v)| (k.to_string(), v)).collect(),
            breakdown_error: ledger.breakdown_error(),
        },
        bodies,
    };
    let json = serde_json::to_string_pretty(&summary).map_err(|e| e.to_string())?;
    write_atomically(&dir.join("summary.json"), json.as_bytes()).map_err(|e| format!("{}: {e}", dir.display()))?;
    let frames = world.get_resource::<FrameWriter>().map_or(0, |f| f.frames.len());
    Ok(RunReport { summary, frames, setup_seconds })
}
