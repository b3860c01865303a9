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
    assert_eq!(rows.len(), Stage::ALL.len() + 1, "every stage and the guards");
    assert!(profile.total() > 0.0 && profile.total() <= wall, "{} s of stages in {wall} s", profile.total());
    let force = profile.of(Stage::Force) + profile.of(Stage::Gradient) + profile.of(Stage::Stress);
    for unused in [Stage::Contact, Stage::Damage] {
        // An empty stage is two marker systems apart (about a microsecond): far below the
        // stages that work (about a millisecond a step for 2,744 particles).
        assert!(profile.of(unused) < 0.02 * force, "{unused:?} took {} s against {force} s", profile.of(unused));
    }
}
