//! Step benchmark: the engine's explicit step against a plain-array reference of the same physics.
//!
//! Run with `cargo bench --bench step` (release profile). Environment:
//! - `PERIMPACT_THREADS`: rayon threads for both the engine and the reference (default: all cores);
//! - `PERIMPACT_BENCH_STEPS`: timed steps (default `DEFAULT_STEPS`);
//! - `PERIMPACT_BENCH_CELLS`: lattice cells per edge of the cube (default 46, i.e. 97,336 particles).
//!
//! What is compared. The engine runs its ECS schedule (`Simulation::step`); the reference is a
//! hand-written CSR kernel over plain vectors that does the same arithmetic per step:
//! velocity-Verlet predictor, deformation gradient F and its rate, St. Venant-Kirchhoff stress,
//! the correspondence force in gather form, the corrector, the work integral and the kinetic
//! energy. It copies the engine's bond table, reference state and inverse shape tensors, so both
//! solve the identical problem, and it runs in a rayon pool of the same size. Both march from the
//! same initial state in lock step (alternating step by step, so a slow spell of the machine falls
//! on both alike), and the states are compared at the end: the reference is only a valid
//! yardstick if it computes the same answer.
//!
//! Where the reference differs from the engine it is in pass structure only, never in arithmetic:
//! it forms the stress and A = P K^-1 in the gradient pass (the engine has a separate stress pass
//! and a separate P K^-1 pass) and it folds the corrector, work and kinetic energy into the force
//! pass (the engine has separate integration and energy passes). Per particle the floating-point
//! operations are the same and in the same order, so the two agree to round-off (in practice
//! bit for bit). The one piece of engine work the reference leaves out is the per-particle wave
//! speed (and its maximum) that picks the next stable step: it uses the engine's step, which an
//! elastic law never changes (checked at the end).
//!
//! On a shared or throttling machine absolute times drift by 2x within a run; the
//! engine/reference ratio, measured step by step side by side, is the figure to compare.

use bevy_ecs::system::RunSystemOnce;
use glam::{DMat3, DVec3};
use perimpact::build::{RunOptions, build};
use perimpact::correspondence::{Deformation, FamilyTable};
use perimpact::family::Families;
use perimpact::material::MaterialRegistry;
use perimpact::math::CHUNK;
use perimpact::points::{Constraints, Points};
use perimpact::scene::{parse_scene, validate};
use perimpact::sim::Simulation;
use rayon::prelude::*;
use std::time::{Duration, Instant};

/// Steps timed by default: the engine takes 0.06-0.13 s per step for ~100k particles on two
/// cores (depending on how busy the machine is), so this is 6-13 s of engine time.
const DEFAULT_STEPS: u64 = 100;
/// Untimed steps before timing, so page faults, first-touch and caches settle for both codes.
const WARMUP_STEPS: u64 = 3;
/// Repetitions of the per-stage breakdown (medians are reported).
const STAGE_REPS: usize = 7;
/// Agreement required between engine and reference positions, relative to the largest
/// displacement (positions themselves are ~1e-2 m, displacements ~1e-5 m, so this is the
/// demanding measure).
const AGREEMENT: f64 = 1e-9;
/// Targets the report states.
const TARGET_RATIO: f64 = 0.8;
const TARGET_HOT_BYTES: usize = 24;

// Material constants, in the scene below and again in the reference's stress law.
const DENSITY: f64 = 7850.0;
const YOUNGS: f64 = 200e9;
const POISSON: f64 = 0.3;

fn env_usize(name: &str) -> Option<usize> {
    std::env::var(name).ok().and_then(|s| s.trim().parse().ok())
}

/// The benchmark scene: a steel cube ringing in its first longitudinal mode, so the state changes
/// every step (a body at rest would let branch predictors and the memory system see the same
/// numbers over and over). The end time is far beyond the steps run, so the clock never shortens
/// the last step and no output falls due.
fn scene_source(cells: usize) -> String {
    let edge = cells as f64 * 1e-3;
    format!(
        r#"Scene(
    name: "bench_step",
    materials: {{
        "steel": LinearElastic(density: {DENSITY:?}, youngs_modulus: {YOUNGS:e}, poisson_ratio: {POISSON:?}),
    }},
    bodies: [
        Body(
            name: "block",
            material: "steel",
            shape: Box(min: (0.0, 0.0, 0.0), max: ({edge:?}, {edge:?}, {edge:?})),
            spacing: 0.001,
            horizon_factor: 3.015,
            influence: Gaussian,
            initial_velocity: [LongitudinalMode(axis: X, amplitude: 10.0)],
        ),
    ],
    solver: Solver(end_time: 1.0, safety_factor: 0.5),
    output: Output(vtu: false),
)"#
    )
}

fn build_sim(cells: usize, threads: usize) -> Simulation {
    let file = "bench_step.ron";
    let registry = MaterialRegistry::with_builtin();
    let source = scene_source(cells);
    let scene = parse_scene(file, &source, &registry).unwrap_or_else(|e| panic!("{e}"));
    validate(file, &scene, &registry).unwrap_or_else(|e| panic!("{e}"));
    let options = RunOptions { output_dir: None, threads };
    build(file, &scene, &registry, &options).unwrap_or_else(|e| panic!("{e}"))
}

/// Lame constants, the same expressions as the engine's, so lambda and mu are the same doubles.
fn lame(e: f64, nu: f64) -> (f64, f64) {
    let mu = e / (2.0 * (1.0 + nu));
    let lambda = e * nu / ((1.0 + nu) * (1.0 - 2.0 * nu));
    (lambda, mu)
}

/// Time spent in each pass of the reference, to say where a difference comes from.
#[derive(Default, Clone, Copy)]
struct PassTimes {
    predict: Duration,
    gradient_stress: Duration,
    force_correct: Duration,
}

/// The plain-array reference: CSR bonds, structure-of-arrays state, nothing else.
/// Vectors are `DVec3` (three f64, the layout of `[f64; 3]`) and tensors `DMat3` (nine f64,
/// column-major), so the arithmetic is glam's, exactly as in the engine.
struct Reference {
    offsets: Vec<u32>,
    neighbours: Vec<u32>,
    /// Influence weights as the engine stores them (f32), widened per bond as it does.
    weights: Vec<f32>,
    /// Reference positions and volumes in separate arrays (the engine packs them in one record).
    x0: Vec<DVec3>,
    volume: Vec<f64>,
    mass: Vec<f64>,
    k_inv: Vec<DMat3>,
    lambda: f64,
    mu: f64,
    dt: f64,
    y: Vec<DVec3>,
    v: Vec<DVec3>,
    /// Force of the current step; `f_prev` keeps the last one for the trapezoidal work.
    f: Vec<DVec3>,
    f_prev: Vec<DVec3>,
    /// F and Fdot are kept per particle as the engine keeps them (outputs and rate laws read them).
    def_grad: Vec<DMat3>,
    def_rate: Vec<DMat3>,
    /// A = P K^-1 per particle: what the force pass gathers from neighbours.
    a: Vec<DMat3>,
    kinetic: f64,
    internal: f64,
    times: PassTimes,
}

impl Reference {
    /// Copies the problem out of a built simulation: its bond table, reference state, inverse
    /// shape tensors, current kinematic state (including the forces of the current step, which
    /// the next predictor uses) and the step the engine will take next.
    fn from_sim(sim: &Simulation) -> Self {
        let world = &sim.world;
        let families: &Families = &world.resource::<FamilyTable>().0;
        let points = world.resource::<Points>();
        let deformation = world.resource::<Deformation>();
        let constraints = world.resource::<Constraints>();
        // The reference leaves out prescribed motion; the bench scene has none.
        assert!(constraints.points.is_empty(), "bench scene must be unconstrained");
        assert_eq!(families.rows(), points.len(), "every point is a particle");
        let n = points.len();
        let (lambda, mu) = lame(YOUNGS, POISSON);
        let clock = sim.clock();
        Self {
            offsets: families.offsets.clone(),
            neighbours: families.neighbours.clone(),
            weights: families.weight.clone(),
            x0: points.reference.iter().map(|r| r.x).collect(),
            volume: points.reference.iter().map(|r| r.volume).collect(),
            mass: points.mass.clone(),
            k_inv: deformation.k_inv.clone(),
            lambda,
            mu,
            dt: clock.dt,
            y: points.position.clone(),
            v: points.velocity.clone(),
            f: points.force.clone(),
            f_prev: points.force_prev.clone(),
            def_grad: deformation.f.clone(),
            def_rate: deformation.f_dot.clone(),
            a: vec![DMat3::ZERO; n],
            kinetic: sim.energy().kinetic,
            internal: sim.energy().internal,
            times: PassTimes::default(),
        }
    }

    /// One velocity-Verlet step in three passes over the particles.
    fn step(&mut self) {
        let dt = self.dt;
        let half = 0.5 * dt;
        // The forces of step n become the "previous" ones; the force pass overwrites `f`.
        std::mem::swap(&mut self.f, &mut self.f_prev);

        // Pass 1, predictor: v(n+1/2) = v(n) + dt/2 f(n)/m, y(n+1) = y(n) + dt v(n+1/2).
        // It must finish before any gradient is formed, since gradients read neighbours' y and v.
        let t0 = Instant::now();
        self.y
            .par_chunks_mut(CHUNK)
            .zip(self.v.par_chunks_mut(CHUNK))
            .zip(self.f_prev.par_chunks(CHUNK))
            .zip(self.mass.par_chunks(CHUNK))
            .for_each(|(((yc, vc), fc), mc)| {
                for k in 0..yc.len() {
                    vc[k] += fc[k] * (half / mc[k]);
                    yc[k] += vc[k] * dt;
                }
            });
        let t1 = Instant::now();

        // Pass 2, gradient and stress: F_i = (sum_j w V_j (y_j - y_i) (x) xi) K_i^-1, Fdot_i from
        // the velocities likewise, then P = F S and A_i = P K_i^-1 while F is still in registers.
        {
            let (offsets, neighbours, weights) = (&self.offsets, &self.neighbours, &self.weights);
            let (x0, volume, k_inv) = (&self.x0, &self.volume, &self.k_inv);
            let (y, v) = (&self.y, &self.v);
            let (lambda, two_mu) = (self.lambda, 2.0 * self.mu);
            self.def_grad
                .par_chunks_mut(CHUNK)
                .zip(self.def_rate.par_chunks_mut(CHUNK))
                .zip(self.a.par_chunks_mut(CHUNK))
                .enumerate()
                .for_each(|(c, ((fc, fdc), ac))| {
                    for k in 0..fc.len() {
                        let i = c * CHUNK + k;
                        let (s, e) = (offsets[i] as usize, offsets[i + 1] as usize);
                        let (x_i, y_i, v_i) = (x0[i], y[i], v[i]);
                        // Columns of the two sums, accumulated in the engine's column form so
                        // that every sum rounds exactly as the engine's does.
                        let (mut n0, mut n1, mut n2) = (DVec3::ZERO, DVec3::ZERO, DVec3::ZERO);
                        let (mut d0, mut d1, mut d2) = (DVec3::ZERO, DVec3::ZERO, DVec3::ZERO);
                        // Zipped slices: no bounds checks on the bond arrays inside the loop
                        // (measured to matter little; the neighbour-indexed loads keep theirs).
                        for (&j, &w) in neighbours[s..e].iter().zip(&weights[s..e]) {
                            let j = j as usize;
                            // xi from the f64 reference positions (exact patch test).
                            let wxi = (x0[j] - x_i) * (w as f64 * volume[j]);
                            let dy = y[j] - y_i;
                            let dv = v[j] - v_i;
                            n0 += dy * wxi.x;
                            n1 += dy * wxi.y;
                            n2 += dy * wxi.z;
                            d0 += dv * wxi.x;
                            d1 += dv * wxi.y;
                            d2 += dv * wxi.z;
                        }
                        let f = DMat3::from_cols(n0, n1, n2) * k_inv[i];
                        fc[k] = f;
                        // The elastic law does not read Fdot, but the engine forms it for
                        // every law, so the reference pays for it too.
                        fdc[k] = DMat3::from_cols(d0, d1, d2) * k_inv[i];
                        // St. Venant-Kirchhoff: E = (F^T F - I)/2, S = lambda tr(E) I + 2 mu E.
                        let green = (f.transpose() * f - DMat3::IDENTITY) * 0.5;
                        let tr = green.x_axis.x + green.y_axis.y + green.z_axis.z;
                        let stress = DMat3::from_diagonal(DVec3::splat(lambda * tr)) + green * two_mu;
                        ac[k] = (f * stress) * k_inv[i];
                    }
                });
        }
        let t2 = Instant::now();

        // Pass 3, force and corrector: f_i = V_i sum_j w V_j (A_i + A_j) xi, evaluated as
        // V_i (A_i sum w V_j xi + sum w V_j A_j xi) as the engine does (A_i leaves the sum);
        // then the work dt/2 (f(n) + f(n+1)) . v(n+1/2), the closing half kick and the kinetic
        // energy, all of row i only, so they ride along in the same pass.
        let partials: Vec<(f64, f64)> = {
            let (offsets, neighbours, weights) = (&self.offsets, &self.neighbours, &self.weights);
            let (x0, volume, mass, a) = (&self.x0, &self.volume, &self.mass, &self.a);
            let f_prev = &self.f_prev;
            self.f
                .par_chunks_mut(CHUNK)
                .zip(self.v.par_chunks_mut(CHUNK))
                .enumerate()
                .map(|(c, (fc, vc))| {
                    let (mut work, mut kinetic) = (0.0, 0.0);
                    for k in 0..fc.len() {
                        let i = c * CHUNK + k;
                        let (s, e) = (offsets[i] as usize, offsets[i + 1] as usize);
                        let x_i = x0[i];
                        let mut sum_wxi = DVec3::ZERO;
                        let mut sum_a_wxi = DVec3::ZERO;
                        for (&j, &w) in neighbours[s..e].iter().zip(&weights[s..e]) {
                            let j = j as usize;
                            let wxi = (x0[j] - x_i) * (w as f64 * volume[j]);
                            sum_wxi += wxi;
                            sum_a_wxi += a[j] * wxi;
                        }
                        let f = (a[i] * sum_wxi + sum_a_wxi) * volume[i];
                        fc[k] = f;
                        work += (f_prev[i] + f).dot(vc[k]) * half;
                        vc[k] += f * (half / mass[i]);
                        kinetic += 0.5 * mass[i] * vc[k].length_squared();
                    }
                    (work, kinetic)
                })
                .collect()
        };
        // Partial sums over fixed chunks, combined in chunk order: the same sums as the
        // engine's, whatever the thread count.
        let (work, kinetic) = partials.iter().fold((0.0, 0.0), |acc, p| (acc.0 + p.0, acc.1 + p.1));
        self.internal -= work;
        self.kinetic = kinetic;
        let t3 = Instant::now();
        self.times.predict += t1 - t0;
        self.times.gradient_stress += t2 - t1;
        self.times.force_correct += t3 - t2;
    }
}

/// Largest componentwise difference between two point fields.
fn max_diff(a: &[DVec3], b: &[DVec3]) -> f64 {
    a.par_iter().zip(b.par_iter()).map(|(p, q)| (*p - *q).abs().max_element()).reduce(|| 0.0, f64::max)
}

/// Largest componentwise magnitude of a point field.
fn max_norm(a: impl IndexedParallelIterator<Item = DVec3>) -> f64 {
    a.map(|p| p.abs().max_element()).reduce(|| 0.0, f64::max)
}

fn median(samples: &[f64]) -> f64 {
    let mut sorted = samples.to_vec();
    sorted.sort_by(f64::total_cmp);
    let n = sorted.len();
    if n % 2 == 1 { sorted[n / 2] } else { 0.5 * (sorted[n / 2 - 1] + sorted[n / 2]) }
}

fn seconds(f: impl FnOnce()) -> f64 {
    let t = Instant::now();
    f();
    t.elapsed().as_secs_f64()
}

/// Where the time goes: the engine's public stage systems run one at a time through
/// `run_system_once` (in a pool of the same size), interleaved with whole engine steps and
/// reference steps, `STAGE_REPS` times; medians. The material stress system is private to the
/// engine, so its time is what a whole step has beyond the listed systems. This moves the
/// engine's state off the reference's, so it runs after the comparison.
fn stage_breakdown(sim: &mut Simulation, reference: &mut Reference, pool: &rayon::ThreadPool) {
    use bevy_ecs::system::IntoSystem;
    use bevy_ecs::world::World;
    use perimpact::correspondence::{gradient, internal_force};
    use perimpact::integrate::{correct, finalise, predict};
    fn run<M>(pool: &rayon::ThreadPool, world: &mut World, system: impl IntoSystem<(), (), M> + Send) -> f64 {
        seconds(|| pool.install(|| world.run_system_once(system).expect("stage system runs")))
    }
    let mut engine: Vec<[f64; 6]> = Vec::new();
    let mut refs: Vec<[f64; 4]> = Vec::new();
    for _ in 0..STAGE_REPS {
        let w = &mut sim.world;
        // In step order, so each system sees the state it would see inside a step.
        let stages = [
            run(pool, w, predict),
            run(pool, w, gradient),
            run(pool, w, internal_force),
            run(pool, w, correct),
            run(pool, w, finalise),
            seconds(|| sim.step()),
        ];
        engine.push(stages);
        reference.times = PassTimes::default();
        let whole = seconds(|| pool.install(|| reference.step()));
        let t = reference.times;
        refs.push([t.predict.as_secs_f64(), t.gradient_stress.as_secs_f64(), t.force_correct.as_secs_f64(), whole]);
    }
    let e = |k: usize| median(&engine.iter().map(|s| s[k]).collect::<Vec<_>>()) * 1e3;
    let r = |k: usize| median(&refs.iter().map(|s| s[k]).collect::<Vec<_>>()) * 1e3;
    let listed = e(0) + e(1) + e(2) + e(3) + e(4);
    println!("  where the time goes (ms per step, medians of {STAGE_REPS}, each pass timed alone):");
    println!("    engine                                          reference");
    println!("    predict (kick, drift, clear f) {:>7.2}          predict                      {:>7.2}", e(0), r(0));
    println!("    gradient (F, Fdot)             {:>7.2}          gradient + stress + P K^-1   {:>7.2}", e(1), r(1));
    println!("    stress (step minus the rest)   {:>7.2}", (e(5) - listed).max(0.0));
    println!("    internal_force (P K^-1, bonds) {:>7.2}          force + corrector + energy   {:>7.2}", e(2), r(2));
    println!("    correct (kick, work)           {:>7.2}", e(3));
    println!("    finalise (kinetic energy, dt)  {:>7.2}", e(4));
    println!("    whole step                     {:>7.2}          whole step                   {:>7.2}", e(5), r(3));
}

fn main() {
    let threads = env_usize("PERIMPACT_THREADS")
        .filter(|&t| t > 0)
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let steps = env_usize("PERIMPACT_BENCH_STEPS").map_or(DEFAULT_STEPS, |s| s.max(1) as u64);
    let cells = env_usize("PERIMPACT_BENCH_CELLS").unwrap_or(46).max(8);

    let t_build = Instant::now();
    let mut sim = build_sim(cells, threads);
    let build_s = t_build.elapsed().as_secs_f64();
    assert_eq!(sim.threads(), threads);
    let particles = sim.points().len();
    let bonds = sim.directed_bonds();
    let dt = sim.clock().dt;

    // Both codes start from the state after the engine's priming pass (initial forces, t = 0).
    let mut reference = Reference::from_sim(&sim);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("reference thread pool");

    for _ in 0..WARMUP_STEPS {
        sim.step();
        pool.install(|| reference.step());
    }
    reference.times = PassTimes::default();

    // Timed part. The two codes alternate step by step, so that a slow spell of the machine (a
    // shared VM here varies by 2x over seconds) falls on both alike; per-step times are kept so
    // medians can be reported beside the totals.
    let mut engine_steps = Vec::with_capacity(steps as usize);
    let mut reference_steps = Vec::with_capacity(steps as usize);
    for _ in 0..steps {
        engine_steps.push(seconds(|| sim.step()));
        reference_steps.push(seconds(|| pool.install(|| reference.step())));
    }
    let engine_s: f64 = engine_steps.iter().sum();
    let reference_s: f64 = reference_steps.iter().sum();
    let total_steps = WARMUP_STEPS + steps;

    // Agreement after the same number of steps from the same state. The engine picks its step
    // itself; the reference assumes it stays the initial one (true for an elastic law, whose
    // wave speed does not depend on the state), which is checked here.
    let clock = sim.clock();
    assert_eq!(clock.step, total_steps, "engine took every step");
    assert!(
        clock.dt == dt && !clock.finished,
        "engine step must stay {dt:e} s (it is {:e}) for the reference to follow it",
        clock.dt
    );
    let points = sim.points();
    let displacement = max_norm(points.position.par_iter().zip(points.reference.par_iter()).map(|(y, r)| *y - r.x));
    let speed = max_norm(points.velocity.par_iter().copied());
    let dy = max_diff(&points.position, &reference.y);
    let dv = max_diff(&points.velocity, &reference.v);
    let (engine_kinetic, engine_internal) = (sim.energy().kinetic, sim.energy().internal);
    let energy_scale = engine_kinetic.abs().max(engine_internal.abs());
    let rel_y = dy / displacement;
    let rel_v = dv / speed;
    let rel_ke = (engine_kinetic - reference.kinetic).abs() / energy_scale;
    let rel_ie = (engine_internal - reference.internal).abs() / energy_scale;
    let agree = [rel_y, rel_v, rel_ke, rel_ie].iter().all(|e| *e <= AGREEMENT);

    // Bytes. Hot bond data is what each directed bond itself costs in the bond loops: its CSR
    // entry (neighbour u32 + weight f32). The per-particle tables the step reads or writes
    // (reference record, y, v, f, f_prev, mass, K^-1, F, Fdot, P, P K^-1, the CSR offset and the
    // constraint mask) are shared by the bonds of a row; amortised over the mean row length
    // they are the second figure.
    let hot = Families::HOT_BYTES_PER_BOND;
    let per_particle = std::mem::size_of::<perimpact::points::RefPoint>()
        + 4 * std::mem::size_of::<DVec3>()
        + std::mem::size_of::<f64>()
        + 5 * std::mem::size_of::<DMat3>()
        + std::mem::size_of::<u32>()
        + std::mem::size_of::<bool>();
    let bonds_per_particle = bonds as f64 / particles as f64;
    let amortised = per_particle as f64 / bonds_per_particle;

    let per_second = |secs: f64, count: usize| count as f64 * steps as f64 / secs;
    let ratio = reference_s / engine_s;
    let median_ratio = median(&reference_steps) / median(&engine_steps);

    println!("perimpact step benchmark: engine (ECS schedule) vs plain-array CSR reference");
    println!(
        "  problem        : {cells}^3 steel cube, dx 1 mm, horizon 3.015 dx, Gaussian influence, St. Venant-Kirchhoff"
    );
    println!("  particles      : {particles}");
    println!("  directed bonds : {bonds} ({bonds_per_particle:.1} per particle)");
    println!("  threads        : {threads} (rayon pool of this size for each code)");
    println!("  time step      : {dt:.4e} s");
    println!("  build          : {build_s:.2} s");
    println!("  steps          : {steps} timed per code, after {WARMUP_STEPS} warm-up, alternating step by step");
    println!();
    println!("                 seconds  ms/step (median)  particle-steps/s  bond-visits/s");
    for (name, secs, per_step) in [("engine", engine_s, &engine_steps), ("reference", reference_s, &reference_steps)] {
        println!(
            "  {name:<10} {secs:>10.3} {:>8.2} ({:>6.2}) {:>17.3e} {:>14.3e}",
            secs / steps as f64 * 1e3,
            median(per_step) * 1e3,
            per_second(secs, particles),
            per_second(secs, bonds)
        );
    }
    println!("  (bond-visits/s = directed bonds x steps / s; each step visits every bond twice, gradient and force)");
    println!();
    println!("  agreement after {total_steps} steps from the same state:");
    println!("    max |dy| / max |u| = {rel_y:.3e}  (max |dy| = {dy:.3e} m, max |u| = {displacement:.3e} m)");
    println!("    max |dv| / max |v| = {rel_v:.3e}");
    println!("    kinetic energy {rel_ke:.3e}, internal energy {rel_ie:.3e} (differences / max energy)");
    println!("    {} (tolerance {AGREEMENT:e})", if agree { "AGREE" } else { "DISAGREE" });
    println!();
    println!("  hot bond data  : {hot} B per directed bond (CSR neighbour u32 + weight f32)");
    println!(
        "                   + per-particle tables {per_particle} B per particle = {amortised:.1} B per bond amortised; {:.1} B per bond in all",
        hot as f64 + amortised
    );
    println!("  engine / reference throughput: {ratio:.3} (from totals), {median_ratio:.3} (from median steps)");
    println!(
        "  target engine >= {TARGET_RATIO} x reference          : {}",
        if ratio >= TARGET_RATIO { "MET" } else { "NOT MET" }
    );
    println!(
        "  target hot bond data <= {TARGET_HOT_BYTES} B per directed bond : {}",
        if hot <= TARGET_HOT_BYTES { "MET" } else { "NOT MET" }
    );
    println!();
    stage_breakdown(&mut sim, &mut reference, &pool);

    if !agree {
        eprintln!("engine and reference disagree: the throughput comparison is not valid");
        std::process::exit(1);
    }
}
