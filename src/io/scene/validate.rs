//! Semantic checks of a parsed scene: every name resolves, every number is in range. The
//! checks that need the particles (empty bodies, too few neighbours) run when the scene is
//! discretised, still before any step (`build::discretise`).

use super::{Scene, SceneError};
use crate::cadence::STANDARD_FIELDS;
use crate::field_check::{FieldProblem, positive, valid_name};
use crate::geometry::{MAX_LATTICE_CELLS, lattice_cells};
use crate::material::MaterialRegistry;
use std::collections::BTreeSet;

/// What an FE body may and may not have, as (field, message).
fn check_elements(
    body: &super::BodySpec,
    info: &crate::material::MaterialInfo,
    model: &str,
) -> Result<(), (&'static str, String)> {
    let Some(kind) = body.elements else {
        return match (&body.shape, &body.mesh, &body.points) {
            (Some(_), Some(_), _) => Err((
                "mesh",
                "a particle body fills either its `shape` or its Gmsh `mesh` with a lattice: remove one".into(),
            )),
            (Some(_), None, Some(_)) | (None, Some(_), Some(_)) => Err((
                "points",
                "a particle body's points come from the `points` file alone: remove its `shape` or `mesh`".into(),
            )),
            (_, _, Some(_)) if body.lattice_jitter != 0.0 => Err((
                "lattice_jitter",
                "moves particles off a lattice; a `points` body has its points from the file: remove the field".into(),
            )),
            _ => Ok(()),
        };
    };
    if body.points.is_some() {
        return Err((
            "points",
            "a point file gives particles; an FE body's nodes come from its `mesh` or `shape`".into(),
        ));
    }
    if !info.correspondence {
        return Err((
            "elements",
            format!(
                "material '{}' is a {model} bond model, which has no stress tensor for {kind:?} elements to integrate; use a stress-from-F material",
                body.material
            ),
        ));
    }
    if body.lattice_jitter != 0.0 {
        return Err((
            "lattice_jitter",
            "moves particles off their lattice; an FE body has none: remove the field".into(),
        ));
    }
    if body.stabilisation.is_some() {
        return Err((
            "stabilisation",
            "zero-energy-mode control is for correspondence particles; fully integrated tets have no such modes: remove the field".into(),
        ));
    }
    if body.damage.iter().any(|d| matches!(d, crate::damage::DamageSpec::CriticalStretch { .. })) {
        return Err((
            "damage",
            "CriticalStretch breaks peridynamic bonds and elements have none; use JohnsonCook (elements erode when a quadrature point fails)".into(),
        ));
    }
    Ok(())
}

pub const MAX_HORIZON_FACTOR: f64 = 10.0;

/// A section's own problem, placed: `place` names the section and turns its field path into
/// the full place (`wall 'floor' (walls[0]), field 'motion.velocity'`).
fn placed(file: &str, place: impl Fn(&str) -> String) -> impl Fn(FieldProblem) -> SceneError {
    move |problem| SceneError::invalid(file, place(&problem.field), problem.message)
}

/// Every independent problem of a scene at once: each material, body, boundary, wall,
/// projectile and probe reports its first problem, and so do the solver, output and contact
/// sections, so one `check` lists all there is to fix. A single problem comes back as itself,
/// several as `SceneError::Several`.
pub fn validate(file: &str, scene: &Scene, registry: &MaterialRegistry) -> Result<(), SceneError> {
    let mut found = Vec::new();
    let keep = |result: Result<(), SceneError>, found: &mut Vec<SceneError>| {
        if let Err(e) = result {
            found.push(e);
        }
    };
    keep(validate_name(file, scene), &mut found);
    if scene.materials.is_empty() {
        found.push(SceneError::invalid(file, "field 'materials'", "at least one material is needed"));
    }
    let mut infos = std::collections::BTreeMap::new();
    for (name, decl) in &scene.materials {
        match material_info(file, registry, name, decl) {
            Ok(info) => {
                infos.insert(name.as_str(), info);
            }
            Err(e) => found.push(e),
        }
    }
    if scene.bodies.is_empty() {
        found.push(SceneError::invalid(file, "field 'bodies'", "at least one body is needed"));
    } else if scene.bodies.iter().all(|b| b.appears_at.is_some()) {
        found.push(SceneError::invalid(
            file,
            "field 'bodies'",
            "every body has `appears_at`; at least one must be there from the start",
        ));
    }
    let mut body_names = BTreeSet::new();
    let mut stable_dt = f64::INFINITY;
    for (index, body) in scene.bodies.iter().enumerate() {
        match validate_body(file, scene, registry, &infos, &mut body_names, index, body) {
            Ok(dt) => stable_dt = stable_dt.min(dt),
            Err(e) => found.push(e),
        }
    }
    let body_names: BTreeSet<&str> = scene.bodies.iter().map(|b| b.name.as_str()).collect();
    for (index, boundary) in scene.boundaries.iter().enumerate() {
        keep(validate_boundary(file, scene, &body_names, index, boundary), &mut found);
    }
    let mut wall_names = BTreeSet::new();
    for (index, wall) in scene.walls.iter().enumerate() {
        keep(validate_wall(file, &mut wall_names, index, wall), &mut found);
    }
    keep(validate_projectiles(file, scene), &mut found);
    keep(validate_solver(file, scene, stable_dt), &mut found);
    keep(validate_output(file, scene), &mut found);
    let mut probe_names = BTreeSet::new();
    for (index, probe) in scene.probes.iter().enumerate() {
        keep(validate_probe(file, scene, &infos, &mut probe_names, index, probe), &mut found);
    }
    keep(validate_scene_contact(file, scene), &mut found);
    match found.len() {
        0 => Ok(()),
        1 => Err(found.remove(0)),
        _ => Err(SceneError::Several(found)),
    }
}

fn validate_name(file: &str, scene: &Scene) -> Result<(), SceneError> {
    let err = |place: String, message: String| Err(SceneError::invalid(file, place, message));
    if !valid_name(&scene.name) {
        return err(
            "field 'name'".into(),
            format!(
                "'{}' must start with a letter or digit and hold only letters, digits, '_', '-' or '.' (it names the output folder)",
                scene.name
            ),
        );
    }
    Ok(())
}

fn material_info(
    file: &str,
    registry: &MaterialRegistry,
    name: &str,
    decl: &super::MaterialDecl,
) -> Result<crate::material::MaterialInfo, SceneError> {
    let kind = registry.get(&decl.model).ok_or_else(|| {
        SceneError::invalid(
            file,
            format!("material '{name}'"),
            format!("unknown model '{}'; registered models: {}", decl.model, registry.names().join(", ")),
        )
    })?;
    (kind.describe)(&decl.params).map_err(|e| super::material_error(file, name, &e))
}

/// One body's fields; its step length over its wave speed, for the fixed-step check.
fn validate_body<'a>(
    file: &str,
    scene: &Scene,
    registry: &MaterialRegistry,
    infos: &std::collections::BTreeMap<&str, crate::material::MaterialInfo>,
    body_names: &mut BTreeSet<&'a str>,
    index: usize,
    body: &'a super::BodySpec,
) -> Result<f64, SceneError> {
    let err = |place: String, message: String| Err(SceneError::invalid(file, place, message));
    let material_names = || scene.materials.keys().cloned().collect::<Vec<_>>().join(", ");
    let place = |field: &str| format!("body '{}' (bodies[{index}]), field '{field}'", body.name);
    if !valid_name(&body.name) {
        return err(
            place("name"),
            "must start with a letter or digit and hold only letters, digits, '_', '-' or '.'".into(),
        );
    }
    if !body_names.insert(body.name.as_str()) {
        return err(place("name"), "another body has this name".into());
    }
    let Some(info) = infos.get(body.material.as_str()) else {
        return err(
            place("material"),
            format!("unknown material '{}'; materials in this scene: {}", body.material, material_names()),
        );
    };
    if !positive(body.spacing) {
        return err(place("spacing"), format!("must be a positive length in metres, got {}", body.spacing));
    }
    check_elements(body, info, &scene.materials[&body.material].model)
        .map_err(|(f, m)| SceneError::invalid(file, place(f), m))?;
    let cells = match (&body.shape, &body.mesh) {
        (Some(shape), None) => {
            shape.validate().map_err(|m| SceneError::invalid(file, place("shape"), m))?;
            lattice_cells(shape, body.spacing)
        }
        // A mesh's lattice is counted against the limit once the mesh is read (build).
        (_, Some(_)) => 0.0,
        (None, None) if body.points.is_some() => 0.0,
        (None, None) => {
            return err(
                place("shape"),
                "is missing: every body needs a shape, a Gmsh `mesh` or (a particle body) a `points` file".into(),
            );
        }
    };
    if cells > MAX_LATTICE_CELLS {
        return err(
            place("spacing"),
            format!(
                "{:.3e} lattice cells over the shape's bounds, more than the limit of {MAX_LATTICE_CELLS:.0e}",
                cells
            ),
        );
    }
    // Under half a spacing no two particles can meet, whatever the pattern.
    if !(0.0..0.5).contains(&body.lattice_jitter) {
        return err(place("lattice_jitter"), format!("must lie in [0, 0.5), got {}", body.lattice_jitter));
    }
    // Above 10 spacings a family holds over 4000 bonds per particle: far beyond any
    // converged study, and enough to exhaust memory on a modest body.
    if !(body.horizon_factor > 0.0 && body.horizon_factor <= MAX_HORIZON_FACTOR) {
        return err(
            place("horizon_factor"),
            format!("must lie in (0, {MAX_HORIZON_FACTOR}], got {}", body.horizon_factor),
        );
    }
    validate_body_options(file, scene, registry, info, &place, body)?;
    // A Kuhn tet of a cube of size h has smallest altitude h / sqrt(2).
    let step_length = match body.elements {
        Some(kind) => kind.stable_length_factor() * body.spacing / 2f64.sqrt(),
        None => body.spacing,
    };
    Ok(step_length / info.wave_speed)
}

/// A body's optional physics: initial velocity, viscosity, zero-energy control, damage.
fn validate_body_options(
    file: &str,
    scene: &Scene,
    registry: &MaterialRegistry,
    info: &crate::material::MaterialInfo,
    place: &dyn Fn(&str) -> String,
    body: &super::BodySpec,
) -> Result<(), SceneError> {
    let err = |place: String, message: String| Err(SceneError::invalid(file, place, message));
    if let Some(t) = body.appears_at {
        let end = scene.solver.end_time;
        if !(t > 0.0 && t < end) {
            return err(place("appears_at"), format!("must lie after 0 and before the end time {end:e} s, got {t}"));
        }
        if body.elements.is_some() {
            return err(
                place("appears_at"),
                "only particle bodies can enter during a run; this one has `elements`".into(),
            );
        }
    }
    if let Some(update) = &body.reference_update {
        update.check().map_err(|(field, message)| {
            SceneError::invalid(file, place(&format!("reference_update.{field}")), message)
        })?;
        let refused = if body.elements.is_some() {
            Some(
                "an FE body has no families; its elements can convert into particles instead (`conversion`)"
                    .to_string(),
            )
        } else if !info.correspondence {
            Some(format!(
                "material '{}' is a bond model: its bonds' stretches count from the reference, which an update would reset",
                body.material
            ))
        } else if body.damage.iter().any(|d| matches!(d, crate::damage::DamageSpec::CriticalStretch { .. })) {
            Some("CriticalStretch damage counts stretches from the reference, which an update would reset".into())
        } else if body.appears_at.is_some() {
            Some("a body entering during the run cannot update its reference yet; remove one".into())
        } else if scene.bodies.iter().any(|b| b.conversion.is_some() && b.material == body.material) {
            Some(format!(
                "an FE body of material '{}' converts, and its particles bond to this body's, whose references would part",
                body.material
            ))
        } else {
            None
        };
        if let Some(message) = refused {
            return err(place("reference_update"), message);
        }
    }
    for v in &body.initial_velocity {
        let finite = match v {
            super::InitialVelocity::Uniform(u) => u.is_finite(),
            super::InitialVelocity::Rotation { center, angular_velocity } => {
                center.is_finite() && angular_velocity.is_finite()
            }
            super::InitialVelocity::LongitudinalMode { amplitude, .. } => amplitude.is_finite(),
        };
        if !finite {
            return err(place("initial_velocity"), "every component must be finite".into());
        }
    }
    let at = placed(file, place);
    if let Some(v) = &body.viscosity {
        v.check().map_err(|p| at(p.under("viscosity")))?;
    }
    if let Some(stabilisation) = &body.stabilisation {
        stabilisation.check().map_err(|p| at(p.under("stabilisation")))?;
    }
    for (k, law) in body.damage.iter().enumerate() {
        law.check()
            .map_err(|(field, message)| SceneError::invalid(file, place(&format!("damage[{k}].{field}")), message))?;
        let reads = law.reads().unwrap_or_else(|| match law {
            crate::damage::DamageSpec::Registered { law, params } => {
                registry.damage_law(law).map_or_else(Vec::new, |kind| (kind.reads)(params))
            }
            _ => Vec::new(),
        });
        if let Some(missing) = reads.iter().find(|q| !info.publishes.contains(q)) {
            let model = &scene.materials[&body.material].model;
            let published = if info.publishes.is_empty() { "none".to_string() } else { info.publishes.join(", ") };
            let hint = if *missing == crate::material::quantity::EQUIVALENT_PLASTIC_STRAIN {
                "; use a plastic material (J2Plasticity, JohnsonCook, ModifiedJohnsonCook) or CriticalStretch"
            } else {
                ""
            };
            return err(
                place(&format!("damage[{k}]")),
                format!(
                    "{} damage reads the quantity '{missing}', and material '{}' ({model}) does not publish it (it publishes: {published}){hint}",
                    law.name(),
                    body.material
                ),
            );
        }
    }
    if let Some(conversion) = &body.conversion {
        validate_conversion(file, info, place, body, conversion)?;
    }
    if body.element_failure.is_some() {
        if body.elements.is_none() {
            return err(
                place("element_failure"),
                "only an FE body (elements: Tet10 or Tet4) has elements; a failed particle carries no stress".into(),
            );
        }
        if body.damage.is_empty() {
            return err(
                place("element_failure"),
                "the body has no damage law, so none of its points fails; add one or remove the field".into(),
            );
        }
    }
    // Viscosity and zero-energy control act on the correspondence stress and F; a body of
    // a bond model (PMB, LPS) has neither.
    if !info.correspondence {
        let model = &scene.materials[&body.material].model;
        for (field, present) in
            [("viscosity", body.viscosity.is_some()), ("stabilisation", body.stabilisation.is_some())]
        {
            if present {
                return err(
                    place(field),
                    format!(
                        "material '{}' is a {model} bond model, which has no stress tensor for {field} to act on; remove the field",
                        body.material
                    ),
                );
            }
        }
    }
    Ok(())
}

/// An FE body's conversion into particles: its criteria, and what its particles need.
fn validate_conversion(
    file: &str,
    info: &crate::material::MaterialInfo,
    place: &dyn Fn(&str) -> String,
    body: &super::BodySpec,
    conversion: &crate::fe::conversion::ConversionSpec,
) -> Result<(), SceneError> {
    use crate::fe::conversion::ConversionCriterion;
    let err = |place: String, message: String| Err(SceneError::invalid(file, place, message));
    if body.elements.is_none() {
        return err(
            place("conversion"),
            "only an FE body (elements: Tet10 or Tet4) has elements to convert into particles".into(),
        );
    }
    conversion.check().map_err(|p| placed(file, place)(p.under("conversion")))?;
    if body.element_failure.is_some() {
        return err(
            place("element_failure"),
            "does nothing on a converting body: an element with a failed point becomes particles (the failed \
             ones among them fail); remove element_failure or conversion"
                .into(),
        );
    }
    for (k, criterion) in conversion.criteria().iter().enumerate() {
        let at = place(&format!("conversion.when[{k}]"));
        match criterion {
            ConversionCriterion::PlasticStrain(_)
                if !info.publishes.contains(&crate::material::quantity::EQUIVALENT_PLASTIC_STRAIN) =>
            {
                return err(at, format!("material '{}' publishes no equivalent plastic strain", body.material));
            }
            ConversionCriterion::Damage(_)
                if !body.damage.iter().any(|d| matches!(d, crate::damage::DamageSpec::JohnsonCook { .. })) =>
            {
                return err(at, "reads Johnson-Cook damage, and the body has no JohnsonCook damage law".into());
            }
            _ => {}
        }
    }
    for (k, law) in body.damage.iter().enumerate() {
        if !matches!(law, crate::damage::DamageSpec::JohnsonCook { .. }) {
            return err(
                place(&format!("damage[{k}]")),
                format!(
                    "{} damage is not carried to the particles of a converting body yet (JohnsonCook is)",
                    law.name()
                ),
            );
        }
    }
    for (field, present) in [("viscosity", body.viscosity.is_some()), ("stabilisation", body.stabilisation.is_some())] {
        if present {
            return err(
                place(field),
                format!("is not carried to the particles of a converting body yet; remove {field} or conversion"),
            );
        }
    }
    Ok(())
}

/// Why a body that enters during the run cannot be named where `what` from the start.
fn later_body(body: &super::BodySpec, t: f64, what: &str) -> String {
    format!("body '{}' enters the run at t = {t:e} s (`appears_at`), and {what} from the start", body.name)
}

fn validate_boundary(
    file: &str,
    scene: &Scene,
    body_names: &BTreeSet<&str>,
    index: usize,
    boundary: &super::Boundary,
) -> Result<(), SceneError> {
    let err = |place: String, message: String| Err(SceneError::invalid(file, place, message));
    let body_list = || scene.bodies.iter().map(|b| b.name.clone()).collect::<Vec<_>>().join(", ");
    let place = |field: &str| format!("boundaries[{index}], field '{field}'");
    if !body_names.contains(boundary.body()) {
        return err(place("body"), format!("unknown body '{}'; bodies: {}", boundary.body(), body_list()));
    }
    if let Some((body, t)) =
        scene.bodies.iter().find_map(|b| b.appears_at.filter(|_| b.name == boundary.body()).map(|t| (b, t)))
    {
        return err(place("body"), later_body(body, t, "boundaries hold bodies"));
    }
    boundary.region().validate().or_else(|m| err(place("region"), m))?;
    if let Some(curve) = boundary.curve() {
        curve.check().or_else(|m| err(place("curve"), m))?;
    }
    if !boundary.velocity().is_finite() {
        return err(place("velocity"), "must be finite".into());
    }
    Ok(())
}

fn validate_wall<'a>(
    file: &str,
    wall_names: &mut BTreeSet<&'a str>,
    index: usize,
    wall: &'a super::WallSpec,
) -> Result<(), SceneError> {
    let place = |field: &str| format!("wall '{}' (walls[{index}]), field '{field}'", wall.name);
    wall.check().map_err(placed(file, place))?;
    if !wall_names.insert(wall.name.as_str()) {
        return Err(SceneError::invalid(file, place("name"), crate::wall::NAME_RULE));
    }
    Ok(())
}

fn validate_solver(file: &str, scene: &Scene, stable_dt: f64) -> Result<(), SceneError> {
    let err = |place: String, message: String| Err(SceneError::invalid(file, place, message));
    let solver = &scene.solver;
    if !positive(solver.end_time) {
        return err(
            "solver, field 'end_time'".into(),
            format!("must be a positive time in seconds, got {}", solver.end_time),
        );
    }
    if !(solver.safety_factor > 0.0 && solver.safety_factor <= 1.0) {
        return err(
            "solver, field 'safety_factor'".into(),
            format!("must lie in (0, 1], got {}", solver.safety_factor),
        );
    }
    if let Some(dt) = solver.time_step {
        if !positive(dt) {
            return err("solver, field 'time_step'".into(), format!("must be positive, got {dt}"));
        }
        let limit = solver.safety_factor * stable_dt;
        if dt > limit {
            return err(
                "solver, field 'time_step'".into(),
                format!("{dt:.4e} s exceeds safety_factor x stable step = {limit:.4e} s"),
            );
        }
    }
    if let Some(limit) = solver.max_balance_error
        && !positive(limit)
    {
        return err("solver, field 'max_balance_error'".into(), format!("must be a positive fraction, got {limit}"));
    }
    if let Some(scaling) = &solver.mass_scaling {
        scaling.check().map_err(|p| placed(file, |f| format!("solver, field '{f}'"))(p.under("mass_scaling")))?;
    }
    if solver.max_steps == Some(0) {
        return err("solver, field 'max_steps'".into(), "must be at least 1".into());
    }
    Ok(())
}

fn validate_output(file: &str, scene: &Scene) -> Result<(), SceneError> {
    let err = |place: String, message: String| Err(SceneError::invalid(file, place, message));
    for (field, value) in
        [("frame_interval", scene.output.frame_interval), ("history_interval", scene.output.history_interval)]
    {
        if let Some(v) = value
            && !positive(v)
        {
            return err(format!("output, field '{field}'"), format!("must be a positive time, got {v}"));
        }
    }
    if let Some(fragments) = &scene.output.fragments
        && fragments.min_points == 0
    {
        return err("output, field 'fragments.min_points'".into(), "must be at least 1 (points a fragment has)".into());
    }
    Ok(())
}

/// A probe's own fields, and what it names of the rest of the scene: its body (and the field
/// it reads there), wall or projectile.
fn validate_probe<'a>(
    file: &str,
    scene: &Scene,
    infos: &std::collections::BTreeMap<&str, crate::material::MaterialInfo>,
    probe_names: &mut BTreeSet<&'a str>,
    index: usize,
    probe: &'a super::ProbeSpec,
) -> Result<(), SceneError> {
    let err = |place: String, message: String| Err(SceneError::invalid(file, place, message));
    let body_list = || scene.bodies.iter().map(|b| b.name.clone()).collect::<Vec<_>>().join(", ");
    let place = |field: &str| format!("probe '{}' (probes[{index}]), field '{field}'", probe.name());
    probe.check().map_err(placed(file, place))?;
    if !probe_names.insert(probe.name()) {
        return err(place("name"), crate::output::probe_spec::name_rule());
    }
    if let super::ProbeSpec::WallForce { wall, .. }
    | super::ProbeSpec::WallImpulse { wall, .. }
    | super::ProbeSpec::WallDisplacement { wall, .. } = probe
    {
        if !scene.walls.iter().any(|w| &w.name == wall) {
            let walls: Vec<&str> = scene.walls.iter().map(|w| w.name.as_str()).collect();
            return err(place("wall"), format!("unknown wall '{wall}'; walls: {}", walls.join(", ")));
        }
        return Ok(());
    }
    if let super::ProbeSpec::ReactionForce { boundary, .. } = probe {
        if *boundary >= scene.boundaries.len() {
            return err(
                place("boundary"),
                format!(
                    "the scene has {} boundar{} (numbered from 0), so there is no boundary {boundary}",
                    scene.boundaries.len(),
                    if scene.boundaries.len() == 1 { "y" } else { "ies" }
                ),
            );
        }
        return Ok(());
    }
    if matches!(probe, super::ProbeSpec::Registered { .. }) || probe.reads_fragments() {
        return Ok(());
    }
    if let Some(projectile) = probe.projectile() {
        if !scene.projectiles.iter().any(|p| p.name == projectile) {
            let names: Vec<&str> = scene.projectiles.iter().map(|p| p.name.as_str()).collect();
            return err(
                place("projectile"),
                format!("unknown projectile '{projectile}'; projectiles: {}", names.join(", ")),
            );
        }
        return Ok(());
    }
    let body_name = probe.body().unwrap_or_default();
    let Some(body) = scene.bodies.iter().find(|b| b.name == body_name) else {
        return err(place("body"), format!("unknown body '{body_name}'; bodies: {}", body_list()));
    };
    if let Some(t) = body.appears_at {
        return err(place("body"), later_body(body, t, "probes read bodies"));
    }
    if let Some(field) = probe.field() {
        // A body whose material is unknown or invalid is reported with the body; its
        // fields cannot be known, so the probe's field is not judged.
        if let Some(info) = infos.get(body.material.as_str()) {
            let extra = info.fields;
            let damage = crate::damage::field_names(&body.damage);
            if !STANDARD_FIELDS.contains(&field) && !extra.contains(&field) && !damage.contains(&field) {
                let valid: Vec<&str> =
                    STANDARD_FIELDS.iter().chain(extra.iter()).chain(damage.iter()).copied().collect();
                return err(
                    place("field"),
                    format!("unknown field '{field}' for body '{}'; valid: {}", body.name, valid.join(", ")),
                );
            }
        }
    }
    if probe.reads_a_face() && body.elements.is_some() {
        return err(
            place("body"),
            format!("body '{}' is made of finite elements; this probe reads particles", body.name),
        );
    }
    if matches!(probe, super::ProbeSpec::BrokenBondFraction { .. }) && body.damage.is_empty() {
        return err(
            place("body"),
            format!("body '{}' has no damage law, so no bond ever breaks; add `damage: [...]` to it", body.name),
        );
    }
    Ok(())
}

fn validate_scene_contact(file: &str, scene: &Scene) -> Result<(), SceneError> {
    let err = |place: String, message: String| Err(SceneError::invalid(file, place, message));
    if let Some(contact) = &scene.contact {
        contact.check().map_err(placed(file, |f| format!("contact, field '{f}'")))?;
        // A jittered lattice brings neighbours as close as (1 - 2 jitter) spacings: a contact
        // distance beyond that pushes apart every pair whose bond breaks, which breaks the bonds
        // around them, and the body shatters.
        for body in scene.bodies.iter().filter(|b| b.lattice_jitter > 0.0) {
            let closest = 1.0 - 2.0 * body.lattice_jitter;
            if contact.distance_factor >= closest {
                return err(
                    "contact, field 'distance_factor'".into(),
                    format!(
                        "{} reaches the nearest neighbours of body '{}', whose lattice_jitter {} leaves them {closest:.3} spacings apart; use a distance_factor below {closest:.3}",
                        contact.distance_factor, body.name, body.lattice_jitter
                    ),
                );
            }
        }
    }
    Ok(())
}

// --- Rigid projectiles ---

/// Every projectile's own fields, and that their names are unique. That none starts
/// overlapping a body needs the particles and is checked in `build::discretise`.
fn validate_projectiles(file: &str, scene: &Scene) -> Result<(), SceneError> {
    let mut names = BTreeSet::new();
    for (index, p) in scene.projectiles.iter().enumerate() {
        let place = |field: &str| format!("projectile '{}' (projectiles[{index}]), field '{field}'", p.name);
        p.check().map_err(placed(file, place))?;
        if !names.insert(p.name.as_str()) {
            return Err(SceneError::invalid(file, place("name"), crate::projectile::NAME_RULE));
        }
    }
    Ok(())
}
