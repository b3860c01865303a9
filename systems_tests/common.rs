//! Shared helpers: scenes from strings, built without output files.

use perimpact::build::{RunOptions, build};
use perimpact::material::MaterialRegistry;
use perimpact::scene::{Scene, SceneError, parse_scene, validate};
use perimpact::sim::Simulation;

pub fn scene(src: &str, registry: &MaterialRegistry) -> Result<Scene, SceneError> {
    let scene = parse_scene("test.ron", src, registry)?;
    validate("test.ron", &scene, registry)?;
    Ok(scene)
}

pub fn sim_with(src: &str, registry: &MaterialRegistry, threads: usize) -> Simulation {
    let scene = scene(src, registry).unwrap_or_else(|e| panic!("test scene should be valid: {e}"));
    build("test.ron", &scene, registry, &RunOptions { output_dir: None, threads, share: None })
        .unwrap_or_else(|e| panic!("test scene should build: {e}"))
}

pub fn sim(src: &str) -> Simulation {
    sim_with(src, &MaterialRegistry::with_builtin(), 2)
}

/// Steel as used across the tests (E 200 GPa, nu 0.3, rho 7850 kg/m^3).
pub const STEEL: &str = r#""steel": LinearElastic(density: 7850.0, youngs_modulus: 200e9, poisson_ratio: 0.3)"#;

/// A scene of one box body of `material` (a name in `materials`), spacing 1 mm.
pub fn box_scene(
    materials: &str,
    material: &str,
    cells: (usize, usize, usize),
    extra_body: &str,
    solver: &str,
) -> String {
    let dx = 1e-3;
    let (nx, ny, nz) = cells;
    format!(
        r#"Scene(
    name: "test",
    materials: {{ {materials} }},
    bodies: [Body(
        name: "block",
        material: "{material}",
        shape: Box(min: (0.0, 0.0, 0.0), max: ({}, {}, {})),
        spacing: {dx},
        horizon_factor: 3.015,
        {extra_body}
    )],
    solver: {solver},
    output: Output(vtu: false),
)"#,
        nx as f64 * dx,
        ny as f64 * dx,
        nz as f64 * dx
    )
}

/// Damage laws that break bonds and fail particles early in a Taylor bar (critical stretch
/// 0.08 with toughening `alpha`, and Johnson-Cook failure at a plastic strain of 0.3), so
/// short runs exercise every piece of damage state.
pub fn taylor_damage_laws(alpha: f64) -> Vec<perimpact::damage::DamageSpec> {
    vec![
        perimpact::damage::DamageSpec::CriticalStretch { critical_stretch: 0.08, alpha },
        perimpact::damage::DamageSpec::JohnsonCook {
            d1: 0.3,
            d2: 0.0,
            d3: 0.0,
            d4: 0.0,
            d5: 0.0,
            reference_strain_rate: 1.0,
            failure_damage: 0.99,
            triaxiality: Default::default(),
            nonpositive_failure_strain: Default::default(),
            fracture_energy: None,
        },
    ]
}

/// A shipped scene (`scenes/<scene>`) with `--set` assignments.
pub fn shipped_scene(scene: &str, sets: &[&str]) -> Scene {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes").join(scene);
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    perimpact::scene::load_scene(&path, &sets, &MaterialRegistry::with_builtin()).unwrap()
}

/// A shipped scene with `--set` assignments, built on 2 threads without output.
pub fn shipped_sim(scene: &str, sets: &[&str]) -> Simulation {
    let options = perimpact::build::RunOptions { output_dir: None, threads: 2, share: None };
    perimpact::build::build("scene.ron", &shipped_scene(scene, sets), &MaterialRegistry::with_builtin(), &options)
        .unwrap()
}

/// Asserts that two simulations hold the same bits: every point's position and velocity, and
/// the internal energy (a resumed or an unchanged run against its original).
pub fn assert_same_bits(a: &Simulation, b: &Simulation) {
    let (p, q) = (a.points(), b.points());
    assert_eq!(p.len(), q.len());
    for i in 0..p.len() {
        assert_eq!(p.position[i].to_array().map(f64::to_bits), q.position[i].to_array().map(f64::to_bits), "row {i}");
        assert_eq!(p.velocity[i].to_array().map(f64::to_bits), q.velocity[i].to_array().map(f64::to_bits), "row {i}");
    }
    assert_eq!(a.energy().internal.to_bits(), b.energy().internal.to_bits());
}

/// A simulation of `scene` built afresh and resumed from a checkpoint of `sim` taken now, through
/// the bytes a file holds.
pub fn resumed_copy(
    sim: &Simulation,
    file: &str,
    scene: &perimpact::scene::Scene,
    registry: &perimpact::material::MaterialRegistry,
) -> Simulation {
    let state = perimpact::checkpoint::State::of(sim.world());
    let mut resumed = perimpact::build(file, scene, registry, &Default::default()).unwrap();
    perimpact::runner::resume_state(&mut resumed, file, registry, &state).unwrap();
    resumed
}

/// Resumes a copy of `sim` from a checkpoint taken now (`resumed_copy`), steps both `steps`
/// times and asserts they have the same bits; returns the copy for further checks.
pub fn assert_resumes_bitwise(
    sim: &mut Simulation,
    file: &str,
    scene: &perimpact::scene::Scene,
    registry: &perimpact::material::MaterialRegistry,
    steps: usize,
) -> Simulation {
    let mut resumed = resumed_copy(sim, file, scene, registry);
    for _ in 0..steps {
        sim.step();
        resumed.step();
    }
    assert_same_bits(sim, &resumed);
    resumed
}
