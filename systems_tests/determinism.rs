//! Results do not depend on the thread count: every reduction combines fixed chunks in order.

use crate::common::{STEEL, box_scene, sim_with};
use perimpact::material::MaterialRegistry;

#[test]
fn one_and_two_threads_give_bitwise_identical_results() {
    let src = box_scene(
        STEEL,
        "steel",
        (20, 12, 10),
        "initial_velocity: [LongitudinalMode(axis: X, amplitude: 30.0), Rotation(center: (0.0, 0.0, 0.0), angular_velocity: (500.0, 0.0, 1000.0))],",
        "Solver(end_time: 1.0)",
    );
    let registry = MaterialRegistry::with_builtin();
    let run = |threads| {
        let mut sim = sim_with(&src, &registry, threads);
        assert_eq!(sim.threads(), threads);
        sim.run_steps(150);
        let points = sim.points();
        let state: Vec<u64> = points
            .position
            .iter()
            .chain(&points.velocity)
            .chain(&points.force)
            .flat_map(|v| v.to_array())
            .map(f64::to_bits)
            .collect();
        let e = sim.energy();
        (state, [e.kinetic, e.internal, sim.clock().dt, sim.clock().time].map(f64::to_bits))
    };
    let (one, e1) = run(1);
    let (two, e2) = run(2);
    assert_eq!(one.len(), two.len());
    let first_difference = one.iter().zip(&two).position(|(a, b)| a != b);
    assert_eq!(first_difference, None, "state differs between 1 and 2 threads");
    assert_eq!(e1, e2, "energies or time step differ between 1 and 2 threads");
}

/// Every stage a scene can have today -- J2 plasticity, viscosity, zero-energy control, the
/// wall (contact stage), guards, output cadence -- gives the same bits on 1 and 2 threads.
#[test]
fn every_stage_gives_bitwise_identical_results_on_one_and_two_threads() {
    let path = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/taylor_copper.ron"));
    let registry = MaterialRegistry::with_builtin();
    let sets = ["bodies.bar.spacing=0.00108".to_string()];
    let mut scene = perimpact::scene::load_scene(path, &sets, &registry).unwrap();
    let bar = &mut scene.bodies[0];
    bar.viscosity = Some(perimpact::scene::ViscositySpec { newtonian: 50.0, linear: 0.06, quadratic: 1.2 });
    bar.stabilisation = Some(perimpact::scene::StabilisationSpec::Silling { coefficient: 0.1 });
    let run = |threads| {
        let options = perimpact::build::RunOptions { output_dir: None, threads, share: None };
        let mut sim = perimpact::build("taylor.ron", &scene, &registry, &options).unwrap();
        sim.run_steps(400);
        assert!(sim.world.resource::<perimpact::wall::Walls>().0[0].impulse > 0.0, "the bar should be on the wall");
        let mut bits = motion_bits(&sim);
        let e = sim.energy();
        bits.extend([e.kinetic, e.internal, e.external_work, sim.clock().dt].map(f64::to_bits));
        bits
    };
    assert_eq!(run(1), run(2), "results differ between 1 and 2 threads");
}

/// Damage decided and applied across threads: critical-stretch breaking and Johnson-Cook
/// failure in a Taylor bar fast enough to break bonds give the same bits on 1 and 2 threads.
#[test]
fn damage_gives_bitwise_identical_results_on_one_and_two_threads() {
    let path = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/taylor_copper.ron"));
    let registry = MaterialRegistry::with_builtin();
    let sets = ["bodies.bar.spacing=0.00108".to_string()];
    let mut scene = perimpact::scene::load_scene(path, &sets, &registry).unwrap();
    scene.bodies[0].damage = crate::common::taylor_damage_laws(0.0);
    let run = |threads| {
        let options = perimpact::build::RunOptions { output_dir: None, threads, share: None };
        let mut sim = perimpact::build("taylor.ron", &scene, &registry, &options).unwrap();
        sim.run_steps(600);
        let failed = sim.world.resource::<perimpact::damage::ParticleFailure>().count();
        let fam = &sim.world.resource::<perimpact::correspondence::FamilyTable>().0;
        let broken = fam.weight.iter().filter(|w| **w == 0.0).count();
        assert!(failed > 0 && broken > 0, "the run must break bonds ({broken}) and fail particles ({failed})");
        let mut bits = motion_bits(&sim);
        bits.extend(fam.weight.iter().map(|w| w.to_bits() as u64));
        let e = sim.energy();
        bits.extend([e.kinetic, e.internal, e.external_work, sim.clock().dt].map(f64::to_bits));
        bits
    };
    assert_eq!(run(1), run(2), "results differ between 1 and 2 threads");
}

/// The bond models (PMB, LPS) beside a correspondence body, all moving and deforming: each
/// force kernel writes only its own rows and every energy is a chunked sum.
#[test]
fn bond_models_give_bitwise_identical_results_on_one_and_two_threads() {
    let body = |name: &str, material: &str, y: f64| {
        format!(
            r#"Body(name: "{name}", material: "{material}", shape: Box(min: (0.0, {y}, 0.0), max: (0.020, {}, 0.012)),
               spacing: 1e-3, horizon_factor: 3.015,
               initial_velocity: [LongitudinalMode(axis: X, amplitude: 30.0), Rotation(center: (0.0, {y}, 0.0), angular_velocity: (500.0, 0.0, 1000.0))])"#,
            y + 0.012
        )
    };
    let src = format!(
        r#"Scene(name: "bond", materials: {{ {STEEL}, "glass": PMB(density: 2500.0, youngs_modulus: 60e9), "alu": LPS(density: 2700.0, youngs_modulus: 70e9, poisson_ratio: 0.33) }},
           bodies: [{}, {}, {}], solver: Solver(end_time: 1.0), output: Output(vtu: false, history_interval: 1e-7))"#,
        body("glass", "glass", 0.0),
        body("steel", "steel", 0.05),
        body("alu", "alu", 0.1)
    );
    let registry = MaterialRegistry::with_builtin();
    let run = |threads| {
        let mut sim = sim_with(&src, &registry, threads);
        sim.run_steps(150);
        let mut bits = motion_bits(&sim);
        let e = sim.energy();
        bits.extend([e.kinetic, e.internal, e.parts()["elastic"], sim.clock().dt].map(f64::to_bits));
        bits
    };
    assert_eq!(run(1), run(2), "results differ between 1 and 2 threads");
}

/// Rigid spheres, one by decomposition and one by penalty, on a block of 1536 particles (two
/// chunks of the fixed reductions): the same bits on 1 and 2 threads.
#[test]
fn projectiles_give_bitwise_identical_results_on_one_and_two_threads() {
    let src = box_scene(STEEL, "steel", (16, 16, 6), "", "Solver(end_time: 1.0)").replace(
        "solver:",
        r#"projectiles: [
        RigidSphere(name: "dcr", center: (0.004, 0.0035, 0.00851), radius: 0.0025, velocity: (1.0, 0.0, -60.0),
            motion: Free(density: 7850.0), response: Decomposition(restitution: 0.5)),
        RigidSphere(name: "pen", center: (0.012, 0.0125, 0.00851), radius: 0.0025, velocity: (0.0, -1.0, -60.0),
            motion: Free(density: 7850.0), response: Penalty(stiffness: 2e8)),
    ],
    solver:"#,
    );
    let registry = MaterialRegistry::with_builtin();
    let run = |threads| {
        let mut sim = sim_with(&src, &registry, threads);
        sim.run_steps(150);
        let projectiles = &sim.world.resource::<perimpact::projectile::Projectiles>().0;
        assert!(projectiles.iter().all(|p| p.state.last_contact.is_some()), "both spheres should have hit");
        let mut bits = motion_bits(&sim);
        for p in projectiles {
            bits.extend(
                [p.state.center, p.state.velocity, p.state.force, p.state.impulse]
                    .iter()
                    .flat_map(|v| v.to_array())
                    .map(f64::to_bits),
            );
            bits.push(p.state.work.to_bits());
        }
        let e = sim.energy();
        bits.extend([e.kinetic, e.internal, e.external_work].map(f64::to_bits));
        bits
    };
    assert_eq!(run(1), run(2), "results differ between 1 and 2 threads");
}

/// Particle contact (Verlet list rebuilds, the gather penalty pass, its energy and its part of
/// the stable step) gives the same bits on 1 and 2 threads: two spinning cubes, 13^3 = 2197
/// particles each so the force pass spans several chunks, driven into each other.
#[test]
fn particle_contact_gives_bitwise_identical_results_on_one_and_two_threads() {
    let body = |name: &str, x0: f64, vx: f64, spin: f64| {
        format!(
            r#"Body(name: "{name}", material: "steel", shape: Box(min: ({x0}, 0, 0), max: ({}, 0.013, 0.013)), spacing: 0.001,
            horizon_factor: 3.015, initial_velocity: [Uniform(({vx}, 0, 0)), Rotation(center: ({}, 0.0065, 0.0065), angular_velocity: ({spin}, 0, 0))])"#,
            x0 + 0.013,
            x0 + 0.0065
        )
    };
    let src = format!(
        r#"Scene(name: "det_contact", materials: {{ {STEEL} }},
    bodies: [{}, {}],
    solver: Solver(end_time: 1.0), output: Output(vtu: false), contact: Contact(skin: 0.3))"#,
        body("a", 0.0, 250.0, 20000.0),
        body("b", 0.0135, -250.0, -15000.0)
    );
    let registry = MaterialRegistry::with_builtin();
    let run = |threads| {
        let mut sim = sim_with(&src, &registry, threads);
        sim.run_steps(60);
        let contact = sim.world.resource::<perimpact::contact::ParticleContact>();
        assert!(contact.active_pairs > 0 && contact.rebuilds > 2, "the cubes should be in contact");
        let points = sim.points();
        let mut bits: Vec<u64> = points
            .position
            .iter()
            .chain(&points.velocity)
            .chain(&points.force)
            .flat_map(|v| v.to_array())
            .map(f64::to_bits)
            .collect();
        let e = sim.energy();
        bits.extend([e.kinetic, e.internal, contact.energy, sim.clock().dt].map(f64::to_bits));
        bits
    };
    assert_eq!(run(1), run(2), "results differ between 1 and 2 threads");
}

/// Bits of every position and velocity, the state each determinism test compares first.
fn motion_bits(sim: &perimpact::Simulation) -> Vec<u64> {
    let points = sim.points();
    points.position.iter().chain(&points.velocity).flat_map(|v| v.to_array()).map(f64::to_bits).collect()
}
