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
