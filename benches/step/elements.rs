//! Section [4] of the step benchmark: finite elements.
//!
//! A steel cube meshed with tet10 (4 quadrature points each) and with tet4 (1 point), ringing
//! in its first longitudinal mode, stepped by the engine (`Simulation::step`, the whole ECS
//! schedule) and by a plain-array reference of the same physics: velocity-Verlet predictor,
//! F and Fdot at every quadrature point from the node positions, the St. Venant-Kirchhoff
//! stress (the engine's own `Constitutive::stress`, as the J2 section calls the engine's return
//! mapping), the wave speed over the smallest stretch, the element forces and their per-node
//! gather, the corrector, the work integral and the kinetic energy. The reference copies the
//! engine's mesh tables (connectivity, shape gradients, quadrature volumes, node incidence), so
//! it does the same arithmetic in the same order; both take the engine's fixed step, alternate
//! step by step in the same pool, and must end in the same state (to `AGREEMENT`).

use super::*;
use perimpact::correspondence::StressTable;
use perimpact::fe::FeBodies;
use perimpact::material::{Constitutive, StVenantKirchhoff, StressInput};

/// Fixed step of both codes (below safety x stable step of the tet10 mesh at 1 mm).
const FE_STEP: f64 = 1e-8;

fn fe_source(cells: usize, kind: &str) -> String {
    let w = cells as f64 * SPACING;
    format!(
        r#"Scene(
    name: "bench_fe",
    materials: {{ "steel": {} }},
    bodies: [Body(name: "cube", material: "steel", shape: Box(min: (0.0, 0.0, 0.0), max: ({w:?}, {w:?}, {w:?})),
        spacing: {SPACING:?}, elements: {kind}, initial_velocity: [LongitudinalMode(axis: X, amplitude: {AMPLITUDE:?})])],
    solver: Solver(end_time: 1.0, safety_factor: {SAFETY:?}, time_step: {FE_STEP:?}),
    output: Output(vtu: false),
)"#,
        elastic_material()
    )
}

/// The plain-array FE step.
struct FeReference {
    law: StVenantKirchhoff,
    nn: usize,
    nq: usize,
    connectivity: Vec<u32>,
    gradients: Vec<DVec3>,
    volume: Vec<f64>,
    offsets: Vec<u32>,
    incidence: Vec<u32>,
    x: Vec<DVec3>,
    v: Vec<DVec3>,
    f: Vec<DVec3>,
    f_prev: Vec<DVec3>,
    mass: Vec<f64>,
    element_force: Vec<DVec3>,
    p: Vec<DMat3>,
    f_dot: Vec<DMat3>,
    grad: Vec<DMat3>,
    /// Lower bound on each quadrature point's smallest stretch, for the stable step's screen.
    stretch_bound: Vec<StretchScreen>,
    work: f64,
    kinetic: f64,
    max_speed: f64,
}

impl FeReference {
    fn of(sim: &Simulation) -> Self {
        let fe = &sim.world.resource::<FeBodies>().0[0];
        let points = sim.points();
        let volume = sim.world.resource::<Deformation>().volume[fe.rows.clone()].to_vec();
        let law = StVenantKirchhoff { density: DENSITY, youngs_modulus: YOUNGS, poisson_ratio: POISSON };
        let n = fe.rows.len();
        Self {
            law,
            nn: fe.kind.nodes(),
            nq: fe.quadrature_per_element(),
            connectivity: fe.connectivity.clone(),
            gradients: fe.gradients.clone(),
            volume,
            offsets: fe.incidence_offsets.clone(),
            incidence: fe.incidence.clone(),
            x: points.position.clone(),
            v: points.velocity.clone(),
            f: points.force.clone(),
            f_prev: points.force_prev.clone(),
            mass: points.mass.clone(),
            element_force: vec![DVec3::ZERO; fe.connectivity.len()],
            p: vec![DMat3::ZERO; n],
            f_dot: vec![DMat3::ZERO; n],
            grad: vec![DMat3::ZERO; n],
            stretch_bound: vec![StretchScreen::of(&DMat3::IDENTITY); n],
            work: 0.0,
            kinetic: 0.0,
            max_speed: 0.0,
        }
    }

    fn step(&mut self, dt: f64) {
        let half = 0.5 * dt;
        std::mem::swap(&mut self.f, &mut self.f_prev);
        let (f_prev, mass) = (&self.f_prev, &self.mass);
        self.x.par_iter_mut().zip(self.v.par_iter_mut()).enumerate().for_each(|(i, (x, v))| {
            *v += f_prev[i] * (half / mass[i]);
            *x += *v * dt;
        });
        let (nn, nq) = (self.nn, self.nq);
        let (x, v, conn, grads, law) = (&self.x, &self.v, &self.connectivity, &self.gradients, &self.law);
        let chunk = nq * 256;
        self.grad
            .par_chunks_mut(chunk)
            .zip(self.f_dot.par_chunks_mut(chunk))
            .zip(self.p.par_chunks_mut(chunk))
            .zip(self.stretch_bound.par_chunks_mut(chunk))
            .enumerate()
            .for_each(|(c, (((gc, fdc), pc), bc))| {
                for k in 0..gc.len() {
                    let row = c * chunk + k;
                    let e = row / nq;
                    let nodes = &conn[e * nn..(e + 1) * nn];
                    let (y0, v0) = (x[nodes[0] as usize], v[nodes[0] as usize]);
                    let g = &grads[row * nn..(row + 1) * nn];
                    let (mut n0, mut n1, mut n2) = (DVec3::ZERO, DVec3::ZERO, DVec3::ZERO);
                    let (mut d0, mut d1, mut d2) = (DVec3::ZERO, DVec3::ZERO, DVec3::ZERO);
                    for (a, ga) in nodes.iter().zip(g) {
                        let y = x[*a as usize] - y0;
                        let dv = v[*a as usize] - v0;
                        n0 += y * ga.x;
                        n1 += y * ga.y;
                        n2 += y * ga.z;
                        d0 += dv * ga.x;
                        d1 += dv * ga.y;
                        d2 += dv * ga.z;
                    }
                    gc[k] = DMat3::from_cols(n0, n1, n2);
                    fdc[k] = DMat3::from_cols(d0, d1, d2);
                    pc[k] = law.stress(&StressInput { f: gc[k], f_dot: fdc[k], dt }, &mut ());
                    bc[k] = stretch_bound(&gc[k]);
                }
            });
        // The law's wave speed does not depend on F (St Venant-Kirchhoff), so the largest speed
        // is the smallest stretch's.
        let smallest = screened_smallest_stretch(&self.grad, &self.stretch_bound);
        self.max_speed = law.wave_speed(&DMat3::IDENTITY, &()) / smallest.max(1e-3);
        let (p, volume) = (&self.p, &self.volume);
        self.element_force.par_chunks_mut(nn).enumerate().for_each(|(e, forces)| {
            forces.fill(DVec3::ZERO);
            for q in 0..nq {
                let row = e * nq + q;
                let pv = p[row] * volume[row];
                for (f, ga) in forces.iter_mut().zip(&grads[row * nn..(row + 1) * nn]) {
                    *f -= pv * *ga;
                }
            }
        });
        let (offsets, incidence, element_force) = (&self.offsets, &self.incidence, &self.element_force);
        let (f_prev, mass) = (&self.f_prev, &self.mass);
        let sums: Vec<(f64, f64)> = self
            .f
            .par_iter_mut()
            .zip(self.v.par_iter_mut())
            .enumerate()
            .map(|(k, (f, v))| {
                let slots = &incidence[offsets[k] as usize..offsets[k + 1] as usize];
                *f = slots.iter().fold(DVec3::ZERO, |s, slot| s + element_force[*slot as usize]);
                let work = (f_prev[k] + *f).dot(*v) * half;
                *v += *f * (half / mass[k]);
                (work, 0.5 * mass[k] * v.length_squared())
            })
            .collect();
        self.work -= sums.iter().map(|s| s.0).sum::<f64>();
        self.kinetic = sums.iter().map(|s| s.1).sum();
    }
}

fn fe_case(kind: &str, cells: usize, threads: usize, steps: u64, pool: &rayon::ThreadPool) -> bool {
    let source = fe_source(cells, kind);
    let build_s = Instant::now();
    let mut sim = build_sim(&source, threads);
    let build_s = build_s.elapsed().as_secs_f64();
    let mut reference = FeReference::of(&sim);
    let (elements, nodes) = {
        let fe = &sim.world.resource::<FeBodies>().0[0];
        (fe.elements(), fe.nodes.len())
    };
    let qps = reference.volume.len();
    let (mut engine, mut plain) = (Vec::new(), Vec::new());
    for k in 0..WARMUP_STEPS + steps {
        let dt = sim.clock().dt;
        let e = seconds(|| sim.step());
        let r = seconds(|| pool.install(|| reference.step(dt)));
        if k >= WARMUP_STEPS {
            engine.push(e);
            plain.push(r);
        }
    }
    let points = sim.points();
    let displacement = max_norm(points.position.par_iter().zip(&points.reference).map(|(y, r)| *y - r.x));
    let rel_x = max_diff(&points.position, &reference.x) / displacement.max(f64::MIN_POSITIVE);
    let rel_v = max_diff(&points.velocity, &reference.v) / max_norm(points.velocity.par_iter().copied());
    let stress = sim.world.resource::<StressTable>();
    let fe_rows = sim.world.resource::<FeBodies>().0[0].rows.clone();
    let rel_p = stress.p[fe_rows]
        .iter()
        .zip(&reference.p)
        .map(|(a, b)| (*a - *b).to_cols_array().iter().map(|d| d.abs()).fold(0.0, f64::max))
        .fold(0.0, f64::max)
        / reference.p.iter().map(|p| p.to_cols_array().iter().map(|d| d.abs()).fold(0.0, f64::max)).fold(0.0, f64::max);
    let ok = rel_x < AGREEMENT && rel_v < AGREEMENT && rel_p < AGREEMENT;
    let (engine_s, plain_s): (f64, f64) = (engine.iter().sum(), plain.iter().sum());
    let n = steps as f64;
    println!("  {kind}: {elements} elements, {nodes} nodes, {qps} quadrature points; build {build_s:.2} s");
    println!("                 seconds  ms/step (median)  element-steps/s  quadrature-point-steps/s");
    for (name, secs, per_step) in [("engine", engine_s, &engine), ("reference", plain_s, &plain)] {
        println!(
            "    {name:<10} {secs:>8.3}  {:>16.3}  {:>15.3e}  {:>24.3e}",
            1e3 * median(per_step),
            elements as f64 * n / secs,
            qps as f64 * n / secs
        );
    }
    println!(
        "    engine / reference throughput: {:.2} (total), {:.2} (median step)",
        plain_s / engine_s,
        median(&plain) / median(&engine)
    );
    println!(
        "    agreement after {} steps: |dx|/max|u| = {rel_x:.2e}, |dv|/max|v| = {rel_v:.2e}, |dP|/max|P| = {rel_p:.2e}: {}",
        WARMUP_STEPS + steps,
        if ok { "AGREE" } else { "DISAGREE" }
    );
    let e = sim.energy();
    println!(
        "    energy: engine internal {:.6e} J vs reference {:.6e} J, kinetic {:.6e} vs {:.6e}; wave speed bound {:.1} m/s",
        e.internal, reference.work, e.kinetic, reference.kinetic, reference.max_speed
    );
    ok
}

pub fn elements_section(threads: usize, steps: u64, pool: &rayon::ThreadPool) -> bool {
    let cells = env_usize("PERIMPACT_BENCH_FE_CELLS").unwrap_or(16);
    println!("[4] finite elements");
    println!(
        "  steel cube of {cells}^3 mm cubes, 6 tets each, St. Venant-Kirchhoff, ringing at {AMPLITUDE} m/s; fixed step {FE_STEP:e} s; {threads} threads"
    );
    let mut ok = true;
    for kind in ["Tet10", "Tet4"] {
        ok &= fe_case(kind, cells, threads, steps, pool);
    }
    println!();
    ok
}
