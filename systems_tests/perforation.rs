//! Plate perforation (issue 5): a free rigid steel sphere against the shipped 6061-T6 plate
//! scene (thesis table 2.1 plasticity, Johnson-Cook damage with the thesis failure rule,
//! particle contact, decomposition contact response), at a CI resolution.

use perimpact::build::{RunOptions, build};
use perimpact::material::MaterialRegistry;
use perimpact::projectile::Projectiles;
use perimpact::scene::load_scene;
use std::path::Path;

/// Runs one impact until it is decided: the sphere has stopped (its velocity turned upwards)
/// or its top has passed the plate's back face (z = 0). Returns the residual speed (0 when
/// stopped) and the worst energy balance error.
pub fn impact(speed: f64, spacing: f64) -> (f64, f64) {
    let registry = MaterialRegistry::with_builtin();
    let path = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/plate_perforation.ron"));
    let sets = [
        format!("projectiles.ball.velocity=[0,0,-{speed}]"),
        format!("bodies.plate.spacing={spacing}"),
        "output.vtu=false".to_string(),
        "solver.end_time=400e-6".to_string(),
    ];
    let scene = load_scene(path, &sets, &registry).unwrap();
    let mut sim =
        build("plate.ron", &scene, &registry, &RunOptions { output_dir: None, threads: 2, share: None }).unwrap();
    let radius = scene.projectiles[0].radius;
    let mut worst: f64 = 0.0;
    loop {
        sim.step();
        if let Some(trip) = sim.guard_trip() {
            panic!("{speed} m/s: {trip:?}");
        }
        worst = worst.max(sim.energy().balance_error());
        let ball = &sim.world.resource::<Projectiles>().0[0].state;
        if ball.velocity.z >= 0.0 {
            return (0.0, worst);
        }
        if ball.center.z + radius < 0.0 {
            return (-ball.velocity.z, worst);
        }
        assert!(!sim.clock().finished, "{speed} m/s: undecided at the end time");
    }
}

/// Residual speed rises monotonically with impact speed over six speeds that bracket the
/// ballistic limit (the plate stops the slowest, the fastest go through; the limit now lies
/// between 140 and 180 m/s, docs/validation.md). The runs' worst energy balance errors are
/// printed, not asserted (all under 1.6e-3 since contact across just-broken bonds and the
/// refit of thinned families were fixed; 2.9e-2 at 60 m/s before); the 2 % hard-case bound is
/// checked at 2000 m/s in hard_cases.rs.
#[test]
fn residual_velocity_rises_with_impact_speed_and_brackets_the_ballistic_limit() {
    let speeds = [15.0, 30.0, 60.0, 100.0, 140.0, 180.0];
    let results: Vec<(f64, f64)> = speeds.iter().map(|v| impact(*v, 0.0005)).collect();
    for (v, (residual, balance)) in speeds.iter().zip(&results) {
        eprintln!("impact {v} m/s: residual {residual:.1} m/s, worst balance error {balance:.2e}");
    }
    for (pair, v) in results.windows(2).zip(&speeds) {
        assert!(pair[1].0 >= pair[0].0, "residual speed fell from {} after {v} m/s to {}", pair[0].0, pair[1].0);
    }
    assert!(results.iter().all(|(_, b)| b.is_finite()), "{results:?}");
    assert_eq!(results[0].0, 0.0, "the slowest sphere must be stopped: {results:?}");
    assert!(results.last().unwrap().0 > 0.0, "the fastest must perforate: {results:?}");
}
