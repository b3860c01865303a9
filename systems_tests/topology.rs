//! A world that changes during a run: a body added at t > 0 strikes a brittle plate, the
//! particles it frees are retired, and mass, momentum and energy stay accounted for; a
//! checkpoint written after the changes resumes bitwise.

use crate::common::scene;
use glam::DVec3;
use perimpact::material::MaterialRegistry;
use perimpact::scene::{BodySpec, Scene};
use perimpact::sim::Simulation;
use perimpact::topology::Topology;

const DX: f64 = 1e-3;

/// A free-floating glass plate (no supports, so momentum is conserved) with bond breaking and
/// particle contact; a steel block material is declared for the body added later.
fn plate_scene() -> Scene {
    let registry = MaterialRegistry::with_builtin();
    scene(
        r#"Scene(
    name: "grow",
    materials: {
        "glass": PMB(density: 2440.0, youngs_modulus: 72e9),
        "steel": LinearElastic(density: 7850.0, youngs_modulus: 200e9, poisson_ratio: 0.3),
    },
    bodies: [
        Body(name: "plate", material: "glass", shape: Box(min: (0, 0, 0), max: (0.012, 0.012, 0.002)),
            spacing: 1e-3, horizon_factor: 3.015, damage: [CriticalStretch(critical_stretch: 5e-4)]),
    ],
    solver: Solver(end_time: 1.0),
    output: Output(vtu: false),
    contact: Contact(),
)"#,
        &registry,
    )
    .unwrap()
}

/// The block added during the run: 4 mm of steel above the plate's centre, at 400 m/s down.
fn block() -> BodySpec {
    let registry = MaterialRegistry::with_builtin();
    let with_block = scene(
        r#"Scene(
    name: "block",
    materials: { "steel": LinearElastic(density: 7850.0, youngs_modulus: 200e9, poisson_ratio: 0.3) },
    bodies: [
        Body(name: "block", material: "steel", shape: Box(min: (0.004, 0.004, 0.0032), max: (0.008, 0.008, 0.0072)),
            spacing: 1e-3, horizon_factor: 3.015, initial_velocity: [Uniform((0, 0, -400))]),
    ],
    solver: Solver(end_time: 1.0),
)"#,
        &registry,
    )
    .unwrap();
    with_block.bodies[0].clone()
}

fn totals(sim: &Simulation) -> (f64, DVec3) {
    let p = sim.points();
    (0..p.len()).fold((0.0, DVec3::ZERO), |(m, q), i| (m + p.mass[i], q + p.velocity[i] * p.mass[i]))
}

/// Sum of 1/2 m v^2 over the rows, in row order (as the ledger sums it).
fn kinetic(sim: &Simulation) -> f64 {
    let p = sim.points();
    (0..p.len()).map(|i| 0.5 * p.mass[i] * p.velocity[i].length_squared()).sum()
}

/// Steps until `until` holds (at most `limit` steps).
fn step_until(sim: &mut Simulation, limit: usize, until: impl Fn(&Simulation) -> bool) -> bool {
    for _ in 0..limit {
        if until(sim) {
            return true;
        }
        sim.step();
    }
    until(sim)
}

#[test]
fn a_body_added_during_the_run_strikes_and_the_particles_it_frees_are_retired_with_everything_accounted() {
    let registry = MaterialRegistry::with_builtin();
    let scene = plate_scene();
    let mut sim = perimpact::build("grow.ron", &scene, &registry, &Default::default()).unwrap();
    let (mass_0, momentum_0) = totals(&sim);
    for _ in 0..20 {
        sim.step();
    }
    let spawn_time = sim.clock().time;
    assert!(spawn_time > 0.0);
    let rows_before = sim.points().len();
    let index = sim.spawn_body("grow.ron", &scene, block(), &registry).unwrap();
    let bodies = sim.world().resource::<perimpact::points::Bodies>().0.clone();
    assert_eq!((index, bodies.len()), (1, 2));
    assert_eq!(bodies[1].points, rows_before..sim.points().len());
    let added = bodies[1].points.len();
    // Mass brought in: rho dx^3 per particle (7850 kg/m^3, 1 mm cells).
    let block_mass = 7850.0 * DX.powi(3) * added as f64;
    let topology = sim.world().resource::<Topology>().clone();
    assert!((topology.mass_added - block_mass).abs() <= 1e-12 * block_mass);
    assert!(
        (topology.momentum_added - DVec3::new(0.0, 0.0, -400.0 * block_mass)).length() <= 1e-12 * 400.0 * block_mass
    );

    // Step until the block has struck and freed particles of the plate.
    assert!(step_until(&mut sim, 4000, |s| !s.free_particles().is_empty()), "the strike freed no particle");
    assert!(sim.ambiguities().is_empty(), "the grown schedule: {:?}", sim.ambiguities());
    let residual = |s: &Simulation| {
        let l = s.world().resource::<perimpact::energy::EnergyLedger>();
        l.total() - l.external_work - l.with_rows - l.initial_total
    };
    // The ledger's kinetic energy is of the end of the last step, the same state as kinetic().
    let (residual_before, kinetic_before) = (residual(&sim), sim.energy().kinetic);
    assert_eq!(kinetic_before, kinetic(&sim));
    let free = sim.free_particles();

    let (n_before, freed_velocity) = (sim.points().len(), sim.points().velocity[free[0] as usize]);
    sim.retire_points(&free).unwrap();
    assert_eq!(sim.points().len(), n_before - free.len());
    // The retired particles' kinetic energy left with them and is booked: with the kinetic
    // energy of the rows that stay (what the next step's ledger holds), the balance's residual
    // is what it was, to round-off.
    let kinetic_after = kinetic(&sim);
    let retired_kinetic = kinetic_before - kinetic_after;
    assert!(retired_kinetic > 0.0 && freed_velocity.length() > 0.0);
    let ledger = sim.world().resource::<perimpact::energy::EnergyLedger>().clone();
    let residual_after =
        kinetic_after + ledger.internal - ledger.external_work - ledger.with_rows - ledger.initial_total;
    assert!(
        (residual_after - residual_before).abs() <= 1e-12 * kinetic_before,
        "{residual_after} vs {residual_before}"
    );
    // Brought in: the block's 1/2 m v^2 at 400 m/s; taken out: what the freed particles had.
    let block_kinetic = 0.5 * block_mass * 400.0 * 400.0;
    assert!((ledger.with_rows - (block_kinetic - retired_kinetic)).abs() <= 1e-12 * block_kinetic);

    // A retired point cannot be retired twice, nor a bonded one at all.
    assert!(sim.retire_points(&[0]).unwrap_err().contains("intact bonds"));
    for _ in 0..200 {
        sim.step();
    }

    // Mass and momentum: what was there, plus what came, minus what left.
    let topology = sim.world().resource::<Topology>().clone();
    let (mass, momentum) = totals(&sim);
    assert!((mass - (mass_0 + topology.mass_added - topology.mass_retired)).abs() <= 1e-12 * mass);
    let expected = momentum_0 + topology.momentum_added - topology.momentum_retired;
    // Bonds and contact pairs act equal and opposite, so nothing else changes the momentum.
    assert!((momentum - expected).length() <= 1e-12 * topology.momentum_added.length(), "{momentum} vs {expected}");
    assert!(topology.mass_retired > 0.0 && topology.events.len() == 2);
    assert!(sim.energy().balance_error() < 1e-2, "balance {:e}", sim.energy().balance_error());

    // Entities: the retired ones keep their story but no row; the rows' entities are renumbered.
    let world = sim.world_mut();
    let retired = world.query::<&perimpact::lifecycle::Retired>().iter(world).count();
    assert_eq!(retired, free.len());
    let mut rows: Vec<u32> = world.query::<&perimpact::points::PointId>().iter(world).map(|p| p.0).collect();
    rows.sort_unstable();
    assert_eq!(rows, (0..sim.points().len() as u32).collect::<Vec<_>>());

    // A checkpoint written after the changes resumes bitwise.
    let resumed = crate::common::assert_resumes_bitwise(&mut sim, "grow.ron", &scene, &registry, 100);
    assert_eq!(sim.world().resource::<Topology>(), resumed.world().resource::<Topology>());
}

#[test]
fn a_body_that_cannot_be_added_is_refused_with_a_located_error_and_nothing_changes() {
    let registry = MaterialRegistry::with_builtin();
    let scene = plate_scene();
    let mut sim = perimpact::build("grow.ron", &scene, &registry, &Default::default()).unwrap();
    sim.step();
    let rows = sim.points().len();
    let refused = |sim: &mut Simulation, body: BodySpec| {
        sim.spawn_body("grow.ron", &scene, body, &registry).unwrap_err().to_string()
    };
    // Inside the plate: the bodies would overlap.
    let mut inside = block();
    inside.shape = block_at(0.0005);
    assert!(refused(&mut sim, inside).contains("overlap"), "overlap");
    // A name the scene has already.
    let mut twin = block();
    twin.name = "plate".into();
    assert!(refused(&mut sim, twin).contains("plate"));
    // Elements on a body added during a run are not supported yet: said, with the field.
    let mut meshed = block();
    meshed.elements = Some(perimpact::fe::TetKind::Tet10);
    assert!(refused(&mut sim, meshed).contains("field 'elements'"));
    assert_eq!(sim.points().len(), rows, "a refused body left rows behind");
    assert!(sim.world().get_resource::<Topology>().is_none_or(|t| t.events.is_empty()));
}

/// Mass scaling follows rows added and retired: the block spawned into a mass-scaled run starts
/// unscaled and is scaled where its own step asks for it, the plate (a bond model, never scaled)
/// keeps ratio 1, the mass is what was there plus what came and what the scaling added, minus
/// what left, and a checkpoint written after the changes resumes bitwise.
#[test]
fn mass_scaling_follows_a_body_added_and_particles_retired_and_resumes_bitwise() {
    use perimpact::mass_scaling::MassScaling;
    let registry = MaterialRegistry::with_builtin();
    let mut scene = plate_scene();
    // Steel at 1 mm spacing steps about 0.5 x 1e-3 m / 5.8 km/s = 8.6e-8 s (P wave): a minimum
    // of 1.5e-7 s asks every block particle for about (1.5 / 0.86)^2 = 3 times its mass.
    scene.solver.mass_scaling = Some(perimpact::scene::MassScalingSpec { minimum_step: 1.5e-7 });
    let mut sim = perimpact::build("grow.ron", &scene, &registry, &Default::default()).unwrap();
    let mass_0 = totals(&sim).0;
    for _ in 0..20 {
        sim.step();
    }
    let rows_before = sim.points().len();
    sim.spawn_body("grow.ron", &scene, block(), &registry).unwrap();
    let block_rows = rows_before..sim.points().len();
    {
        let scaling = sim.world().resource::<MassScaling>();
        assert_eq!(scaling.point_ratio.len(), block_rows.end);
        for i in block_rows.clone() {
            assert_eq!((scaling.point_ratio[i], scaling.initial_mass[i]), (1.0, sim.points().mass[i]));
        }
    }
    assert!(step_until(&mut sim, 4000, |s| !s.free_particles().is_empty()), "the strike freed no particle");
    let free = sim.free_particles();
    sim.retire_points(&free).unwrap();
    for _ in 0..100 {
        sim.step();
    }
    let scaling = sim.world().resource::<MassScaling>().clone();
    let bodies = sim.world().resource::<perimpact::points::Bodies>().0.clone();
    let (plate, block) = (bodies[0].points.clone(), bodies[1].points.clone());
    assert_eq!(scaling.point_ratio.len(), sim.points().len());
    assert!(plate.clone().all(|i| scaling.point_ratio[i] == 1.0), "a bond model was scaled");
    let most = block.clone().map(|i| scaling.point_ratio[i]).fold(0.0, f64::max);
    assert!(most > 1.5, "the block was not scaled after it came: largest ratio {most}");
    for i in 0..sim.points().len() {
        assert_eq!(sim.points().mass[i], scaling.initial_mass[i] * scaling.point_ratio[i], "row {i}");
    }
    let topology = sim.world().resource::<Topology>().clone();
    let added = scaling.total_added_mass();
    let expected = mass_0 + topology.mass_added + added - topology.mass_retired;
    let mass = totals(&sim).0;
    assert!((mass - expected).abs() <= 1e-12 * mass, "{mass} vs {expected}");
    assert!(sim.energy().balance_error() < 1e-2, "balance {:e}", sim.energy().balance_error());

    let resumed = crate::common::assert_resumes_bitwise(&mut sim, "grow.ron", &scene, &registry, 100);
    let (a, b) = (sim.world().resource::<MassScaling>(), resumed.world().resource::<MassScaling>());
    assert_eq!((&a.point_ratio, &a.initial_mass), (&b.point_ratio, &b.initial_mass));
    assert_eq!(sim.points().mass, resumed.points().mass);
}

/// The block's box, its lowest layer `bottom` above the plate's base.
fn block_at(bottom: f64) -> Option<perimpact::geometry::Shape> {
    let mut shape = block().shape;
    if let Some(perimpact::geometry::Shape::Box { min, max }) = shape.as_mut() {
        let height = max.z - min.z;
        (min.z, max.z) = (bottom, bottom + height);
    }
    shape
}

/// With an FE body in the world, a particle body added during the run moves the quadrature
/// rows (they come after every point): the FE plate still takes the strike with momentum
/// conserved, and a checkpoint after the change resumes bitwise.
#[test]
fn a_body_added_beside_an_fe_body_moves_its_quadrature_rows_and_resumes_bitwise() {
    let registry = MaterialRegistry::with_builtin();
    let scene = scene(
        r#"Scene(
    name: "grow_fe",
    materials: { "steel": LinearElastic(density: 7850.0, youngs_modulus: 200e9, poisson_ratio: 0.3) },
    bodies: [
        Body(name: "plate", material: "steel", shape: Box(min: (0, 0, 0), max: (0.012, 0.012, 0.002)),
            spacing: 1e-3, elements: Tet10),
    ],
    solver: Solver(end_time: 1.0),
    output: Output(vtu: false),
    contact: Contact(),
)"#,
        &registry,
    )
    .unwrap();
    let mut sim = perimpact::build("grow_fe.ron", &scene, &registry, &Default::default()).unwrap();
    let quadrature_before = sim.world().resource::<perimpact::fe::FeBodies>().0[0].rows.clone();
    for _ in 0..5 {
        sim.step();
    }
    sim.spawn_body("grow_fe.ron", &scene, block(), &registry).unwrap();
    let added = sim.world().resource::<perimpact::points::Bodies>().0[1].points.len();
    let fe = &sim.world().resource::<perimpact::fe::FeBodies>().0[0];
    // The quadrature rows moved up by the particles added before them; the nodes stayed.
    assert_eq!(fe.rows, quadrature_before.start + added..quadrature_before.end + added);
    let momentum_in = sim.world().resource::<Topology>().momentum_added;
    for _ in 0..150 {
        sim.step();
    }
    let contact = sim.world().resource::<perimpact::contact::ParticleContact>();
    assert!(contact.rebuilds > 0);
    // The block has struck the plate: the plate moves down, and the total is what came in
    // (the FE body at rest had none), to 1e-12.
    let plate = sim.world().resource::<perimpact::points::Bodies>().0[0].points.clone();
    let p = sim.points();
    let plate_momentum: DVec3 = plate.map(|i| p.velocity[i] * p.mass[i]).sum();
    assert!(plate_momentum.z < -1e-3 * momentum_in.length(), "the block never reached the plate: {plate_momentum}");
    let (_, momentum) = totals(&sim);
    assert!((momentum - momentum_in).length() <= 1e-12 * momentum_in.length(), "{momentum} vs {momentum_in}");
    assert!(sim.energy().balance_error() < 1e-2, "balance {:e}", sim.energy().balance_error());

    let _ = crate::common::assert_resumes_bitwise(&mut sim, "grow_fe.ron", &scene, &registry, 50);
}

/// A glass block (PMB, critical stretch 1e-3) striking the plate at 400 m/s, as a scene body.
const GLASS_BLOCK: &str = r#"Body(name: "block", material: "glass",
            shape: Box(min: (0.004, 0.004, 0.0032), max: (0.008, 0.008, 0.0072)), spacing: 1e-3,
            horizon_factor: 3.015, initial_velocity: [Uniform((0, 0, -400))],
            damage: [CriticalStretch(critical_stretch: 1e-3)])"#;

/// The plate of `plate_scene` with `block` (a body, or nothing) and a fixed step of 20 ns,
/// under both the plate's and the block's stable steps, so both runs step alike.
fn glass_scene(block: &str) -> Scene {
    let registry = MaterialRegistry::with_builtin();
    scene(
        &format!(
            r#"Scene(
    name: "grow",
    materials: {{ "glass": PMB(density: 2440.0, youngs_modulus: 72e9) }},
    bodies: [
        Body(name: "plate", material: "glass", shape: Box(min: (0, 0, 0), max: (0.012, 0.012, 0.002)),
            spacing: 1e-3, horizon_factor: 3.015, damage: [CriticalStretch(critical_stretch: 5e-4)]),
        {block}
    ],
    solver: Solver(end_time: 1.0, time_step: 2e-8),
    output: Output(vtu: false),
    contact: Contact(),
)"#
        ),
        &registry,
    )
    .unwrap()
}

/// A body with a damage law added before the first step joins the law the plate has, and
/// then breaks exactly as the same body built with the scene: the same bits through the
/// strike. (A bond model at rest in its reference carries exactly zero force, so the built
/// body's priming pass gives it nothing the added one lacks.)
#[test]
fn a_body_added_with_a_damage_law_breaks_bitwise_like_the_same_body_built_with_the_scene() {
    let registry = MaterialRegistry::with_builtin();
    let built_scene = glass_scene(GLASS_BLOCK);
    let mut built = perimpact::build("grow.ron", &built_scene, &registry, &Default::default()).unwrap();
    let scene = glass_scene("");
    let mut grown = perimpact::build("grow.ron", &scene, &registry, &Default::default()).unwrap();
    grown.spawn_body("grow.ron", &scene, built_scene.bodies[1].clone(), &registry).unwrap();
    // 400 steps of 20 ns: the block crosses the 1.2 mm gap in 3 us and is 5 us into the strike.
    for _ in 0..400 {
        built.step();
        grown.step();
    }
    let block = built.world().resource::<perimpact::points::Bodies>().0[1].points.clone();
    let families = &built.world().resource::<perimpact::correspondence::FamilyTable>().0;
    let broken = block.clone().flat_map(|i| families.row(i)).filter(|&b| families.weight[b] == 0.0).count();
    assert!(broken > 0, "the strike broke no bond of the block: the law was never put to the test");
    crate::common::assert_same_bits(&built, &grown);
    let weights = |s: &Simulation| s.world().resource::<perimpact::correspondence::FamilyTable>().0.weight.clone();
    assert_eq!(weights(&built), weights(&grown));
}

/// A block of steel with a damage law, artificial viscosity and the zero-energy control added
/// at t > 0 to a scene that has neither viscosity nor the control: both plugins are installed
/// with it and act on its rows only, its bonds break by its own law, the step is cut to its
/// finer spacing before it takes one, the energy balance stays closed, and a checkpoint
/// written after the strike resumes bitwise.
#[test]
fn a_body_added_with_damage_viscosity_and_stabilisation_gets_them_and_resumes_bitwise() {
    use perimpact::correspondence::StabilisationStiffness;
    let registry = MaterialRegistry::with_builtin();
    let scene = plate_scene();
    let mut body = block();
    body.spacing = 0.5e-3;
    body.viscosity = Some(perimpact::viscosity::ViscositySpec { newtonian: 0.0, linear: 0.06, quadratic: 1.2 });
    body.stabilisation = Some(perimpact::scene::StabilisationSpec::Silling { coefficient: 0.5 });
    body.damage = vec![perimpact::damage::DamageSpec::CriticalStretch { critical_stretch: 2e-3, alpha: 0.0 }];
    let mut sim = perimpact::build("grow.ron", &scene, &registry, &Default::default()).unwrap();
    for _ in 0..20 {
        sim.step();
    }
    assert!(!sim.plugin_names().contains(&"viscosity") && !sim.plugin_names().contains(&"stabilisation"));
    // Steel's P-wave speed: sqrt(E (1 - nu) / ((1 + nu)(1 - 2 nu)) / rho) = sqrt(269.2 GPa / 7850) = 5,856 m/s;
    // at 0.5 mm its stable step is 85 ns, under the 1 mm glass plate's.
    let p_wave_modulus = 200e9 * 0.7 / (1.3 * 0.4);
    let block_step = sim.clock().safety_factor * 0.5e-3 / (p_wave_modulus / 7850.0f64).sqrt();
    assert!(sim.clock().dt > block_step, "the plate's step {} is already under the block's", sim.clock().dt);
    let rows_before = sim.points().len();
    sim.spawn_body("grow.ron", &scene, body, &registry).unwrap();
    let block = rows_before..sim.points().len();
    assert!(
        sim.clock().dt <= block_step,
        "the first step with the block: {} over its stable {block_step}",
        sim.clock().dt
    );
    assert!(sim.plugin_names().contains(&"viscosity") && sim.plugin_names().contains(&"stabilisation"));
    {
        // k_i = C_s M / tr(K_i) on the block's rows (tr K = sum_j w V_j |xi|^2), none on the plate's.
        let stiffness = &sim.world().resource::<StabilisationStiffness>().0;
        let (fam, points) = (&sim.world().resource::<perimpact::correspondence::FamilyTable>().0, sim.points());
        assert!((0..rows_before).all(|i| stiffness[i] == 0.0));
        for i in block.clone() {
            let trace: f64 = fam
                .row(i)
                .map(|b| {
                    let j = fam.neighbours[b] as usize;
                    fam.weight[b] as f64
                        * points.reference[j].volume
                        * (points.reference[j].x - points.reference[i].x).length_squared()
                })
                .sum();
            let expected = 0.5 * p_wave_modulus / trace;
            assert!((stiffness[i] - expected).abs() <= 1e-12 * expected, "row {i}: {} vs {expected}", stiffness[i]);
        }
    }
    for _ in 0..600 {
        sim.step();
    }
    assert!(sim.ambiguities().is_empty(), "the grown schedule: {:?}", sim.ambiguities());
    let fam = &sim.world().resource::<perimpact::correspondence::FamilyTable>().0;
    let broken = block.clone().flat_map(|i| fam.row(i)).filter(|&b| fam.weight[b] == 0.0).count();
    assert!(broken > 0, "no bond of the block broke by its own law");
    // The energy parts are reported at output cadence: ask for them now.
    sim.evaluate();
    let ledger = sim.world().resource::<perimpact::energy::EnergyLedger>().clone();
    let part = |name: &str| ledger.contributions.iter().find(|((_, s), _)| s == name).map(|(_, v)| *v);
    assert!(
        part("artificial_viscosity").is_some_and(|e| e > 0.0),
        "no viscous dissipation: {:?}",
        ledger.contributions
    );
    assert!(part("silling").is_some_and(|e| e > 0.0), "no stabilisation energy: {:?}", ledger.contributions);
    let plate_positions = &sim.points().position[..rows_before];
    assert!(plate_positions.iter().chain(&sim.points().position[block.clone()]).all(|x| x.is_finite()));
    assert!(sim.energy().balance_error() < 1e-2, "balance {:e}", sim.energy().balance_error());

    let _ = crate::common::assert_resumes_bitwise(&mut sim, "grow.ron", &scene, &registry, 100);
}

/// The first body with a damage law in a run may be one added during it: the damage tables,
/// the law and their checkpoint parts are installed with it, its bonds break, and a checkpoint
/// written after the strike resumes bitwise (the replay installs them again, in the same order).
#[test]
fn the_first_body_with_damage_may_come_during_the_run_and_resumes_bitwise() {
    let registry = MaterialRegistry::with_builtin();
    let mut scene = plate_scene();
    scene.bodies[0].damage.clear();
    let mut body = block();
    body.damage = vec![perimpact::damage::DamageSpec::CriticalStretch { critical_stretch: 2e-3, alpha: 0.0 }];
    let mut sim = perimpact::build("grow.ron", &scene, &registry, &Default::default()).unwrap();
    for _ in 0..20 {
        sim.step();
    }
    assert!(!sim.plugin_names().contains(&"damage"));
    let rows_before = sim.points().len();
    sim.spawn_body("grow.ron", &scene, body, &registry).unwrap();
    assert!(sim.plugin_names().contains(&"damage"));
    let block = rows_before..sim.points().len();
    for _ in 0..400 {
        sim.step();
    }
    let fam = &sim.world().resource::<perimpact::correspondence::FamilyTable>().0;
    let broken = |rows: std::ops::Range<usize>| rows.flat_map(|i| fam.row(i)).filter(|&b| fam.weight[b] == 0.0).count();
    assert!(broken(block.clone()) > 0, "no bond of the block broke by its law");
    assert_eq!(broken(0..rows_before), 0, "the plate has no damage law, yet lost bonds");
    assert!(sim.energy().balance_error() < 1e-2, "balance {:e}", sim.energy().balance_error());
    crate::common::assert_resumes_bitwise(&mut sim, "grow.ron", &scene, &registry, 100);
}

/// The plate scene with the steel block of `block()` entering at `appears_at` (RON text), and
/// `extra` fields in the scene.
fn arrival_scene(block_fields: &str, extra: &str) -> String {
    format!(
        r#"Scene(
    name: "arrival",
    materials: {{
        "glass": PMB(density: 2440.0, youngs_modulus: 72e9),
        "steel": LinearElastic(density: 7850.0, youngs_modulus: 200e9, poisson_ratio: 0.3),
    }},
    bodies: [
        Body(name: "plate", material: "glass", shape: Box(min: (0, 0, 0), max: (0.012, 0.012, 0.002)),
            spacing: 1e-3, horizon_factor: 3.015, damage: [CriticalStretch(critical_stretch: 5e-4)]),
        Body(name: "block", material: "steel", spacing: 1e-3, horizon_factor: 3.015,
            initial_velocity: [Uniform((0, 0, -400))], {block_fields}),
    ],
    solver: Solver(end_time: 1.0),
    output: Output(vtu: false),
    contact: Contact(),
    {extra}
)"#
    )
}

const BLOCK_ABOVE: &str = "shape: Box(min: (0.004, 0.004, 0.0032), max: (0.008, 0.008, 0.0072))";

/// `Body(..., appears_at: t)`: the run is built without the block, which enters at the end of
/// the first step that reaches t, exactly as a block added by hand then (the same bits through
/// the strike), with its mass booked as brought in; a checkpoint written after resumes bitwise
/// and does not add it twice.
#[test]
fn a_body_with_an_arrival_time_enters_then_as_if_added_by_hand_and_resumes_bitwise() {
    let registry = MaterialRegistry::with_builtin();
    let scene = scene(&arrival_scene(&format!("{BLOCK_ABOVE}, appears_at: 2e-6"), ""), &registry).unwrap();
    let mut arriving = perimpact::build("arrival.ron", &scene, &registry, &Default::default()).unwrap();
    let mut start = scene.clone();
    let block = start.bodies.pop().unwrap();
    let mut by_hand = perimpact::build("arrival.ron", &start, &registry, &Default::default()).unwrap();
    let bodies = |s: &Simulation| s.world().resource::<perimpact::points::Bodies>().0.len();
    assert_eq!((bodies(&arriving), arriving.points().len()), (1, by_hand.points().len()));
    while by_hand.clock().time < 2e-6 {
        assert_eq!(bodies(&arriving), 1, "the block came before its time");
        arriving.step();
        by_hand.step();
    }
    by_hand.spawn_body("arrival.ron", &start, block, &registry).unwrap();
    assert_eq!(bodies(&arriving), 2, "the block did not come at the step that reached its time");
    // The 4 mm steel cube at 1 mm spacing: 4 x 4 x 4 particles of rho dx^3.
    let brought = 7850.0 * DX.powi(3) * 64.0;
    let mass_added = arriving.world().resource::<Topology>().mass_added;
    assert!((mass_added - brought).abs() <= 1e-12 * brought, "{mass_added} vs {brought}");
    for _ in 0..300 {
        arriving.step();
        by_hand.step();
    }
    let broken = arriving
        .world()
        .resource::<perimpact::correspondence::FamilyTable>()
        .0
        .weight
        .iter()
        .filter(|w| **w == 0.0)
        .count();
    assert!(broken > 0, "the block never struck the plate");
    crate::common::assert_same_bits(&arriving, &by_hand);
    let resumed = crate::common::assert_resumes_bitwise(&mut arriving, "arrival.ron", &scene, &registry, 100);
    assert_eq!(bodies(&resumed), 2);
}

/// What cannot enter later is said at its field before the run; a body whose place is taken
/// when its time comes stops the run with an error naming it, and adds nothing.
#[test]
fn arrival_times_are_checked_and_a_blocked_arrival_stops_the_run() {
    let registry = MaterialRegistry::with_builtin();
    let error = |block_fields: &str, extra: &str| {
        crate::common::scene(&arrival_scene(block_fields, extra), &registry).unwrap_err().to_string()
    };
    let late = error(&format!("{BLOCK_ABOVE}, appears_at: 2.0"), "");
    assert!(late.contains("body 'block' (bodies[1]), field 'appears_at'") && late.contains("end time"), "{late}");
    let meshed = error(&format!("{BLOCK_ABOVE}, appears_at: 1e-6, elements: Tet10"), "");
    assert!(meshed.contains("field 'appears_at'") && meshed.contains("particle bodies"), "{meshed}");
    let held = error(
        &format!("{BLOCK_ABOVE}, appears_at: 1e-6"),
        r#"boundaries: [Fixed(body: "block", region: Box(min: (-1, -1, -1), max: (1, 1, 1)))],"#,
    );
    assert!(held.contains("boundaries[0], field 'body'") && held.contains("appears_at"), "{held}");
    let probed = error(
        &format!("{BLOCK_ABOVE}, appears_at: 1e-6"),
        r#"probes: [MeanVelocity(name: "v", body: "block", axis: Z)],"#,
    );
    assert!(probed.contains("probe 'v' (probes[0]), field 'body'"), "{probed}");

    // Inside the plate when its time comes: the run stops there, naming the body.
    let inside = "shape: Box(min: (0.004, 0.004, 0.0), max: (0.008, 0.008, 0.002)), appears_at: 1e-7";
    let scene = scene(&arrival_scene(inside, ""), &registry).unwrap();
    let mut sim = perimpact::build("arrival.ron", &scene, &registry, &Default::default()).unwrap();
    let rows = sim.points().len();
    let stop = sim.run(|_| {}).unwrap_err().to_string();
    assert!(stop.contains("body 'block' could not enter the run") && stop.contains("overlap"), "{stop}");
    assert!(sim.clock().time >= 1e-7 && sim.clock().time < 1.0);
    assert_eq!(sim.points().len(), rows);
}
