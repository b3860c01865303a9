//! Section [6] of the step benchmark: a run shared between processes (`engine/row_share.rs`).
//! The elastic and J2 cubes of sections [1] and [2], stepped three ways in the same run, in
//! turn, a block of steps each, from the same state:
//! - the engine alone on 1 thread;
//! - the engine alone on 2 threads (the yardstick: sharing must beat it to be worth having
//!   on one machine);
//! - 2 replicas of 1 thread each sharing the bond passes and the stress update
//!   (`InProcessExchange`, the threads of this process standing in for MPI's processes; the
//!   gathers copy through shared memory).
//!
//! It prints ms a step, particle-steps/s and bytes received a step by each replica, and
//! checks that the shared run's state is bitwise that of the run alone.

use super::*;
use perimpact::build::SharedRows;
use perimpact::row_share::{InProcessExchange, RowShare};

/// Steps in a block; blocks alternate between the three ways.
const BLOCK: u64 = 5;

fn build_shared(source: &str, threads: usize, share: Option<SharedRows>) -> Simulation {
    let file = "bench_step.ron";
    let registry = MaterialRegistry::with_builtin();
    let scene = parse_scene(file, source, &registry).unwrap_or_else(|e| panic!("{e}"));
    let options = RunOptions { output_dir: None, threads, share };
    build(file, &scene, &registry, &options).unwrap_or_else(|e| panic!("{e}"))
}

fn bits(sim: &Simulation) -> Vec<u64> {
    let p = sim.points();
    p.position.iter().chain(&p.velocity).flat_map(|v| v.to_array()).map(f64::to_bits).collect()
}

/// One cube: returns whether the shared state matched.
fn cube(name: &str, source: &str, steps: u64) -> bool {
    let mut one = build_shared(source, 1, None);
    let mut two = build_shared(source, 2, None);
    // Built side by side: building primes the run, which gathers already.
    let mut replicas: Vec<Simulation> = std::thread::scope(|s| {
        let handles: Vec<_> = InProcessExchange::group(2)
            .into_iter()
            .map(|e| s.spawn(move || build_shared(source, 1, Some(SharedRows(e)))))
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let particles = one.points().len();
    let bonds = one.directed_bonds();
    let (mut t_one, mut t_two, mut t_shared) = (0.0, 0.0, 0.0);
    let blocks = steps.div_ceil(BLOCK);
    for _ in 0..blocks {
        t_one += seconds(|| one.run_steps(BLOCK));
        t_two += seconds(|| two.run_steps(BLOCK));
        t_shared += seconds(|| {
            std::thread::scope(|s| {
                for sim in replicas.iter_mut() {
                    s.spawn(move || sim.run_steps(BLOCK));
                }
            })
        });
    }
    let n = (blocks * BLOCK) as f64;
    let received = replicas[0].world.resource::<RowShare>().received_bytes() as f64 / (n + 1.0);
    println!("  {name}: {particles} particles, {bonds} directed bonds, {} steps each", n as u64);
    println!("                               ms/step   particle-steps/s   vs 1 thread");
    for (label, t) in [("alone, 1 thread", t_one), ("alone, 2 threads", t_two), ("2 replicas x 1 thread", t_shared)] {
        println!("    {label:<24} {:>9.2}   {:>16.3e}   {:>9.2}x", 1e3 * t / n, particles as f64 * n / t, t_one / t);
    }
    println!("    shared / 2 threads: {:.2}x the time", t_shared / t_two);
    println!(
        "    bytes received a step by each replica: {received:.3e} ({:.1} per particle)",
        received / particles as f64
    );
    let same = bits(&replicas[0]) == bits(&one) && bits(&replicas[1]) == bits(&one) && bits(&two) == bits(&one);
    println!("    states bitwise equal (alone 1 and 2 threads, both replicas): {same}");
    same
}

pub fn shared_section(steps: u64) -> bool {
    println!(
        "[6] shared: bond passes and stress update shared by 2 replicas (stand-ins for MPI processes) against threads"
    );
    let cells = env_usize("PERIMPACT_BENCH_CELLS").unwrap_or(46);
    let j2_cells = env_usize("PERIMPACT_BENCH_J2_CELLS").unwrap_or(30);
    let elastic = cube("elastic", &scene_source(cells, &elastic_material(), HORIZON, AMPLITUDE), steps);
    let j2 = cube("J2", &scene_source(j2_cells, &j2_material(), J2_HORIZON, J2_AMPLITUDE), steps);
    println!();
    elastic && j2
}
