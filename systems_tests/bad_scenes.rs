//! Bad scenes give an error that says where, and nothing runs.

use crate::common::{STEEL, box_scene, scene};
use perimpact::build::discretise;
use perimpact::material::MaterialRegistry;
use perimpact::scene::{SceneError, apply_override, validate};

fn error_of(src: &str) -> SceneError {
    let registry = MaterialRegistry::with_builtin();
    match scene(src, &registry) {
        Err(e) => e,
        Ok(s) => discretise("test.ron", &s).err().expect("the scene should be rejected"),
    }
}

fn good() -> String {
    box_scene(STEEL, "steel", (6, 6, 6), "", "Solver(end_time: 1e-6)")
}

#[test]
fn syntax_error_is_located_by_line_and_column() {
    // Line 4 of the scene: `bodies` without its colon; the error points just after `bodies`,
    // where the colon should stand.
    let src = good().replace("bodies: [Body(", "bodies [Body(");
    let e = error_of(&src);
    let SceneError::Parse { file, line, column, .. } = &e else { panic!("expected a parse error, got {e}") };
    assert_eq!(file, "test.ron");
    assert_eq!((*line, *column), (4, 11), "{e}");
    assert!(e.to_string().starts_with("test.ron:4:11: Expected colon"), "{e}");
}

#[test]
fn unknown_field_is_named_and_located() {
    let src = good().replace("spacing: 0.001", "spaceing: 0.001");
    let e = error_of(&src);
    let SceneError::Parse { line, .. } = &e else { panic!("expected a parse error, got {e}") };
    assert_eq!(*line, 8, "{e}");
    assert!(e.to_string().contains("spaceing"), "{e}");
}

/// A value of the wrong type names its field, not only its line and column.
#[test]
fn a_value_of_the_wrong_type_names_its_field() {
    let src = good().replace("spacing: 0.001", r#"spacing: "fine""#);
    assert_ne!(src, good());
    let e = error_of(&src);
    let SceneError::Parse { line, .. } = &e else { panic!("expected a parse error, got {e}") };
    assert_eq!(*line, 8, "{e}");
    assert!(e.to_string().contains("field 'bodies[0].spacing': Expected float"), "{e}");
    // Inside a list entry read on its own (a probe) too.
    let src = good().replace(
        "solver:",
        r#"probes: [MeanVelocity(name: "v", body: "block", axis: 3)],
    solver:"#,
    );
    let e = error_of(&src).to_string();
    assert!(e.contains("probe MeanVelocity") && e.contains("axis'"), "{e}");
}

#[test]
fn unknown_material_name_lists_the_valid_ones() {
    let src = good().replace(r#"material: "steel""#, r#"material: "stel""#);
    let e = error_of(&src);
    let text = e.to_string();
    assert!(matches!(e, SceneError::Invalid { .. }), "{text}");
    assert!(text.contains("body 'block'") && text.contains("field 'material'"), "{text}");
    assert!(text.contains("unknown material 'stel'") && text.contains("steel"), "{text}");
}

#[test]
fn unknown_material_model_lists_the_registry_and_is_located() {
    let src = good().replace("LinearElastic(", "LinearElastik(");
    let e = error_of(&src);
    let text = e.to_string();
    let SceneError::Parse { line, column, .. } = &e else { panic!("expected a located error, got {text}") };
    // The model name stands on line 3, after `    materials: { "steel": `.
    let col_of_model = src.lines().nth(2).unwrap().find("LinearElastik").unwrap() + 1;
    assert_eq!((*line, *column), (3, col_of_model), "{text}");
    assert!(text.contains("LinearElastic") && text.contains("NeoHookean"), "{text}");
}

#[test]
fn negative_modulus_names_material_and_field() {
    let src = good().replace("youngs_modulus: 200e9", "youngs_modulus: -200e9");
    let text = error_of(&src).to_string();
    assert!(text.contains("material 'steel', field 'youngs_modulus'") && text.contains("positive"), "{text}");
}

#[test]
fn error_inside_material_parameters_is_located_in_the_file() {
    let src = good().replace("poisson_ratio: 0.3", "poisson_ration: 0.3");
    let e = error_of(&src);
    let SceneError::Parse { line, column, .. } = &e else { panic!("expected a parse error, got {e}") };
    assert_eq!(*line, 3, "{e}");
    let col_of_field = good().lines().nth(2).unwrap().find("poisson_ratio").unwrap() + 1;
    assert_eq!(*column, col_of_field, "{e}");
    assert!(e.to_string().contains("poisson_ration"), "{e}");
}

#[test]
fn horizon_with_too_few_neighbours_is_rejected_naming_the_field() {
    let src = good().replace("horizon_factor: 3.015", "horizon_factor: 0.9");
    let text = error_of(&src).to_string();
    assert!(
        text.contains("body 'block'") && text.contains("field 'horizon_factor'") && text.contains("0 neighbour"),
        "{text}"
    );
}

#[test]
fn empty_body_is_rejected_naming_the_body() {
    let src = good().replace(
        "shape: Box(min: (0.0, 0.0, 0.0), max: (0.006, 0.006, 0.006)),",
        "shape: Difference(base: Box(min: (0.0, 0.0, 0.0), max: (0.006, 0.006, 0.006)), subtract: [Sphere(center: (0.003, 0.003, 0.003), radius: 0.01)]),",
    );
    let text = error_of(&src).to_string();
    assert!(text.contains("body 'block'") && text.contains("empty body"), "{text}");
}

#[test]
fn out_of_range_numbers_are_rejected_before_anything_runs() {
    for (from, to, field) in [
        ("spacing: 0.001", "spacing: -0.001", "spacing"),
        ("spacing: 0.001", "spacing: 1e-9", "spacing"),
        ("horizon_factor: 3.015", "horizon_factor: 1e6", "horizon_factor"),
        ("end_time: 1e-6", "end_time: 0.0", "end_time"),
        ("Solver(end_time: 1e-6)", "Solver(end_time: 1e-6, safety_factor: 1.5)", "safety_factor"),
        ("Solver(end_time: 1e-6)", "Solver(end_time: 1e-6, time_step: 1.0)", "time_step"),
        ("poisson_ratio: 0.3", "poisson_ratio: 0.5", "poisson_ratio"),
        ("density: 7850.0", "density: NaN", "density"),
    ] {
        let src = good().replace(from, to);
        assert_ne!(src, good(), "replacement of {from} did not apply");
        let text = error_of(&src).to_string();
        assert!(text.contains(&format!("field '{field}'")), "{to}: {text}");
    }
}

#[test]
fn overrides_reach_nested_fields_and_reject_unknown_paths() {
    let registry = MaterialRegistry::with_builtin();
    let s = scene(&good(), &registry).unwrap();
    let s2 = apply_override(&s, "bodies.block.horizon_factor=4.0").unwrap();
    assert_eq!(s2.bodies[0].horizon_factor, 4.0);
    let s3 = apply_override(&s, "materials.steel.youngs_modulus=1e9").unwrap();
    assert_eq!(s3.materials["steel"].params["youngs_modulus"], 1e9);
    // A whole material, as the file writes it, model included; the registry then checks it.
    let lps =
        apply_override(&s, "materials.steel=LPS(density: 2440.0, youngs_modulus: 72e9, poisson_ratio: 0.3)").unwrap();
    assert_eq!(lps.materials["steel"].model, "LPS");
    assert_eq!(lps.materials["steel"].params["poisson_ratio"], 0.3);
    let bad = apply_override(&s, "materials.steel=LPS(density: 2440.0, youngs_modulus: 72e9)").unwrap();
    let e = validate("scene.ron", &bad, &registry).unwrap_err().to_string();
    assert!(e.contains("poisson_ratio") || e.contains("shear_modulus"), "{e}");
    let s4 = apply_override(&s, "bodies.0.shape.max=(0.01, 0.006, 0.006)").unwrap();
    assert_ne!(s4.bodies[0].shape, s.bodies[0].shape);
    let e = apply_override(&s, "solver.end_tim=1").unwrap_err().to_string();
    assert!(e.contains("end_tim") && e.contains("end_time"), "{e}");
    let e = apply_override(&s, "solver.end_time=fast").unwrap_err().to_string();
    assert!(e.contains("does not fit"), "{e}");
}

/// Values in the file's own RON form: enum variants (which keep their name), named structs
/// (which must not), options the file leaves out, and a misspelt variant refused.
#[test]
fn overrides_take_enum_variants_and_structs_as_the_file_writes_them() {
    use perimpact::geometry::Shape;
    use perimpact::scene::StabilisationSpec;
    let registry = MaterialRegistry::with_builtin();
    let s = scene(&good(), &registry).unwrap();
    let set = |a: &str| apply_override(&s, a).unwrap_or_else(|e| panic!("{a}: {e}"));
    let stabilised = set("bodies.block.stabilisation=Silling(coefficient: 0.5)");
    assert_eq!(stabilised.bodies[0].stabilisation, Some(StabilisationSpec::Silling { coefficient: 0.5 }));
    let sphere = set("bodies.block.shape=Sphere(center: (0.003, 0.003, 0.003), radius: 0.002)");
    assert_eq!(sphere.bodies[0].shape, Some(Shape::Sphere { center: glam::DVec3::splat(0.003), radius: 0.002 }));
    let scaled = set("solver.mass_scaling=MassScaling(minimum_step: 1e-9)");
    assert_eq!(scaled.solver.mass_scaling.unwrap().minimum_step, 1e-9);
    let contact = set("contact=Contact(distance_factor: 0.5)");
    assert_eq!(contact.contact.unwrap().distance_factor, 0.5);
    let e = apply_override(&s, "bodies.block.shape=Sphear(radius: 0.002)").unwrap_err().to_string();
    assert!(e.contains("does not fit"), "{e}");
    // A whole list of variants, as a study sweeping the impact speed writes it; brackets and
    // commas inside an element do not split it.
    use perimpact::scene::InitialVelocity;
    let moving = set("bodies.block.initial_velocity=[Uniform((0.0, 0.0, -150.0)), \
                      Rotation(center: (0.0, 0.0, 0.0), angular_velocity: (0.0, 0.0, 10.0)),]");
    assert_eq!(
        moving.bodies[0].initial_velocity,
        vec![
            InitialVelocity::Uniform(glam::DVec3::new(0.0, 0.0, -150.0)),
            InitialVelocity::Rotation { center: glam::DVec3::ZERO, angular_velocity: glam::DVec3::new(0.0, 0.0, 10.0) },
        ]
    );
    assert_eq!(set("bodies.block.initial_velocity=[]").bodies[0].initial_velocity, vec![]);
    // A variant's fields may themselves be unit variants (a damage law's options).
    let damaged = set("bodies.block.damage=[JohnsonCook(d1: -0.77, d2: 1.45, d3: -0.47, d4: 0.0, d5: 1.6, \
         triaxiality: FamilyAverage, nonpositive_failure_strain: NoDamage)]");
    let written = ron::ser::to_string(&damaged.bodies[0].damage).unwrap();
    assert!(written.contains("FamilyAverage") && written.contains("NoDamage"), "{written}");
    let e = apply_override(&s, "bodies.block.damage=[JohnsonCook(d1: 0.1, d2: 0.0, d3: 0.0, triaxiality: Everywhere)]")
        .unwrap_err();
    assert!(e.to_string().contains("does not fit"), "{e}");
    let e = apply_override(&s, "bodies.block.initial_velocity=[Uniform((0.0, 0.0, -1.0)), Spin(1.0)]").unwrap_err();
    assert!(e.to_string().contains("does not fit"), "{e}");
}

#[test]
fn bad_damage_laws_are_named_with_their_field() {
    let with =
        |law: &str| good().replace("horizon_factor: 3.015,", &format!("horizon_factor: 3.015, damage: [{law}],"));
    for (law, field) in [
        ("CriticalStretch(critical_stretch: -0.01)", "damage[0].critical_stretch"),
        ("CriticalStretch(critical_stretch: 0.01, alpha: -1.0)", "damage[0].alpha"),
        ("JohnsonCook(d1: 0.05, d2: -1.0, d3: 0.0)", "damage[0].d2"),
        ("JohnsonCook(d1: -0.5, d2: 0.2, d3: 0.0)", "damage[0].d1"),
        ("JohnsonCook(d1: 0.05, d2: 0.0, d3: 0.0, failure_damage: 1.5)", "damage[0].failure_damage"),
        ("JohnsonCook(d1: 0.05, d2: 0.0, d3: 0.0, reference_strain_rate: 0.0)", "damage[0].reference_strain_rate"),
    ] {
        let text = error_of(&with(law)).to_string();
        assert!(text.contains("body 'block'") && text.contains(&format!("field '{field}'")), "{law}: {text}");
    }
    // Johnson-Cook damage on an elastic material could never accumulate: it reads a plastic
    // strain the material does not publish.
    let text = error_of(&with("JohnsonCook(d1: 0.05, d2: 0.0, d3: 0.0)")).to_string();
    assert!(
        text.contains("field 'damage[0]'") && text.contains("reads the quantity 'equivalent_plastic_strain'"),
        "{text}"
    );
    // So does a law that fails points where the material says, on a material with no failure state.
    let text = error_of(&with("MaterialFailure(threshold: 1.0)")).to_string();
    assert!(text.contains("field 'damage[0]'") && text.contains("'failure_state'"), "{text}");
    let text = error_of(&with("MaterialFailure(threshold: 0.0)")).to_string();
    assert!(text.contains("field 'damage[0].threshold'"), "{text}");
    // A misspelt law is a located parse error naming it.
    let text = error_of(&with("CriticalStrech(critical_stretch: 0.01)")).to_string();
    assert!(text.contains("CriticalStrech") && text.contains("test.ron:"), "{text}");
    // A broken-bond probe on a body without damage can never read anything.
    let src = good().replace(
        "output: Output(vtu: false),",
        r#"output: Output(vtu: false), probes: [BrokenBondFraction(name: "b", body: "block")],"#,
    );
    let text = error_of(&src).to_string();
    assert!(text.contains("probe 'b'") && text.contains("no damage law"), "{text}");
}

/// A material can live in its own file; a missing file and an error inside one are located.
#[test]
fn material_files_are_read_relative_to_the_scene_and_their_errors_located() {
    let registry = MaterialRegistry::with_builtin();
    let dir = std::env::temp_dir().join(format!("perimpact-material-file-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("materials")).unwrap();
    std::fs::write(
        dir.join("materials/steel.ron"),
        "// steel\nLinearElastic(density: 7850.0, youngs_modulus: 200e9, poisson_ratio: 0.3)\n",
    )
    .unwrap();
    let scene_path = dir.join("scene.ron");
    let inline = good();
    let by_file = inline.replace(
        r#""steel": LinearElastic(density: 7850.0, youngs_modulus: 200e9, poisson_ratio: 0.3)"#,
        r#""steel": File("materials/steel.ron")"#,
    );
    assert_ne!(inline, by_file);
    std::fs::write(&scene_path, &by_file).unwrap();
    let from_file = perimpact::scene::load_scene(&scene_path, &[], &registry).unwrap();
    assert_eq!(from_file.materials, scene(&inline, &registry).unwrap().materials);

    std::fs::write(&scene_path, by_file.replace("steel.ron", "stele.ron")).unwrap();
    let text = perimpact::scene::load_scene(&scene_path, &[], &registry).unwrap_err().to_string();
    assert!(
        text.contains("cannot read material file") && text.contains("stele.ron") && text.contains("scene.ron:3:"),
        "{text}"
    );

    std::fs::write(
        dir.join("materials/steel.ron"),
        "// steel\nLinearElastic(density: 7850.0,\n youngs_modulus: 200e9, poisson: 0.3)\n",
    )
    .unwrap();
    std::fs::write(&scene_path, &by_file).unwrap();
    let text = perimpact::scene::load_scene(&scene_path, &[], &registry).unwrap_err().to_string();
    assert!(text.contains("steel.ron:3:") && text.contains("poisson"), "{text}");
    std::fs::remove_dir_all(&dir).unwrap();
}

// Bond models (PMB, LPS): their parameters and the body fields they cannot take.

const GLASS: &str = r#""glass": PMB(density: 2500.0, bulk_modulus: 40e9)"#;

fn bond_block(materials: &str, extra: &str) -> String {
    box_scene(materials, "glass", (6, 6, 6), extra, "Solver(end_time: 1e-6)")
}

/// Scenes that give a bond model what it cannot take are refused, naming material and field.
#[test]
fn bad_bond_model_parameters_are_located() {
    let registry = MaterialRegistry::with_builtin();
    let cases = [
        (r#""glass": PMB(density: 2500.0)"#, "field 'youngs_modulus'"),
        (r#""glass": PMB(density: 2500.0, youngs_modulus: 60e9, bulk_modulus: 40e9)"#, "field 'bulk_modulus'"),
        (r#""glass": PMB(density: 2500.0, youngs_modulus: 60e9, poisson_ratio: 0.3)"#, "field 'poisson_ratio'"),
        (r#""glass": PMB(density: -1.0, youngs_modulus: 60e9)"#, "field 'density'"),
        (r#""glass": PMB(density: 2500.0, bulk_modulus: -4e9)"#, "field 'bulk_modulus'"),
        (r#""glass": LPS(density: 2500.0, bulk_modulus: 40e9)"#, "field 'shear_modulus'"),
        (
            r#""glass": LPS(density: 2500.0, bulk_modulus: 40e9, shear_modulus: 2e9, poisson_ratio: 0.3)"#,
            "field 'poisson_ratio'",
        ),
        (r#""glass": LPS(density: 2500.0, youngs_modulus: 60e9, poisson_ratio: 0.5)"#, "field 'poisson_ratio'"),
        (r#""glass": LPS(density: 2500.0, shear_modulus: 0.0, bulk_modulus: 1e9)"#, "field 'shear_modulus'"),
    ];
    for (materials, place) in cases {
        let e = scene(&bond_block(materials, ""), &registry).err().expect("should be refused").to_string();
        assert!(e.contains("material 'glass'") && e.contains(place), "{materials}: {e}");
    }
    for extra in ["viscosity: Viscosity(newtonian: 10.0),", "stabilisation: Silling(coefficient: 0.1),"] {
        let e = scene(&bond_block(GLASS, extra), &registry).err().expect("should be refused").to_string();
        let field = extra.split(':').next().unwrap();
        assert!(e.contains("body 'block'") && e.contains(&format!("field '{field}'")), "{e}");
    }
}

// --- Rigid projectiles ---

fn with_sphere(sphere: &str) -> String {
    good().replace("solver:", &format!("projectiles: [{sphere}],\n    solver:"))
}

const SPHERE: &str = r#"RigidSphere(name: "ball", center: (0.003, 0.003, 0.01), radius: 0.002, velocity: (0, 0, -100), motion: Free(mass: 0.01), response: Decomposition(restitution: 1.0))"#;

#[test]
fn bad_projectiles_are_rejected_naming_the_projectile_and_field() {
    let base = scene(&with_sphere(SPHERE), &MaterialRegistry::with_builtin()).expect("the base sphere is valid");
    // Overrides reach a projectile by name, through its variants.
    let s = apply_override(&base, "projectiles.ball.response.restitution=0.25").unwrap();
    assert_eq!(s.projectiles[0].response, perimpact::scene::ContactResponse::Decomposition { restitution: 0.25 });
    let s = apply_override(&s, "projectiles.ball.motion.mass=0.02").unwrap();
    assert_eq!(s.projectiles[0].motion, perimpact::scene::ProjectileMotion::Free { mass: Some(0.02), density: None });
    for (from, to, field) in [
        ("radius: 0.002", "radius: 0.0", "radius"),
        ("radius: 0.002", "radius: NaN", "radius"),
        ("restitution: 1.0", "restitution: 1.5", "response.restitution"),
        ("Free(mass: 0.01)", "Free(mass: -1.0)", "motion.mass"),
        ("Free(mass: 0.01)", "Free(density: 0.0)", "motion.density"),
        ("Free(mass: 0.01)", "Free(mass: 0.01, density: 7850.0)", "motion"),
        ("Free(mass: 0.01)", "Free()", "motion"),
        ("Decomposition(restitution: 1.0)", "Penalty(stiffness: -5.0)", "response.stiffness"),
        ("Decomposition(restitution: 1.0)", "Penalty(stiffness: 1e8, exponent: 0.5)", "response.exponent"),
        ("Decomposition(restitution: 1.0)", "Penalty(stiffness: 1e8, exponent: NaN)", "response.exponent"),
        ("velocity: (0, 0, -100)", "velocity: (0, 0, inf)", "velocity"),
        ("radius: 0.002,", "radius: 0.002, release_gap: 0.0,", "release_gap"),
        // A curve drives a prescribed sphere only, and must be a valid table.
        ("radius: 0.002,", "radius: 0.002, curve: [(0.0, 0.0), (1e-5, 1.0)],", "curve"),
        ("Free(mass: 0.01)", "Prescribed, curve: [(1e-5, 0.0), (1e-5, 1.0)]", "curve"),
        ("name: \"ball\"", "name: \"../ball\"", "name"),
        // The sphere reaches down to z = 0.004 < 0.0055, the top particles of the block.
        ("center: (0.003, 0.003, 0.01)", "center: (0.003, 0.003, 0.006)", "center"),
    ] {
        let sphere = SPHERE.replace(from, to);
        assert_ne!(sphere, SPHERE, "replacement of {from} did not apply");
        let text = error_of(&with_sphere(&sphere)).to_string();
        assert!(text.contains(&format!("(projectiles[0]), field '{field}'")), "{to}: {text}");
    }
    let text = error_of(&with_sphere(&format!("{SPHERE}, {SPHERE}"))).to_string();
    assert!(text.contains("projectiles[1]") && text.contains("field 'name'"), "{text}");
    let src = with_sphere(SPHERE).replace(
        "output:",
        r#"probes: [ResidualVelocity(name: "v_res", projectile: "bal")],
    output:"#,
    );
    let text = error_of(&src).to_string();
    assert!(
        text.contains("probe 'v_res'") && text.contains("unknown projectile 'bal'") && text.contains("ball"),
        "{text}"
    );
}

#[test]
fn bad_contact_parameters_name_the_contact_field() {
    let with_contact = |contact: &str| {
        good().replace("output: Output(vtu: false),", &format!("output: Output(vtu: false),\n    contact: {contact},"))
    };
    assert!(error_of_or_none(&with_contact("Contact()")).is_none(), "the defaults are valid");
    for (contact, field) in [
        ("Contact(distance_factor: 1.0)", "distance_factor"),
        ("Contact(distance_factor: 0.0)", "distance_factor"),
        ("Contact(distance_factor: NaN)", "distance_factor"),
        ("Contact(stiffness: -1.0)", "stiffness"),
        ("Contact(stiffness: 1e3)", "stiffness"),
        ("Contact(skin: 0.0)", "skin"),
        ("Contact(skin: inf)", "skin"),
    ] {
        let text = error_of(&with_contact(contact)).to_string();
        assert!(text.starts_with(&format!("test.ron: contact, field '{field}': must lie in")), "{contact}: {text}");
    }
    // A misspelt field is located in the file, like every other.
    let src = with_contact("Contact(stifness: 1.0)");
    let line = src.lines().position(|l| l.contains("stifness")).unwrap() + 1;
    let e = error_of(&src);
    assert!(matches!(e, SceneError::Parse { line: l, .. } if l == line) && e.to_string().contains("stifness"), "{e}");
}

fn error_of_or_none(src: &str) -> Option<SceneError> {
    let registry = MaterialRegistry::with_builtin();
    match scene(src, &registry) {
        Err(e) => Some(e),
        Ok(s) => discretise("test.ron", &s).err(),
    }
}

/// FE bodies: what elements cannot have is refused naming the body and field, and a bad or
/// empty mesh is an error, never a panic.
#[test]
fn bad_finite_element_bodies_name_the_body_and_field() {
    let fe = |extra: &str| good().replace("horizon_factor: 3.015,", &format!("horizon_factor: 3.015, {extra}"));
    let cases = [
        // Without `elements` a mesh is a particle body's solid, which its shape would contradict.
        (fe("mesh: \"x.msh\","), "field 'mesh'", "either its `shape` or its Gmsh `mesh`"),
        (fe("elements: Tet10, stabilisation: Silling(coefficient: 0.1),"), "field 'stabilisation'", "remove the field"),
        (fe("elements: Tet4, damage: [CriticalStretch(critical_stretch: 0.01)],"), "field 'damage'", "JohnsonCook"),
        (
            fe("elements: Tet10,").replace(
                r#"LinearElastic(density: 7850.0, youngs_modulus: 200e9, poisson_ratio: 0.3)"#,
                "PMB(density: 7850.0, youngs_modulus: 200e9)",
            ),
            "field 'elements'",
            "bond model",
        ),
        (fe("elements: Tet10, mesh: \"assets/meshes/README.md\","), "field 'mesh'", "README.md"),
    ];
    for (src, field, hint) in &cases {
        let text = error_of(src).to_string();
        assert!(text.contains("body 'block'") && text.contains(field) && text.contains(hint), "{text}");
    }
    // A shape too small for a single cube meshes to nothing: an error naming the shape.
    // A shape no cube centre falls in (a thin shell) meshes to nothing: an error naming the shape.
    let src = fe("elements: Tet10,");
    let start = src.find("shape: Box(").unwrap();
    let end = start + src[start..].find(")),").unwrap() + 3;
    let shell = "shape: Difference(base: Sphere(center: (0.0005, 0.0005, 0.0005), radius: 0.0003), subtract: [Sphere(center: (0.0005, 0.0005, 0.0005), radius: 0.00029)]),";
    let tiny = format!("{}{shell}{}", &src[..start], &src[end..]);
    let text = error_of(&tiny).to_string();
    assert!(text.contains("field 'shape'") && text.contains("no Tet10 element"), "{text}");
}

#[test]
fn bad_mass_scaling_names_its_field_and_unknown_fields_are_located() {
    for bad in ["0.0", "-1e-9", "inf"] {
        let src = good().replace(
            "Solver(end_time: 1e-6)",
            &format!("Solver(end_time: 1e-6, mass_scaling: MassScaling(minimum_step: {bad}))"),
        );
        let text = error_of(&src).to_string();
        assert!(
            text.contains("solver, field 'mass_scaling.minimum_step'") && text.contains("positive"),
            "{bad}: {text}"
        );
    }
    let src =
        good().replace("Solver(end_time: 1e-6)", "Solver(end_time: 1e-6, mass_scaling: MassScaling(minimum: 1e-9))");
    let e = error_of(&src);
    assert!(matches!(e, SceneError::Parse { .. }) && e.to_string().contains("minimum"), "{e}");
}

#[test]
fn lattice_jitter_out_of_range_names_the_field() {
    for bad in ["0.5", "-0.1", "NaN"] {
        let src = good().replace("spacing: 0.001", &format!("spacing: 0.001, lattice_jitter: {bad}"));
        let text = error_of(&src).to_string();
        assert!(text.contains("body 'block'") && text.contains("field 'lattice_jitter'"), "{bad}: {text}");
    }
}

/// With a jittered lattice, a contact distance that reaches the nearest neighbours would push
/// apart every broken pair and shatter the body (the large disk did, at 0.9 with jitter 0.2).
#[test]
fn contact_reaching_jittered_neighbours_is_refused() {
    let src = good().replace("spacing: 0.001", "spacing: 0.001, lattice_jitter: 0.2").replace(
        "output: Output(vtu: false),",
        "output: Output(vtu: false),\n    contact: Contact(distance_factor: 0.9),",
    );
    let text = error_of(&src).to_string();
    assert!(
        text.contains("contact, field 'distance_factor'") && text.contains("body 'block'") && text.contains("0.600"),
        "{text}"
    );
    let fine = src.replace("distance_factor: 0.9", "distance_factor: 0.55");
    assert!(scene(&fine, &MaterialRegistry::with_builtin()).is_ok());
}

/// Validation goes on past the first problem: a scene wrong in its body, its solver and a probe
/// reports all three at once, each on its own line with its place, in scene order.
#[test]
fn every_independent_problem_of_a_scene_is_reported_at_once() {
    let src = good()
        .replace("horizon_factor: 3.015", "horizon_factor: 30.0")
        .replace("Solver(end_time: 1e-6)", "Solver(end_time: -1e-6)")
        .replace(
            "output: Output(vtu: false),",
            r#"output: Output(vtu: false), probes: [FieldMax(name: "m", body: "nobody", field: "von_mises")],"#,
        );
    let e = error_of(&src);
    let SceneError::Several(problems) = &e else { panic!("expected several problems, got {e}") };
    let text: Vec<String> = problems.iter().map(|p| p.to_string()).collect();
    assert_eq!(text.len(), 3, "{text:#?}");
    assert!(text[0].contains("body 'block' (bodies[0]), field 'horizon_factor'"), "{text:#?}");
    assert!(text[1].contains("solver, field 'end_time'"), "{text:#?}");
    assert!(text[2].contains("probe 'm' (probes[0]), field 'body'"), "{text:#?}");
    assert_eq!(e.to_string().lines().count(), 3, "{e}");
}

/// Going on past the first problem must not trip over it: a body with an unknown material and a
/// field probe on that body give the body's error, not a panic (found by scene_fuzz).
#[test]
fn a_probe_on_a_body_with_an_unknown_material_reports_the_body() {
    let src = good().replace(r#"material: "steel""#, r#"material: "stell""#).replace(
        "output: Output(vtu: false),",
        r#"output: Output(vtu: false), probes: [FieldMax(name: "m", body: "block", field: "von_mises")],"#,
    );
    let e = error_of(&src).to_string();
    assert!(e.contains("body 'block' (bodies[0]), field 'material'") && e.contains("unknown material 'stell'"), "{e}");
}
