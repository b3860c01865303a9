//! A material defined outside the engine's `src/`, registered and used by a scene by name,
//! with no edit to the engine: the plugin extension point.

use crate::common::{scene, sim_with};
use glam::{DMat3, DVec3};
use perimpact::correspondence::StressTable;
use perimpact::material::{Constitutive, MaterialError, MaterialModel, MaterialRegistry, StressInput};
use perimpact::points::Points;
use serde::{Deserialize, Serialize};

/// Small-strain isotropic elasticity in bulk and shear moduli: sigma = K tr(eps) I +
/// 2 G dev(eps), eps = sym(F) - I, P = sigma. Not objective (fine for a test); it records
/// the volumetric strain as history and exports it as a field.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct SmallStrainElastic {
    density: f64,
    bulk_modulus: f64,
    shear_modulus: f64,
}

impl Constitutive for SmallStrainElastic {
    type State = f64;

    fn stress(&self, input: &StressInput, volumetric: &mut f64) -> DMat3 {
        let eps = (input.f + input.f.transpose()) * 0.5 - DMat3::IDENTITY;
        let tr = eps.x_axis.x + eps.y_axis.y + eps.z_axis.z;
        *volumetric = tr;
        let dev = eps - DMat3::from_diagonal(DVec3::splat(tr / 3.0));
        DMat3::from_diagonal(DVec3::splat(self.bulk_modulus * tr)) + dev * (2.0 * self.shear_modulus)
    }

    fn wave_speed(&self, _: &DMat3, _: &f64) -> f64 {
        ((self.bulk_modulus + 4.0 * self.shear_modulus / 3.0) / self.density).sqrt()
    }

    fn density(&self) -> f64 {
        self.density
    }

    fn field_names(&self) -> &'static [&'static str] {
        &["volumetric_strain"]
    }

    fn field(&self, volumetric: &f64, _: usize) -> f64 {
        *volumetric
    }
}

impl MaterialModel for SmallStrainElastic {
    const NAME: &'static str = "SmallStrainElastic";

    fn validate(&self) -> Result<(), MaterialError> {
        if self.bulk_modulus <= 0.0 {
            return Err(MaterialError::field("bulk_modulus", "must be positive"));
        }
        Ok(())
    }
}

const SCENE: &str = r#"Scene(
    name: "plugin",
    materials: { "gel": SmallStrainElastic(density: 1000.0, bulk_modulus: 2e9, shear_modulus: 1e6) },
    bodies: [Body(name: "cube", material: "gel", shape: Box(min: (0, 0, 0), max: (0.006, 0.006, 0.006)), spacing: 0.001)],
    solver: Solver(end_time: 1e-6),
    output: Output(vtu: false),
    probes: [FieldMax(name: "max_volumetric_strain", body: "cube", field: "volumetric_strain")],
)"#;

#[test]
fn a_material_registered_from_outside_src_is_used_by_name() {
    let mut registry = MaterialRegistry::with_builtin();
    registry.register::<SmallStrainElastic>();
    let mut sim = sim_with(SCENE, &registry, 1);
    // Uniaxial stretch of 1e-3 along x: sigma_xx = (K + 4G/3) eps, sigma_yy = (K - 2G/3) eps.
    let strain = 1e-3;
    {
        let mut points = sim.world.resource_mut::<Points>();
        for i in 0..points.len() {
            let x = points.reference[i].x;
            points.position[i] = x + DVec3::new(strain * x.x, 0.0, 0.0);
        }
    }
    sim.evaluate();
    let (k, g) = (2e9, 1e6);
    let p = sim.world.resource::<StressTable>().p[0];
    assert!((p.x_axis.x - (k + 4.0 * g / 3.0) * strain).abs() < 1e-6 * k * strain);
    assert!((p.y_axis.y - (k - 2.0 * g / 3.0) * strain).abs() < 1e-6 * k * strain);
    // Its history field reaches probes.
    let probe = sim.probe("max_volumetric_strain").expect("probe value");
    assert!((probe - strain).abs() < 1e-12, "probe {probe}");
}

#[test]
fn an_unregistered_material_is_an_error_listing_what_is_registered() {
    let e = scene(SCENE, &MaterialRegistry::with_builtin()).unwrap_err().to_string();
    assert!(e.contains("unknown model 'SmallStrainElastic'"), "{e}");
    for model in MaterialRegistry::with_builtin().names() {
        assert!(e.contains(model), "the list of models should name {model}: {e}");
    }
    let mut registry = MaterialRegistry::with_builtin();
    registry.register::<SmallStrainElastic>();
    let e = scene(&SCENE.replace("bulk_modulus: 2e9", "bulk_modulus: -1.0"), &registry).unwrap_err().to_string();
    assert!(e.contains("material 'gel', field 'bulk_modulus'"), "{e}");
}

/// A purely viscous law, P = eta Fdot: it reads the rate, so it says so.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RateLaw {
    density: f64,
    viscosity: f64,
}

impl Constitutive for RateLaw {
    type State = ();

    fn stress(&self, input: &StressInput, _: &mut ()) -> DMat3 {
        input.f_dot * self.viscosity
    }

    fn wave_speed(&self, _: &DMat3, _: &()) -> f64 {
        1000.0
    }

    fn density(&self) -> f64 {
        self.density
    }

    fn uses_deformation_rate(&self) -> bool {
        true
    }
}

impl MaterialModel for RateLaw {
    const NAME: &'static str = "RateLaw";

    fn validate(&self) -> Result<(), MaterialError> {
        Ok(())
    }
}

/// Fdot is formed only where something reads it: a law that declares it gets the exact rate of
/// an affine motion; a scene whose laws and plugins do not read it never forms it.
#[test]
fn the_deformation_rate_is_formed_only_for_the_laws_that_read_it() {
    let mut registry = MaterialRegistry::with_builtin();
    registry.register::<SmallStrainElastic>();
    registry.register::<RateLaw>();
    let gradient = DMat3::from_cols(DVec3::new(10.0, 0.0, 5.0), DVec3::new(-3.0, 2.0, 0.0), DVec3::new(0.0, 7.0, -1.0));
    for (material, reads_rate) in [
        ("SmallStrainElastic(density: 1000.0, bulk_modulus: 2e9, shear_modulus: 1e6)", false),
        ("RateLaw(density: 1000.0, viscosity: 3.0)", true),
    ] {
        let src = SCENE
            .replace("SmallStrainElastic(density: 1000.0, bulk_modulus: 2e9, shear_modulus: 1e6)", material)
            .replace(r#"FieldMax(name: "max_volumetric_strain", body: "cube", field: "volumetric_strain")"#, "");
        let mut sim = sim_with(&src, &registry, 1);
        {
            let mut points = sim.world.resource_mut::<Points>();
            for i in 0..points.len() {
                points.velocity[i] = gradient * points.reference[i].x;
            }
        }
        sim.evaluate();
        let f_dot = sim.world.resource::<perimpact::correspondence::Deformation>().f_dot[0];
        if reads_rate {
            // Correspondence is exact for an affine velocity field: Fdot = L at every particle.
            assert!((f_dot - gradient).abs().to_cols_array().iter().all(|d| *d < 1e-9), "{f_dot}");
            let p = sim.world.resource::<StressTable>().p[0];
            assert!((p - gradient * 3.0).abs().to_cols_array().iter().all(|d| *d < 1e-8), "{p}");
        } else {
            assert_eq!(f_dot, DMat3::ZERO, "an elastic scene must not pay for Fdot");
        }
    }
}

// --- A damage law, a probe and a stage plugin, all from outside `src/` ---

use bevy_ecs::prelude::*;
use perimpact::extension::{DamageLaw, Probe, StagePlugin};
use perimpact::stage::{DamagePhase, ForcePhase, SimBuilder};
use std::ops::Range;

/// Fails a point whose volume has grown by more than `limit` (J - 1 > limit): a spall-like
/// criterion read from the deformation gradient, proposed through the damage channel.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct VolumetricFailure {
    limit: f64,
}

#[derive(Resource, Default)]
struct VolumetricFailureBodies(Vec<(Range<usize>, f64)>);

fn fail_swollen_points(
    law: Res<VolumetricFailureBodies>,
    deformation: Res<perimpact::correspondence::Deformation>,
    failure: Res<perimpact::damage::ParticleFailure>,
    mut pending: ResMut<perimpact::damage::PendingDamage>,
) {
    for (rows, limit) in &law.0 {
        for i in rows.clone() {
            if !failure.failed[i] && deformation.f[i].determinant() - 1.0 > *limit {
                pending.failing.push(i as u32);
            }
        }
    }
}

impl DamageLaw for VolumetricFailure {
    const NAME: &'static str = "VolumetricFailure";

    fn validate(&self) -> Result<(), MaterialError> {
        if !(self.limit > 0.0) {
            return Err(MaterialError::field("limit", "must be positive"));
        }
        Ok(())
    }

    fn install(&self, builder: &mut SimBuilder, _body: usize, rows: Range<usize>) {
        // One system serves every body that lists the law.
        if !builder.world.contains_resource::<VolumetricFailureBodies>() {
            builder.world.init_resource::<VolumetricFailureBodies>();
            builder.schedule.add_systems(fail_swollen_points.in_set(DamagePhase::Decide));
        }
        builder.world.resource_mut::<VolumetricFailureBodies>().0.push((rows, self.limit));
    }
}

/// The mass-weighted mean position of a body along `direction` (m).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CentreOfMass {
    name: String,
    body: String,
    direction: DVec3,
}

impl Probe for CentreOfMass {
    const NAME: &'static str = "CentreOfMass";

    fn name(&self) -> &str {
        &self.name
    }

    fn evaluate(&self, world: &World) -> f64 {
        let Some((_, body)) = world.resource::<perimpact::points::Bodies>().by_name(&self.body) else {
            return f64::NAN;
        };
        let points = world.resource::<Points>();
        let (moment, mass) = body.points.clone().fold((0.0, 0.0), |(s, m), i| {
            (s + points.mass[i] * points.position[i].dot(self.direction), m + points.mass[i])
        });
        moment / mass
    }
}

/// A uniform body force m g on every point, added onto the internal forces. Its work is booked
/// with the internal energy, as the potential energy of the field (a conservative force).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Gravity {
    acceleration: DVec3,
}

#[derive(Resource)]
struct GravityField(DVec3);

fn add_gravity(field: Res<GravityField>, mut points: ResMut<Points>) {
    let Points { force, mass, .. } = &mut *points;
    for (f, m) in force.iter_mut().zip(mass.iter()) {
        *f += *m * field.0;
    }
}

impl StagePlugin for Gravity {
    const NAME: &'static str = "Gravity";

    fn install(&self, builder: &mut SimBuilder) {
        builder.world.insert_resource(GravityField(self.acceleration));
        builder.schedule.add_systems(add_gravity.in_set(ForcePhase::Applied));
    }
}

fn extended_registry() -> MaterialRegistry {
    let mut registry = MaterialRegistry::with_builtin();
    registry.register::<SmallStrainElastic>();
    registry.register_damage_law::<VolumetricFailure>();
    registry.register_probe::<CentreOfMass>();
    registry.register_plugin::<Gravity>();
    registry
}

const EXTENDED: &str = r#"Scene(
    name: "extended",
    materials: { "gel": SmallStrainElastic(density: 1000.0, bulk_modulus: 2e9, shear_modulus: 1e6) },
    bodies: [Body(name: "cube", material: "gel", shape: Box(min: (0, 0, 0), max: (0.006, 0.006, 0.006)), spacing: 0.001,
        damage: [VolumetricFailure(limit: 5e-4)])],
    solver: Solver(end_time: 2e-6),
    output: Output(vtu: false),
    probes: [
        CentreOfMass(name: "centre_z", body: "cube", direction: (0, 0, 1)),
        MeanVelocity(name: "vz", body: "cube", axis: Z),
    ],
    plugins: [Gravity(acceleration: (0, 0, -1e6))],
)"#;

/// A body in free fall under the registered gravity: every point keeps the same
/// acceleration, so the body translates rigidly (no internal force) and Verlet integrates a
/// constant acceleration exactly: v = g t and the centre of mass (the registered probe; the
/// cube 0..6 mm of 1 mm cells has its centre at 3 mm) moves by g t^2 / 2. The field's work is
/// booked with the internal energy, so the balance closes.
#[test]
fn a_stage_plugin_and_a_probe_registered_from_outside_src_run_in_the_step() {
    let registry = extended_registry();
    let mut sim = sim_with(EXTENDED, &registry, 1);
    let names = sim.system_names();
    assert!(names.iter().any(|n| n.ends_with("add_gravity")), "{names:?}");
    assert!(names.iter().any(|n| n.ends_with("fail_swollen_points")), "{names:?}");
    assert!((sim.probe("centre_z").unwrap() - 0.003).abs() < 1e-15);
    sim.run(|_| {}).unwrap();
    let (t, g) = (sim.clock().time, -1e6);
    let vz = sim.probe("vz").unwrap();
    assert!((vz - g * t).abs() < 1e-9 * (g * t).abs(), "v {vz} against g t {}", g * t);
    let centre = sim.probe("centre_z").unwrap();
    let fallen = 0.5 * g * t * t;
    assert!((centre - 0.003 - fallen).abs() < 1e-9 * fallen.abs(), "{} against {fallen}", centre - 0.003);
    let e = sim.energy();
    assert!((e.kinetic + e.internal).abs() < 1e-9 * e.kinetic, "kinetic {} internal {}", e.kinetic, e.internal);
    // Free fall swells nothing: the registered law failed no point.
    assert_eq!(sim.world.resource::<perimpact::damage::ParticleFailure>().count(), 0);
}

/// The registered damage law decides through the engine's damage channel: a uniform stretch
/// of 1e-3 gives J - 1 = 1e-3 at every particle (correspondence is exact for affine motion),
/// over a limit of 5e-4 every particle fails and then carries no stress; under a limit of
/// 2e-3 none does.
#[test]
fn a_damage_law_registered_from_outside_src_fails_points_through_the_damage_channel() {
    let registry = extended_registry();
    for (limit, fails) in [("5e-4", true), ("2e-3", false)] {
        let src = EXTENDED.replace("limit: 5e-4", &format!("limit: {limit}"));
        let mut sim = sim_with(&src, &registry, 1);
        let n = sim.points().len();
        {
            let mut points = sim.world.resource_mut::<Points>();
            for i in 0..n {
                let x = points.reference[i].x;
                points.position[i] = x + DVec3::new(1e-3 * x.x, 0.0, 0.0);
            }
        }
        sim.evaluate();
        let failed = sim.world.resource::<perimpact::damage::ParticleFailure>().count();
        assert_eq!(failed, if fails { n } else { 0 }, "limit {limit}");
        if fails {
            sim.evaluate();
            let p = &sim.world.resource::<StressTable>().p;
            assert!(p.iter().all(|p| *p == DMat3::ZERO), "a failed point carries no stress");
        }
    }
}

/// Extensions' errors are located like the engine's own: a bad parameter names the body, the
/// law and the field; an unknown plugin names its line and lists the registered ones.
#[test]
fn extension_errors_name_the_place_and_the_registered_names() {
    let registry = extended_registry();
    let e = scene(&EXTENDED.replace("limit: 5e-4", "limit: -1.0"), &registry).unwrap_err().to_string();
    assert!(e.contains("body 'cube', damage law 'VolumetricFailure', field 'limit'"), "{e}");
    let e = scene(&EXTENDED.replace("Gravity(", "Gravityy("), &registry).unwrap_err().to_string();
    assert!(e.contains(":12:15:") && e.contains("unknown plugin 'Gravityy'") && e.contains("Gravity"), "{e}");
    let e = scene(&EXTENDED.replace("direction: (0, 0, 1)", "direction: 1"), &registry).unwrap_err().to_string();
    assert!(e.contains(":9:") && e.contains("probe CentreOfMass"), "{e}");
}

/// A scene read by a registry with more extensions (a checkpoint of another program, say) is
/// refused by a program without them with an error naming what is missing, not a panic.
#[test]
fn building_with_a_registry_that_lacks_an_extension_is_an_error() {
    let scene = scene(EXTENDED, &extended_registry()).unwrap();
    let mut registry = MaterialRegistry::with_builtin();
    registry.register::<SmallStrainElastic>();
    let e = perimpact::build("test.ron", &scene, &registry, &Default::default()).err().expect("refused").to_string();
    assert!(e.contains("damage law 'VolumetricFailure' is not registered in this program"), "{e}");
}

// --- The open channel of per-point quantities between materials and damage laws ---

use perimpact::material::quantity::FAILURE_STATE;
use perimpact::material_points::PointQuantities;

/// Small-strain elasticity (as `SmallStrainElastic`) that cracks in shear: its crack density
/// is the largest equivalent shear strain sqrt(2/3 dev eps : dev eps) seen so far over
/// `cracking_strain` (cracks never heal). It publishes the crack density and a failure state
/// min(c, 1), and defines what its failed points carry: the pressure of the rubble at the
/// moment it failed, in compression only (a comminuted solid holds no tension).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CrackingGel {
    density: f64,
    bulk_modulus: f64,
    shear_modulus: f64,
    cracking_strain: f64,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
struct CrackState {
    crack_density: f64,
    pressure: f64,
}

impl Constitutive for CrackingGel {
    type State = CrackState;

    fn stress(&self, input: &StressInput, state: &mut CrackState) -> DMat3 {
        let eps = (input.f + input.f.transpose()) * 0.5 - DMat3::IDENTITY;
        let tr = eps.x_axis.x + eps.y_axis.y + eps.z_axis.z;
        let dev = eps - DMat3::from_diagonal(DVec3::splat(tr / 3.0));
        let shear = (2.0 / 3.0 * perimpact::math::ddot(&dev, &dev)).sqrt();
        state.crack_density = state.crack_density.max(shear / self.cracking_strain);
        state.pressure = -self.bulk_modulus * tr;
        DMat3::from_diagonal(DVec3::splat(self.bulk_modulus * tr)) + dev * (2.0 * self.shear_modulus)
    }

    fn wave_speed(&self, _: &DMat3, _: &CrackState) -> f64 {
        ((self.bulk_modulus + 4.0 * self.shear_modulus / 3.0) / self.density).sqrt()
    }

    fn density(&self) -> f64 {
        self.density
    }

    fn published(&self) -> &'static [&'static str] {
        &["crack_density", FAILURE_STATE]
    }

    fn quantity(&self, state: &CrackState, index: usize) -> f64 {
        match index {
            0 => state.crack_density,
            _ => state.crack_density.min(1.0),
        }
    }

    fn failed_stress(&self, _: &StressInput, state: &mut CrackState) -> DMat3 {
        DMat3::from_diagonal(DVec3::splat(-state.pressure.max(0.0)))
    }
}

impl MaterialModel for CrackingGel {
    const NAME: &'static str = "CrackingGel";

    fn validate(&self) -> Result<(), MaterialError> {
        Ok(())
    }
}

/// Fails a point whose crack density, as its material publishes it, reaches `limit`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CrackLimit {
    limit: f64,
}

#[derive(Resource, Default)]
struct CrackLimitBodies(Vec<(Range<usize>, f64)>);

fn fail_cracked_points(
    law: Res<CrackLimitBodies>,
    quantities: Res<PointQuantities>,
    failure: Res<perimpact::damage::ParticleFailure>,
    mut pending: ResMut<perimpact::damage::PendingDamage>,
) {
    let cracks = quantities.get("crack_density").expect("asked for by the engine, as the law reads it");
    for (rows, limit) in &law.0 {
        pending.failing.extend(rows.clone().filter(|&i| !failure.failed[i] && cracks[i] >= *limit).map(|i| i as u32));
    }
}

impl DamageLaw for CrackLimit {
    const NAME: &'static str = "CrackLimit";

    fn reads(&self) -> &'static [&'static str] {
        &["crack_density"]
    }

    fn install(&self, builder: &mut SimBuilder, _body: usize, rows: Range<usize>) {
        if !builder.world.contains_resource::<CrackLimitBodies>() {
            builder.world.init_resource::<CrackLimitBodies>();
            builder.schedule.add_systems(fail_cracked_points.in_set(DamagePhase::Decide));
        }
        builder.world.resource_mut::<CrackLimitBodies>().0.push((rows, self.limit));
    }
}

fn cracking_registry() -> MaterialRegistry {
    let mut registry = extended_registry();
    registry.register::<CrackingGel>();
    registry.register_damage_law::<CrackLimit>();
    registry
}

const CRACKING: &str = r#"Scene(
    name: "cracking",
    materials: {
        "gel": CrackingGel(density: 1000.0, bulk_modulus: 2e9, shear_modulus: 1e6, cracking_strain: 1e-3),
        "plain": SmallStrainElastic(density: 1000.0, bulk_modulus: 2e9, shear_modulus: 1e6),
    },
    bodies: [Body(name: "cube", material: "gel", shape: Box(min: (0, 0, 0), max: (0.006, 0.006, 0.006)), spacing: 0.001,
        damage: [LAW])],
    solver: Solver(end_time: 1e-6),
    output: Output(vtu: false),
)"#;

/// Uniaxial compression eps_xx = -1e-3 (correspondence gives this F exactly for an affine
/// field), so tr eps = -1e-3 and dev eps = diag(-2, 1, 1) / 3 * 1e-3, whose equivalent shear
/// strain is 2/3 * 1e-3: with a cracking strain of 1e-3 every point has c = 2/3.
fn compress(sim: &mut perimpact::Simulation) {
    let mut points = sim.world.resource_mut::<Points>();
    for i in 0..points.len() {
        let x = points.reference[i].x;
        points.position[i] = x + DVec3::new(-1e-3 * x.x, 0.0, 0.0);
    }
}

/// A damage law registered from outside reads a quantity only the material knows, through the
/// engine's open channel: the crack density the law sees is the material's, and it fails the
/// points above its limit and none below.
#[test]
fn a_damage_law_reads_a_quantity_its_material_publishes() {
    let registry = cracking_registry();
    for (limit, fails) in [(0.6, true), (0.7, false)] {
        let mut sim = sim_with(&CRACKING.replace("LAW", &format!("CrackLimit(limit: {limit})")), &registry, 1);
        compress(&mut sim);
        sim.evaluate();
        let cracks = sim.world.resource::<PointQuantities>().get("crack_density").unwrap().to_vec();
        assert!(cracks.iter().all(|c| (c - 2.0 / 3.0).abs() < 1e-9), "{:?}", &cracks[..3]);
        let failed = sim.world.resource::<perimpact::damage::ParticleFailure>().count();
        assert_eq!(failed, if fails { cracks.len() } else { 0 }, "limit {limit}");
    }
    // A scene whose laws read nothing has no quantity table at all.
    let sim = sim_with(SCENE, &registry, 1);
    assert!(sim.world.get_resource::<PointQuantities>().is_none());
}

/// Failure as the material defines it: the built-in `MaterialFailure` law fails a point when
/// the failure state its material publishes reaches the threshold, and the failed point then
/// carries what the material says (the pressure K * 1e-3 = 2 MPa it had in compression), not
/// the engine's default zero.
#[test]
fn a_material_defines_when_its_points_fail_and_what_they_then_carry() {
    let registry = cracking_registry();
    for (cracking_strain, fails) in [("5e-4", true), ("1e-3", false)] {
        let src = CRACKING
            .replace("LAW", "MaterialFailure(threshold: 1.0)")
            .replace("cracking_strain: 1e-3", &format!("cracking_strain: {cracking_strain}"));
        let mut sim = sim_with(&src, &registry, 1);
        compress(&mut sim);
        sim.evaluate();
        let n = sim.points().len();
        let failed = sim.world.resource::<perimpact::damage::ParticleFailure>().count();
        assert_eq!(failed, if fails { n } else { 0 }, "cracking strain {cracking_strain}");
        if fails {
            sim.evaluate();
            let expected = DMat3::from_diagonal(DVec3::splat(-2e9 * 1e-3));
            for p in &sim.world.resource::<StressTable>().p {
                assert!((*p - expected).abs().to_cols_array().iter().all(|d| *d < 1e-6 * 2e6), "{p}");
            }
        }
    }
}

/// A body whose material does not publish what its law reads is refused before the run, with
/// the body, the law, the quantity and what the material does publish.
#[test]
fn a_law_reading_a_quantity_the_material_lacks_is_a_located_error() {
    let registry = cracking_registry();
    let src = CRACKING.replace("LAW", "CrackLimit(limit: 0.5)").replace(r#"material: "gel""#, r#"material: "plain""#);
    let e = scene(&src, &registry).unwrap_err().to_string();
    assert!(
        e.contains("body 'cube'")
            && e.contains("damage[0]")
            && e.contains("CrackLimit damage reads the quantity 'crack_density'"),
        "{e}"
    );
    assert!(e.contains("it publishes: none"), "{e}");
}
