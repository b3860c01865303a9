//! Conservation: linear and angular momentum of a free deforming body (the force is
//! antisymmetric bond by bond, physics.md 1; torque-free for a symmetric Cauchy stress,
//! thesis 4.2.3) and energy of an elastic vibration.

use crate::common::{STEEL, box_scene, sim};
use glam::DVec3;
use perimpact::material::{StVenantKirchhoff, stored_energy};
use perimpact::points::Points;

fn momenta(points: &Points) -> (DVec3, DVec3, f64) {
    let mut p = DVec3::ZERO;
    let mut l = DVec3::ZERO;
    let mut scale = 0.0;
    for i in 0..points.len() {
        let mv = points.velocity[i] * points.mass[i];
        p += mv;
        l += points.position[i].cross(mv);
        scale += mv.length();
    }
    (p, l, scale)
}

/// A free block, set deforming by a mode, a spin and a drift at once.
fn free_deforming_block() -> String {
    box_scene(
        STEEL,
        "steel",
        (12, 8, 6),
        "initial_velocity: [LongitudinalMode(axis: X, amplitude: 30.0), Rotation(center: (0.006, 0.004, 0.003), angular_velocity: (0.0, 0.0, 2000.0)), Uniform((5.0, -3.0, 1.0))],",
        "Solver(end_time: 1.0)",
    )
}

#[test]
fn linear_and_angular_momentum_are_conserved_in_a_free_deforming_body() {
    let mut sim = sim(&free_deforming_block());
    let (p0, l0, scale) = momenta(sim.points());
    let lever = 0.012;
    sim.run_steps(400);
    let (p, l, _) = momenta(sim.points());
    let dp = (p - p0).length() / scale;
    let dl = (l - l0).length() / (scale * lever);
    assert!(dp < 1e-10, "linear momentum drifted by {dp:e} (relative to sum m|v|)");
    assert!(dl < 1e-10, "angular momentum drifted by {dl:e} (relative to sum m|v| x body length)");
    // The body did deform: otherwise the test proves nothing.
    assert!(sim.energy().internal > 1e-3 * sim.energy().kinetic, "the block should store strain energy");
}

#[test]
fn elastic_vibration_energy_drift_stays_under_half_a_percent_over_2000_steps() {
    let src = box_scene(
        STEEL,
        "steel",
        (20, 5, 5),
        "initial_velocity: [LongitudinalMode(axis: X, amplitude: 20.0)],",
        "Solver(end_time: 1.0)",
    );
    let mut sim = sim(&src);
    let total = |sim: &perimpact::Simulation| {
        sim.energy().kinetic + stored_energy::<StVenantKirchhoff>(&sim.world).expect("SVK has a stored energy")
    };
    let e0 = total(&sim);
    let mut worst: f64 = 0.0;
    let mut max_strain_energy: f64 = 0.0;
    for _ in 0..200 {
        sim.run_steps(10);
        let e = total(&sim);
        worst = worst.max((e - e0).abs() / e0);
        max_strain_energy = max_strain_energy.max(e - sim.energy().kinetic);
    }
    assert_eq!(sim.clock().step, 2000);
    // Several periods of the mode (T = 2L/c = 7.9 us, dt ~ 85 ns): energy really moved.
    assert!(max_strain_energy > 0.3 * e0, "strain energy peaked at only {:.3} of the total", max_strain_energy / e0);
    assert!(worst < 5e-3, "total energy (kinetic + stored elastic) drifted by {:.3} %", 100.0 * worst);
    // The engine's own ledger (work of the internal forces) agrees with the stored energy.
    let stored = stored_energy::<StVenantKirchhoff>(&sim.world).unwrap();
    assert!(
        (sim.energy().internal - stored).abs() < 5e-3 * e0,
        "ledger internal {} vs stored {}",
        sim.energy().internal,
        stored
    );
    assert!(sim.energy().balance_error() < 5e-3);
}
