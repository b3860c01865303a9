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

/// The same bar pulled by a velocity that follows a load curve (a ramp 0 -> 2 m/s over 20 us,
/// then held): the pulled particles move by the curve's integral (t^2 / 20 us in the ramp,
/// then 20 um + 2 m/s (t - 20 us)), to the midpoint rule's error at the one step that straddles
/// the ramp's end; and the energy balance closes with the kinetic energy the support gives
/// the ramped points booked as its work. Without a curve nothing of this runs.
#[test]
fn a_velocity_boundary_follows_its_load_curve_and_its_work_is_booked() {
    let src = r#"Scene(
    name: "ramp",
    materials: { "steel": LinearElastic(density: 7850.0, youngs_modulus: 200e9, poisson_ratio: 0.3) },
    bodies: [Body(name: "bar", material: "steel", shape: Box(min: (0, 0, 0), max: (0.03, 0.005, 0.005)), spacing: 0.001, horizon_factor: 3.015)],
    boundaries: [
        Fixed(body: "bar", region: Box(min: (-1, -1, -1), max: (0.0021, 1, 1))),
        Velocity(body: "bar", region: Box(min: (0.0279, -1, -1), max: (1, 1, 1)), velocity: (2.0, 0.0, 0.0),
            curve: [(0.0, 0.0), (20e-6, 1.0)]),
    ],
    solver: Solver(end_time: 1.0),
    output: Output(vtu: false),
)"#;
    let mut sim = sim(src);
    assert!(sim.plugin_names().contains(&"prescribed_motion"));
    let initial = sim.points().position.clone();
    let pulled: Vec<usize> = (0..initial.len()).filter(|&i| sim.points().reference[i].x.x > 0.0279).collect();
    assert!(pulled.iter().all(|&i| sim.points().velocity[i] == glam::DVec3::ZERO), "the ramp starts at rest");
    let mut worst: f64 = 0.0;
    for _ in 0..60 {
        sim.run_steps(10);
        let t = sim.clock().time;
        let expected = if t < 20e-6 { t * t / 20e-6 } else { 20e-6 + 2.0 * (t - 20e-6) };
        for &i in &pulled {
            let moved = sim.points().position[i] - initial[i];
            assert!(
                (moved.x - expected).abs() < 1e-4 * expected,
                "moved {} m, curve integral {expected} m at t = {t}",
                moved.x
            );
        }
        worst = worst.max(sim.energy().balance_error());
    }
    assert!(sim.clock().time > 40e-6, "the run must pass the end of the ramp");
    assert!(sim.energy().external_work > 0.0);
    assert!(worst < 1e-2, "energy balance error {worst:e}");
    // The plain boundary of the test above adds no such system.
    let plain = sim_without_curve();
    assert!(!plain.plugin_names().contains(&"prescribed_motion"));
}

fn sim_without_curve() -> perimpact::Simulation {
    sim(r#"Scene(
    name: "pull",
    materials: { "steel": LinearElastic(density: 7850.0, youngs_modulus: 200e9, poisson_ratio: 0.3) },
    bodies: [Body(name: "bar", material: "steel", shape: Box(min: (0, 0, 0), max: (0.01, 0.005, 0.005)), spacing: 0.001, horizon_factor: 3.015)],
    boundaries: [Velocity(body: "bar", region: Box(min: (0.0079, -1, -1), max: (1, 1, 1)), velocity: (2.0, 0.0, 0.0))],
    solver: Solver(end_time: 1.0),
    output: Output(vtu: false),
)"#)
}

/// The pulled steel bar of the first test, with reaction-force probes on both supports.
fn pulled_bar(pull: &str, end_time: f64) -> perimpact::Simulation {
    sim(&pulled_bar_scene(pull, end_time))
}

fn pulled_bar_scene(pull: &str, end_time: f64) -> String {
    format!(
        r#"Scene(
    name: "reaction",
    materials: {{ "steel": LinearElastic(density: 7850.0, youngs_modulus: 200e9, poisson_ratio: 0.3) }},
    bodies: [Body(name: "bar", material: "steel", shape: Box(min: (0, 0, 0), max: (0.03, 0.005, 0.005)), spacing: 0.001, horizon_factor: 3.015)],
    boundaries: [
        Fixed(body: "bar", region: Box(min: (-1, -1, -1), max: (0.0021, 1, 1))),
        Velocity(body: "bar", region: Box(min: (0.0279, -1, -1), max: (1, 1, 1)), {pull}),
    ],
    solver: Solver(end_time: {end_time:e}),
    // Probes at every step (the interval is shorter than any step).
    output: Output(vtu: false, history_interval: 1e-12),
    probes: [
        ReactionForce(name: "clamp_x", boundary: 0, axis: X),
        ReactionForce(name: "pull_x", boundary: 1, axis: X),
        ReactionForce(name: "pull", boundary: 1),
    ],
)"#
    )
}

fn reactions(sim: &perimpact::Simulation) -> Vec<glam::DVec3> {
    let (clock, points) = (sim.clock(), sim.points());
    let held = sim.world().resource::<perimpact::points::BoundaryRows>();
    held.0.iter().map(|h| h.reaction(points, clock.time, clock.dt)).collect()
}

fn momentum(sim: &perimpact::Simulation) -> glam::DVec3 {
    let p = sim.points();
    (0..p.len()).map(|i| p.velocity[i] * p.mass[i]).sum()
}

/// The supports' reactions are the only forces on the bar from outside (its bonds act in equal
/// and opposite pairs), so the velocity-Verlet step changes its momentum by exactly
/// dt/2 (R(n) + R(n+1)) summed over both supports: checked step by step to round-off, while a
/// wave from the pulled end reaches the clamp. The probes report the same numbers.
#[test]
fn the_reactions_of_the_supports_account_for_the_bars_momentum_step_by_step() {
    let mut sim = pulled_bar("velocity: (2.0, 0.0, 0.0)", 1.0);
    sim.run_steps(1);
    let mut before = (momentum(&sim), reactions(&sim).iter().sum::<glam::DVec3>());
    let mut largest = 0.0f64;
    for _ in 0..800 {
        // The clock holds the length of the step it is about to take.
        let dt = sim.clock().dt;
        sim.step();
        let (p, r) = (momentum(&sim), reactions(&sim).iter().sum::<glam::DVec3>());
        let impulse = (before.1 + r) * (0.5 * dt);
        let scale = 1e-12 * (p.length() + before.0.length() + impulse.length());
        assert!(((p - before.0) - impulse).length() <= scale, "{} vs {impulse}", p - before.0);
        largest = largest.max(r.length());
        before = (p, r);
    }
    // The wave has reached the clamp: it pulls back on the bar (against +x).
    let at = reactions(&sim);
    assert!(at[0].x < -0.01 * largest && largest > 0.0, "clamp {} of {largest}", at[0]);
    for (name, value) in [("clamp_x", at[0].x), ("pull_x", at[1].x), ("pull", at[1].length())] {
        assert_eq!(sim.probe(name), Some(value), "{name}");
    }
    // A boundary the scene does not have is refused at the probe's field.
    let registry = perimpact::material::MaterialRegistry::with_builtin();
    let wrong =
        pulled_bar_scene("velocity: (2.0, 0.0, 0.0)", 1.0).replace("boundary: 1, axis: X", "boundary: 2, axis: X");
    let error = crate::common::scene(&wrong, &registry).unwrap_err().to_string();
    assert!(
        error.contains("probe 'pull_x' (probes[1]), field 'boundary'") && error.contains("2 boundaries"),
        "{error}"
    );
}

/// A slow pull (the end's speed ramped over 25 wave transits, then held) is quasi-static: the
/// clamp holds what the pulled end applies (their sum is the bar's m a and its ringing: measured
/// 0.003 % of either, bound 0.5 %), and the load is E A d / L (measured 0.15 % under it, bound
/// 1 %), with A the 5 x 5 mm section, d the end's displacement and L = 27 mm between the
/// innermost held layers (particle centres at x = 1.5 and 28.5 mm).
#[test]
fn a_slowly_pulled_bar_takes_at_its_clamp_the_load_applied_at_its_end() {
    // Wave transit of the 30 mm bar: 30 mm / 5.8 km/s = 5.2 us; ramp to 0.5 m/s over 130 us.
    let end = 200e-6;
    let mut sim = pulled_bar("velocity: (0.5, 0.0, 0.0), curve: [(0.0, 0.0), (130e-6, 1.0)]", end);
    sim.run(|_| {}).unwrap();
    let (clamp, pulled) = (sim.probe("clamp_x").unwrap(), sim.probe("pull_x").unwrap());
    assert!(pulled > 0.0 && clamp < 0.0, "the end pulls, the clamp holds back: {pulled}, {clamp}");
    assert!((clamp + pulled).abs() < 0.005 * pulled, "clamp {clamp} N, pulled end {pulled} N");
    // Displacement of the end: 0.5 m/s x (130 us / 2 + 70 us) = 67.5 um.
    let d = 0.5 * (130e-6 / 2.0 + (end - 130e-6));
    let closed_form = 200e9 * 0.005 * 0.005 * d / 0.027;
    assert!((pulled - closed_form).abs() < 0.01 * closed_form, "pulled {pulled} N, E A d / L = {closed_form} N");
}
