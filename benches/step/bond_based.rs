//! Section [5] of the step benchmark: a bond-based body that breaks bonds by critical stretch,
//! the shipped brittle disk (`scenes/brittle_disk.ron`: PMB glass, 11,856 particles, 1.1 M
//! directed bonds, particle contact and a decomposition indenter).
//!
//! 1. The bond stage, after a warm-up that breaks bonds: the engine's PMB force pass with the
//!    critical-stretch verdicts judged inside it (`pmb_force`, then `break_stretched_bonds`,
//!    which applies them) against two plain-array references of the same arithmetic measured in
//!    the same run: the fused loop, and the two passes the engine ran before the fusion (the
//!    force over every bond, then a second walk that checks every intact bond's stretch). Forces
//!    must agree bit for bit. What the fusion saves is the two-pass reference over the fused one.
//! 2. Thread scaling: whole engine steps of the disk on 1 and on 2 threads (runs in turn, one
//!    simulation alive at a time), with each stage's speed-up and the serial fraction it
//!    implies (Amdahl, 2 threads: f = 2 / S - 1).

use super::*;
use perimpact::damage::{CriticalStretchBodies, break_stretched_bonds};
use perimpact::material::bond_based::{PmbBodies, pmb_force};
use perimpact::points::RefPoint;
use perimpact::profile::StageProfile;
use perimpact::stage::Stage;

/// Steps run before timing, so that the indenter has cracked the disk (bonds break from about
/// step 300 at 60 m/s).
const WARM_STEPS: u64 = 900;

fn disk(threads: usize) -> Simulation {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/brittle_disk.ron");
    let text = std::fs::read_to_string(path).expect("shipped scene");
    let source = text.replacen("output: Output(", "output: Output(vtu: false, ", 1);
    build_sim(&source, threads)
}

/// The plain-array copy of the disk's bond data.
struct PmbReference {
    offsets: Vec<u32>,
    neighbours: Vec<u32>,
    weights: Vec<f32>,
    reference: Vec<RefPoint>,
    position: Vec<DVec3>,
    threshold: Vec<f64>,
    micromodulus: f64,
}

#[allow(clippy::needless_range_loop)]
impl PmbReference {
    /// Force and stretch check in one walk (what the engine does now).
    fn fused(&self, force: &mut [DVec3], next: &mut [f64]) -> usize {
        force
            .par_chunks_mut(64)
            .zip(next.par_chunks_mut(64))
            .enumerate()
            .map(|(c, (force, next))| {
                let mut broke = 0;
                for k in 0..force.len() {
                    let i = c * 64 + k;
                    let (x_i, y_i) = (self.reference[i].x, self.position[i]);
                    let mut sum = DVec3::ZERO;
                    for b in self.offsets[i] as usize..self.offsets[i + 1] as usize {
                        let w = self.weights[b];
                        if w == 0.0 {
                            continue;
                        }
                        let j = self.neighbours[b] as usize;
                        let r = self.reference[j];
                        let y = self.position[j] - y_i;
                        let (length2, current2) = ((r.x - x_i).length_squared(), y.length_squared());
                        let (l0, l) = (length2.sqrt(), current2.sqrt());
                        if l > 0.0 {
                            sum += y * (w as f64 * r.volume * (l - l0) / (l0 * l));
                        }
                        let limit = 1.0 + self.threshold[i].min(self.threshold[j]);
                        broke += (current2 > limit * limit * length2) as usize;
                    }
                    force[k] = sum * (self.micromodulus * self.reference[i].volume);
                    // The disk's law has no toughening (alpha 0): a threshold stays s00.
                    next[k] = self.threshold[i];
                }
                broke
            })
            .sum()
    }

    /// The force over every bond, then the stretch of every intact bond (the engine before the
    /// fusion).
    fn two_passes(&self, force: &mut [DVec3], next: &mut [f64]) -> usize {
        force.par_chunks_mut(64).enumerate().for_each(|(c, force)| {
            for k in 0..force.len() {
                let i = c * 64 + k;
                let (x_i, y_i) = (self.reference[i].x, self.position[i]);
                let mut sum = DVec3::ZERO;
                for b in self.offsets[i] as usize..self.offsets[i + 1] as usize {
                    let j = self.neighbours[b] as usize;
                    let r = self.reference[j];
                    let y = self.position[j] - y_i;
                    let (l0, l) = ((r.x - x_i).length(), y.length());
                    if l > 0.0 {
                        sum += y * (self.weights[b] as f64 * r.volume * (l - l0) / (l0 * l));
                    }
                }
                force[k] = sum * (self.micromodulus * self.reference[i].volume);
            }
        });
        next.par_chunks_mut(1024)
            .enumerate()
            .map(|(c, next)| {
                let mut broke = 0;
                for k in 0..next.len() {
                    let i = c * 1024 + k;
                    let (x_i, y_i) = (self.reference[i].x, self.position[i]);
                    for b in self.offsets[i] as usize..self.offsets[i + 1] as usize {
                        if self.weights[b] == 0.0 {
                            continue;
                        }
                        let j = self.neighbours[b] as usize;
                        let (length2, current2) =
                            ((self.reference[j].x - x_i).length_squared(), (self.position[j] - y_i).length_squared());
                        let limit = 1.0 + self.threshold[i].min(self.threshold[j]);
                        broke += (current2 > limit * limit * length2) as usize;
                    }
                    next[k] = self.threshold[i];
                }
                broke
            })
            .sum()
    }
}

/// One timed run of the disk for the thread-scaling table.
struct Scaling {
    seconds: f64,
    stages: Vec<(Stage, f64)>,
    position: Vec<DVec3>,
}

fn scaling_run(threads: usize, steps: u64) -> Scaling {
    let mut sim = disk(threads);
    sim.run_steps(WARM_STEPS / 3);
    let before = stage_seconds(&sim);
    let seconds = seconds(|| sim.run_steps(steps));
    let stages = stage_seconds(&sim).into_iter().zip(before).map(|((s, t), (_, t0))| (s, t - t0)).collect();
    Scaling { seconds, stages, position: sim.points().position.clone() }
}

fn stage_seconds(sim: &Simulation) -> Vec<(Stage, f64)> {
    let profile = sim.world.resource::<StageProfile>();
    Stage::ALL.iter().map(|s| (*s, profile.of(*s))).collect()
}

#[allow(clippy::needless_range_loop)]
pub fn pmb_section(threads: usize, steps: u64, pool: &rayon::ThreadPool) -> bool {
    println!("[5] bond-based: the brittle disk (PMB + critical stretch), {threads} threads");
    let mut sim = disk(threads);
    pool.install(|| sim.run_steps(WARM_STEPS));
    let broken = {
        let fam = &sim.world.resource::<FamilyTable>().0;
        fam.weight.iter().filter(|w| **w == 0.0).count() as f64 / fam.weight.len() as f64
    };
    // One engine pass first, so the bonds it breaks are gone before the reference copies the
    // table: every timed pass then does the same work.
    let run = |sim: &mut Simulation| {
        let w = &mut sim.world;
        w.resource_mut::<Points>().force.iter_mut().for_each(|f| *f = DVec3::ZERO);
        seconds(|| {
            pool.install(|| {
                w.run_system_once(pmb_force).expect("pmb force runs");
                w.run_system_once(break_stretched_bonds).expect("stretch verdicts apply");
            })
        })
    };
    run(&mut sim);
    let n = sim.points().len();
    let reference = {
        let fam = &sim.world.resource::<FamilyTable>().0;
        let points = sim.points();
        PmbReference {
            offsets: fam.offsets.clone(),
            neighbours: fam.neighbours.clone(),
            weights: fam.weight.clone(),
            reference: points.reference.clone(),
            position: points.position.clone(),
            threshold: sim.world.resource::<CriticalStretchBodies>().threshold.clone(),
            micromodulus: sim.world.resource::<PmbBodies>().0[0].micromodulus,
        }
    };
    let intact = reference.weights.iter().filter(|w| **w != 0.0).count();
    let (mut force, mut next) = (vec![DVec3::ZERO; n], vec![0.0; n]);
    let (mut engine, mut fused, mut two) = (Vec::new(), Vec::new(), Vec::new());
    let mut agree = true;
    for _ in 0..steps.max(3) {
        engine.push(run(&mut sim));
        let (mut a, mut b) = (0, 0);
        fused.push(seconds(|| a = pool.install(|| reference.fused(&mut force, &mut next))));
        agree &= max_diff(&force, &sim.points().force) == 0.0;
        two.push(seconds(|| b = pool.install(|| reference.two_passes(&mut force, &mut next))));
        agree &= max_diff(&force, &sim.points().force) == 0.0;
        // The engine cut what these positions break before the copy: neither finds more.
        agree &= a == 0 && b == 0;
    }
    let (e, f, t) = (median(&engine), median(&fused), median(&two));
    let visits = |s: f64| intact as f64 / s;
    println!(
        "  after {WARM_STEPS} steps: {:.1} % of {} directed bonds broken; {} passes each, medians",
        100.0 * broken,
        reference.weights.len(),
        engine.len()
    );
    println!(
        "  engine, fused (pmb_force + verdicts applied) {:>7.2} ms  {:>6.1} M bond-visits/s",
        e * 1e3,
        visits(e) * 1e-6
    );
    println!(
        "  reference, fused loop                        {:>7.2} ms  {:>6.1} M bond-visits/s",
        f * 1e3,
        visits(f) * 1e-6
    );
    println!(
        "  reference, force then stretch (two passes)   {:>7.2} ms  (fusion saves {:.2}x; engine / fused reference {:.2})",
        t * 1e3,
        t / f,
        e / f
    );
    println!("  forces bitwise equal to the references: {agree}");

    // Thread scaling: the same steps on 1 and on 2 threads, each run twice in turn (1, 2, 1, 2),
    // one simulation alive at a time so that no idle pool competes for the two cores; the
    // faster of each pair is kept (the machine is shared, and only ever slows a run down).
    let block = steps.max(3) * 4;
    let mut best: [Option<Scaling>; 2] = [None, None];
    for _ in 0..2 {
        for (k, t) in [1, 2].into_iter().enumerate() {
            let run = scaling_run(t, block);
            if best[k].as_ref().is_none_or(|b| run.seconds < b.seconds) {
                best[k] = Some(run);
            }
        }
    }
    let [Some(one), Some(both)] = best else { unreachable!("both thread counts ran") };
    let same = one.position == both.position;
    let per_step = 1e3 / block as f64;
    println!(
        "  whole steps ({block} after {} of warm-up, best of two runs each): 1 thread {:.2} ms, 2 threads {:.2} ms a step: {:.2}x; states bitwise equal: {same}",
        WARM_STEPS / 3,
        one.seconds * per_step,
        both.seconds * per_step,
        one.seconds / both.seconds
    );
    println!("    stage        1 thread (ms)  2 threads (ms)  speed-up  serial fraction");
    for ((stage, s1), (_, s2)) in one.stages.iter().zip(&both.stages) {
        if s1 * per_step < 0.005 {
            continue;
        }
        let speedup = s1 / s2;
        println!(
            "    {:<12} {:>13.3}  {:>14.3}  {:>8.2}  {:>15.2}",
            format!("{stage:?}").to_lowercase(),
            s1 * per_step,
            s2 * per_step,
            speedup,
            (2.0 / speedup - 1.0).clamp(0.0, 1.0)
        );
    }
    println!();
    agree && same
}
