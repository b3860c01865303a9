//! Selective mass scaling (LS-DYNA's DT2MS < 0): where the step of a material point, which
//! follows its smallest principal stretch, would fall below the scene's minimum, the points it
//! moves get more mass, enough to hold its step at that minimum.
//!
//! A Lagrangian impact spends most of its steps on a few squashed material points (the centre
//! of a Taylor bar's impact face reaches a stretch of 0.07); scaling only those trades a
//! little inertia where the material barely moves for most of the steps. Velocities are kept
//! when mass is added (as LS-DYNA does), so the added mass brings kinetic energy, booked as
//! external work so the balance still closes, and momentum; the summary reports the mass added
//! to each body, so every result says what it cost in physics as well as in time.
//!
//! Only a point's own stable step is raised, which is what Gershgorin's bound on the largest
//! frequency of M^-1 K asks (row i is divided by m_i). A particle's row moves the particle; a
//! quadrature point's row moves its element's nodes, and sees the smallest mass ratio among
//! them. The stress update of the materials (`material::stress_update`) caps each row's wave
//! speed with `capped_speed` and leaves what the row needs in `MassScaling::row_needed`; the
//! masses change once per step, in `Stage::Finalise`, before the energies and the next step are
//! formed.

use crate::energy::EnergyLedger;
use crate::fe::FeBodies;
use crate::integrate::Clock;
use crate::points::{Bodies, Points};
use crate::stage::{EnginePlugin, FinalisePhase, SimBuilder};
use bevy_ecs::prelude::*;

/// `MassScaling(minimum_step: 2e-9)`: LS-DYNA's DT2MS < 0. Every material point (particle or
/// quadrature point) whose own stable step, times the safety factor, would fall below
/// `minimum_step` gives its points the mass that holds it there; velocities are kept, so the
/// added mass brings kinetic energy (booked as external work) and momentum.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename = "MassScaling", deny_unknown_fields)]
pub struct MassScalingSpec {
    /// The smallest step the run takes (s), the safety factor included.
    pub minimum_step: f64,
}

impl MassScalingSpec {
    pub fn check(&self) -> crate::field_check::FieldCheck {
        if !crate::field_check::positive(self.minimum_step) {
            return crate::field_check::fail(
                "minimum_step",
                format!("must be a positive time in seconds, got {}", self.minimum_step),
            );
        }
        Ok(())
    }
}

#[derive(Resource, Debug, Clone)]
pub struct MassScaling {
    /// The smallest step the run takes (s), the safety factor included.
    pub minimum_step: f64,
    /// Per body: the wave speed at which a row's step is `minimum_step`.
    pub speed_cap: Vec<f64>,
    /// Per material row: the mass ratio its step sees now (the smallest of its points').
    pub row_ratio: Vec<f64>,
    /// Per material row: the ratio it asked for in this step's stress update (0: none).
    pub row_needed: Vec<f64>,
    /// Per point: current mass over starting mass.
    pub point_ratio: Vec<f64>,
    pub initial_mass: Vec<f64>,
    /// Points moved by each material row (CSR): row r moves `row_points[row_offsets[r]..]`.
    row_offsets: Vec<u32>,
    row_points: Vec<u32>,
    /// Its transpose: the rows that move point p are `point_rows[point_offsets[p]..]`.
    point_offsets: Vec<u32>,
    point_rows: Vec<u32>,
    /// Kinetic energy the added mass brought (J).
    pub added_energy: f64,
    /// Per body: the mass the scaling has added to its points (kg). Kept as it is added, so it
    /// stays true when rows change (a node's added mass that goes to converted particles, a
    /// retired particle that takes its mass away: the topology books what leaves).
    pub added_per_body: Vec<f64>,
}

/// A row's wave speed as its step sees it with its mass ratio, and the ratio it needs (0 when
/// it needs none) for that speed to stay at `cap`, where the step is the minimum.
pub fn capped_speed(speed: f64, ratio: f64, cap: f64) -> (f64, f64) {
    let seen = speed / ratio.sqrt();
    if seen > cap { (cap, (speed / cap).powi(2)) } else { (seen, 0.0) }
}

impl MassScaling {
    fn row(&self, r: usize) -> &[u32] {
        &self.row_points[self.row_offsets[r] as usize..self.row_offsets[r + 1] as usize]
    }

    /// Mass the scaling has added to the points of body `body` so far (kg).
    pub fn added_mass(&self, body: usize) -> f64 {
        self.added_per_body.get(body).copied().unwrap_or(0.0)
    }

    /// Mass the scaling has added so far, all bodies (kg).
    pub fn total_added_mass(&self) -> f64 {
        self.added_per_body.iter().sum()
    }

    fn refresh_row(&mut self, r: usize) {
        self.row_ratio[r] = self.row(r).iter().map(|p| self.point_ratio[*p as usize]).fold(f64::INFINITY, f64::min);
    }

    fn refresh_row_ratios(&mut self) {
        for r in 0..self.row_ratio.len() {
            self.refresh_row(r);
        }
    }
}

/// Raises the masses the rows asked for, keeping velocities; books the kinetic energy the
/// added mass brings as external work (at the priming pass the initial energy takes it).
fn apply_mass_scaling(
    clock: Res<Clock>,
    mut scaling: ResMut<MassScaling>,
    mut points: ResMut<Points>,
    mut ledger: ResMut<EnergyLedger>,
) {
    let s = &mut *scaling;
    let Points { mass, velocity, body, .. } = &mut *points;
    let mut added = 0.0;
    let mut changed = Vec::new();
    for r in 0..s.row_needed.len() {
        let needed = std::mem::take(&mut s.row_needed[r]);
        if needed <= s.row_ratio[r] {
            continue;
        }
        for k in s.row_offsets[r] as usize..s.row_offsets[r + 1] as usize {
            let p = s.row_points[k] as usize;
            if needed > s.point_ratio[p] {
                let gained = s.initial_mass[p] * (needed - s.point_ratio[p]);
                added += 0.5 * gained * velocity[p].length_squared();
                s.added_per_body[body[p] as usize] += gained;
                s.point_ratio[p] = needed;
                mass[p] = s.initial_mass[p] * needed;
                changed.push(p);
            }
        }
    }
    // Only the rows that move a point whose mass changed see a new ratio.
    for p in changed {
        for k in s.point_offsets[p] as usize..s.point_offsets[p + 1] as usize {
            s.refresh_row(s.point_rows[k] as usize);
        }
    }
    s.added_energy += added;
    if !clock.priming {
        ledger.external_work += added;
    }
}

/// Per body: the wave speed at which a row's step is `minimum_step` (`finalise` divides the
/// spacing by the speed times the body's stabilisation factor).
fn speed_caps(world: &World, minimum_step: f64) -> Vec<f64> {
    let safety = world.resource::<Clock>().safety_factor;
    world.resource::<Bodies>().0.iter().map(|b| safety * b.spacing / (minimum_step * b.stiffening)).collect()
}

type Csr = (Vec<u32>, Vec<u32>);

/// The points each material row moves and, transposed, the rows that move each point (both
/// CSR). A row moves its own point, unless it is an element's quadrature point, which moves
/// its element's nodes (material rows below `points` are the points' own, during a run too).
fn rows_and_points(world: &World, points: usize, rows: usize) -> (Vec<u32>, Vec<u32>, Vec<u32>, Vec<u32>) {
    let mut moved: Vec<Vec<u32>> = (0..rows).map(|r| if r < points { vec![r as u32] } else { vec![] }).collect();
    if let Some(fe) = world.get_resource::<FeBodies>() {
        for body in &fe.0 {
            let (nn, nq) = (body.kind.nodes(), body.quadrature_per_element());
            for (k, row) in body.rows.clone().enumerate() {
                let e = k / nq;
                moved[row] = body.connectivity[e * nn..(e + 1) * nn].to_vec();
            }
        }
    }
    let mut row_offsets = vec![0u32];
    let mut row_points = Vec::new();
    for m in moved {
        row_points.extend(m);
        row_offsets.push(row_points.len() as u32);
    }
    let (point_offsets, point_rows) = transpose(&row_offsets, &row_points, points);
    (row_offsets, row_points, point_offsets, point_rows)
}

fn transpose(row_offsets: &[u32], row_points: &[u32], points: usize) -> Csr {
    let mut point_offsets = vec![0u32; points + 1];
    for p in row_points {
        point_offsets[*p as usize + 1] += 1;
    }
    for p in 0..points {
        point_offsets[p + 1] += point_offsets[p];
    }
    let mut fill = point_offsets.clone();
    let mut point_rows = vec![0u32; row_points.len()];
    for r in 0..row_offsets.len() - 1 {
        for p in &row_points[row_offsets[r] as usize..row_offsets[r + 1] as usize] {
            point_rows[fill[*p as usize] as usize] = r as u32;
            fill[*p as usize] += 1;
        }
    }
    (point_offsets, point_rows)
}

/// Rows added and retired (a body spawned, elements converted into particles): each point
/// keeps its mass ratio (an added point starts unscaled), its unscaled mass is its mass now
/// over that ratio (a node that gave part of its mass to converted particles keeps the rest,
/// scaled as before), and the row-point maps and speed caps are formed anew. The engine has
/// moved `Points` and the bodies already.
fn follow_rows(world: &mut World, change: &crate::rows::RowChange) {
    // The row counts from the change itself: the material tables' follower may come after this
    // one. The FE bodies' follower comes before (FiniteElementPlugin is built with the tables,
    // mass scaling later, as a section), so `rows_and_points` reads their moved rows.
    let (points, rows) = (change.points.new_len(), change.material.new_len());
    let (row_offsets, row_points, point_offsets, point_rows) = rows_and_points(world, points, rows);
    let speed_cap = speed_caps(world, world.resource::<MassScaling>().minimum_step);
    let bodies = world.resource::<Bodies>().0.len();
    let mut ratio = std::mem::take(&mut world.resource_mut::<MassScaling>().point_ratio);
    change.points.table(&mut ratio, 1.0);
    let mass = &mut world.resource_mut::<Points>().mass;
    let initial_mass: Vec<f64> = mass.iter().zip(&ratio).map(|(m, r)| m / r).collect();
    // The mass is its unscaled part times the ratio, as every later step and a resumed run form it.
    for (m, (m0, r)) in mass.iter_mut().zip(initial_mass.iter().zip(&ratio)) {
        *m = m0 * r;
    }
    let mut s = world.resource_mut::<MassScaling>();
    s.speed_cap = speed_cap;
    (s.row_ratio, s.row_needed) = (vec![1.0; rows], vec![0.0; rows]);
    (s.point_ratio, s.initial_mass) = (ratio, initial_mass);
    (s.row_offsets, s.row_points, s.point_offsets, s.point_rows) = (row_offsets, row_points, point_offsets, point_rows);
    s.added_per_body.resize(bodies, 0.0);
    s.refresh_row_ratios();
}

pub struct MassScalingPlugin {
    pub minimum_step: f64,
}

impl EnginePlugin for MassScalingPlugin {
    fn name(&self) -> &'static str {
        "mass_scaling"
    }

    fn build(&self, builder: &mut SimBuilder) {
        let world = &mut builder.world;
        let initial_mass = world.resource::<Points>().mass.clone();
        let rows = crate::correspondence::material_row_count(world);
        let (row_offsets, row_points, point_offsets, point_rows) = rows_and_points(world, initial_mass.len(), rows);
        world.insert_resource(MassScaling {
            minimum_step: self.minimum_step,
            speed_cap: speed_caps(world, self.minimum_step),
            row_ratio: vec![1.0; rows],
            row_needed: vec![0.0; rows],
            point_ratio: vec![1.0; initial_mass.len()],
            initial_mass,
            row_offsets,
            row_points,
            point_offsets,
            point_rows,
            added_energy: 0.0,
            added_per_body: vec![0.0; world.resource::<Bodies>().0.len()],
        });
        crate::rows::follow(world, "mass_scaling", follow_rows);
        // The unscaled masses change only with the rows (a node that gives mass to converted
        // particles), so they are saved with the ratios.
        crate::checkpoint::register::<(Vec<f64>, f64, Vec<f64>, Vec<f64>)>(
            world,
            "mass_scaling",
            |w| {
                let s = w.resource::<MassScaling>();
                (s.point_ratio.clone(), s.added_energy, s.initial_mass.clone(), s.added_per_body.clone())
            },
            |w, (ratio, energy, initial, added)| {
                let mut s = w.resource_mut::<MassScaling>();
                (s.point_ratio, s.added_energy, s.initial_mass, s.added_per_body) = (ratio, energy, initial, added);
                s.refresh_row_ratios();
                let mass: Vec<f64> = s.initial_mass.iter().zip(&s.point_ratio).map(|(m, r)| m * r).collect();
                w.resource_mut::<Points>().mass = mass;
            },
        );
        builder.schedule.add_systems(apply_mass_scaling.in_set(FinalisePhase::MassScaling));
    }
}

#[cfg(test)]
mod tests {
    use super::capped_speed;

    #[test]
    fn capped_speed_asks_for_the_mass_that_holds_the_cap() {
        // Below the cap nothing is asked; the ratio already there slows the row down.
        assert_eq!(capped_speed(3.0, 4.0, 2.0), (1.5, 0.0));
        // Above it: speed / sqrt(needed) is the cap (wave speed scales as 1/sqrt(mass)).
        let (seen, needed) = capped_speed(6.0, 1.0, 2.0);
        assert_eq!(seen, 2.0);
        assert!((6.0 / needed.sqrt() - 2.0).abs() < 1e-15, "{needed}");
    }
}
