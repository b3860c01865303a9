//! The schedule holds only what the scene needs (the user's third demand).

use crate::common::{STEEL, box_scene, scene};
use bevy_ecs::prelude::*;
use perimpact::material::MaterialRegistry;
use perimpact::stage::{EnginePlugin, SimBuilder, Stage};

fn elastic_scene() -> String {
    box_scene(STEEL, "steel", (6, 6, 6), "", "Solver(end_time: 1e-6)")
}

#[test]
fn a_scene_without_contact_or_damage_has_no_contact_or_damage_system() {
    let registry = MaterialRegistry::with_builtin();
    let sim = crate::common::sim_with(&elastic_scene(), &registry, 1);
    let names = sim.system_names();
    for expected in ["predict", "gradient", "stress_update", "internal_force", "correct", "finalise"] {
        assert!(names.iter().any(|n| n.contains(expected)), "missing system {expected} in {names:?}");
    }
    // The stages run in the card's order: prepare, gradient, stress, force, ..., integration.
    let position = |name: &str| names.iter().position(|n| n.contains(name)).unwrap();
    let order = ["predict", "gradient", "stress_update", "internal_force", "correct", "finalise"].map(position);
    assert!(order.windows(2).all(|w| w[0] < w[1]), "stages out of order: {names:?}");
    for forbidden in ["contact", "damage", "bond_break"] {
        assert!(
            !names.iter().any(|n| n.to_lowercase().contains(forbidden)),
            "an elastic scene runs a {forbidden} system: {names:?}"
        );
    }
}

fn toy_damage_system() {}

struct ToyDamagePlugin;

impl EnginePlugin for ToyDamagePlugin {
    fn name(&self) -> &'static str {
        "toy_damage"
    }

    fn build(&self, builder: &mut SimBuilder) {
        builder.schedule.add_systems(toy_damage_system.in_set(Stage::Damage));
    }
}

/// The check above can fail: a plugin that adds a damage system shows up in the list.
#[test]
fn a_damage_plugin_added_to_a_builder_appears_in_the_schedule() {
    let registry = MaterialRegistry::with_builtin();
    let scene = scene(&elastic_scene(), &registry).unwrap();
    let sim = perimpact::build("test.ron", &scene, &registry, &Default::default()).unwrap();
    let base = sim.system_names().len();
    let mut builder = SimBuilder::new();
    builder.add_plugin(ToyDamagePlugin);
    builder.add_plugin(ToyDamagePlugin); // a second add is ignored
    let mut schedule = builder.schedule;
    schedule.initialize(&mut builder.world).unwrap();
    let names: Vec<String> = schedule.systems().unwrap().map(|(_, s)| s.name().to_string()).collect();
    assert_eq!(names.iter().filter(|n| n.contains("toy_damage_system")).count(), 1, "{names:?}");
    assert!(base > names.len());
}

/// Every run times its stages; the stages of a scene without contact or damage hold no system,
/// so their share of the step is the gap between two marker systems.
#[test]
fn stage_profile_accounts_for_the_step_and_unused_stages_cost_nothing() {
    let registry = MaterialRegistry::with_builtin();
    let src = box_scene(STEEL, "steel", (14, 14, 14), "", "Solver(end_time: 1e-6)");
    let mut sim = crate::common::sim_with(&src, &registry, 1);
    // The priming pass at build is timed too; start from zero to compare with this clock.
    *sim.world.resource_mut::<perimpact::profile::StageProfile>() = Default::default();
    let start = std::time::Instant::now();
    sim.run_steps(20);
    let wall = start.elapsed().as_secs_f64();
    let profile = sim.world.resource::<perimpact::profile::StageProfile>();
    let rows = profile.rows();
    assert_eq!(rows.len(), Stage::ALL.len() + 2, "every stage, the guards and the changes between steps");
    assert_eq!(profile.between_steps, 0.0, "a scene that changes no topology spends nothing between steps");
    assert!(profile.total() > 0.0 && profile.total() <= wall, "{} s of stages in {wall} s", profile.total());
    let force = profile.of(Stage::Force) + profile.of(Stage::Gradient) + profile.of(Stage::Stress);
    for unused in [Stage::Contact, Stage::Damage] {
        // An empty stage is two marker systems apart (about a microsecond): far below the
        // stages that work (about a millisecond a step for 2,744 particles).
        assert!(profile.of(unused) < 0.02 * force, "{unused:?} took {} s against {force} s", profile.of(unused));
    }
}

fn shipped_scene(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes").join(name)
}

fn build_scene(name: &str, sets: &[&str], options: &perimpact::build::RunOptions) -> perimpact::Simulation {
    let registry = MaterialRegistry::with_builtin();
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    let path = shipped_scene(name);
    let scene = perimpact::scene::load_scene(&path, &sets, &registry).unwrap();
    perimpact::build(&path.display().to_string(), &scene, &registry, options).unwrap()
}

/// bevy's ambiguity detection (the pairs `LogLevel::Error` refuses): every shipped scene, and
/// the Taylor bar with every optional body plugin on, declares the order of every two systems
/// that touch the same data, so the step is the same whatever order bevy would pick.
#[test]
fn every_shipped_scene_orders_every_pair_of_systems_that_share_data() {
    let mut scenes: Vec<(String, Vec<&str>)> = std::fs::read_dir(shipped_scene(""))
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|n| n.ends_with(".ron"))
        .map(|n| (n, Vec::new()))
        .collect();
    scenes.sort();
    assert!(scenes.len() >= 9, "{scenes:?}");
    scenes.push((
        "taylor_copper_jc.ron".into(),
        vec![
            "bodies.bar.viscosity=(newtonian: 1.0)",
            "bodies.bar.stabilisation=Silling(coefficient: 0.5)",
            "solver.mass_scaling=(minimum_step: 1e-9)",
            "contact=(distance_factor: 0.9)",
        ],
    ));
    scenes.push((
        "brittle_disk.ron".into(),
        vec!["output.fracture_log=true", "output.fragments=(min_points: 2)", "probes=[Fragments(name: \"pieces\")]"],
    ));
    for (name, sets) in &scenes {
        let sim = build_scene(name, sets, &Default::default());
        assert_eq!(sim.ambiguities(), Vec::<String>::new(), "{name} with {sets:?}");
    }
}

struct FirstWallWriter;
struct SecondWallWriter;

fn first_writer(mut points: ResMut<perimpact::points::Points>) {
    points.force[0].x += 1.0;
}

fn second_writer(mut points: ResMut<perimpact::points::Points>) {
    points.force[0].x *= 2.0;
}

impl EnginePlugin for FirstWallWriter {
    fn name(&self) -> &'static str {
        "first_wall_writer"
    }

    fn build(&self, builder: &mut SimBuilder) {
        builder.schedule.add_systems(first_writer.in_set(perimpact::stage::ContactPhase::Walls));
    }
}

impl EnginePlugin for SecondWallWriter {
    fn name(&self) -> &'static str {
        "second_wall_writer"
    }

    fn build(&self, builder: &mut SimBuilder) {
        builder.schedule.add_systems(second_writer.in_set(perimpact::stage::ContactPhase::Walls));
    }
}

/// The check above can fail: two systems in one (non-commuting) phase that both write the
/// forces, in no declared order, are reported by name by the same `Simulation::ambiguities`.
#[test]
fn two_unordered_writers_of_one_table_are_reported() {
    let mut builder = SimBuilder::new();
    let mut points = perimpact::points::Points::default();
    points.push(glam::DVec3::ZERO, 1.0, 1.0, glam::DVec3::ZERO, 0);
    builder.world.insert_resource(points);
    builder.add_plugin(FirstWallWriter);
    builder.add_plugin(SecondWallWriter);
    let sim = perimpact::Simulation::new(builder, 1);
    let ambiguities = sim.ambiguities();
    assert_eq!(ambiguities.len(), 1, "{ambiguities:?}");
    let pair = &ambiguities[0];
    assert!(pair.contains("first_writer") && pair.contains("second_writer") && pair.contains("Points"), "{pair}");
}

/// `Simulation::schedule_listing` (what `check --schedule` prints) places every stage's
/// systems in their stage, stages in the step's order and phases in their stage's order.
#[test]
fn the_schedule_listing_reads_stage_by_stage_in_the_step_order() {
    let sim = build_scene("plate_perforation.ron", &[], &Default::default());
    let listing = sim.schedule_listing();
    let phases = perimpact::stage::phases();
    let rank = |s: &perimpact::sim::ScheduledSystem| {
        phases.iter().position(|(stage, name, _)| Some(*stage) == s.stage && Some(*name) == s.phase)
    };
    let ranks: Vec<usize> = listing.iter().filter_map(rank).collect();
    assert!(ranks.windows(2).all(|w| w[0] <= w[1]), "{listing:?}");
    // Every system placed in a stage is in one of its named phases.
    assert!(listing.iter().all(|s| s.stage.is_none() || rank(s).is_some()), "{listing:?}");
    let find = |name: &str| listing.iter().find(|s| s.name.ends_with(name)).unwrap_or_else(|| panic!("{name}"));
    assert_eq!((find("::predict").stage, find("::predict").phase), (Some(Stage::Prepare), Some("drift")));
    assert_eq!(find("advance_projectiles").phase, Some("rigid_bodies"));
    assert_eq!(find("decomposition_contact").phase, Some("projectiles"));
    assert_eq!(find("apply_failures").phase, Some("apply"));
    assert_eq!(find("neutralise_failed_gradients").phase, Some("repair"));
}
