//! fracture.csv: one row per broken bond, failed particle, eroded element, failed quadrature
//! point of a kept element and element converted into particles, read from the entities just
//! marked: time, kind (bond, point, element, quadrature_point, converted), the current position
//! (a bond's midpoint, the particle, the element's centroid, the quadrature point; a converted
//! element's centroid when it converted) and the body.

use super::OutputErrors;
use crate::family::Bond;
use crate::integrate::Clock;
use crate::lifecycle::{Broken, Eroded, Failed, FailedPoints, Lifecycle};
use crate::points::{Bodies, Element, PointId, Points};
use bevy_ecs::prelude::*;
use glam::DVec3;
use std::fmt::Write;

super::csv::partial_csv_resource!(
    /// Appends to `fracture.csv.partial`; `finish` renames it to `fracture.csv`.
    FractureLogWriter,
    "fracture.csv"
);

pub const FRACTURE_HEADER: &str = "time,kind,x,y,z,body";

/// Runs on the steps whose marking pass marked something, and at the start, so that a run
/// in which nothing breaks still has a log (its header).
pub fn fracture_log_due(lifecycle: Res<Lifecycle>, clock: Res<Clock>) -> bool {
    clock.step == 0 || !lifecycle.newly_marked.is_empty()
}

#[allow(clippy::too_many_arguments)]
pub fn write_fracture_log(
    mut lifecycle: ResMut<Lifecycle>,
    bonds: Query<(&Bond, &Broken)>,
    failed: Query<(&PointId, &Failed)>,
    eroded: Query<(&Element, &Eroded)>,
    partly_failed: Query<(&Element, &FailedPoints)>,
    clock: Res<Clock>,
    converted: Query<&crate::lifecycle::Converted>,
    ids: Query<&PointId>,
    points: Res<Points>,
    bodies: Res<Bodies>,
    mut writer: ResMut<FractureLogWriter>,
    mut errors: ResMut<OutputErrors>,
) {
    let row_of = |e: Entity| ids.get(e).expect("a marked entity's points have rows").0 as usize;
    let mut text = String::new();
    for entity in std::mem::take(&mut lifecycle.newly_marked) {
        let (time, kind, position, row) = if let Ok(c) = converted.get(entity) {
            let body = &bodies.0[c.body as usize].name;
            let p = c.centroid;
            let _ = writeln!(text, "{:e},converted,{:e},{:e},{:e},{body}", c.time, p.x, p.y, p.z);
            continue;
        } else if let Ok((bond, broken)) = bonds.get(entity) {
            let (a, b) = (row_of(bond.a), row_of(bond.b));
            (broken.time, "bond", 0.5 * (points.position[a] + points.position[b]), a)
        } else if let Ok((id, failed)) = failed.get(entity) {
            let i = id.0 as usize;
            (failed.time, "point", points.position[i], i)
        } else if let Ok((element, eroded)) = eroded.get(entity) {
            let rows: Vec<usize> = element.nodes.iter().map(|n| row_of(*n)).collect();
            let sum = rows.iter().fold(DVec3::ZERO, |s, &i| s + points.position[i]);
            (eroded.time, "element", sum / rows.len() as f64, rows[0])
        } else if let Ok((element, failed)) = partly_failed.get(entity) {
            // The element is marked once a step; its points of this step are the ones to log.
            let rows: Vec<usize> = element.nodes.iter().map(|n| row_of(*n)).collect();
            let body = &bodies.0[points.body[rows[0]] as usize].name;
            for &(q, time) in failed.0.iter().filter(|(_, t)| *t == clock.time) {
                let p = element.kind.at_quadrature_point(q as usize, rows.iter().map(|&i| points.position[i]));
                let _ = writeln!(text, "{time:e},quadrature_point,{:e},{:e},{:e},{body}", p.x, p.y, p.z);
            }
            continue;
        } else {
            continue;
        };
        let body = &bodies.0[points.body[row] as usize].name;
        let _ = writeln!(text, "{time:e},{kind},{:e},{:e},{:e},{body}", position.x, position.y, position.z);
    }
    if let Err(e) = writer.append(|| FRACTURE_HEADER.to_string(), &text) {
        errors.0.push(format!("{}: {e}", writer.partial_path().display()));
    }
}

/// Writes fracture.csv into `dir`; built with the lifecycle plugin, whose marks it reads.
pub struct FractureLogPlugin {
    pub dir: std::path::PathBuf,
}

impl crate::stage::EnginePlugin for FractureLogPlugin {
    fn name(&self) -> &'static str {
        "fracture_log"
    }

    fn build(&self, builder: &mut crate::stage::SimBuilder) {
        crate::rows::holds_no_rows(&mut builder.world, "fracture_log");
        builder.add_plugin(crate::lifecycle::LifecyclePlugin);
        builder.world.insert_resource(FractureLogWriter::new(self.dir.clone()));
        super::csv::register_checkpoint::<FractureLogWriter>(&mut builder.world, "fracture_log");
        builder
            .schedule
            .add_systems(write_fracture_log.in_set(crate::stage::OutputPhase::Write).run_if(fracture_log_due));
    }
}
