//! Changing the world during a run: a body added at t > 0, points retired.
//!
//! A change is made between steps. The engine's own tables (`Points`, `Constraints`,
//! `Bodies`, the family table, the point entities) are changed here first; then every plugin
//! moves its per-row tables with the function it registered in `rows` (which may read the new
//! engine tables, to fill the rows added). Mass, momentum and kinetic energy that enter or
//! leave with the rows are booked (`Topology`, `EnergyLedger::with_rows`), so conservation
//! checks stay closed.
//!
//! Every change is logged. A checkpoint written after a change holds the log and the engine
//! tables; a resumed run replays the log on the scene's world (which rebuilds the structure:
//! rows, bodies, material plugins), then loads every table, and so continues bitwise.

use crate::build::{DiscretisedBody, body_info, discretise_body};
use crate::correspondence::{CorrespondenceRows, Deformation, FamilyTable, StressTable};
use crate::family::Families;
use crate::integrate::WaveSpeeds;
use crate::lifecycle::PointEntities;
use crate::material::MaterialRegistry;
use crate::points::{Bodies, BodyId, Constraints, Particle, PointId, Points};
pub use crate::row_log::{ConvertElements, Topology, TopologyEvent};
use crate::row_log::{apply_change, init_topology, move_body_ranges};
use crate::rows::{Remap, RowChange};
use crate::scene::{BodySpec, MaterialDecl, Scene, SceneError};
use crate::sim::Simulation;
use crate::start_checks::{check_overlaps, check_projectiles, check_walls};
use bevy_ecs::prelude::*;
use glam::{DMat3, DVec3};

/// The plugins of `sim` that cannot follow a change, as an error.
pub(crate) fn check_followers(sim: &Simulation) -> Result<(), String> {
    let missing = crate::rows::unfollowed(sim.world(), sim.plugin_names());
    if missing.is_empty() {
        return Ok(());
    }
    Err(format!(
        "the plugin(s) {} keep per-row state that cannot follow rows added or retired during a run",
        missing.join(", ")
    ))
}

/// Rows of the points inside each body, for the overlap and wall checks.
fn body_positions(world: &World) -> Vec<Vec<DVec3>> {
    let points = world.resource::<Points>();
    world.resource::<Bodies>().0.iter().map(|b| points.position[b.points.clone()].to_vec()).collect()
}

impl Simulation {
    /// Adds a particle body during the run, between steps: `body` is checked as a body of
    /// `scene` (the scene this simulation was built from, whose `materials` must hold its
    /// material), must not overlap a body, a wall or a projectile as they are now, and starts
    /// with its own initial velocity. Its kinetic energy, mass and momentum are booked as
    /// brought in. Returns the body's index.
    ///
    /// Its damage laws (registered ones too), viscosity and zero-energy control join those of
    /// the bodies that have them, or are installed with it. Not yet: FE bodies (refused with
    /// an error naming the field); bonds to existing bodies.
    pub fn spawn_body(
        &mut self,
        file: &str,
        scene: &Scene,
        body: BodySpec,
        registry: &MaterialRegistry,
    ) -> Result<usize, SceneError> {
        let index = self.world.resource::<Bodies>().0.len();
        let place = |field: &str| format!("body '{}' (added at t > 0), field '{field}'", body.name);
        let mut grown = scene.clone();
        // The bodies added before this one (already in the world) are part of the scene now.
        for event in &self.world.get_resource::<Topology>().map(|t| t.events.clone()).unwrap_or_default() {
            if let TopologyEvent::Spawned { body, .. } = event {
                grown.bodies.push((**body).clone());
            }
        }
        grown.bodies.push(body.clone());
        crate::scene::validate(file, &grown, registry)?;
        if body.elements.is_some() {
            return Err(SceneError::invalid(
                file,
                place("elements"),
                "is not supported yet for a body added during a run (particle bodies only)",
            ));
        }
        check_followers(self).map_err(|e| SceneError::invalid(file, place("name"), e))?;
        let first_row = self.points().len();
        let discretised = discretise_body(file, &body, index, first_row)?;
        let mut positions = body_positions(&self.world);
        positions.push(discretised.positions.clone());
        check_overlaps(file, &grown, &positions, &[index])?;
        check_walls(file, &grown, &positions, &[index])?;
        check_projectiles(file, &grown, &positions, &[index])?;
        let material = grown.materials[&body.material].clone();
        let time = self.clock().time;
        self.insert_body(file, body.clone(), &material, discretised, registry)?;
        let step = self.clock().step;
        self.world.resource_mut::<Topology>().events.push(TopologyEvent::Spawned {
            time,
            step,
            body: Box::new(body),
            material,
        });
        Ok(index)
    }

    /// Puts a checked, discretised body into the world: engine tables, entities, the shape
    /// tensors of its rows, its material and its contact law; books what it brings.
    fn insert_body(
        &mut self,
        file: &str,
        body: BodySpec,
        material: &MaterialDecl,
        discretised: DiscretisedBody,
        registry: &MaterialRegistry,
    ) -> Result<(), SceneError> {
        let DiscretisedBody { positions, volumes, rows, .. } = discretised;
        let kind = registry.get(&material.model).expect("validated model");
        let info = (kind.describe)(&material.params)
            .map_err(|e| SceneError::invalid(file, format!("material '{}'", body.material), e.message))?;
        let index = self.world.resource::<Bodies>().0.len();
        let (p, m, k) = (self.points().len(), crate::correspondence::material_row_count(&self.world), positions.len());
        let new_rows = p..p + k;
        // The new rows' K^-1, from their own family (the bonds stay inside the body).
        let k_inv = if info.correspondence {
            let mut own = Points::default();
            crate::build::push_body_points(&mut own, &body, 0, &positions, &volumes, info.density);
            let mut fam = Families::default();
            fam.push_rows(rows.iter().map(|r| r.iter().map(|(j, w)| (j - p as u32, *w)).collect()).collect());
            let all = CorrespondenceRows(vec![0..k]);
            Some(crate::correspondence::inverse_shape_tensors(&fam, &own, &all).map_err(|row| {
                SceneError::invalid(
                    file,
                    format!("body '{}', field 'horizon_factor'", body.name),
                    format!("the family of the particle at {} is flat (its shape tensor is singular)", positions[row]),
                )
            })?)
        } else {
            None
        };
        init_topology(&mut self.world);
        let change = RowChange { points: Remap::insert(p, p, k), material: Remap::insert(m, p, k) };
        move_body_ranges(&mut self.world, &change);
        {
            let world = &mut self.world;
            crate::build::push_body_points(
                &mut world.resource_mut::<Points>(),
                &body,
                index,
                &positions,
                &volumes,
                info.density,
            );
            world.resource_mut::<Constraints>().mask.resize(p + k, false);
            world.resource_mut::<FamilyTable>().0.push_rows(rows);
            world.resource_mut::<Bodies>().0.push(body_info(&body, new_rows.clone(), None));
            world.resource_mut::<WaveSpeeds>().0.push(0.0);
            let spawned: Vec<Entity> = world
                .spawn_batch(new_rows.clone().map(|i| (Particle, PointId(i as u32), BodyId(index as u16))))
                .collect();
            world.resource_mut::<PointEntities>().0.extend(spawned);
        }
        if k_inv.is_some() && !self.world.contains_resource::<Deformation>() {
            // The first body with a stress from F: the material-point tables over the old
            // rows (all points: without an FE body the rows are the points), then the change.
            let volume: Vec<f64> = self.points().reference[..p].iter().map(|r| r.volume).collect();
            self.world.insert_resource(Deformation {
                k_inv: vec![DMat3::ZERO; p],
                f: vec![DMat3::IDENTITY; p],
                f_dot: vec![DMat3::ZERO; p],
                volume,
            });
            self.world.insert_resource(StressTable { p: vec![DMat3::ZERO; p], p_k_inv: vec![DMat3::ZERO; p] });
        }
        // The first correspondence particle body (the tables may be there already, for FE
        // bodies): its gradient and force systems.
        if k_inv.is_some() && !self.plugin_names().contains(&"correspondence") {
            self.with_builder(|builder| {
                builder.add_plugin(crate::correspondence::CorrespondencePlugin);
            });
        }
        crate::rows::apply(&mut self.world, &change);
        if let Some(k_inv) = k_inv {
            if let Some(mut d) = self.world.get_resource_mut::<Deformation>() {
                d.k_inv[new_rows.clone()].copy_from_slice(&k_inv);
                d.volume[new_rows.clone()].copy_from_slice(&volumes);
            }
            self.world.resource_mut::<CorrespondenceRows>().push(new_rows.clone());
        }
        if let Some(mut contact) = self.world.get_resource_mut::<crate::contact::ParticleContact>() {
            contact.add_body(crate::contact::ContactBody {
                spacing: body.spacing,
                self_contact: true,
                p_wave_modulus: info.density * info.wave_speed * info.wave_speed,
            });
        }
        let installed = self.with_builder(|builder| (kind.install)(builder, &material.params, index, new_rows.clone()));
        installed.map_err(|e| SceneError::invalid(file, format!("material '{}'", body.material), e.message))?;
        self.with_builder(|builder| crate::sections::add_body_sections(builder, file, registry, &body, &info))?;
        self.limit_next_step(index, info.wave_speed);
        let (mass, momentum, kinetic) = row_totals(self.points(), new_rows);
        let mut topology = self.world.resource_mut::<Topology>();
        topology.mass_added += mass;
        topology.momentum_added += momentum;
        self.world.resource_mut::<crate::energy::EnergyLedger>().with_rows += kinetic;
        Ok(())
    }

    /// The next step is the one chosen at the end of the last, from the bodies there were: a
    /// body added since, stiffer or finer than they, must not take a step longer than its own
    /// stable one (its material's small-strain wave speed `wave_speed` over its spacing, with
    /// the step's safety factor; its own systems set it exactly from the next step on).
    fn limit_next_step(&mut self, body: usize, wave_speed: f64) {
        let info = &self.world.resource::<Bodies>().0[body];
        let stable = info.spacing / (wave_speed * info.stiffening);
        let mut clock = self.world.resource_mut::<crate::integrate::Clock>();
        let allowed = clock.safety_factor * stable;
        if allowed < clock.dt {
            clock.dt = allowed;
            clock.step_size = allowed;
        }
    }

    /// Retires the particles at rows `points` between steps: they leave the tables (the rows
    /// after them move down), their entities lose `PointId` and get `Retired`, and their mass,
    /// momentum (with the half kick of their last force, which their contact partners still
    /// get) and kinetic energy are booked as taken out. A point may be retired only once it
    /// is free, with no intact bond: what LS-DYNA does with eroded SPH particles, and what
    /// keeps every remaining point's forces and energies as they were.
    pub fn retire_points(&mut self, points: &[u32]) -> Result<(), String> {
        let n = self.points().len();
        let mut keep = vec![true; n];
        let fam = &self.world.resource::<FamilyTable>().0;
        let fe = self.world.get_resource::<crate::fe::FeBodies>();
        for &i in points {
            let i = i as usize;
            if i >= n {
                return Err(format!("no point at row {i} (there are {n})"));
            }
            if fe.is_some_and(|fe| fe.owning_point(i).is_some()) {
                return Err(format!("the point at row {i} is an FE node; only particles can be retired"));
            }
            if fam.row(i).any(|b| fam.weight[b] > 0.0) {
                return Err(format!(
                    "the particle at row {i} still has intact bonds; only free particles can be retired"
                ));
            }
            keep[i] = false;
        }
        check_followers(self)?;
        let retired: Vec<u32> = (0..n as u32).filter(|&i| !keep[i as usize]).collect();
        let (mass, mut momentum, kinetic) = row_totals(self.points(), retired.iter().map(|&i| i as usize));
        // The next step's first half kick applies this step's forces, and the rows that stay
        // still get theirs from a retired partner (a contact spring of this step): the
        // retired rows take the momentum they would have held after that kick.
        let half = 0.5 * self.clock().dt;
        let mask = &self.world.resource::<Constraints>().mask;
        momentum += retired
            .iter()
            .filter(|&&i| !mask[i as usize])
            .map(|&i| self.points().force[i as usize] * half)
            .sum::<DVec3>();
        let change = self.retirement(&keep);
        let (time, step) = (self.clock().time, self.clock().step);
        init_topology(&mut self.world);
        self.apply_change(&change, time);
        let mut topology = self.world.resource_mut::<Topology>();
        topology.mass_retired += mass;
        topology.momentum_retired += momentum;
        topology.events.push(TopologyEvent::Retired { time, step, points: retired });
        self.world.resource_mut::<crate::energy::EnergyLedger>().with_rows -= kinetic;
        Ok(())
    }

    /// The change that keeps the point rows flagged in `keep`: a retired particle's material
    /// row is its point's, and the quadrature rows after the points all stay.
    fn retirement(&self, keep: &[bool]) -> RowChange {
        let mut material_keep = keep.to_vec();
        material_keep.resize(crate::correspondence::material_row_count(&self.world), true);
        RowChange { points: Remap::keep(keep), material: Remap::keep(&material_keep) }
    }

    fn apply_change(&mut self, change: &RowChange, time: f64) {
        apply_change(&mut self.world, change, time);
    }

    /// The free particles now: rows with no intact bond (all broken, or a body of one point),
    /// FE nodes left out.
    pub fn free_particles(&self) -> Vec<u32> {
        let fam = &self.world.resource::<FamilyTable>().0;
        let fe = self.world.get_resource::<crate::fe::FeBodies>();
        (0..self.points().len())
            .filter(|&i| fe.is_none_or(|fe| fe.owning_point(i).is_none()))
            .filter(|&i| fam.row(i).all(|b| fam.weight[b] == 0.0))
            .map(|i| i as u32)
            .collect()
    }

    /// Replays the changes of a checkpoint's log on a world just built from its scene, so its
    /// rows, bodies and plugins are those the checkpoint's tables fit (the tables themselves
    /// are loaded after).
    pub fn replay_topology(
        &mut self,
        file: &str,
        registry: &MaterialRegistry,
        events: &[TopologyEvent],
    ) -> Result<(), String> {
        for event in events {
            match event {
                TopologyEvent::Spawned { body, material, .. } => {
                    let index = self.world.resource::<Bodies>().0.len();
                    let first_row = self.points().len();
                    let discretised = discretise_body(file, body, index, first_row).map_err(|e| e.to_string())?;
                    self.insert_body(file, (**body).clone(), material, discretised, registry)
                        .map_err(|e| e.to_string())?;
                }
                TopologyEvent::Converted { time, converting, elements, .. } => {
                    let convert = self
                        .world
                        .get_resource::<ConvertElements>()
                        .ok_or("the checkpoint converts elements, and its scene converts none")?
                        .0;
                    convert(self, *converting, elements, *time);
                }
                TopologyEvent::Retired { time, points, .. } => {
                    let n = self.points().len();
                    let mut keep = vec![true; n];
                    for &i in points {
                        *keep.get_mut(i as usize).ok_or_else(|| format!("the checkpoint retires row {i} of {n}"))? =
                            false;
                    }
                    init_topology(&mut self.world);
                    self.apply_change(&self.retirement(&keep), *time);
                }
            }
        }
        Ok(())
    }
}

/// Mass, momentum and kinetic energy of the given rows.
fn row_totals(points: &Points, rows: impl Iterator<Item = usize>) -> (f64, DVec3, f64) {
    rows.fold((0.0, DVec3::ZERO, 0.0), |(m, p, e), i| {
        let (mi, vi) = (points.mass[i], points.velocity[i]);
        (m + mi, p + vi * mi, e + 0.5 * mi * vi.length_squared())
    })
}
