//! Fixed and prescribed-velocity regions, and the external work they do.

use crate::common::sim;
use perimpact::material::{StVenantKirchhoff, stored_energy};

/// A bar held at x = 0 and pulled at x = L with 2 m/s: the held particles stay put, the pulled
/// ones move at exactly the prescribed speed, and the work the supports do equals the
/// kinetic plus stored elastic energy of the bar (energy balance with external work).
#[test]
fn fixed_and_velocity_regions_hold_and_their_work_balances_the_energy() {
    let src = r#"Scene(
    name: "pull",
    materials: { "steel": LinearElastic(density: 7850.0, youngs_modulus: 200e9, poisson_ratio: 0.3) },
    bodies: [Body(name: "bar", material: "steel", shape: Box(min: (0, 0, 0), max: (0.03, 0.005, 0.005)), spacing: 0.001, horizon_factor: 3.015)],
    boundaries: [
        Fixed(body: "bar", region: Box(min: (-1, -1, -1), max: (0.0021, 1, 1))),
        Velocity(body: "bar", region: Box(min: (0.0279, -1, -1), max: (1, 1, 1)), velocity: (2.0, 0.0, 0.0)),
    ],
    solver: Solver(end_time: 1.0),
    output: Output(vtu: false),
)"#;
    let mut sim = sim(src);
    let initial = sim.points().position.clone();
    sim.run_steps(600);
    let t = sim.clock().time;
    let points = sim.points();
    let (mut held, mut pulled) = (0, 0);
    for i in 0..points.len() {
        let x = points.reference[i].x.x;
        if x < 0.0021 {
            held += 1;
            assert_eq!(points.position[i], initial[i], "a fixed particle moved");
        } else if x > 0.0279 {
            pulled += 1;
            let moved = points.position[i] - initial[i];
            // Sum of v dt over steps of varying dt, on positions of about 0.03 m: round-off ~1e-15 m.
            assert!((moved.x - 2.0 * t).abs() < 1e-9 * (2.0 * t) && moved.y == 0.0 && moved.z == 0.0, "{moved}");
        }
    }
    assert_eq!((held, pulled), (2 * 25, 2 * 25));
    let e = sim.energy();
    let stored = stored_energy::<StVenantKirchhoff>(&sim.world).unwrap();
    assert!(e.external_work > 0.0);
    // Kinetic energy of the pulled ends is held constant by the support, so it is not work.
    let moving_ke: f64 = (0..points.len())
        .filter(|&i| points.reference[i].x.x > 0.0279)
        .map(|i| 0.5 * points.mass[i] * points.velocity[i].length_squared())
        .sum();
    let balance = (e.kinetic - moving_ke + stored - e.external_work).abs() / e.external_work;
    assert!(
        balance < 1e-2,
        "supports did {:.4e} J, bar holds {:.4e} J: error {balance:.2e}",
        e.external_work,
        e.kinetic - moving_ke + stored
    );
}
