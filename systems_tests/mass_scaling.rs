//! Selective mass scaling (`solver.mass_scaling`): the step never falls below the minimum,
//! mass goes only where a point's own step asked for it, the energy it brings is booked, a
//! minimum the run never reaches changes nothing, and a resumed run stays bitwise identical.

use crate::common::{STEEL, box_scene, shipped_scene as load, shipped_sim as scene_sim, sim};
use perimpact::energy::EnergyLedger;
use perimpact::integrate::Clock;
use perimpact::mass_scaling::MassScaling;
use perimpact::material::MaterialRegistry;
use perimpact::runner::{resume, run_scene};
use perimpact::sim::Simulation;

/// What a run went through: the smallest step but the last (which only lands on the end
/// time), the worst balance error, the step count.
struct Trace {
    smallest_step: f64,
    worst_balance: f64,
    steps: u64,
}

fn run(sim: &mut Simulation) -> Trace {
    let mut trace = Trace { smallest_step: f64::INFINITY, worst_balance: 0.0, steps: 0 };
    sim.run(|world| {
        let clock = world.resource::<Clock>();
        // The step that lands on the end time is whatever remains.
        if clock.time + clock.dt < clock.end_time * (1.0 - 1e-12) {
            trace.smallest_step = trace.smallest_step.min(clock.dt);
        }
        trace.worst_balance = trace.worst_balance.max(world.resource::<EnergyLedger>().balance_error());
    })
    .unwrap_or_else(|e| panic!("{e}"));
    trace.steps = sim.clock().step;
    trace
}

fn scaling(sim: &Simulation) -> &MassScaling {
    sim.world.get_resource::<MassScaling>().expect("the mass-scaling plugin")
}

/// The Taylor bar at 30 layers squashes its impact face: the unscaled step falls from 63 ns to
/// under 30 ns by 40 us. Held at 40 ns, the run takes fewer steps, never a shorter one, and
/// adds mass only to squashed particles.
#[test]
fn taylor_bar_step_is_held_at_the_minimum_with_mass_on_the_squashed_particles_only() {
    let sets = ["bodies.bar.spacing=0.00108", "solver.end_time=40e-6", "output.vtu=false"];
    let mut plain = scene_sim("taylor_copper.ron", &sets);
    let unscaled = run(&mut plain);
    let minimum = 4e-8;
    assert!(unscaled.smallest_step < 0.75 * minimum, "the test needs a collapsing step: {:e}", unscaled.smallest_step);

    let mut sets = sets.to_vec();
    sets.push("solver.mass_scaling=(minimum_step: 4e-8)");
    let mut scaled = scene_sim("taylor_copper.ron", &sets);
    let held = run(&mut scaled);
    assert!(held.smallest_step >= minimum * (1.0 - 1e-12), "step {:e} under the minimum", held.smallest_step);
    assert!(held.steps < unscaled.steps, "{} steps against {}", held.steps, unscaled.steps);
    // Energy accounted for: the kinetic energy the added mass brought is in the external work.
    let s = scaling(&scaled);
    assert!(s.added_energy > 0.0);
    // The worst error of both runs is the same impact transient at step 25, before any mass is
    // added (1.1e-3); at the end both close to 3.4e-4.
    assert!(held.worst_balance <= unscaled.worst_balance, "balance error {:e}", held.worst_balance);
    let final_balance = scaled.energy().balance_error();
    assert!(final_balance < 5e-4, "final balance error {final_balance:e}");
    let without_booking = {
        let l = scaled.energy();
        (l.total() - (l.external_work - s.added_energy) - l.initial_total).abs() / l.total().abs()
    };
    assert!(without_booking > 2.0 * final_balance, "the booking must matter: {without_booking:e}");

    // Mass goes where the step asked for it: the impact face (z < 5 mm), not the bar's tail.
    let points = scaled.points();
    let total: f64 = s.initial_mass.iter().sum();
    let (mut added_near, mut added_far) = (0.0, 0.0);
    for i in 0..points.len() {
        let added = points.mass[i] - s.initial_mass[i];
        assert!(added >= 0.0 && (points.mass[i] / s.initial_mass[i] - s.point_ratio[i]).abs() < 1e-12);
        if points.reference[i].x.z < 0.005 { added_near += added } else { added_far += added }
    }
    assert!(added_near > 0.0 && added_far == 0.0, "added {added_near:e} kg near the wall, {added_far:e} kg away");
    assert!((s.total_added_mass() - added_near).abs() < 1e-12 * total);
    // The mass (7 % of the bar's here) sits where the material has stopped against the wall,
    // so the length barely moves: 24.0247 mm unscaled, 24.0246 mm scaled.
    let (a, b) = (plain.probe("length").unwrap(), scaled.probe("length").unwrap());
    assert!((a - b).abs() < 1e-3 * a, "length {a} unscaled, {b} scaled");
}

/// A minimum below every step the run takes is never reached: the run is bitwise the run
/// without mass scaling, and no mass is added.
#[test]
fn a_minimum_below_the_natural_step_changes_nothing() {
    let scene = |scaling: &str| {
        box_scene(
            STEEL,
            "steel",
            (20, 3, 3),
            "initial_velocity: [LongitudinalMode(axis: X, amplitude: 50.0)],",
            &format!("Solver(end_time: 2e-5, safety_factor: 0.5{scaling})"),
        )
    };
    let (mut plain, mut scaled) = (sim(&scene("")), sim(&scene(", mass_scaling: MassScaling(minimum_step: 1e-12)")));
    let (a, b) = (run(&mut plain), run(&mut scaled));
    assert_eq!(a.steps, b.steps);
    assert!(a.steps > 50);
    for (x, y) in plain.points().position.iter().zip(&scaled.points().position) {
        assert_eq!(x.to_array().map(f64::to_bits), y.to_array().map(f64::to_bits));
    }
    assert_eq!(scaling(&scaled).total_added_mass(), 0.0);
}

/// FE: a quadrature point asks for mass on its element's nodes, so the element's step (which
/// sees the smallest of its nodes' ratios) is held; nodes of untouched elements keep theirs.
#[test]
fn fe_elements_hold_the_minimum_through_their_nodes() {
    let sets = [
        "bodies.bar.elements=Tet4",
        "bodies.bar.spacing=0.0016",
        "solver.end_time=15e-6",
        "output.vtu=false",
        "solver.mass_scaling=(minimum_step: 4e-8)",
    ];
    let mut sim = scene_sim("taylor_copper_fe.ron", &sets);
    let trace = run(&mut sim);
    // Unscaled, this bar's step falls from 55 ns to 31 ns by 12 us (tet4, h = 1.6 mm).
    assert!(trace.smallest_step >= 4e-8 * (1.0 - 1e-12), "{:e}", trace.smallest_step);
    assert!(trace.worst_balance < 1e-3, "{:e}", trace.worst_balance);
    let s = scaling(&sim);
    let points = sim.points();
    let scaled: Vec<usize> = (0..points.len()).filter(|&i| s.point_ratio[i] > 1.0).collect();
    assert!(!scaled.is_empty() && scaled.len() < points.len() / 2, "{} of {} nodes scaled", scaled.len(), points.len());
    // The squashed foot is the third of the bar next to the wall; the rest keeps its mass.
    let far: Vec<f64> = scaled.iter().map(|&i| points.reference[i].x.z).filter(|z| *z >= 0.0324 / 3.0).collect();
    assert!(far.is_empty(), "mass went to nodes away from the impact face: {far:?}");
    // Every element's quadrature row sees the smallest ratio among its nodes.
    let fe = &sim.world.resource::<perimpact::fe::FeBodies>().0[0];
    for (e, nodes) in fe.connectivity.chunks(4).enumerate() {
        let smallest = nodes.iter().map(|n| s.point_ratio[*n as usize]).fold(f64::INFINITY, f64::min);
        assert_eq!(s.row_ratio[fe.rows.start + e], smallest, "element {e}");
    }
}

/// The masses are state: a run resumed from a checkpoint taken after mass was added ends
/// bitwise where the uninterrupted run ends.
#[test]
fn a_resumed_mass_scaled_run_is_bitwise_identical() {
    let registry = MaterialRegistry::with_builtin();
    let scene = load(
        "taylor_copper.ron",
        &[
            "bodies.bar.spacing=0.00108",
            "solver.end_time=30e-6",
            "output.frame_interval=10e-6",
            "solver.mass_scaling=(minimum_step: 5.5e-8)",
        ],
    );
    let base = std::env::temp_dir().join(format!("perimpact-mass-scaling-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let (plain, checked) = (base.join("plain"), base.join("checked"));
    let a = run_scene("taylor_copper.ron", &scene, &registry, &plain, 2, None, |_| {}).unwrap().summary;
    assert!(a.bodies[0].added_mass > 0.0);
    run_scene("taylor_copper.ron", &scene, &registry, &checked, 2, Some(200), |_| {}).unwrap();
    let saved: serde_json::Value = perimpact::runner::checkpoint_as_json(&checked, &registry).unwrap();
    let ratios = saved["state"]["mass_scaling"][0].as_array().unwrap();
    assert!(ratios.iter().any(|r| r.as_f64().unwrap() > 1.0), "the checkpoint must hold added mass");
    std::fs::rename(checked.join("history.csv"), checked.join("history.csv.partial")).unwrap();
    std::fs::remove_file(checked.join("summary.json")).unwrap();
    let c = resume(&checked, &registry, 2, None, |_| {}).unwrap().summary;
    assert_eq!(std::fs::read(checked.join("history.csv")).unwrap(), std::fs::read(plain.join("history.csv")).unwrap());
    assert_eq!(c.bodies[0].added_mass.to_bits(), a.bodies[0].added_mass.to_bits());
    std::fs::remove_dir_all(&base).unwrap();
}

/// A stabilised body's step is its speed times the control's factor sqrt(1 + C): the minimum
/// still holds.
#[test]
fn the_minimum_holds_for_a_stabilised_body() {
    let mut sim = scene_sim(
        "taylor_copper.ron",
        &[
            "bodies.bar.spacing=0.00108",
            "solver.end_time=40e-6",
            "output.vtu=false",
            "solver.mass_scaling=(minimum_step: 6e-8)",
            "bodies.bar.stabilisation=Silling(coefficient: 0.5)",
        ],
    );
    let trace = run(&mut sim);
    assert!(trace.smallest_step >= 6e-8 * (1.0 - 1e-12), "step {:e} under the minimum", trace.smallest_step);
    assert!(scaling(&sim).total_added_mass() > 0.0, "the test must add mass");
}
