//! Section [3] of the step benchmark: particle-to-particle penalty contact.
//!
//! 1. A sphere driven into a plate (the shape of a perforation scene, elastic, so the step is
//!    as cheap as it gets and the contact's share as large as it gets): whole engine steps, and
//!    the contact system alone (`run_system_once`) over the same run, give its share of the
//!    step; the issue asks for under 30 %.
//! 2. The contact kernels on a block of unbonded particles squeezed to 0.85 of the spacing
//!    (a block whose bonds were cut in place would repel only when pushed closer than it was
//!    when they broke, so it would cost the pass less than particles that were never bonded), so every particle has six pairs inside the contact distance: the engine's
//!    Verlet-list build and gather pass against a plain-array reference of the same penalty
//!    physics that searches a dense cell grid from scratch (linked cells, no list, no skin),
//!    run in the same pool, alternating; their forces must agree bit for bit.

use super::*;
use perimpact::contact::{PairTable, ParticleContact, build_verlet_list, particle_contact, penalty_forces};

/// Contact distance of the benchmark scenes (the scene default), as a fraction of the spacing.
const DISTANCE_FACTOR: f64 = 0.9;

fn impact_source(plate_cells: usize, thickness: usize, radius_cells: f64, speed: f64) -> String {
    let (w, t, r) = (plate_cells as f64 * SPACING, thickness as f64 * SPACING, radius_cells * SPACING);
    let centre_z = t + r + SPACING;
    format!(
        r#"Scene(
    name: "bench_contact",
    materials: {{ "steel": {} }},
    bodies: [
        Body(name: "plate", material: "steel", shape: Box(min: (0.0, 0.0, 0.0), max: ({w:?}, {w:?}, {t:?})),
            spacing: {SPACING:?}, horizon_factor: {HORIZON:?}),
        Body(name: "ball", material: "steel", shape: Sphere(center: ({:?}, {:?}, {centre_z:?}), radius: {r:?}),
            spacing: {SPACING:?}, horizon_factor: {HORIZON:?}, initial_velocity: [Uniform((0.0, 0.0, {:?}))]),
    ],
    solver: Solver(end_time: 1.0, safety_factor: {SAFETY:?}),
    output: Output(vtu: false),
    contact: Contact(distance_factor: {DISTANCE_FACTOR:?}),
)"#,
        elastic_material(),
        0.5 * w,
        0.5 * w,
        -speed
    )
}

/// The reference: contact pairs found from scratch every call in a dense grid of linked cells of
/// size delta_c, the same pair law, forces summed over each particle's partners in neighbour
/// order (as the engine's sorted rows), so the two agree bit for bit.
struct ContactReference {
    head: Vec<u32>,
    next: Vec<u32>,
    partners: Vec<Vec<u32>>,
}

const NONE: u32 = u32::MAX;

impl ContactReference {
    fn new(n: usize) -> Self {
        Self { head: Vec::new(), next: vec![NONE; n], partners: vec![Vec::new(); n] }
    }

    /// Penalty forces into `force` (overwritten); returns (energy, directed active pairs,
    /// candidates visited).
    fn forces(
        &mut self,
        y: &[DVec3],
        body: &[u16],
        table: &PairTable,
        families: &Families,
        force: &mut [DVec3],
    ) -> (f64, u64, u64) {
        let cell = table.max_distance();
        let lo = y.iter().fold(DVec3::splat(f64::INFINITY), |a, b| a.min(*b));
        let hi = y.iter().fold(DVec3::splat(f64::NEG_INFINITY), |a, b| a.max(*b));
        let dims = ((hi - lo) / cell).floor() + DVec3::ONE;
        let (nx, ny, nz) = (dims.x as usize, dims.y as usize, dims.z as usize);
        let index = |p: DVec3| {
            let c = ((p - lo) / cell).floor();
            ((c.x as usize).min(nx - 1), (c.y as usize).min(ny - 1), (c.z as usize).min(nz - 1))
        };
        self.head.clear();
        self.head.resize(nx * ny * nz, NONE);
        for (i, p) in y.iter().enumerate() {
            let (a, b, c) = index(*p);
            let slot = &mut self.head[(a * ny + b) * nz + c];
            self.next[i] = *slot;
            *slot = i as u32;
        }
        let (head, next) = (&self.head, &self.next);
        let nb = table.bodies;
        let bonded_intact = |i: usize, j: u32| {
            let row = families.row(i);
            families.neighbours[row.clone()].binary_search(&j).is_ok_and(|k| {
                let back = families.reverse_slot(i as u32, j).expect("symmetric");
                families.weight[row.start + k] > 0.0 || families.weight[back] > 0.0
            })
        };
        let sums: Vec<(f64, u64, u64)> = force
            .par_chunks_mut(CHUNK)
            .zip(self.partners.par_chunks_mut(CHUNK))
            .enumerate()
            .map(|(c, (fc, pc))| {
                let (mut energy, mut active, mut visited) = (0.0, 0u64, 0u64);
                for k in 0..fc.len() {
                    let i = c * CHUNK + k;
                    let y_i = y[i];
                    let (a, b, cz) = index(y_i);
                    let partners = &mut pc[k];
                    partners.clear();
                    for ia in a.saturating_sub(1)..=(a + 1).min(nx - 1) {
                        for ib in b.saturating_sub(1)..=(b + 1).min(ny - 1) {
                            for ic in cz.saturating_sub(1)..=(cz + 1).min(nz - 1) {
                                let mut j = head[(ia * ny + ib) * nz + ic];
                                while j != NONE {
                                    visited += 1;
                                    let law = table.laws[body[i] as usize * nb + body[j as usize] as usize];
                                    let r_sq = (y_i - y[j as usize]).length_squared();
                                    if j as usize != i && r_sq < law.distance_sq && !bonded_intact(i, j) {
                                        partners.push(j);
                                    }
                                    j = next[j as usize];
                                }
                            }
                        }
                    }
                    partners.sort_unstable();
                    let (mut f, mut e) = (DVec3::ZERO, 0.0);
                    for &j in partners.iter() {
                        let law = table.laws[body[i] as usize * nb + body[j as usize] as usize];
                        let d = y_i - y[j as usize];
                        let r = d.length_squared().sqrt();
                        let overlap = law.distance - r;
                        f += d * (law.stiffness * overlap / r);
                        e += 0.25 * law.stiffness * overlap * overlap;
                    }
                    energy += e;
                    active += partners.len() as u64;
                    fc[k] = f;
                }
                (energy, active, visited)
            })
            .collect();
        sums.iter().fold((0.0, 0, 0), |a, b| (a.0 + b.0, a.1 + b.1, a.2 + b.2))
    }
}

fn impact_share(threads: usize, steps: u64, pool: &rayon::ThreadPool) {
    use bevy_ecs::system::RunSystemOnce;
    let plate = env_usize("PERIMPACT_BENCH_PLATE_CELLS").unwrap_or(50).max(10);
    let speed = 600.0;
    let mut sim = build_sim(&impact_source(plate, 8, 5.0, speed), threads);
    let particles = sim.points().len();
    // Into contact first: the ball starts one spacing above the plate.
    let mut approach = 0;
    while sim.world.resource::<ParticleContact>().active_pairs == 0 && approach < 100 {
        sim.step();
        approach += 1;
    }
    let rebuilds_before = sim.world.resource::<ParticleContact>().rebuilds;
    let (mut step_s, mut contact_s) = (Vec::new(), Vec::new());
    let mut active = Vec::new();
    for _ in 0..steps {
        step_s.push(seconds(|| sim.step()));
        active.push(sim.world.resource::<ParticleContact>().active_pairs);
        // The contact system once more on the state the step left (it adds its force again,
        // which the next step's predictor clears): what it costs inside a step.
        contact_s.push(seconds(|| {
            pool.install(|| sim.world.run_system_once(particle_contact).expect("contact system runs"))
        }));
    }
    let c = sim.world.resource::<ParticleContact>();
    // The extra passes see the positions the step just used, so they never rebuild: these are
    // the steps' own rebuilds, and the extra passes time the move check and the force pass.
    let rebuilds = c.rebuilds - rebuilds_before;
    let list = c.list.len();
    let (step_ms, contact_ms) = (median(&step_s) * 1e3, median(&contact_s) * 1e3);
    let mut build_s: Vec<f64> = Vec::new();
    let fam = &sim.world.resource::<FamilyTable>().0;
    let anchor = c.anchor.clone();
    let mut scratch = perimpact::contact::VerletList::default();
    for _ in 0..STAGE_REPS {
        build_s.push(seconds(|| {
            pool.install(|| build_verlet_list(&anchor, c.cutoff, fam, &mut scratch));
        }));
    }
    let build_ms = median(&build_s) * 1e3;
    println!("[3] particle contact");
    println!(
        "  impact         : elastic steel ball r 5 dx at {speed} m/s onto a {plate} x {plate} x 8 plate, dx 1 mm, {particles} particles,"
    );
    println!(
        "                   contact distance {DISTANCE_FACTOR} dx, skin {:.2} dx; in contact after {approach} steps",
        c.skin / SPACING
    );
    println!(
        "  over {steps} steps in contact: {}..{} pairs in contact, Verlet list {list} entries ({:.1} per particle), rebuilt in {rebuilds} steps",
        active.iter().min().unwrap(),
        active.iter().max().unwrap(),
        list as f64 / particles as f64
    );
    // In a step: the move check and the force pass every step, the rebuild in `rebuilds` of them.
    let amortised = contact_ms + build_ms * rebuilds as f64 / steps as f64;
    println!(
        "  ms per step (medians): whole step {step_ms:.2}; contact pass {contact_ms:.2}; list rebuild {build_ms:.2}"
    );
    println!(
        "  contact per step, rebuilds amortised: {amortised:.2} ms = {:.1} % of the step (target < 30 %: {})",
        100.0 * amortised / step_ms,
        if amortised < 0.3 * step_ms { "MET" } else { "NOT MET" }
    );
}

/// The block of unbonded particles: returns whether engine and reference forces agree bitwise.
fn kernels(threads: usize, pool: &rayon::ThreadPool) -> bool {
    let cells = env_usize("PERIMPACT_BENCH_CONTACT_CELLS").unwrap_or(40).max(8);
    let edge = cells as f64 * SPACING;
    let src = format!(
        r#"Scene(name: "bench_contact_block", materials: {{ "steel": {} }},
    bodies: [Body(name: "block", material: "steel", shape: Box(min: (0.0, 0.0, 0.0), max: ({edge:?}, {edge:?}, {edge:?})),
        spacing: {SPACING:?}, horizon_factor: 1.5)],
    solver: Solver(end_time: 1.0), output: Output(vtu: false), contact: Contact(distance_factor: {DISTANCE_FACTOR:?}))"#,
        elastic_material()
    );
    let sim = build_sim(&src, threads);
    let n = sim.points().len();
    // No bonds, the block squeezed to 0.85 dx between neighbours (inside 0.9 dx).
    let n_rows = sim.world.resource::<FamilyTable>().0.rows();
    let mut unbonded = Families::default();
    unbonded.push_rows(vec![Vec::new(); n_rows]);
    let y: Vec<DVec3> = sim.points().reference.iter().map(|r| r.x * 0.85).collect();
    let body = sim.points().body.clone();
    let mass = sim.points().mass.clone();
    let still = vec![DVec3::ZERO; n];
    let fam = unbonded;
    let contact = sim.world.resource::<ParticleContact>().clone();
    let mut reference = ContactReference::new(n);
    let (mut engine_force, mut reference_force) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
    let mut list = perimpact::contact::VerletList::default();
    let (mut t_build, mut t_pass, mut t_ref) = (Vec::new(), Vec::new(), Vec::new());
    let (mut engine_out, mut reference_out) = ((0.0, 0, Vec::new()), (0.0, 0, 0));
    for _ in 0..STAGE_REPS {
        t_build.push(seconds(|| pool.install(|| build_verlet_list(&y, contact.cutoff, &fam, &mut list))));
        t_pass.push(seconds(|| {
            pool.install(|| {
                engine_force.par_iter_mut().for_each(|f| *f = DVec3::ZERO);
                engine_out =
                    penalty_forces(&mut list, &contact.table, &y, &still, 0.0, &mass, &body, &fam, &mut engine_force);
            })
        }));
        t_ref.push(seconds(|| {
            pool.install(|| reference_out = reference.forces(&y, &body, &contact.table, &fam, &mut reference_force))
        }));
    }
    let forces_agree = engine_force
        .iter()
        .zip(&reference_force)
        .all(|(a, b)| a.to_array().map(f64::to_bits) == b.to_array().map(f64::to_bits));
    let agree = forces_agree && engine_out.1 == reference_out.1 && engine_out.0.to_bits() == reference_out.0.to_bits();
    let (build, pass, refr) = (median(&t_build), median(&t_pass), median(&t_ref));
    let entries = list.len() as f64;
    let active = engine_out.1 as f64;
    println!(
        "  kernels on a {cells}^3 block of unbonded particles squeezed to 0.85 dx ({n} particles, {threads} threads):"
    );
    println!(
        "    directed pairs in contact {active:.0} ({:.2} per particle); Verlet list {entries:.0} entries ({:.1} per particle); reference visits {} candidates",
        active / n as f64,
        entries / n as f64,
        reference_out.2
    );
    println!("                                   ms      particles/s   pairs visited/s");
    for (name, secs, visited) in [
        ("engine list build", build, entries),
        ("engine force pass", pass, entries),
        ("engine build + pass", build + pass, entries),
        ("reference (search + force)", refr, reference_out.2 as f64),
    ] {
        println!("    {name:<28} {:>7.2} {:>14.3e} {:>15.3e}", secs * 1e3, n as f64 / secs, visited / secs);
    }
    println!(
        "    engine force pass / reference: {:.2}x faster; a step that rebuilds: {:.2}x",
        refr / pass,
        refr / (build + pass)
    );
    println!(
        "    forces {}, energy {:.6e} / {:.6e} J, directed pairs {} / {}: {}",
        if forces_agree { "bitwise equal" } else { "DIFFER" },
        engine_out.0,
        reference_out.0,
        engine_out.1,
        reference_out.1,
        if agree { "AGREE (bitwise)" } else { "DISAGREE" }
    );
    agree
}

/// Section [3]; false if the kernels disagree.
pub(crate) fn contact_section(threads: usize, steps: u64, pool: &rayon::ThreadPool) -> bool {
    impact_share(threads, steps, pool);
    let agree = kernels(threads, pool);
    println!();
    agree
}
