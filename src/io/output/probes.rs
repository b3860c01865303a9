//! Probes: named scalar results declared in the scene, sampled with the history and reported
//! in summary.json.

use super::{FieldView, output_due};
use crate::correspondence::{Deformation, StressTable};
use crate::damage::{BondDamage, broken_bond_fraction};
use crate::output::{FieldTable, FragmentTable};
use crate::points::{Bodies, BodyInfo, Points};
use crate::projectile::Projectiles;
use crate::scene::{MeasuredOn, ProbeSpec};
use crate::stage::{EnginePlugin, OutputPhase, SimBuilder};
use crate::wall::Walls;
use bevy_ecs::prelude::*;
use glam::{DMat3, DVec3};

#[derive(Resource, Debug, Clone, Default)]
pub struct ProbeSet(pub Vec<ProbeSpec>);

/// Latest value of every probe, in scene order.
#[derive(Resource, Debug, Clone, Default)]
pub struct ProbeValues(pub Vec<(String, f64)>);

fn extent(values: impl Iterator<Item = f64>) -> f64 {
    extent_of_intervals(values.map(|s| (s, 0.0)))
}

/// max (s + h) - min (s - h) over (centre s, half-width h) pairs.
fn extent_of_intervals(values: impl Iterator<Item = (f64, f64)>) -> f64 {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (s, h)| (lo.min(s - h), hi.max(s + h)));
    hi - lo
}

/// Half the width along the unit vector `n` of point `i`'s cell under `measured_on`: for a
/// particle the cube of side `spacing` mapped by F is a parallelepiped whose half-width along n
/// is spacing/2 * sum_I |n . F e_I| = spacing/2 * |F^T n|_1; FE nodes and centres have none.
fn cell_half_width(measured_on: MeasuredOn, body: &BodyInfo, view: &FieldView, i: usize, n: DVec3) -> f64 {
    if measured_on == MeasuredOn::Centres || body.elements.is_some() {
        return 0.0;
    }
    let row = body.material_rows.start + (i - body.points.start);
    let f = view.deformation.and_then(|d| d.f.get(row)).copied().unwrap_or(DMat3::IDENTITY);
    let image = f.transpose() * n;
    0.5 * body.spacing * (image.x.abs() + image.y.abs() + image.z.abs())
}

/// Evaluates one probe over the current state.
pub fn evaluate_probe(
    spec: &ProbeSpec,
    bodies: &Bodies,
    walls: Option<&Walls>,
    bonds: Option<&BondDamage>,
    projectiles: Option<&Projectiles>,
    fragments: Option<&FragmentTable>,
    view: &FieldView,
) -> f64 {
    if let Some(name) = spec.projectile() {
        return projectiles.and_then(|p| p.by_name(name)).map_or(f64::NAN, |p| projectile_probe(spec, p));
    }
    match spec {
        ProbeSpec::WallForce { wall, .. } => return walls.and_then(|w| w.by_name(wall)).map_or(f64::NAN, |w| w.force),
        ProbeSpec::WallImpulse { wall, .. } => {
            return walls.and_then(|w| w.by_name(wall)).map_or(f64::NAN, |w| w.impulse);
        }
        ProbeSpec::Fragments { min_points, .. } => {
            return fragments.map_or(f64::NAN, |f| f.count(*min_points) as f64);
        }
        ProbeSpec::LargestFragmentMass { .. } => return fragments.map_or(f64::NAN, FragmentTable::largest_mass),
        _ => {}
    }
    let Some((index, body)) = spec.body().and_then(|b| bodies.by_name(b)) else {
        return f64::NAN;
    };
    // A body and the particles its elements became (`<name>.particles`) are one body to probes.
    let parts: Vec<&BodyInfo> = std::iter::once(body).chain(bodies.parts_of(index)).collect();
    let points = || parts.iter().flat_map(|b| b.points.clone().map(move |i| (*b, i)));
    let range = body.points.clone();
    let pts = view.points;
    match spec {
        ProbeSpec::Extent { axis, measured_on, .. } => extent_of_intervals(
            points()
                .map(|(b, i)| (pts.position[i][axis.index()], cell_half_width(*measured_on, b, view, i, axis.unit()))),
        ),
        ProbeSpec::ExtentChange { axis, .. } => {
            // Against the body as it was: the particles' reference is where they were made.
            let a = axis.index();
            extent(points().map(|(_, i)| pts.position[i][a])) - extent(range.map(|i| pts.reference[i].x[a]))
        }
        ProbeSpec::MaxRadialDistance { origin, direction, measured_on, .. } => {
            let n = direction.normalize();
            points()
                .map(|(b, i)| {
                    let d = pts.position[i] - *origin;
                    let radial = d - n * d.dot(n);
                    let r = radial.length();
                    if r > 0.0 { r + cell_half_width(*measured_on, b, view, i, radial / r) } else { 0.0 }
                })
                .fold(0.0, f64::max)
        }
        ProbeSpec::FieldMax { field, .. } => parts
            .iter()
            .flat_map(|b| view.rows_of(field, b))
            .filter_map(|i| view.scalar(field, i))
            .fold(f64::NEG_INFINITY, f64::max),
        ProbeSpec::FieldMean { field, .. } => {
            let (sum, volume) = parts.iter().flat_map(|b| view.rows_of(field, b)).fold((0.0, 0.0), |(s, v), i| {
                let vol = view.volume(field, i);
                (s + view.scalar(field, i).unwrap_or(0.0) * vol, v + vol)
            });
            sum / volume
        }
        ProbeSpec::MeanVelocity { axis, .. } => {
            let (momentum, mass) = points()
                .fold((0.0, 0.0), |(p, m), (_, i)| (p + pts.mass[i] * pts.velocity[i][axis.index()], m + pts.mass[i]));
            momentum / mass
        }
        ProbeSpec::BrokenBondFraction { .. } => bonds.map_or(f64::NAN, |b| broken_bond_fraction(b, range)),
        ProbeSpec::WallForce { .. }
        | ProbeSpec::WallImpulse { .. }
        | ProbeSpec::Fragments { .. }
        | ProbeSpec::LargestFragmentMass { .. } => unreachable!("answered above"),
        ProbeSpec::ProjectilePosition { .. }
        | ProbeSpec::ProjectileVelocity { .. }
        | ProbeSpec::ProjectileForce { .. }
        | ProbeSpec::ResidualVelocity { .. } => unreachable!("answered above"),
        ProbeSpec::Registered { .. } => unreachable!("reads no body: answered above, then by its own type"),
    }
}

fn projectile_probe(spec: &ProbeSpec, p: &crate::projectile::Projectile) -> f64 {
    match spec {
        ProbeSpec::ProjectilePosition { axis, .. } => p.state.center[axis.index()],
        ProbeSpec::ProjectileVelocity { axis, .. } => p.state.velocity[axis.index()],
        ProbeSpec::ProjectileForce { axis: Some(axis), .. } => p.state.force[axis.index()],
        ProbeSpec::ProjectileForce { axis: None, .. } => p.state.force.length(),
        ProbeSpec::ResidualVelocity { .. } => p.residual_velocity(),
        _ => f64::NAN,
    }
}

#[allow(clippy::too_many_arguments)]
pub fn evaluate_probes(
    set: Res<ProbeSet>,
    bodies: Res<Bodies>,
    points: Res<Points>,
    deformation: Option<Res<Deformation>>,
    stress: Option<Res<StressTable>>,
    fields: Option<Res<FieldTable>>,
    walls: Option<Res<Walls>>,
    bonds: Option<Res<BondDamage>>,
    projectiles: Option<Res<Projectiles>>,
    fragments: Option<Res<FragmentTable>>,
    mut values: ResMut<ProbeValues>,
) {
    let view = FieldView {
        points: &points,
        deformation: deformation.as_deref(),
        stress: stress.as_deref(),
        fields: fields.as_deref(),
        elements: None,
    };
    values.0 = set
        .0
        .iter()
        .map(|spec| {
            let value = evaluate_probe(
                spec,
                &bodies,
                walls.as_deref(),
                bonds.as_deref(),
                projectiles.as_deref(),
                fragments.as_deref(),
                &view,
            );
            (spec.name().to_string(), value)
        })
        .collect();
}

/// The scene's probes of registered types, with their slot in `ProbeValues`.
#[derive(Resource, Default)]
pub struct RegisteredProbes(pub Vec<(usize, Box<dyn crate::extension::ErasedProbe>)>);

/// Registered probes read the whole world, once the built-in ones have filled their slots.
fn evaluate_registered_probes(world: &mut World) {
    world.resource_scope(|world, probes: Mut<RegisteredProbes>| {
        let values: Vec<(usize, f64)> = probes.0.iter().map(|(slot, p)| (*slot, p.evaluate(world))).collect();
        let mut slots = world.resource_mut::<ProbeValues>();
        for (slot, value) in values {
            slots.0[slot].1 = value;
        }
    });
}

pub struct ProbePlugin(pub Vec<ProbeSpec>);

impl EnginePlugin for ProbePlugin {
    fn name(&self) -> &'static str {
        "probes"
    }

    fn build(&self, builder: &mut SimBuilder) {
        crate::rows::holds_no_rows(&mut builder.world, "probes");
        builder.world.insert_resource(ProbeSet(self.0.clone()));
        builder.world.init_resource::<ProbeValues>();
        if builder.world.contains_resource::<RegisteredProbes>() {
            builder.schedule.add_systems(
                (evaluate_probes, evaluate_registered_probes).chain().in_set(OutputPhase::Probe).run_if(output_due),
            );
        } else {
            builder.schedule.add_systems(evaluate_probes.in_set(OutputPhase::Probe).run_if(output_due));
        }
    }
}
