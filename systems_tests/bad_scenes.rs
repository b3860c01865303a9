//! Bad scenes give an error that says where, and nothing runs.

use crate::common::{STEEL, box_scene, scene};
use perimpact::build::discretise;
use perimpact::material::MaterialRegistry;
use perimpact::scene::{SceneError, apply_override};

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
    let s4 = apply_override(&s, "bodies.0.shape.max=(0.01, 0.006, 0.006)").unwrap();
    assert_ne!(s4.bodies[0].shape, s.bodies[0].shape);
    let e = apply_override(&s, "solver.end_tim=1").unwrap_err().to_string();
    assert!(e.contains("end_tim") && e.contains("end_time"), "{e}");
    let e = apply_override(&s, "solver.end_time=fast").unwrap_err().to_string();
    assert!(e.contains("does not fit"), "{e}");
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
