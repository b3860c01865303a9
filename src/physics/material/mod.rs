//! Constitutive models as plugins.
//!
//! Two kinds. A correspondence material supplies one stress hook (first Piola-Kirchhoff
//! stress from F, its rate, dt and its own history) and the wave speed for the stable step;
//! the correspondence pipeline (K, F, force state) is shared (Peridigm's template method).
//! `MaterialPlugin<M>` adds the stress system for `M`. A bond material (`BondMaterial`: PMB,
//! LPS) brings its own force system and its body skips correspondence altogether.
//! `MaterialRegistry` maps the name used in scene files to the model, and is open: a crate
//! outside this one registers its own model with `register::<M>()` or
//! `register_bond_material::<M>()`.

pub mod bond_based;
pub mod deshpande_evans;
mod elastic;
pub mod eos;
pub mod j2;
pub mod jh2;
pub mod johnson_cook;
pub mod lps;
mod registry;

pub use bond_based::Pmb;
pub use deshpande_evans::DeshpandeEvans;
pub use elastic::{NeoHookean, StVenantKirchhoff};
pub use eos::MieGruneisen;
pub use j2::J2Plasticity;
pub use jh2::JohnsonHolmquist2;
pub use johnson_cook::{JohnsonCook, ModifiedJohnsonCook};
pub use lps::Lps;
pub use registry::{MaterialError, MaterialInfo, MaterialKind, MaterialRegistry, ParseFailure};

use crate::cadence::{FieldTable, output_due};
use crate::correspondence::{Deformation, StressTable};
use crate::damage::{FamilyStiffening, ParticleFailure};
use crate::energy::EnergyLedger;
use crate::integrate::{Clock, WaveSpeeds};
use crate::mass_scaling::{MassScaling, capped_speed};
use crate::material_points::PointQuantities;
use crate::math::{CHUNK, StretchScreen, min_stretch};
use crate::row_share::{DEALT_BLOCK, RowShare};
use crate::stage::{EnginePlugin, OutputPhase, SimBuilder, StressPhase};
use bevy_ecs::prelude::*;
use glam::DMat3;
use rayon::prelude::*;
use serde::{Serialize, de::DeserializeOwned};
use std::marker::PhantomData;
use std::ops::Range;

/// What a stress update sees at one material point.
#[derive(Debug, Clone, Copy)]
pub struct StressInput {
    /// Deformation gradient at the end of the step.
    pub f: DMat3,
    /// Its rate, from the mid-step velocities: formed only in scenes where something reads it,
    /// so a law that does must say so (`Constitutive::uses_deformation_rate`); zero otherwise.
    pub f_dot: DMat3,
    /// Time step (0 on the priming pass that evaluates the initial forces).
    pub dt: f64,
}

/// A constitutive law. Parameters are the implementing struct itself (read from the scene).
pub trait Constitutive: Clone + Send + Sync + 'static {
    /// Per-point history (plastic strain, damage, ...); `()` for elastic laws.
    type State: Clone + Default + Send + Sync + Serialize + DeserializeOwned + 'static;

    /// First Piola-Kirchhoff stress; may update the history.
    fn stress(&self, input: &StressInput, state: &mut Self::State) -> DMat3;

    /// Dilatational wave speed at the current state, for the stable time step.
    fn wave_speed(&self, f: &DMat3, state: &Self::State) -> f64;

    fn density(&self) -> f64;

    /// Stored elastic energy per reference volume, where the law has one.
    fn strain_energy_density(&self, _f: &DMat3, _state: &Self::State) -> Option<f64> {
        None
    }

    /// Energy per reference volume dissipated so far (plastic work, say).
    fn dissipated_energy_density(&self, _state: &Self::State) -> f64 {
        0.0
    }

    /// Whether the law dissipates (so reports plastic work from the first output on).
    fn dissipates(&self) -> bool {
        false
    }

    /// Whether the stress reads `StressInput::f_dot` (a viscous or rate-of-deformation law);
    /// the correspondence gradient forms Fdot only in scenes where something does.
    fn uses_deformation_rate(&self) -> bool {
        false
    }

    /// Names of the per-point output fields this law adds (e.g. equivalent plastic strain).
    fn field_names(&self) -> &'static [&'static str] {
        &[]
    }

    fn field(&self, _state: &Self::State, _index: usize) -> f64 {
        0.0
    }

    /// Names of the per-point quantities this law publishes for the damage laws that read
    /// them (`quantity` has the names several laws share; a law may publish its own, a crack
    /// density, say). Written only where some law of the scene reads them.
    fn published(&self) -> &'static [&'static str] {
        &[]
    }

    /// The value of published quantity `index` (an index into `published`).
    fn quantity(&self, _state: &Self::State, _index: usize) -> f64 {
        0.0
    }

    /// The stress a failed point carries. The thesis (ch. 5.2) sets it to zero, the default;
    /// a law may keep part of it, a comminuted ceramic its pressure under compression, say.
    /// A failed particle has no family, so it sees F = I; a failed quadrature point of an
    /// element that is kept sees the element's F.
    fn failed_stress(&self, _input: &StressInput, _state: &mut Self::State) -> DMat3 {
        DMat3::ZERO
    }

    /// Stored energy per reference volume of a failed point, the energy of its
    /// `failed_stress`. None by default, since the default carries no stress: read through
    /// `strain_energy_density`, the history a failed point keeps (its plastic strain) would
    /// count as elastic strain at the F = I a failed particle sees.
    fn failed_strain_energy_density(&self, _f: &DMat3, _state: &Self::State) -> Option<f64> {
        Some(0.0)
    }
}

/// The names of the per-point quantities that several laws publish or read.
pub use crate::material_points::quantity;

/// A constitutive law that can be named in a scene file.
pub trait MaterialModel: Constitutive + Serialize + DeserializeOwned {
    /// The name scene files use, e.g. `LinearElastic` in `"steel": LinearElastic(...)`.
    const NAME: &'static str;

    /// Checks the parameters; an error names the field.
    fn validate(&self) -> Result<(), MaterialError>;
}

/// A peridynamic model with its own bond force instead of a stress from F (bond-based PMB,
/// ordinary state-based LPS). Its force system runs in `Stage::Force` in gather form and it
/// reports its stored energy as the ledger's "elastic" part; its bodies have no F or stress.
pub trait BondMaterial: Clone + Send + Sync + Serialize + DeserializeOwned + 'static {
    /// The name scene files use, e.g. `PMB` in `"glass": PMB(...)`.
    const NAME: &'static str;

    /// Checks the parameters; an error names the field.
    fn validate(&self) -> Result<(), MaterialError>;

    fn density(&self) -> f64;

    /// Dilatational wave speed sqrt((K + 4G/3) / rho) of the equivalent isotropic continuum
    /// (scene checks, summaries); the stable step uses the model's own bound.
    fn wave_speed(&self) -> f64;

    /// Names of the per-point output fields the model exports.
    fn field_names(&self) -> &'static [&'static str] {
        &[]
    }

    /// Adds the model's plugin and one body; `points`, `FamilyTable` and `Bodies` are in the
    /// world already, so constants can be calibrated on the body's families.
    fn install(&self, builder: &mut SimBuilder, body: usize, points: Range<usize>);
}

/// Checks a density the way every model does.
pub(crate) fn check_density(density: f64) -> Result<(), MaterialError> {
    if !(density > 0.0 && density.is_finite()) {
        return Err(MaterialError::field("density", format!("must be a positive density in kg/m^3, got {density}")));
    }
    Ok(())
}

/// Checks a parameter that must be positive and finite, naming it.
pub(crate) fn check_positive(field: &str, value: f64) -> Result<(), MaterialError> {
    if value > 0.0 && value.is_finite() {
        Ok(())
    } else {
        Err(MaterialError::field(field, format!("must be positive, got {value}")))
    }
}

/// One body made of material `M`: its parameters, its points and their history.
pub struct MaterialBody<M: Constitutive> {
    pub params: M,
    pub body: usize,
    pub points: Range<usize>,
    pub state: Vec<M::State>,
    /// Scratch of the stable-step screen, a row each (not state: rebuilt every step).
    speed_screen: Vec<RowSpeed>,
    /// The largest speed the body's rows set last step (0 before the first): which rows take
    /// the second screen at once. Not state: it chooses work, never a result.
    last_speed: f64,
}

/// A row's material wave speed before the lattice's squashing, the stiffening factor on it,
/// and an upper bound on what the stable step sees of it after, raised by the relative error
/// the exact speed may have (`StretchScreen::error`): only a row whose reach meets the step's
/// threshold can set the step. `refined` says whether the reach is the second screen's.
/// Plain words, so that a shared run can gather it (`row_share`); `refined` is 0 or 1.
#[derive(Debug, Clone, Copy, Default, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
struct RowSpeed {
    unsquashed: f64,
    factor: f64,
    reach: f64,
    refined: u64,
}

/// Present only where a check asks for it: the stable step evaluates the eigenvalues of every
/// row and skips the screen, which must give bitwise the same steps (systems_tests/wave_speed.rs).
#[derive(Resource, Debug, Default, Clone, Copy)]
pub struct EvaluateEveryRow;

/// How far under the previous step's largest speed a row's first reach may fall and still be
/// refined while its F is at hand: the largest speed moves far less than this in a step.
const REFINE_BELOW_LAST: f64 = 1e-3;

/// The speed a row's step sees before the lattice's squashing: its material's, times its
/// stiffening factor, slowed by any mass ratio.
fn seen_speed(unsquashed: f64, factor: f64, ratio: f64) -> f64 {
    unsquashed * factor / ratio.sqrt()
}

/// The reach of a row whose speed before squashing, with its factor and any mass ratio, is
/// `speed`, and whose stretch is screened by `screen`; the 1e-12 covers the few roundings
/// between the stretch and the speed.
fn reach(speed: f64, screen: &StretchScreen) -> f64 {
    speed / screen.lower.max(1e-3) * (1.0 + screen.error + 1e-12)
}

#[derive(Resource)]
pub struct MaterialBodies<M: Constitutive>(pub Vec<MaterialBody<M>>);

impl<M: Constitutive> Default for MaterialBodies<M> {
    fn default() -> Self {
        Self(Vec::new())
    }
}

/// Adds the stress update and field export of material `M`.
pub struct MaterialPlugin<M>(PhantomData<M>);

impl<M> Default for MaterialPlugin<M> {
    fn default() -> Self {
        Self(PhantomData)
    }
}

impl<M: Constitutive> EnginePlugin for MaterialPlugin<M> {
    fn name(&self) -> &'static str {
        crate::stage::short_type_name::<M>()
    }

    fn build(&self, builder: &mut SimBuilder) {
        builder.world.init_resource::<MaterialBodies<M>>();
        crate::rows::follow(&mut builder.world, self.name(), follow_material_rows::<M>);
        crate::checkpoint::register::<Vec<Vec<M::State>>>(
            &mut builder.world,
            &format!("material:{}", crate::stage::short_type_name::<M>()),
            |w| w.resource::<MaterialBodies<M>>().0.iter().map(|b| b.state.clone()).collect(),
            |w, states| {
                for (b, s) in w.resource_mut::<MaterialBodies<M>>().0.iter_mut().zip(states) {
                    b.state = s;
                }
            },
        );
        builder.schedule.add_systems(stress_update::<M>.in_set(StressPhase::Material));
        builder.schedule.add_systems(export_fields::<M>.in_set(OutputPhase::Export).run_if(output_due));
    }
}

/// Each body's rows and history through a change of rows (material rows).
/// A row added as a copy of another (an element's quadrature point becoming a particle) takes
/// that row's history, from whichever body of `M` held it.
fn follow_material_rows<M: Constitutive>(world: &mut World, change: &crate::rows::RowChange) {
    let mut bodies = world.resource_mut::<MaterialBodies<M>>();
    let copies: Vec<(usize, M::State)> = change
        .material
        .sources()
        .iter()
        .filter_map(|&(new, old)| {
            let mb = bodies.0.iter().find(|mb| mb.points.contains(&old))?;
            Some((new, mb.state[old - mb.points.start].clone()))
        })
        .collect();
    for mb in bodies.0.iter_mut() {
        change.material.body_table(mb.points.clone(), &mut mb.state, M::State::default());
        mb.points = change.material.range(mb.points.clone());
        mb.speed_screen.clear();
    }
    for (new, state) in copies {
        if let Some(mb) = bodies.0.iter_mut().find(|mb| mb.points.contains(&new)) {
            mb.state[new - mb.points.start] = state;
        }
    }
}

/// Registers a body of material `M` (its plugin must be added too).
pub fn add_material_body<M: Constitutive>(builder: &mut SimBuilder, params: M, body: usize, points: Range<usize>) {
    builder.add_plugin(MaterialPlugin::<M>::default());
    if params.uses_deformation_rate() {
        builder.world.insert_resource(crate::correspondence::DeformationRateWanted);
    }
    for name in params.field_names() {
        builder.world.resource_mut::<FieldTable>().declare(name);
    }
    let state = vec![M::State::default(); points.len()];
    builder.world.resource_mut::<MaterialBodies<M>>().0.push(MaterialBody {
        params,
        body,
        points,
        state,
        speed_screen: Vec::new(),
        last_speed: 0.0,
    });
}

#[allow(clippy::too_many_arguments)] // a bevy system: one parameter per resource it reads
fn stress_update<M: Constitutive>(
    mut bodies: ResMut<MaterialBodies<M>>,
    deformation: Res<Deformation>,
    mut stress: ResMut<StressTable>,
    clock: Res<Clock>,
    mut speeds: ResMut<WaveSpeeds>,
    failure: Option<Res<ParticleFailure>>,
    quantities: Option<ResMut<PointQuantities>>,
    stiffening: Option<Res<FamilyStiffening>>,
    mut scaling: Option<ResMut<MassScaling>>,
    carried: Option<Res<crate::correspondence::CarriedDeformation>>,
    every_row: Option<Res<EvaluateEveryRow>>,
    share: Option<Res<RowShare>>,
) {
    let dt = clock.dt;
    let screened = every_row.is_none();
    for mb in bodies.0.iter_mut() {
        let range = mb.points.clone();
        // Shared between processes, each updates the blocks of rows dealt to it and gathers the
        // others' stresses, screens and histories.
        let deals = |b: usize| share.as_ref().is_none_or(|s| s.deals(b));
        let params = &mb.params;
        let f = &deformation.f[range.clone()];
        let f_dot = &deformation.f_dot[range.clone()];
        // Failed particles carry no stress and their history stops (thesis ch. 5.2).
        let failed = failure.as_deref().map(|fl| &fl.failed[range.clone()]);
        let stiffened = stiffening.as_deref().map(|s| &s.0[range.clone()]);
        let scaled = scaling.as_deref().map(|s| (s.speed_cap[mb.body], &s.row_ratio[range.clone()]));
        // Particles made from elements: their lattice is squashed by F F0^-1, not by F.
        let carried = carried
            .as_deref()
            .filter(|c| c.rows.iter().any(|r| r.start < range.end && range.start < r.end))
            .map(|c| &c.inverse[range.clone()]);
        // The smallest stretch (or the screen of it) of row i's lattice; the plain rows read
        // F in place.
        fn lattice<T>(f: &[DMat3], carried: Option<&[DMat3]>, i: usize, of: fn(&DMat3) -> T) -> T {
            match carried {
                None => of(&f[i]),
                Some(inverse) => of(&(f[i] * inverse[i])),
            }
        }
        let screen = &mut mb.speed_screen;
        screen.resize(range.len(), RowSpeed::default());
        let last_largest = mb.last_speed;
        // Stress, and for the stable step each row's wave speed before the lattice's squashing
        // and an upper bound on it after (from a cheap lower bound on the smallest stretch).
        // Each row's stress is its own, so rayon splits the rows as it balances best; the largest
        // bound goes to the first row that has it, whatever the split.
        let first_of_largest = |a: (f64, usize), b: (f64, usize)| {
            if b.0 > a.0 || (b.0 == a.0 && b.1 < a.1) { b } else { a }
        };
        let top = stress.p[range.clone()]
            .par_chunks_mut(DEALT_BLOCK)
            .zip(mb.state.par_chunks_mut(DEALT_BLOCK))
            .zip(screen.par_chunks_mut(DEALT_BLOCK))
            .enumerate()
            .filter(|(b, _)| deals(*b))
            .flat_map_iter(|(b, ((p, state), screen))| {
                let first = b * DEALT_BLOCK;
                p.iter_mut().zip(state).zip(screen).enumerate().map(move |(k, row)| (first + k, row))
            })
            .map(|(i, ((p, state), screen))| {
                let input = StressInput { f: f[i], f_dot: f_dot[i], dt };
                if failed.is_some_and(|fl| fl[i]) {
                    *p = params.failed_stress(&input, state);
                    // A failed point that carries nothing sets no step.
                    if *p == DMat3::ZERO {
                        *screen = RowSpeed { unsquashed: 0.0, factor: 1.0, reach: f64::NEG_INFINITY, refined: 1 };
                        return (f64::NEG_INFINITY, usize::MAX);
                    }
                } else {
                    *p = params.stress(&input, state);
                }
                let unsquashed = params.wave_speed(&f[i], state);
                let factor = stiffened.map_or(1.0, |factor| factor[i]);
                let first = lattice(f, carried, i, StretchScreen::of);
                let speed = seen_speed(unsquashed, factor, scaled.map_or(1.0, |(_, ratio)| ratio[i]));
                let bound = speed / first.lower.max(1e-3);
                let mut row = RowSpeed { unsquashed, factor, reach: reach(speed, &first), refined: 0 };
                // Rows near the last step's largest speed take the second screen now, from the
                // products the first has formed (the rest only if the final pass needs them).
                if row.reach >= last_largest * (1.0 - REFINE_BELOW_LAST) {
                    row = RowSpeed { reach: reach(speed, &first.refined()), refined: 1, ..row };
                }
                *screen = row;
                (bound, i)
            })
            .reduce(|| (f64::NEG_INFINITY, usize::MAX), first_of_largest);
        // Every process's largest bound, combined as the reduction combines parts: the first
        // row of the largest, whatever the split.
        let top = match share.as_deref() {
            None => top,
            Some(share) => {
                share.gather_dealt(&mut stress.p[range.clone()]);
                share.gather_dealt(screen);
                share
                    .gather_dealt_serialised(&mut mb.state)
                    .unwrap_or_else(|e| panic!("a material history that does not serialise: {e}"));
                let tops = share.gather_one([top.0, top.1 as f64]);
                tops.into_iter().map(|[bound, i]| (bound, i as usize)).fold(top, first_of_largest)
            }
        };
        // The speed the step sees at row i: the lattice compressed to a third in one
        // direction needs a third of the step; with mass scaling, capped at the minimum step,
        // and the mass ratio that takes asked for.
        let exact = |i: usize| {
            let speed = screen[i].unsquashed / lattice(f, carried, i, min_stretch).max(1e-3) * screen[i].factor;
            match scaled {
                Some((cap, ratio)) => capped_speed(speed, ratio[i], cap),
                None => (speed, 0.0),
            }
        };
        // The eigenvalues are paid only where the bound, raised by their own rounding, reaches
        // the exact speed of the row with the largest bound (a lower bound on the maximum), or
        // the cap, by the first screen and then by the second: the maximum and every mass
        // request come out as if every row had been evaluated. A row left out has a speed
        // under the threshold.
        let threshold = if top.1 == usize::MAX { 0.0 } else { exact(top.1).0 };
        let floor = if top.1 == usize::MAX { f64::INFINITY } else { threshold };
        let cap = scaled.map_or(f64::INFINITY, |(cap, _)| cap);
        let chunks: Vec<(f64, Vec<(usize, f64)>)> = screen
            .par_chunks(CHUNK)
            .enumerate()
            .map(|(c, screen)| {
                let mut max_speed = 0.0f64;
                // Rows that need more mass (few: the squashed ones), as (row in body, ratio).
                let mut needed = Vec::new();
                for (k, row) in screen.iter().enumerate() {
                    let reaches = |reach: f64| !screened || reach >= floor || reach > cap;
                    if !reaches(row.reach) {
                        continue;
                    }
                    let i = c * CHUNK + k;
                    if screened && row.refined == 0 {
                        let speed = seen_speed(row.unsquashed, row.factor, scaled.map_or(1.0, |(_, ratio)| ratio[i]));
                        if !reaches(reach(speed, &lattice(f, carried, i, StretchScreen::of).refined())) {
                            continue;
                        }
                    }
                    let (seen, need) = exact(i);
                    if need > 0.0 {
                        needed.push((i, need));
                    }
                    max_speed = max_speed.max(seen);
                }
                (max_speed, needed)
            })
            .collect();
        speeds.0[mb.body] = chunks.iter().map(|c| c.0).fold(threshold, f64::max);
        mb.last_speed = speeds.0[mb.body];
        if let Some(s) = scaling.as_deref_mut() {
            for (i, need) in chunks.into_iter().flat_map(|c| c.1) {
                s.row_needed[range.start + i] = need;
            }
        }
    }
    // Laws that read a material's quantities find them here, so they need not know the material.
    if let Some(mut quantities) = quantities {
        for mb in bodies.0.iter() {
            for (k, name) in mb.params.published().iter().enumerate() {
                let Some(column) = quantities.index(name) else { continue };
                quantities.column_mut(column)[mb.points.clone()]
                    .par_iter_mut()
                    .zip(mb.state.par_iter())
                    .for_each(|(value, state)| *value = mb.params.quantity(state, k));
            }
        }
    }
}

/// Stored energy of material row `i` (None where the law has none).
fn row_energy<M: Constitutive>(
    params: &M,
    state: &M::State,
    deformation: &Deformation,
    failure: Option<&ParticleFailure>,
    i: usize,
) -> Option<f64> {
    let f = &deformation.f[i];
    let density = if failure.is_some_and(|fl| fl.failed[i]) {
        params.failed_strain_energy_density(f, state)
    } else {
        params.strain_energy_density(f, state)
    };
    Some(density? * deformation.volume[i])
}

fn export_fields<M: Constitutive>(
    bodies: Res<MaterialBodies<M>>,
    deformation: Res<Deformation>,
    failure: Option<Res<ParticleFailure>>,
    mut fields: ResMut<FieldTable>,
    mut ledger: ResMut<EnergyLedger>,
) {
    let source = crate::stage::short_type_name::<M>();
    let (mut stored, mut dissipated) = (Some(0.0), 0.0);
    let dissipates = bodies.0.iter().any(|mb| mb.params.dissipates());
    for mb in &bodies.0 {
        for (k, state) in mb.state.iter().enumerate() {
            let i = mb.points.start + k;
            stored = stored.and_then(|s| Some(s + row_energy(&mb.params, state, &deformation, failure.as_deref(), i)?));
            dissipated += mb.params.dissipated_energy_density(state) * deformation.volume[i];
        }
    }
    match stored {
        Some(e) => ledger.set_contribution("elastic", source, e),
        // Without a stored energy the internal energy cannot be broken down.
        None => ledger.breakdown_incomplete = true,
    }
    if dissipates {
        ledger.set_contribution("plastic_work", source, dissipated);
    }
    for mb in &bodies.0 {
        for (index, name) in mb.params.field_names().iter().enumerate() {
            let column = fields.column_mut(name);
            for (k, state) in mb.state.iter().enumerate() {
                column[mb.points.start + k] = mb.params.field(state, index);
            }
        }
    }
}

/// Stored elastic energy of every body of material `M` (None if `M` has no stored energy).
pub fn stored_energy<M: Constitutive>(world: &World) -> Option<f64> {
    let bodies = world.get_resource::<MaterialBodies<M>>()?;
    let deformation = world.resource::<Deformation>();
    let failure = world.get_resource::<ParticleFailure>();
    let mut total = 0.0;
    for mb in &bodies.0 {
        for (k, state) in mb.state.iter().enumerate() {
            total += row_energy(&mb.params, state, deformation, failure, mb.points.start + k)?;
        }
    }
    Some(total)
}
