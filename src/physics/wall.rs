//! Rigid frictionless walls (physics.md 5): a particle found behind the plane after the drift
//! is projected back onto it and its normal velocity relative to the wall is reflected with
//! restitution -- the decomposition contact response with an infinite mass on one side. A wall
//! may move with a prescribed velocity scaled by a load curve (a platen in a crush test).
//!
//! Energy: the projection moves a particle without its velocity, so the internal forces do
//! work f . dy that the trapezoidal rule does not see; it is booked as internal energy and as
//! work of the wall. The velocity jump changes the end-of-step kinetic energy by an exact
//! amount, which is the wall's work (zero for restitution 1), and the closing kick's work
//! integral is corrected back to the velocity the particle actually drifted with.

use crate::energy::EnergyLedger;
use crate::field_check::{FieldCheck, direction, fail, finite, valid_name};
use crate::integrate::Clock;
use crate::load_curve::LoadCurve;
use crate::math::CHUNK;
use crate::points::{Constraints, Points};
use crate::stage::{ContactPhase, EnginePlugin, SimBuilder};
use bevy_ecs::prelude::*;
use glam::DVec3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// A rigid, frictionless, fixed plane; particles stay on the side `normal` points to.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename = "Wall", deny_unknown_fields)]
pub struct WallSpec {
    pub name: String,
    /// Any point of the plane (m).
    pub point: DVec3,
    pub normal: DVec3,
    /// Coefficient of restitution of the normal velocity, in [0, 1].
    #[serde(default = "default_restitution")]
    pub restitution: f64,
    /// Prescribed motion; none for a fixed wall.
    #[serde(default)]
    pub motion: Option<WallMotion>,
}

/// A wall translating with `velocity` (m/s) times the load curve's value at each time (1
/// without a curve): a ramp such as `[(0.0, 0.0), (1e-4, 1.0)]` starts it smoothly.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename = "Moving", deny_unknown_fields)]
pub struct WallMotion {
    pub velocity: DVec3,
    #[serde(default)]
    pub curve: Option<LoadCurve>,
}

impl WallSpec {
    /// The wall's own fields (that its name is unique is the scene's to check).
    pub fn check(&self) -> FieldCheck {
        if !valid_name(&self.name) {
            return fail("name", NAME_RULE);
        }
        finite("point", self.point)?;
        direction("normal", self.normal)?;
        if !(0.0..=1.0).contains(&self.restitution) {
            return fail("restitution", format!("must lie in [0, 1], got {}", self.restitution));
        }
        if let Some(motion) = &self.motion {
            finite("motion.velocity", motion.velocity)?;
            if let Some(curve) = &motion.curve {
                curve.check().or_else(|m| fail("motion.curve", m))?;
            }
        }
        Ok(())
    }
}

/// What a wall's name must be, among the scene's walls.
pub const NAME_RULE: &str = "wall names must be unique and start with a letter or digit";

impl WallMotion {
    /// Displacement from the start at time t (m).
    pub fn displacement(&self, t: f64) -> DVec3 {
        self.velocity * self.curve.as_ref().map_or(t, |c| c.integral(t))
    }

    /// Velocity at time t (m/s).
    pub fn velocity_at(&self, t: f64) -> DVec3 {
        self.velocity * self.curve.as_ref().map_or(1.0, |c| c.value(t))
    }
}

pub(crate) fn default_restitution() -> f64 {
    1.0
}

#[derive(Debug, Clone)]
pub struct Wall {
    pub name: String,
    /// A point of the plane now, and where it started.
    pub point: DVec3,
    pub origin: DVec3,
    pub motion: Option<WallMotion>,
    /// Unit normal, pointing to the side particles stay on.
    pub normal: DVec3,
    pub restitution: f64,
    /// Normal force on the particles in the last step (N).
    pub force: f64,
    /// Normal impulse given so far (N s).
    pub impulse: f64,
    /// Work done on the particles so far (J); negative when restitution < 1.
    pub work: f64,
}

#[derive(Resource, Debug, Clone, Default)]
pub struct Walls(pub Vec<Wall>);

impl Walls {
    pub fn from_specs(specs: &[WallSpec]) -> Self {
        Self(
            specs
                .iter()
                .map(|s| Wall {
                    name: s.name.clone(),
                    point: s.point,
                    origin: s.point,
                    motion: s.motion.clone(),
                    normal: s.normal.normalize(),
                    restitution: s.restitution,
                    force: 0.0,
                    impulse: 0.0,
                    work: 0.0,
                })
                .collect(),
        )
    }

    pub fn by_name(&self, name: &str) -> Option<&Wall> {
        self.0.iter().find(|w| w.name == name)
    }
}

impl Wall {
    /// How far the wall has moved towards the particles' side (along its normal) (m).
    pub fn displacement(&self) -> f64 {
        (self.point - self.origin).dot(self.normal)
    }
}

/// What one chunk of points did against one wall.
#[derive(Default, Clone, Copy)]
struct Contact {
    impulse: f64,
    kinetic_jump: f64,
    /// dt/2 (f_n + f_n+1) . (v_before - v_after): the kick integral's correction.
    kick_correction: f64,
    /// f . dy of the projection.
    projection_work: f64,
}

impl std::ops::Add for Contact {
    type Output = Contact;
    fn add(self, o: Contact) -> Contact {
        Contact {
            impulse: self.impulse + o.impulse,
            kinetic_jump: self.kinetic_jump + o.kinetic_jump,
            kick_correction: self.kick_correction + o.kick_correction,
            projection_work: self.projection_work + o.projection_work,
        }
    }
}

pub fn wall_contact(
    clock: Res<Clock>,
    constraints: Res<Constraints>,
    mut walls: ResMut<Walls>,
    mut points: ResMut<Points>,
    mut ledger: ResMut<EnergyLedger>,
) {
    let half = 0.5 * clock.dt;
    let Points { position, velocity, force, force_prev, mass, .. } = &mut *points;
    let (force, force_prev, mass, mask) = (&*force, &*force_prev, &*mass, &constraints.mask);
    // The points have drifted to the end of the step: so has the wall.
    let t = clock.time + clock.dt;
    for wall in walls.0.iter_mut() {
        let wall_velocity = match &wall.motion {
            Some(motion) => {
                wall.point = wall.origin + motion.displacement(t);
                motion.velocity_at(t)
            }
            None => DVec3::ZERO,
        };
        let (p0, n, restitution) = (wall.point, wall.normal, wall.restitution);
        let partials: Vec<Contact> = position
            .par_chunks_mut(CHUNK)
            .zip(velocity.par_chunks_mut(CHUNK))
            .enumerate()
            .map(|(c, (xc, vc))| {
                let mut sum = Contact::default();
                for k in 0..xc.len() {
                    let i = c * CHUNK + k;
                    let depth = (xc[k] - p0).dot(n);
                    if depth >= 0.0 || mask[i] {
                        continue;
                    }
                    let dy = -depth * n;
                    xc[k] += dy;
                    let before = vc[k];
                    let vn = (before - wall_velocity).dot(n);
                    let after = if vn < 0.0 { before - (1.0 + restitution) * vn * n } else { before };
                    vc[k] = after;
                    let h = force[i] * (half / mass[i]);
                    sum = sum
                        + Contact {
                            impulse: mass[i] * (after - before).dot(n),
                            kinetic_jump: 0.5
                                * mass[i]
                                * ((after + h).length_squared() - (before + h).length_squared()),
                            kick_correction: half * (force_prev[i] + force[i]).dot(before - after),
                            projection_work: force[i].dot(dy),
                        };
                }
                sum
            })
            .collect();
        let total = partials.into_iter().fold(Contact::default(), |a, b| a + b);
        ledger.internal -= total.kick_correction + total.projection_work;
        let work = total.kinetic_jump - total.projection_work;
        ledger.external_work += work;
        wall.work += work;
        wall.impulse += total.impulse;
        wall.force = if clock.dt > 0.0 { total.impulse / clock.dt } else { 0.0 };
    }
}

pub struct WallPlugin(pub Vec<WallSpec>);

impl EnginePlugin for WallPlugin {
    fn name(&self) -> &'static str {
        "walls"
    }

    fn build(&self, builder: &mut SimBuilder) {
        crate::rows::holds_no_rows(&mut builder.world, "walls");
        builder.world.insert_resource(Walls::from_specs(&self.0));
        crate::checkpoint::register::<Vec<(f64, f64, f64)>>(
            &mut builder.world,
            "walls",
            |w| w.resource::<Walls>().0.iter().map(|x| (x.force, x.impulse, x.work)).collect(),
            |w, saved| {
                for (wall, (force, impulse, work)) in w.resource_mut::<Walls>().0.iter_mut().zip(saved) {
                    (wall.force, wall.impulse, wall.work) = (force, impulse, work);
                }
            },
        );
        builder.schedule.add_systems(wall_contact.in_set(ContactPhase::Walls));
    }
}
