//! The `perimpact` command: `run` a scene headless, or `check` it without running.

use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use perimpact::build::{RunOptions, build};
use perimpact::material::MaterialRegistry;
use perimpact::output::{
    BodySummary, EnergySummary, FrameWriter, HistoryWriter, ProbeValues, Summary, write_atomically,
};
use perimpact::points::Bodies;
use perimpact::scene::load_scene;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

#[derive(Parser)]
#[command(name = "perimpact", version, about = "Lagrangian ballistic impact: correspondence peridynamics")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scene to its end time and write VTU/PVD, history.csv and summary.json.
    Run {
        scene: PathBuf,
        /// Output folder (default: out/<scene name>/).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Override a scene field: --set solver.end_time=1e-4 (repeatable).
        #[arg(long = "set", value_name = "PATH=VALUE")]
        set: Vec<String>,
        /// Threads for the step (default: all cores).
        #[arg(long, default_value_t = 0)]
        threads: usize,
    },
    /// Parse, validate and discretise a scene without running it.
    Check {
        scene: PathBuf,
        #[arg(long = "set", value_name = "PATH=VALUE")]
        set: Vec<String>,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run { scene, out, set, threads } => run(&scene, out, &set, threads),
        Command::Check { scene, set } => check(&scene, &set),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("error: {message}");
            ExitCode::FAILURE
        }
    }
}

fn check(path: &Path, set: &[String]) -> Result<(), String> {
    let registry = MaterialRegistry::with_builtin();
    let file = path.display().to_string();
    let scene = load_scene(path, set, &registry).map_err(|e| e.to_string())?;
    // The whole build, so that `check` passes exactly the scenes `run` accepts.
    let sim =
        build(&file, &scene, &registry, &RunOptions { output_dir: None, threads: 0 }).map_err(|e| e.to_string())?;
    let clock = sim.clock();
    println!(
        "{file}: ok: scene '{}', {} bodies, {} particles, {} directed bonds, initial stable step {:.4e} s (about {:.0} steps)",
        scene.name,
        scene.bodies.len(),
        sim.points().len(),
        sim.directed_bonds(),
        clock.initial_stable_dt,
        (scene.solver.end_time / clock.dt.max(1e-300)).ceil()
    );
    Ok(())
}

/// Removes what an earlier run in this folder left, so nothing stale passes for this run's.
fn clear_previous_run(dir: &Path, scene_name: &str) -> std::io::Result<()> {
    for name in ["summary.json", "history.csv", "history.csv.partial", &format!("{scene_name}.pvd")] {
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

fn run(path: &Path, out: Option<PathBuf>, set: &[String], threads: usize) -> Result<(), String> {
    let registry = MaterialRegistry::with_builtin();
    let file = path.display().to_string();
    let scene = load_scene(path, set, &registry).map_err(|e| e.to_string())?;
    let dir = out.unwrap_or_else(|| PathBuf::from("out").join(&scene.name));
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    clear_previous_run(&dir, &scene.name)
        .map_err(|e| format!("{}: cannot clear the previous run: {e}", dir.display()))?;

    let start = Instant::now();
    let mut sim = build(&file, &scene, &registry, &RunOptions { output_dir: Some(dir.clone()), threads })
        .map_err(|e| e.to_string())?;
    let setup_seconds = start.elapsed().as_secs_f64();
    let particles = sim.points().len();
    let bonds = sim.directed_bonds();
    eprintln!(
        "{}: {particles} particles, {bonds} directed bonds, {} threads, set up in {setup_seconds:.2} s",
        scene.name,
        sim.threads()
    );

    let end_time = scene.solver.end_time;
    let bar = ProgressBar::new(1000);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {percent:>3}% t={msg} [{elapsed_precise} < {eta_precise}]")
            .expect("progress template")
            .progress_chars("=> "),
    );
    let run_start = Instant::now();
    let mut last_draw = Instant::now();
    let result = sim.run(|world| {
        if last_draw.elapsed().as_millis() >= 100 {
            last_draw = Instant::now();
            let clock = world.resource::<perimpact::integrate::Clock>();
            let rate = clock.step as f64 / run_start.elapsed().as_secs_f64().max(1e-9);
            bar.set_position((1000.0 * clock.time / end_time) as u64);
            bar.set_message(format!("{:.4e} s, step {}, {:.0} steps/s", clock.time, clock.step, rate));
        }
    });
    bar.finish_and_clear();
    result.map_err(|e| format!("{e} (output so far is in {})", dir.display()))?;
    let wall_seconds = start.elapsed().as_secs_f64();

    let world = &mut sim.world;
    if let Some(mut history) = world.get_resource_mut::<HistoryWriter>() {
        history.finish().map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    let clock = world.resource::<perimpact::integrate::Clock>().clone();
    let ledger = world.resource::<perimpact::energy::EnergyLedger>().clone();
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
        threads: sim.threads(),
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
    let frames = sim.world.get_resource::<FrameWriter>().map_or(0, |f| f.frames.len());
    println!(
        "{}: {} steps to t = {:.4e} s in {:.2} s ({:.3e} particle-steps/s); energy balance error {:.2e}; {} frames in {}",
        scene.name,
        clock.step,
        clock.time,
        wall_seconds,
        (particles as f64 * clock.step as f64) / (wall_seconds - setup_seconds).max(1e-9),
        summary.energy.balance_error,
        frames,
        dir.display()
    );
    for (name, value) in &summary.probes {
        println!("  {name} = {value:.6e}");
    }
    Ok(())
}
