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
        let options = perimpact::build::RunOptions { output_dir: None, threads };
        let mut sim = perimpact::build("taylor.ron", &scene, &registry, &options).unwrap();
        sim.run_steps(400);
        assert!(sim.world.resource::<perimpact::wall::Walls>().0[0].impulse > 0.0, "the bar should be on the wall");
        let points = sim.points();
        let mut bits: Vec<u64> =
            points.position.iter().chain(&points.velocity).flat_map(|v| v.to_array()).map(f64::to_bits).collect();
        let e = sim.energy();
        bits.extend([e.kinetic, e.internal, e.external_work, sim.clock().dt].map(f64::to_bits));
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
        let points = sim.points();
        let mut bits: Vec<u64> =
            points.position.iter().chain(&points.velocity).flat_map(|v| v.to_array()).map(f64::to_bits).collect();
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
