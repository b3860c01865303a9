//! Hard cases that must stay numerically stable (the user's second demand): each runs to its
//! end with no non-finite value (a guard would stop it), an energy balance error under 2 %,
//! and linear momentum conserved wherever no external force acts.

use crate::common::{STEEL, box_scene, sim};
use bevy_ecs::system::RunSystemOnce;
use glam::DVec3;
use perimpact::build::{RunOptions, build};
use perimpact::material::{MaterialRegistry, StVenantKirchhoff, stored_energy};
use perimpact::scene::load_scene;
use perimpact::sim::Simulation;
use std::path::Path;

fn momentum(sim: &Simulation) -> (DVec3, DVec3, f64) {
    let p = sim.points();
    let (mut lin, mut ang, mut scale) = (DVec3::ZERO, DVec3::ZERO, 0.0);
    for i in 0..p.len() {
        let mv = p.velocity[i] * p.mass[i];
        lin += mv;
        ang += p.position[i].cross(mv);
        scale += mv.length();
    }
    (lin, ang, scale)
}

/// Runs to the end, failing on any guard trip; returns the worst balance error seen.
fn run_to_end(sim: &mut Simulation) -> f64 {
    let mut worst: f64 = 0.0;
    sim.run(|world| worst = worst.max(world.resource::<perimpact::energy::EnergyLedger>().balance_error()))
        .unwrap_or_else(|e| panic!("{e}"));
    worst
}

fn taylor(sets: &[String]) -> Simulation {
    let registry = MaterialRegistry::with_builtin();
    let path = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/taylor_copper.ron"));
    let mut sets = sets.to_vec();
    sets.push("solver.max_balance_error=0.02".into());
    let scene = load_scene(path, &sets, &registry).unwrap();
    build("taylor_copper.ron", &scene, &registry, &RunOptions { output_dir: None, threads: 2, share: None }).unwrap()
}

/// The wall is the only external agent and pushes along z: momentum across it is conserved.
fn assert_tangential_momentum_kept(sim: &Simulation, p0: DVec3, scale: f64) {
    let (p, _, _) = momentum(sim);
    assert!(
        (p.x - p0.x).abs() < 1e-10 * scale && (p.y - p0.y).abs() < 1e-10 * scale,
        "tangential momentum {p} from {p0}"
    );
}

#[test]
fn taylor_impact_at_227_400_and_600_m_per_s() {
    for speed in [227.0, 400.0, 600.0] {
        let mut sim = taylor(&[
            "bodies.bar.spacing=0.00108".into(), // 30 layers
            format!("bodies.bar.initial_velocity.0.Uniform=(0.0, 0.0, -{speed})"),
        ]);
        let (p0, _, scale) = momentum(&sim);
        let worst = run_to_end(&mut sim);
        assert!(worst < 0.02, "{speed} m/s: energy balance error {worst:e}");
        assert_tangential_momentum_kept(&sim, p0, scale);
        // The faster the impact, the shorter the bar ends up.
        assert!(sim.probe("length").unwrap() < 0.0324, "{speed} m/s");
    }
}

/// The fastest Taylor bar again with selective mass scaling holding the step at 40 % of its
/// start: the squashed face gains mass every step and the run must still close its energy
/// (the added kinetic energy is booked) with nothing non-finite.
#[test]
fn taylor_impact_at_600_m_per_s_with_mass_scaling() {
    let mut sim = taylor(&[
        "bodies.bar.spacing=0.00108".into(),
        "bodies.bar.initial_velocity.0.Uniform=(0.0, 0.0, -600.0)".into(),
        "solver.mass_scaling=(minimum_step: 2.5e-8)".into(),
    ]);
    let worst = run_to_end(&mut sim);
    assert!(worst < 0.02, "energy balance error {worst:e}");
    let scaling = sim.world.resource::<perimpact::mass_scaling::MassScaling>();
    let added = scaling.total_added_mass();
    assert!(added > 0.0 && scaling.added_energy > 0.0, "the test must add mass");
    // Mass added at constant velocity brings its momentum: across the wall it can be no more
    // than the added mass times the fastest speed in the bar (the impact speed).
    let (p, _, _) = momentum(&sim);
    let tangential = (p.x * p.x + p.y * p.y).sqrt();
    assert!(tangential <= added * 600.0, "tangential momentum {tangential:e} from {added:e} kg added");
    assert!(sim.probe("length").unwrap() < 0.0324);
}

#[test]
fn taylor_bar_with_four_particles_across_its_diameter() {
    let mut sim = taylor(&["bodies.bar.spacing=0.0016".into()]);
    let (p0, _, scale) = momentum(&sim);
    let across = {
        let p = sim.points();
        let layer: Vec<_> = (0..p.len()).filter(|&i| (p.reference[i].x.z - p.reference[0].x.z).abs() < 1e-9).collect();
        layer.iter().map(|&i| p.reference[i].x.x).fold(f64::NEG_INFINITY, f64::max)
            - layer.iter().map(|&i| p.reference[i].x.x).fold(f64::INFINITY, f64::min)
    };
    assert!((across / 0.0016 - 3.0).abs() < 1e-9, "four particles span three spacings");
    let worst = run_to_end(&mut sim);
    assert!(worst < 0.02, "energy balance error {worst:e}");
    assert_tangential_momentum_kept(&sim, p0, scale);
}

/// A rubber cube spinning at 5000 rad/s for two turns: rotation must not make stress (the
/// only stress is the centrifugal one, of order rho omega^2 r^2 = 1 kPa here), and linear and
/// angular momentum stay put.
#[test]
fn fast_spinning_body_stays_unstressed_and_conserves_momentum() {
    let omega = 5000.0;
    let src = box_scene(
        r#""rubber": NeoHookean(density: 1100.0, youngs_modulus: 5e6, poisson_ratio: 0.45)"#,
        "rubber",
        (6, 6, 6),
        &format!("initial_velocity: [Rotation(center: (0.003, 0.003, 0.003), angular_velocity: (0.0, 0.0, {omega}))],"),
        "Solver(end_time: 2.52e-3, max_balance_error: 0.02)",
    )
    .replace("probes: []", "");
    let src = src.replace(
        "output: Output(vtu: false),",
        r#"output: Output(vtu: false), probes: [FieldMax(name: "max_von_mises", body: "block", field: "von_mises")],"#,
    );
    let mut sim = sim(&src);
    let (p0, l0, scale) = momentum(&sim);
    let worst = run_to_end(&mut sim);
    let (p, l, _) = momentum(&sim);
    assert!(worst < 0.02, "energy balance error {worst:e}");
    assert!((p - p0).length() < 1e-10 * scale, "linear momentum {p} from {p0}");
    assert!((l - l0).length() < 1e-9 * l0.length(), "angular momentum {l} from {l0}");
    let centrifugal = 1100.0 * omega * omega * (0.003f64 * 2f64.sqrt()).powi(2);
    let vm = sim.probe("max_von_mises").unwrap();
    assert!(vm < 10.0 * centrifugal, "von Mises {vm} Pa in a spinning body (centrifugal scale {centrifugal} Pa)");
}

/// A bar 20 spacings long: its first mode has omega dt = 0.13 at the full stable step, so
/// Verlet's own energy wobble on it ((omega dt)^2 / 8) is 0.2 %, and anything more is drift
/// or instability.
fn vibrating_bar(safety: f64) -> (Simulation, f64) {
    let src = box_scene(
        STEEL,
        "steel",
        (20, 3, 3),
        "initial_velocity: [LongitudinalMode(axis: X, amplitude: 10.0)],",
        &format!("Solver(end_time: 1.0, safety_factor: {safety})"),
    );
    let sim = sim(&src);
    let e0 = sim.energy().kinetic;
    (sim, e0)
}

fn total_energy(sim: &Simulation) -> f64 {
    sim.energy().kinetic + stored_energy::<StVenantKirchhoff>(&sim.world).unwrap()
}

#[test]
fn fifty_thousand_steps_of_elastic_vibration_drift_under_one_percent() {
    let (mut sim, e0) = vibrating_bar(0.5);
    let (p0, l0, scale) = momentum(&sim);
    let mut worst: f64 = 0.0;
    for _ in 0..500 {
        sim.run_steps(100);
        worst = worst.max((total_energy(&sim) - e0).abs() / e0);
    }
    assert_eq!(sim.clock().step, 50_000);
    let (p, l, _) = momentum(&sim);
    assert!((p - p0).length() < 1e-10 * scale, "linear momentum {p} from {p0}");
    assert!((l - l0).length() < 1e-10 * scale * 0.02, "angular momentum {l} from {l0}");
    assert!(worst < 0.01, "energy drifted by {:.3} % over 50,000 steps", 100.0 * worst);
}

/// At 0.99 of the stable step nothing grows: the energy error over the second half of the run
/// is no larger than over the first (an unstable mode would grow exponentially).
#[test]
fn a_step_at_0_99_of_the_stable_one_stays_stable() {
    let (mut sim, e0) = vibrating_bar(0.99);
    let (p0, _, scale) = momentum(&sim);
    let mut worst = [0.0f64; 2];
    for block in 0..100 {
        sim.run_steps(100);
        worst[block / 50] = worst[block / 50].max((total_energy(&sim) - e0).abs() / e0);
    }
    assert!(worst[1] < 0.02, "energy error {:.3} % at 0.99 of the stable step", 100.0 * worst[1]);
    assert!(worst[1] < 1.5 * worst[0] + 1e-4, "energy error grew from {:e} to {:e}", worst[0], worst[1]);
    assert!((momentum(&sim).0 - p0).length() < 1e-10 * scale, "linear momentum drifted");
}

#[test]
fn a_checkerboard_excited_stabilised_block_stays_bounded() {
    let src = box_scene(
        STEEL,
        "steel",
        (10, 10, 10),
        "initial_velocity: [LongitudinalMode(axis: X, amplitude: 5.0)], stabilisation: Silling(coefficient: 0.5),",
        "Solver(end_time: 1.0, max_balance_error: 0.02)",
    );
    let mut sim = sim(&src);
    {
        let mut points = sim.world.resource_mut::<perimpact::points::Points>();
        for i in 0..points.len() {
            let n = (points.reference[i].x / 1e-3 - DVec3::splat(0.5)).round();
            let sign = if (n.x + n.y + n.z) as i64 % 2 == 0 { 1.0 } else { -1.0 };
            points.velocity[i] += DVec3::new(0.0, 0.0, 2.0 * sign);
        }
    }
    let (p0, _, scale) = momentum(&sim);
    sim.rebase_energy();
    let mut worst: f64 = 0.0;
    for _ in 0..20 {
        sim.run_steps(100);
        assert!(sim.guard_trip().is_none(), "{:?}", sim.guard_trip());
        worst = worst.max(sim.energy().balance_error());
    }
    let (p, _, _) = momentum(&sim);
    assert!(worst < 0.02, "energy balance error {worst:e}");
    assert!((p - p0).length() < 1e-10 * scale);
}

#[test]
fn coincident_particles_in_the_input_are_a_clear_error() {
    let registry = MaterialRegistry::with_builtin();
    let src = format!(
        r#"Scene(
    name: "overlap",
    materials: {{ {STEEL} }},
    bodies: [
        Body(name: "plate", material: "steel", shape: Box(min: (0, 0, 0), max: (0.01, 0.01, 0.003)), spacing: 0.001),
        Body(name: "rod", material: "steel", shape: Box(min: (0.003, 0.003, 0.0), max: (0.006, 0.006, 0.02)), spacing: 0.001),
    ],
    solver: Solver(end_time: 1e-6),
)"#
    );
    let scene = crate::common::scene(&src, &registry).unwrap();
    let e = build("overlap.ron", &scene, &registry, &RunOptions::default())
        .err()
        .expect("overlapping bodies must be rejected");
    let text = e.to_string();
    assert!(text.contains("bodies 'plate' and 'rod'") && text.contains("overlap"), "{text}");
}

/// A 6061-T6 plate (thesis table 2.1 with Johnson-Cook damage and the failure rule) with
/// particle contact, and a free rigid steel sphere.
fn sphere_on_plate(speed: f64, extra_plate: &str) -> String {
    format!(
        r#"Scene(
    name: "hard_plate",
    materials: {{ "al": ModifiedJohnsonCook(density: 2700.0, youngs_modulus: 72e9, poisson_ratio: 0.343,
        sigma_0: 250e6, b: 365e6, c: 0.002, n: 0.04, reference_strain_rate: 1.0) }},
    bodies: [Body(name: "plate", material: "al", shape: Box(min: (-0.005, -0.005, 0.0), max: (0.005, 0.005, 0.0016)),
        spacing: 0.0004, horizon_factor: 3.015,
        damage: [JohnsonCook(d1: -0.77, d2: 1.45, d3: -0.47, d4: 0.0, d5: 1.6)] {extra_plate})],
    boundaries: [Fixed(body: "plate", region: Difference(base: Box(min: (-0.006, -0.006, -0.001), max: (0.006, 0.006, 0.003)),
        subtract: [Cylinder(base: (0.0, 0.0, -0.001), axis: (0.0, 0.0, 0.004), radius: 0.0042)]))],
    projectiles: [RigidSphere(name: "ball", center: (0.0, 0.0, 0.0033), radius: 0.0015, velocity: (0.0, 0.0, -{speed}),
        motion: Free(density: 7850.0), response: Decomposition(restitution: 0.0))],
    contact: Contact(),
    solver: Solver(end_time: 8e-6, max_balance_error: 0.02),
    output: Output(vtu: false),
)"#
    )
}

/// A sphere at 2000 m/s through a plate: fracture, failed particles flying off, contact among
/// them, the sphere's work on the target -- all finite, and the energy balance (damage and
/// contact included) under 2 % at every step; the sphere comes out slower, and the plate's
/// momentum gain is what the sphere lost (the clamped rim takes some: the supports' impulse
/// is bounded by the sphere's total change).
#[test]
fn sphere_at_2000_m_per_s_through_a_plate() {
    let mut sim = sim(&sphere_on_plate(2000.0, ""));
    let worst = run_to_end(&mut sim);
    assert!(worst < 0.02, "energy balance error {worst:e}");
    let failed = sim.world.resource::<perimpact::damage::ParticleFailure>().count();
    assert!(failed > 20, "a 2 km/s sphere must punch particles out of the plate ({failed} failed)");
    let ball = &sim.world.resource::<perimpact::projectile::Projectiles>().0[0].state;
    assert!(ball.center.z < -0.0015, "the sphere must be through the plate (z = {})", ball.center.z);
    assert!(ball.velocity.z < 0.0 && ball.velocity.z > -2000.0, "residual {} m/s", ball.velocity.z);
    assert!(sim.points().position.iter().chain(&sim.points().velocity).all(|v| v.is_finite()));
}

/// The sandwich panel of thesis 5.2 at 1500 m/s, the issue's hard case (the study of
/// docs/studies/sandwich at one cell, 20 mm of the extrusion, spacing 0.75 mm): the elastic tet10
/// steel sphere (12.84 mm, thesis 5.2) goes through both faces and the webs, with fracture,
/// failed particles and node-particle contact; every value stays finite, the energy balance
/// stays under the issue's 2 % at every step, and the sphere comes out below the back face
/// slower than it went in.
#[test]
fn a_sandwich_panel_struck_at_1500_m_per_s_stays_finite_and_balanced() {
    let mut sim = sim(r#"Scene(
    name: "panel_1500",
    materials: {
        "al6061": ModifiedJohnsonCook(density: 2700.0, youngs_modulus: 72e9, poisson_ratio: 0.343,
            sigma_0: 250e6, b: 365e6, c: 0.002, n: 0.04, reference_strain_rate: 1.0),
        "steel": LinearElastic(density: 7800.0, youngs_modulus: 200e9, poisson_ratio: 0.25),
    },
    bodies: [
        Body(name: "panel", material: "al6061",
            shape: CorrugatedPanel(origin: (-0.01, -0.02, 0.0), length: 0.02, cells: 1, cell_pitch: 0.04,
                core_height: 0.02, face_thickness: 0.0015, web_thickness: 0.0015, web_angle: 45.0),
            spacing: 0.00075, horizon_factor: 3.015,
            damage: [JohnsonCook(d1: -0.77, d2: 1.45, d3: -0.47, d4: 0.0, d5: 1.6)]),
        Body(name: "ball", material: "steel", shape: Sphere(center: (0.0, 0.0, 0.0307), radius: 0.00642),
            spacing: 0.0016, elements: Tet10, initial_velocity: [Uniform((0.0, 0.0, -1500.0))]),
    ],
    boundaries: [
        Fixed(body: "panel", region: Box(min: (-0.011, -0.021, -0.001), max: (0.011, -0.0185, 0.024))),
        Fixed(body: "panel", region: Box(min: (-0.011, 0.0185, -0.001), max: (0.011, 0.021, 0.024))),
    ],
    contact: Contact(),
    solver: Solver(end_time: 30e-6, max_balance_error: 0.02),
    output: Output(vtu: false),
    probes: [
        MeanVelocity(name: "ball_vz", body: "ball", axis: Z),
        PointPosition(name: "nose_z", body: "ball", at: (0.0, 0.0, 0.02428), axis: Z),
    ],
)"#);
    let worst = run_to_end(&mut sim);
    assert!(worst < 0.02, "energy balance error {worst:e}");
    assert!(sim.points().position.iter().chain(&sim.points().velocity).all(|v| v.is_finite()));
    let failed = sim.world.resource::<perimpact::damage::ParticleFailure>().count();
    assert!(failed > 100, "the sphere must punch through both faces ({failed} particles failed)");
    let (vz, nose) = (sim.probe("ball_vz").unwrap(), sim.probe("nose_z").unwrap());
    // 30 us at up to 1500 m/s carries the nose 45 mm from its start 24.3 mm up.
    assert!(nose < -0.005, "the sphere must be through the back face (nose at z = {nose})");
    assert!(vz < 0.0 && vz > -1500.0, "residual {vz} m/s");
}

/// A fully fragmented target: a copper block whose every bond breaks at the first stretch
/// (critical stretch 1e-6) is struck, once by an intact steel impactor body at 300 m/s and once
/// by a free rigid sphere (decomposition response); every target particle fails, and the loose
/// particles keep moving and colliding through contact alone (the contact energy is non-zero
/// during the run), with no non-finite value and the energy balance under 2 % at every step.
/// This failed (3.7 % at the default step, 2.4 % at half of it; the sphere and wall versions
/// blew up) until the stable step took the stiffening of damage-thinned families into account
/// (`damage::FamilyStiffening`): a particle left with a few bonds vibrates 1/sqrt(share left)
/// faster than a whole one. Left to its critical stretch the block no longer fails whole (the
/// bonds that stay in compression survive: 240 of 1,000 particles fail by the body), since
/// neither refitted families' jumps of F nor contact springs across just-broken bonds throw
/// particles about any more; so each impact is run twice, once on that block and once on a
/// block failed whole before the impact (every bond cut at the start).
#[test]
fn a_fully_fragmented_target_keeps_moving_and_colliding() {
    let by_body = r#"Scene(
    name: "fragments",
    materials: {
        "copper": J2Plasticity(density: 8930.0, youngs_modulus: 117e9, poisson_ratio: 0.35, yield_stress: 400e6, hardening_modulus: 100e6),
        "steel": LinearElastic(density: 7850.0, youngs_modulus: 200e9, poisson_ratio: 0.3),
    },
    bodies: [
        Body(name: "block", material: "copper", shape: Box(min: (-0.002, -0.002, 0.0), max: (0.002, 0.002, 0.004)),
            spacing: 0.0004, horizon_factor: 3.015, damage: [CriticalStretch(critical_stretch: 1e-6)]),
        Body(name: "impactor", material: "steel", shape: Box(min: (-0.0012, -0.0012, 0.0042), max: (0.0012, 0.0012, 0.0066)),
            spacing: 0.0004, horizon_factor: 3.015, initial_velocity: [Uniform((0.0, 0.0, -300.0))]),
    ],
    contact: Contact(),
    solver: Solver(end_time: 12e-6, max_balance_error: 0.02),
    output: Output(vtu: false, history_interval: 0.1e-6),
)"#;
    let by_sphere = r#"Scene(
    name: "fragments",
    materials: { "copper": J2Plasticity(density: 8930.0, youngs_modulus: 117e9, poisson_ratio: 0.35, yield_stress: 400e6, hardening_modulus: 100e6) },
    bodies: [Body(name: "block", material: "copper", shape: Box(min: (-0.002, -0.002, 0.0), max: (0.002, 0.002, 0.004)),
        spacing: 0.0004, horizon_factor: 3.015, damage: [CriticalStretch(critical_stretch: 1e-6)])],
    projectiles: [RigidSphere(name: "ball", center: (0.0, 0.0, 0.0057), radius: 0.0015, velocity: (0.0, 0.0, -300.0),
        motion: Free(density: 7850.0), response: Decomposition(restitution: 0.0))],
    contact: Contact(),
    solver: Solver(end_time: 12e-6, max_balance_error: 0.02),
    output: Output(vtu: false, history_interval: 0.1e-6),
)"#;
    for src in [by_body, by_sphere] {
        fragment(src, true);
        fragment(src, false);
    }
}

fn fragment(src: &str, fully: bool) {
    let mut sim = sim(src);
    let n = sim.world.resource::<perimpact::points::Bodies>().0[0].points.len();
    if fully {
        sim.world.resource_mut::<perimpact::damage::PendingDamage>().failing.extend(0..n as u32);
        sim.world.run_system_once(perimpact::damage::apply_failures).unwrap();
    }
    let mut worst: f64 = 0.0;
    let mut contact_seen: f64 = 0.0;
    sim.run(|world| {
        let ledger = world.resource::<perimpact::energy::EnergyLedger>();
        worst = worst.max(ledger.balance_error());
        contact_seen = contact_seen.max(ledger.parts().get("contact").copied().unwrap_or(0.0));
    })
    .unwrap_or_else(|e| panic!("{e}"));
    assert!(worst < 0.02, "energy balance error {worst:e}");
    let failure = sim.world.resource::<perimpact::damage::ParticleFailure>();
    let fam = &sim.world.resource::<perimpact::correspondence::FamilyTable>().0;
    if fully {
        assert_eq!(failure.count(), n, "every target particle should have failed");
        assert!(fam.weight[..fam.offsets[n] as usize].iter().all(|w| *w == 0.0), "a target bond survived");
    } else {
        assert!(failure.count() > n / 10, "only {} of {n} target particles failed", failure.count());
    }
    assert!(contact_seen > 0.0, "loose particles must collide through contact");
    let moving = sim.points().velocity[..n].iter().filter(|v| v.length() > 1.0).count();
    assert!(moving > n / 10, "the fragments must move ({moving} of {n} faster than 1 m/s)");
    // No two loose particles end on top of each other: contact kept them apart.
    let p = &sim.points().position[..n];
    let (_, _, closest) = perimpact::family::closest_pair(&p[..n / 2], &p[n / 2..]).unwrap();
    assert!(closest > 0.2 * 0.0004, "two fragments at {closest:e} m: contact let them overlap");
}
