//! Stress-update cost of each constitutive law, in ns per particle-step: the engine's stress
//! stage beside a plain loop that calls the same law on copies of the same arrays.
//!
//! Run with `cargo bench --bench material`. For each law a cube rings in its first
//! longitudinal mode (particles, 1 mm lattice, horizon 3 dx) for a number of steps; the engine's
//! stress stage time comes from its own stage profile (`StageProfile`, which every run has).
//! Then the plain reference: the final F and the law's history are copied into plain vectors,
//! and a rayon loop over them calls `Constitutive::stress` and `wave_speed` (what the engine's
//! stress system does per row, without its screening of the stable step, failure, mass
//! scaling and quantity export), on a fresh copy of the history each repetition.
//!
//! What a law costs is read from the reference column (the kernel alone); the engine column
//! says what the engine adds around it. Environment: `PERIMPACT_BENCH_CELLS` (default 20),
//! `PERIMPACT_BENCH_STEPS` (default 100), `PERIMPACT_BENCH_THREADS` (default: all cores).

use glam::DMat3;
use perimpact::build::{RunOptions, build};
use perimpact::correspondence::Deformation;
use perimpact::material::{
    Constitutive, DeshpandeEvans, J2Plasticity, JohnsonHolmquist2, MaterialBodies, MaterialRegistry, StressInput,
};
use perimpact::profile::StageProfile;
use perimpact::scene::{parse_scene, validate};
use perimpact::stage::Stage;
use perimpact::{Simulation, material::MaterialModel};
use rayon::prelude::*;
use std::time::Instant;

const REPS: usize = 7;

fn env_usize(name: &str) -> Option<usize> {
    std::env::var(name).ok().and_then(|s| s.trim().parse().ok())
}

fn scene(cells: usize, material: &str, amplitude: f64) -> String {
    let edge = cells as f64 * 1e-3;
    format!(
        r#"Scene(
    name: "bench_material",
    materials: {{ "block": {material} }},
    bodies: [Body(name: "block", material: "block", shape: Box(min: (0.0, 0.0, 0.0), max: ({edge:?}, {edge:?}, {edge:?})),
        spacing: 0.001, horizon_factor: 3.015, initial_velocity: [LongitudinalMode(axis: X, amplitude: {amplitude:?})])],
    solver: Solver(end_time: 1.0, safety_factor: 0.5),
    output: Output(vtu: false),
)"#
    )
}

fn build_sim(source: &str, threads: usize) -> Simulation {
    let registry = MaterialRegistry::with_builtin();
    let scene = parse_scene("bench_material.ron", source, &registry).unwrap_or_else(|e| panic!("{e}"));
    validate("bench_material.ron", &scene, &registry).unwrap_or_else(|e| panic!("{e}"));
    build("bench_material.ron", &scene, &registry, &RunOptions { output_dir: None, threads, share: None })
        .unwrap_or_else(|e| panic!("{e}"))
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

struct Row {
    engine_ns: f64,
    reference_ns: f64,
    note: String,
}

/// Runs law `M` in the ringing cube and times both codes.
fn measure<M: Constitutive + MaterialModel>(
    material: &str,
    amplitude: f64,
    cells: usize,
    steps: usize,
    threads: usize,
    pool: &rayon::ThreadPool,
    note: impl Fn(&[M::State]) -> String,
) -> Row {
    let mut sim = build_sim(&scene(cells, material, amplitude), threads);
    let particles = sim.points().len();
    for _ in 0..3 {
        sim.step();
    }
    let before = sim.world.resource::<StageProfile>().of(Stage::Stress);
    for _ in 0..steps {
        sim.step();
    }
    let engine = sim.world.resource::<StageProfile>().of(Stage::Stress) - before;
    let (params, state) = {
        let bodies = &sim.world.resource::<MaterialBodies<M>>().0;
        assert_eq!(bodies.len(), 1);
        (bodies[0].params.clone(), bodies[0].state.clone())
    };
    let f: Vec<DMat3> = sim.world.resource::<Deformation>().f.clone();
    let dt = sim.clock().dt;
    let mut p = vec![DMat3::ZERO; particles];
    let mut speed = vec![0.0f64; particles];
    let samples: Vec<f64> = (0..REPS)
        .map(|_| {
            let mut history = state.clone();
            let start = Instant::now();
            pool.install(|| {
                p.par_iter_mut().zip(speed.par_iter_mut()).zip(history.par_iter_mut()).enumerate().for_each(
                    |(i, ((p, s), h))| {
                        *p = params.stress(&StressInput { f: f[i], f_dot: DMat3::ZERO, dt }, h);
                        *s = params.wave_speed(&f[i], h);
                    },
                )
            });
            let elapsed = start.elapsed().as_secs_f64();
            std::hint::black_box((&p, &speed));
            elapsed
        })
        .collect();
    Row {
        engine_ns: engine * 1e9 / (particles * steps) as f64,
        reference_ns: median(samples) * 1e9 / particles as f64,
        note: format!("{particles} particles, {steps} steps; {}", note(&state)),
    }
}

fn main() {
    let cells = env_usize("PERIMPACT_BENCH_CELLS").unwrap_or(20);
    let steps = env_usize("PERIMPACT_BENCH_STEPS").unwrap_or(100);
    let threads = env_usize("PERIMPACT_BENCH_THREADS").unwrap_or_else(num_cpus);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
    println!(
        "stress update per particle-step, {cells}^3 cube, {threads} threads (engine: its stress stage; reference: a plain loop of the same law)"
    );
    let j2 = measure::<J2Plasticity>(
        "J2Plasticity(density: 8930.0, youngs_modulus: 117e9, poisson_ratio: 0.35, yield_stress: 400e6, hardening_modulus: 100e6)",
        300.0,
        cells,
        steps,
        threads,
        &pool,
        |s| format!("{:.0}% yielded", 100.0 * s.iter().filter(|s| s.eps_p > 0.0).count() as f64 / s.len() as f64),
    );
    let alumina =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/assets/materials/alumina_thesis_table_2_2.ron"))
            .expect("shipped alumina");
    let body: String = alumina.lines().filter(|l| !l.trim_start().starts_with("//")).collect::<Vec<_>>().join(" ");
    // 10 m/s: tension of ~350 MPa at the antinode grows cracks at K_I ~ 3 K_IC without
    // comminuting the cube within the steps timed, so the reference (on the final state) sees
    // the same branches as the engine did over the run; the note says how many coalesced.
    let coalescence =
        DeshpandeEvans::derived(&ron::from_str::<DeshpandeEvans>(&alumina).expect("alumina parses")).coalescence_length;
    let de = measure::<DeshpandeEvans>(&body, 10.0, cells, steps, threads, &pool, |s| {
        let grown = s.iter().filter(|s| s.crack_length > 0.0).count();
        let coalesced = s.iter().filter(|s| s.crack_length >= coalescence).count();
        let plastic = s.iter().filter(|s| s.eps_p > 0.0).count();
        let pct = |k: usize| 100.0 * k as f64 / s.len() as f64;
        format!(
            "cracks grown in {:.0}%, coalesced in {:.0}%, plastic in {:.0}% of points",
            pct(grown),
            pct(coalesced),
            pct(plastic)
        )
    });
    let jh2_text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/assets/materials/alumina_jh2.ron"))
        .expect("shipped JH-2 alumina");
    let jh2_body: String = jh2_text.lines().filter(|l| !l.trim_start().starts_with("//")).collect::<Vec<_>>().join(" ");
    // 20 m/s: a peak strain of ~2e-3 at the nodes, under the HEL strain (~1 %), so most points
    // stay elastic and some tension damages.
    let jh2 = measure::<JohnsonHolmquist2>(&jh2_body, 20.0, cells, steps, threads, &pool, |s| {
        let damaged = s.iter().filter(|s| s.damage > 0.0).count();
        format!("damaged in {:.0}% of points", 100.0 * damaged as f64 / s.len() as f64)
    });
    println!("  {:<18} {:>10} {:>12} {:>8}", "law", "engine ns", "reference ns", "ratio");
    for (name, row) in [("J2Plasticity", &j2), ("DeshpandeEvans", &de), ("JohnsonHolmquist2", &jh2)] {
        println!(
            "  {name:<18} {:>10.1} {:>12.1} {:>8.2}   {}",
            row.engine_ns,
            row.reference_ns,
            row.reference_ns / row.engine_ns,
            row.note
        );
    }
    println!(
        "  against J2 (reference kernels): DeshpandeEvans {:.2}x, JohnsonHolmquist2 {:.2}x",
        de.reference_ns / j2.reference_ns,
        jh2.reference_ns / j2.reference_ns
    );
}

fn num_cpus() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}
