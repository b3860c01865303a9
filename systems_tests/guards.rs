//! Guards stop a run that has gone wrong, say where and why, and keep what was written valid.

use perimpact::build::{RunOptions, build};
use perimpact::material::MaterialRegistry;
use perimpact::sim::RunError;

fn scene(velocity_mode: f64, limit: &str) -> String {
    format!(
        r#"Scene(
    name: "guarded",
    materials: {{ "rubber": NeoHookean(density: 1100.0, youngs_modulus: 5e6, poisson_ratio: 0.45) }},
    bodies: [Body(name: "slab", material: "rubber", shape: Box(min: (0, 0, 0), max: (0.012, 0.004, 0.004)), spacing: 0.001,
        initial_velocity: [LongitudinalMode(axis: X, amplitude: {velocity_mode})])],
    solver: Solver(end_time: 1e-3, time_step: 2e-6 {limit}),
    output: Output(history_interval: 4e-6, frame_interval: 2e-5),
)"#
    )
}

fn run(src: &str, out: &std::path::Path) -> Result<(), RunError> {
    let registry = MaterialRegistry::with_builtin();
    let scene = perimpact::scene::parse_scene("guarded.ron", src, &registry).unwrap();
    perimpact::scene::validate("guarded.ron", &scene, &registry).unwrap();
    let mut sim = build(
        "guarded.ron",
        &scene,
        &registry,
        &RunOptions { output_dir: Some(out.to_path_buf()), threads: 2, share: None },
    )
    .unwrap();
    sim.run(|_| {})
}

/// A slab whose ends rush together at 2 km/s inverts its particles within a few steps: the
/// Neo-Hookean ln J is NaN, and the run stops in the stress stage naming the particle.
#[test]
fn a_non_finite_stress_stops_the_run_naming_stage_particle_and_state() {
    let out = std::env::temp_dir().join(format!("perimpact-guard-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    std::fs::create_dir_all(&out).unwrap();
    let err = run(&scene(2000.0, ""), &out).expect_err("the run must stop");
    let RunError::Guard { trip, last_good } = &err else { panic!("expected a guard trip, got {err}") };
    assert_eq!(trip.stage, "stress", "{err}");
    let text = err.to_string();
    assert!(text.contains("of body 'slab'") && text.contains("F [") && text.contains("P ["), "{text}");
    assert!(trip.point.is_some() && trip.step > 0);
    let last = last_good.as_ref().expect("last good state written");
    assert!(std::fs::read_to_string(last).unwrap().ends_with("</VTKFile>\n"));
    // What was written before the trip is whole and finite; nothing claims completion.
    let history = std::fs::read_to_string(out.join("history.csv.partial")).unwrap();
    assert!(history.lines().count() >= 2);
    assert!(!history.contains("NaN") && !history.contains("inf"), "{history}");
    assert!(!out.join("summary.json").exists() && !out.join("history.csv").exists());
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn an_energy_balance_limit_stops_a_run_that_exceeds_it() {
    let out = std::env::temp_dir().join(format!("perimpact-energy-guard-{}", std::process::id()));
    std::fs::create_dir_all(&out).unwrap();
    // A gentle vibration keeps its balance error near 1e-6; a limit of 1e-12 must trip.
    let err = run(&scene(0.5, ", max_balance_error: 1e-12"), &out).expect_err("the limit must trip");
    let RunError::Guard { trip, .. } = &err else { panic!("expected a guard trip, got {err}") };
    assert_eq!(trip.stage, "energy");
    assert!(err.to_string().contains("exceeds the scene's limit"), "{err}");
    // The same run with a sensible limit finishes.
    run(&scene(0.5, ", max_balance_error: 0.01"), &out).expect("a run within its limit finishes");
    std::fs::remove_dir_all(&out).unwrap();
}

/// Energy the internal forces create balances (kinetic and internal energy both come from the
/// force work), so the balance limit cannot see it; the same limit bounds it as minus the
/// internal energy, which bodies that start unstressed cannot have. Booked here by hand: the
/// vibrating slab is given 2 J that its forces "gave out", with the balance left closed.
#[test]
fn an_energy_limit_stops_a_run_whose_internal_forces_create_energy() {
    let registry = MaterialRegistry::with_builtin();
    let src = scene(0.5, ", max_balance_error: 0.01");
    let scene = perimpact::scene::parse_scene("guarded.ron", &src, &registry).unwrap();
    let mut sim =
        build("guarded.ron", &scene, &registry, &RunOptions { output_dir: None, threads: 2, share: None }).unwrap();
    sim.run_steps(20);
    assert!(sim.guard_trip().is_none());
    let created = 2.0;
    {
        let mut ledger = sim.world.resource_mut::<perimpact::energy::EnergyLedger>();
        assert!(ledger.internal >= 0.0 && ledger.created_fraction() == 0.0, "{ledger:?}");
        ledger.internal -= created;
        ledger.initial_total -= created;
        assert!(ledger.balance_error() < 1e-3, "the balance must stay closed: {}", ledger.balance_error());
    }
    sim.run_steps(1);
    let trip = sim.guard_trip().expect("created energy must trip the limit");
    assert_eq!(trip.stage, "energy");
    assert!(trip.message.contains("created energy"), "{}", trip.message);
}
