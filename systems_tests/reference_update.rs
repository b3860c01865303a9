//! Particle bodies that take their configuration as their new reference once squashed
//! (`Body(reference_update: WhenSquashed(s))`, run::rereference).

use crate::common::{box_scene, scene, sim, sim_with};
use glam::{DMat3, DVec3};
use perimpact::correspondence::{CarriedDeformation, Deformation, StressTable};
use perimpact::material::MaterialRegistry;
use perimpact::reference_update::ReferenceUpdates;

const ELASTIC: &str = r#""steel": LinearElastic(density: 7850.0, youngs_modulus: 200e9, poisson_ratio: 0.3)"#;

fn updates(sim: &perimpact::Simulation) -> usize {
    sim.world.resource::<ReferenceUpdates>().bodies.iter().map(|b| b.updates).sum()
}

/// A block squashed homogeneously to 0.55 along x (and stretched to 1.35 across, so about as
/// much volume), at rest, updates its reference at its first step. Correspondence reproduces a
/// homogeneous F exactly on any family with a usable K, so every particle's F after the update
/// (the new family's fit times the F carried) must be the F it had, and its stress with it; the
/// forces of the rebuilt families, which pair each bond with its twin, must still sum to zero;
/// and the stable step, which followed the squashed lattice (0.55 of the undeformed one), must
/// be back near the undeformed body's.
#[test]
fn a_squashed_block_updates_its_reference_keeping_its_deformation_and_stress() {
    squashed_block("");
}

/// The same with zero-energy control, whose energy penalises each bond's departure from the
/// family's fit: through the update the deformation stays affine, so that energy must stay
/// nil (measured on the total F instead of the F since the new reference, it would be the
/// whole squash of every bond).
#[test]
fn a_squashed_block_under_zero_energy_control_keeps_no_control_energy_through_an_update() {
    let mut sim = squashed_block("stabilisation: Silling(coefficient: 0.1),");
    sim.evaluate();
    let parts = sim.energy().parts();
    let (control, elastic) = (parts["stabilisation"], parts["elastic"]);
    assert!(
        elastic > 0.0 && control.abs() <= 1e-9 * elastic,
        "control energy {control:e} J against {elastic:e} J elastic"
    );
}

/// Squashes a block at rest, updates its reference at its next step and checks what that
/// keeps; returns the simulation one step after the update.
fn squashed_block(extra: &str) -> perimpact::Simulation {
    let src = box_scene(
        ELASTIC,
        "steel",
        (8, 8, 8),
        &format!("reference_update: WhenSquashed(0.6), {extra}"),
        "Solver(end_time: 1e-3, safety_factor: 0.5)",
    );
    let mut sim = sim(&src);
    let undeformed_step = {
        sim.step();
        sim.clock().dt
    };
    assert_eq!(updates(&sim), 0, "an undeformed block has nothing to update");
    let squash = DMat3::from_diagonal(DVec3::new(0.55, 1.35, 1.35));
    {
        let mut points = sim.world.resource_mut::<perimpact::points::Points>();
        for i in 0..points.len() {
            points.position[i] = squash * points.reference[i].x;
            points.velocity[i] = DVec3::ZERO;
        }
    }
    sim.step();
    let squashed_step = sim.clock().dt;
    assert!(squashed_step < 0.6 * undeformed_step, "the squashed lattice sets the step: {squashed_step:e} s");
    assert_eq!(updates(&sim), 1, "a lattice squashed to 0.55 updates at 0.6");
    let (f_before, p_before): (Vec<DMat3>, Vec<DMat3>) =
        (sim.world.resource::<Deformation>().f.clone(), sim.world.resource::<StressTable>().p.clone());
    {
        let carried = sim.world.resource::<CarriedDeformation>();
        assert_eq!(carried.f0[..f_before.len()], f_before[..], "the update carries every particle's F");
    }
    // Held where the update found them (no velocity, no force to drift with), the particles'
    // next gradient is taken in the same configuration, now through the new families.
    {
        let mut points = sim.world.resource_mut::<perimpact::points::Points>();
        let points = &mut *points;
        for v in points.velocity.iter_mut().chain(points.force.iter_mut()).chain(points.force_prev.iter_mut()) {
            *v = DVec3::ZERO;
        }
    }
    sim.step();
    let (f, p) = (&sim.world.resource::<Deformation>().f, &sim.world.resource::<StressTable>().p);
    for i in 0..f.len() {
        let df = (f[i] - f_before[i]).abs().to_cols_array().into_iter().fold(0.0, f64::max);
        assert!(df < 1e-9, "row {i}: F moved by {df:e} through the update");
        let scale = p_before[i].abs().to_cols_array().into_iter().fold(0.0, f64::max);
        let dp = (p[i] - p_before[i]).abs().to_cols_array().into_iter().fold(0.0, f64::max);
        assert!(dp <= 1e-6 * scale, "row {i}: stress moved by {dp:e} of {scale:e}");
    }
    let points = sim.points();
    let total: DVec3 = points.force.iter().copied().sum();
    let magnitude: f64 = points.force.iter().map(|f| f.length()).sum();
    assert!(total.length() <= 1e-10 * magnitude, "forces sum to {total} of {magnitude:e}");
    let step = sim.clock().dt;
    assert!(step > 0.9 * undeformed_step, "step {step:e} s after the update against {undeformed_step:e} s undeformed");
    sim
}

/// The Taylor bar of thesis table 5.2 at the thesis' resolution (71 layers, delta = 4.0 dx),
/// updating its reference whenever a lattice squashes below 0.6: the energy balance and the
/// constitutive breakdown (internal energy against elastic plus plastic work) close to 1 %, in a
/// quarter of the total-Lagrangian run's 15,682 steps (docs/validation.md: its impact face sets
/// the step as it squashes), and the final length lands in the band of table 5.2 (21.05-21.66 mm,
/// the codes the thesis compares). The radius and the peak strain are not asserted: with updates
/// they move with the setting and the resolution (7.15-7.45 mm, 3.1-3.45 over s = 0.5-0.8 and 54
/// to 90 layers, docs/validation.md), so a band here would pass or fail by the resolution chosen.
#[test]
fn taylor_bar_with_reference_updates_keeps_its_energy_and_length_in_a_quarter_of_the_steps() {
    let mut sim = crate::common::shipped_sim(
        "taylor_copper.ron",
        &["output.vtu=false", "bodies.bar.reference_update=WhenSquashed(0.6)"],
    );
    sim.run(|_| {}).unwrap();
    assert!(sim.clock().finished);
    let length = 1e3 * sim.probe("length").unwrap();
    assert!((21.05..=21.66).contains(&length), "length {length} mm");
    let energy = sim.energy();
    assert!(energy.balance_error() < 0.01, "balance {:e}", energy.balance_error());
    let breakdown = energy.breakdown_error().unwrap();
    assert!(breakdown < 0.01, "internal energy against elastic + plastic work: {breakdown:e}");
    assert!(updates(&sim) > 0);
    assert!(sim.clock().step < 15_682 / 4, "{} steps", sim.clock().step);
}

/// A copper bar at 600 m/s (well past the 227 m/s of the table, its foot squashed flat)
/// updates its reference many times and stays finite and balanced, its stable step held near
/// the undeformed one where the total-Lagrangian bar's collapses with its lattice; a
/// checkpoint written after the updates resumes bitwise.
#[test]
fn a_fast_bar_updating_its_reference_stays_stable_and_resumes_bitwise() {
    let src = |update: &str| {
        format!(
            r#"Scene(
    name: "fast_bar",
    materials: {{ "copper": J2Plasticity(density: 8930.0, youngs_modulus: 117e9, poisson_ratio: 0.35,
        yield_stress: 400e6, hardening_modulus: 100e6) }},
    bodies: [Body(name: "bar", material: "copper", spacing: 0.0008, horizon_factor: 3.015,
        shape: Cylinder(base: (0.0, 0.0, 0.0), axis: (0.0, 0.0, 0.012), radius: 0.0032),
        initial_velocity: [Uniform((0.0, 0.0, -600.0))] {update})],
    walls: [Wall(name: "wall", point: (0.0, 0.0, 0.0), normal: (0.0, 0.0, 1.0), restitution: 0.0)],
    solver: Solver(end_time: 12e-6, safety_factor: 0.5),
    output: Output(vtu: false),
)"#
        )
    };
    let registry = MaterialRegistry::with_builtin();
    let updating = src(", reference_update: WhenSquashed(0.6)");
    let mut plain = sim(&src(""));
    let mut sim = sim_with(&updating, &registry, 2);
    sim.step();
    let first_step = sim.clock().dt;
    while sim.clock().time < 6e-6 {
        sim.step();
    }
    assert!(updates(&sim) >= 2, "{} updates by 6 us", updates(&sim));
    let scene = scene(&updating, &registry).unwrap();
    let at_checkpoint = updates(&sim);
    let resumed = crate::common::assert_resumes_bitwise(&mut sim, "test.ron", &scene, &registry, 150);
    assert!(updates(&resumed) > at_checkpoint && updates(&resumed) == updates(&sim), "the resumed run updates too");
    // The smallest step to the end (the last, cut to land on the end time, left out).
    let smallest_step = |s: &mut perimpact::Simulation| {
        let mut smallest = f64::INFINITY;
        while !s.clock().finished {
            let dt = s.clock().dt;
            s.step();
            if !s.clock().finished && dt > 0.0 {
                smallest = smallest.min(dt);
            }
        }
        smallest
    };
    let (updated_step, plain_step) = (smallest_step(&mut sim), smallest_step(&mut plain));
    for s in [&sim, &plain] {
        let p = s.points();
        assert!(p.position.iter().chain(&p.velocity).all(|v| v.is_finite()));
        assert!(s.energy().balance_error() < 0.02, "balance {:e}", s.energy().balance_error());
    }
    assert!(updated_step > 0.4 * first_step, "step {updated_step:e} s against {first_step:e} s at the start");
    assert!(plain_step < 0.5 * updated_step, "the plain bar's step {plain_step:e} s does not collapse");
}

/// A scene that does not ask for updates has no such plugin and no hook; a bad setting, an FE
/// body or a bond model is refused, naming the field.
#[test]
fn reference_updates_cost_nothing_unasked_and_bad_ones_are_refused_by_field() {
    let plain = sim(&box_scene(ELASTIC, "steel", (4, 4, 4), "", "Solver(end_time: 1e-6)"));
    assert!(!plain.plugin_names().contains(&"reference_update"));
    assert!(!plain.world.contains_resource::<ReferenceUpdates>());
    let registry = MaterialRegistry::with_builtin();
    let error = |materials: &str, material: &str, extra: &str| {
        scene(&box_scene(materials, material, (4, 4, 4), extra, "Solver(end_time: 1e-6)"), &registry)
            .expect_err("refused")
            .to_string()
    };
    let e = error(ELASTIC, "steel", "reference_update: WhenSquashed(1.2),");
    assert!(e.contains("field 'reference_update.WhenSquashed'") && e.contains("(0, 1)"), "{e}");
    let e = error(ELASTIC, "steel", "reference_update: WhenSquashed(0.5), elements: Tet4,");
    assert!(e.contains("field 'reference_update'") && e.contains("FE body"), "{e}");
    let pmb = r#""glass": PMB(density: 2440.0, youngs_modulus: 72e9)"#;
    let e = error(pmb, "glass", "reference_update: WhenSquashed(0.5),");
    assert!(e.contains("field 'reference_update'") && e.contains("bond model"), "{e}");
}

/// The long rod of thesis 3.2 (tungsten into the Deshpande-Evans alumina, 1000 m/s) at half the
/// scene's resolution, both bodies updating their reference: to 12 us (the rod a third into the
/// ceramic, mushroomed and comminuting it) every value stays finite, the energy balance stays
/// under 2 % at every step, the smallest step stays above a quarter of the first (without
/// updates the rod's squashed lattice takes it to 0.08 of the first at this resolution, and from
/// 48 ns to 1.1 ns at the scene's, docs/validation.md), and the
/// rod has given the ceramic momentum (its mean speed below 950 m/s).
#[test]
fn a_long_rod_updating_its_reference_runs_on_without_its_step_collapsing() {
    let registry = MaterialRegistry::with_builtin();
    let path = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/long_rod_ceramic.ron"));
    let sets: Vec<String> = [
        "bodies.ceramic.spacing=0.001",
        "bodies.rod.spacing=0.0005",
        "solver.end_time=12e-6",
        "bodies.rod.reference_update=WhenSquashed(0.6)",
        "bodies.ceramic.reference_update=WhenSquashed(0.6)",
        "output.vtu=false",
    ]
    .map(String::from)
    .to_vec();
    let scene = perimpact::scene::load_scene(path, &sets, &registry).unwrap();
    let options = perimpact::build::RunOptions { output_dir: None, threads: 2, share: None };
    let mut sim = perimpact::build::build("long_rod.ron", &scene, &registry, &options).unwrap();
    let first_step = sim.clock().dt;
    let (mut worst, mut smallest) = (0.0_f64, f64::INFINITY);
    while !sim.clock().finished {
        let dt = sim.clock().dt;
        sim.step();
        assert!(sim.guard_trip().is_none(), "{:?}", sim.guard_trip());
        worst = worst.max(sim.energy().balance_error());
        if !sim.clock().finished {
            smallest = smallest.min(dt);
        }
    }
    assert!(worst < 0.02, "energy balance error {worst}");
    assert!(smallest > 0.25 * first_step, "smallest step {smallest:e} s against {first_step:e} s at the start");
    assert!(updates(&sim) > 0);
    let rod = sim.world.resource::<perimpact::points::Bodies>().by_name("rod").unwrap().1.points.clone();
    let points = sim.points();
    assert!(points.position.iter().chain(&points.velocity).all(|v| v.is_finite()));
    let (momentum, mass) =
        rod.fold((0.0, 0.0), |(p, m), i| (p + points.mass[i] * points.velocity[i].z, m + points.mass[i]));
    assert!(momentum / mass > -950.0, "the rod's mean speed {} m/s", momentum / mass);
}
