//! Fragments: the connected pieces of every body, at output cadence. Two particles are in one
//! piece when an intact bond (weight > 0) joins them, two FE nodes when an element holds both
//! (one not eroded, with a quadrature point that has not failed). Each fragment has its point count, mass, centre-of-mass velocity and kinetic
//! energy sum 1/2 m v^2 over its points (its own vibration and spin included, as fragment
//! kinetic energies are usually reported; the motion of its centre alone is
//! 1/2 mass |velocity|^2).

use super::OutputErrors;
use crate::correspondence::FamilyTable;
use crate::family::Families;
use crate::fe::FeBodies;
use crate::integrate::Clock;
use crate::points::{Bodies, Points};
use crate::stage::{EnginePlugin, OutputPhase, SimBuilder};
use bevy_ecs::prelude::*;
use glam::DVec3;
use std::fmt::Write;
use std::path::PathBuf;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fragment {
    /// Index of its body in `Bodies` (bonds and elements never join two bodies).
    pub body: u16,
    /// Its smallest row in `Points`, which names it from one analysis to the next as long as
    /// that point stays in it.
    pub first_row: u32,
    pub points: usize,
    pub mass: f64,
    /// Velocity of its centre of mass (m/s).
    pub velocity: DVec3,
    /// sum 1/2 m v^2 over its points (J).
    pub kinetic_energy: f64,
}

/// Root of `i` with path halving; roots are the smallest row of their set.
fn find(parent: &mut [u32], mut i: u32) -> u32 {
    while parent[i as usize] != i {
        let up = parent[parent[i as usize] as usize];
        parent[i as usize] = up;
        i = up;
    }
    i
}

fn union(parent: &mut [u32], a: u32, b: u32) {
    let (ra, rb) = (find(parent, a), find(parent, b));
    if ra != rb {
        parent[ra.max(rb) as usize] = ra.min(rb);
    }
}

/// The fragments of the current state, by mass (largest first; equal masses by first row).
/// Every sum runs over the fragment's points in row order, so the result does not depend on
/// the thread count.
/// `failed` is the failure flag of every material row, where damage laws keep one.
pub fn find_fragments(
    points: &Points,
    families: &Families,
    fe: Option<&FeBodies>,
    failed: Option<&[bool]>,
) -> Vec<Fragment> {
    let n = points.len();
    let mut parent: Vec<u32> = (0..n as u32).collect();
    for i in 0..families.rows() {
        for b in families.row(i) {
            let j = families.neighbours[b];
            if j as usize > i && families.weight[b] > 0.0 {
                union(&mut parent, i as u32, j);
            }
        }
    }
    for body in fe.map(|f| f.0.as_slice()).unwrap_or_default() {
        let nn = body.kind.nodes();
        let nq = body.quadrature_per_element();
        let holds = |e: usize| {
            let rows = body.rows.start + e * nq..body.rows.start + (e + 1) * nq;
            !body.eroded[e] && failed.is_none_or(|failed| rows.into_iter().any(|r| !failed[r]))
        };
        for (e, nodes) in body.connectivity.chunks(nn).enumerate() {
            if holds(e) {
                for &node in &nodes[1..] {
                    union(&mut parent, nodes[0], node);
                }
            }
        }
    }
    let mut slot = vec![u32::MAX; n];
    let mut fragments: Vec<Fragment> = Vec::new();
    let mut momentum: Vec<DVec3> = Vec::new();
    for i in 0..n {
        let root = find(&mut parent, i as u32) as usize;
        if slot[root] == u32::MAX {
            slot[root] = fragments.len() as u32;
            fragments.push(Fragment {
                body: points.body[i],
                first_row: i as u32,
                points: 0,
                mass: 0.0,
                velocity: DVec3::ZERO,
                kinetic_energy: 0.0,
            });
            momentum.push(DVec3::ZERO);
        }
        let k = slot[root] as usize;
        let (m, v) = (points.mass[i], points.velocity[i]);
        let f = &mut fragments[k];
        f.points += 1;
        f.mass += m;
        f.kinetic_energy += 0.5 * m * v.length_squared();
        momentum[k] += m * v;
    }
    for (f, p) in fragments.iter_mut().zip(momentum) {
        f.velocity = if f.mass > 0.0 { p / f.mass } else { DVec3::ZERO };
    }
    fragments.sort_by(|a, b| b.mass.total_cmp(&a.mass).then(a.first_row.cmp(&b.first_row)));
    fragments
}

/// The fragments of the latest output time.
#[derive(Resource, Debug, Clone, Default)]
pub struct FragmentTable(pub Vec<Fragment>);

impl FragmentTable {
    /// Fragments of at least `min_points` points.
    pub fn count(&self, min_points: usize) -> usize {
        self.0.iter().filter(|f| f.points >= min_points).count()
    }

    pub fn largest_mass(&self) -> f64 {
        self.0.first().map_or(0.0, |f| f.mass)
    }
}

pub fn analyse_fragments(
    points: Res<Points>,
    families: Res<FamilyTable>,
    fe: Option<Res<FeBodies>>,
    failure: Option<Res<crate::damage::ParticleFailure>>,
    mut table: ResMut<FragmentTable>,
) {
    table.0 = find_fragments(&points, &families.0, fe.as_deref(), failure.as_deref().map(|f| f.failed.as_slice()));
}

super::csv::partial_csv_resource!(
    /// Appends to `fragments.csv.partial`; `finish` renames it to `fragments.csv`.
    FragmentsWriter,
    "fragments.csv"
);

pub const FRAGMENTS_HEADER: &str = "time,rank,body,points,mass,vx,vy,vz,kinetic_energy";

/// Fragments written to fragments.csv need at least this many points.
#[derive(Resource, Debug, Clone, Copy)]
pub struct FragmentsFileMinimum(pub usize);

pub fn write_fragments(
    clock: Res<Clock>,
    table: Res<FragmentTable>,
    minimum: Res<FragmentsFileMinimum>,
    bodies: Res<Bodies>,
    mut writer: ResMut<FragmentsWriter>,
    mut errors: ResMut<OutputErrors>,
) {
    let mut text = String::new();
    for (rank, f) in table.0.iter().filter(|f| f.points >= minimum.0).enumerate() {
        let _ = writeln!(
            text,
            "{:e},{},{},{},{:e},{:e},{:e},{:e},{:e}",
            clock.time,
            rank + 1,
            bodies.0[f.body as usize].name,
            f.points,
            f.mass,
            f.velocity.x,
            f.velocity.y,
            f.velocity.z,
            f.kinetic_energy
        );
    }
    if let Err(e) = writer.append(|| FRAGMENTS_HEADER.to_string(), &text) {
        errors.0.push(format!("{}: {e}", writer.partial_path().display()));
    }
}

/// Fragment analysis at output cadence, for the fragment probes and (with a folder and
/// `min_points`) fragments.csv at history cadence.
pub struct FragmentsPlugin {
    pub file: Option<(PathBuf, usize)>,
}

impl EnginePlugin for FragmentsPlugin {
    fn name(&self) -> &'static str {
        "fragments"
    }

    fn build(&self, builder: &mut SimBuilder) {
        crate::rows::holds_no_rows(&mut builder.world, "fragments");
        builder.world.init_resource::<FragmentTable>();
        builder.schedule.add_systems(analyse_fragments.in_set(OutputPhase::Export).run_if(super::output_due));
        if let Some((dir, min_points)) = &self.file {
            builder.world.insert_resource(FragmentsWriter::new(dir.clone()));
            builder.world.insert_resource(FragmentsFileMinimum(*min_points));
            super::csv::register_checkpoint::<FragmentsWriter>(&mut builder.world, "fragments_file");
            builder.schedule.add_systems(write_fragments.in_set(OutputPhase::Write).run_if(super::history_due));
        }
    }
}
