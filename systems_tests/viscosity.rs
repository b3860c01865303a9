//! Artificial viscosity: it dissipates what it should, books it, and leaves rigid motion alone.

use crate::common::{STEEL, box_scene, sim};
use glam::{DMat3, DVec3};
use perimpact::correspondence::StressTable;
use perimpact::points::Points;

const VISCOUS: &str = "initial_velocity: [LongitudinalMode(axis: X, amplitude: 30.0)], viscosity: Viscosity(newtonian: 2000.0, linear: 0.06, quadratic: 1.2),";

#[test]
fn viscosity_dissipates_and_its_dissipation_closes_the_energy_breakdown() {
    let mut sim = sim(&box_scene(STEEL, "steel", (16, 5, 5), VISCOUS, "Solver(end_time: 1.0)"));
    let e0 = sim.energy().kinetic;
    sim.run_steps(1500);
    sim.evaluate(); // sample the energy parts now
    let e = sim.energy();
    let parts = e.parts();
    let (elastic, viscous) = (parts["elastic"], parts["viscous"]);
    // The vibration loses a real share of its energy to viscosity...
    assert!(viscous > 0.05 * e0, "viscous dissipation {viscous:e} J of {e0:e} J");
    assert!(e.kinetic + elastic < 0.95 * e0);
    // ...and kinetic + stored elastic + dissipated is what it started with. The dissipation is
    // booked with the force work's own trapezoid, so what is left is Verlet's O(dt^2) error
    // (measured 1.2e-5, and 1.5e-6 between the internal energy and its parts).
    let balance = (e.kinetic + elastic + viscous - e0).abs() / e0;
    assert!(balance < 1e-4, "kinetic {:e} + elastic {elastic:e} + viscous {viscous:e} vs {e0:e}", e.kinetic);
    assert!(e.breakdown_error().unwrap() < 1e-4, "internal energy vs its parts: {:?}", e.breakdown_error());
}

#[test]
fn viscosity_gives_no_stress_in_a_rigid_spin() {
    let stress = |extra: &str| {
        let mut sim = sim(&box_scene(STEEL, "steel", (6, 6, 6), extra, "Solver(end_time: 1.0)"));
        let r = DMat3::from_axis_angle(DVec3::new(1.0, 1.0, 0.0).normalize(), 0.7);
        let w = DVec3::new(0.0, 500.0, 2000.0);
        let mut points = sim.world.resource_mut::<Points>();
        for i in 0..points.len() {
            let x = points.reference[i].x;
            points.position[i] = r * x;
            points.velocity[i] = w.cross(r * x);
        }
        drop(points);
        sim.evaluate();
        sim.world.resource::<StressTable>().p.clone()
    };
    let plain = stress("");
    let viscous = stress("viscosity: Viscosity(newtonian: 2000.0),");
    for (p, v) in plain.iter().zip(&viscous) {
        let d = (*v - *p).to_cols_array().iter().map(|x| x.abs()).fold(0.0, f64::max);
        // Spin rates of 2000 /s with eta = 2000 Pa s would give 8 MPa if the spin leaked into D.
        assert!(d < 1e-3, "viscous stress {d} Pa in a rigid spin");
    }
}
