//! Elements that are about to fail become peridynamic particles (issue 14): the scene's
//! `conversion: ToParticles(when: [...])` on an FE body names the criteria, and at the end of
//! every step (`DamagePhase::Convert`) the elements that meet any of them are chosen. The
//! change itself (the element and its unused nodes out, particles in, bonded and carrying the
//! element's mass, momentum, history and stress) is made between steps, where bodies and
//! systems may be added (`run::conversion`).
//!
//! What an element becomes: one particle at each point of the 4-point rule (the tet10's own
//! quadrature points; for a tet4, whose single point has no spin to give, the same four points
//! with the one point's history), so the particles can carry the element's angular momentum
//! as well as its linear momentum, and a tet10's four material histories stay where they were
//! computed.

use super::body::FeBodies;
use crate::correspondence::Deformation;
use crate::damage::{JohnsonCookDamageBodies, ParticleFailure};
use crate::material_points::quantity::EQUIVALENT_PLASTIC_STRAIN;
use crate::material_points::PointQuantities;
use crate::math::min_stretch;
use crate::points::Points;
use bevy_ecs::prelude::*;
use serde::{Deserialize, Serialize};

fn default_conversion_horizon() -> f64 {
    3.0
}

/// What the elements of an FE body become when they are about to fail.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum ConversionSpec {
    /// Peridynamic particles of the body's material, bonded within `horizon_factor` times
    /// their spacing (the cube root of a particle's volume).
    ToParticles {
        /// An element converts when any criterion holds at the end of a step.
        when: Vec<ConversionCriterion>,
        #[serde(default = "default_conversion_horizon")]
        horizon_factor: f64,
        /// Contact distance between the particles and the nodes of their mesh, as a fraction
        /// of the particle spacing: a particle sits a fifth to a third of an element's edge
        /// from the element's nodes, inside the scene's contact distance, and would be pushed
        /// off the mesh at once (with energy the scene never had).
        #[serde(default = "default_mesh_contact")]
        mesh_contact_distance: f64,
    },
}

fn default_mesh_contact() -> f64 {
    0.5
}

/// A condition on one element, from the end-of-step state of its quadrature points.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum ConversionCriterion {
    /// Johnson-Cook damage D of a quadrature point at or above this (the body needs the law).
    Damage(f64),
    /// Equivalent plastic strain of a quadrature point at or above this.
    PlasticStrain(f64),
    /// The smallest principal stretch of F at a quadrature point at or below this.
    MinStretch(f64),
    /// min_q J_q / max_q J_q of the isoparametric map over the element's quadrature points at
    /// or below this (a tet10 curving or folding; 0 or less for an inverted point, any kind).
    JacobianRatio(f64),
    /// The element's stable step at or below this fraction of its initial one (the smallest
    /// corner altitude against the reference one).
    StableStepFraction(f64),
    /// The element's stable step at or below this time (s), from its smallest corner altitude
    /// and the material's wave speed at rest.
    StableStepBelow(f64),
}

impl ConversionCriterion {
    pub fn name(&self) -> &'static str {
        match self {
            ConversionCriterion::Damage(_) => "Damage",
            ConversionCriterion::PlasticStrain(_) => "PlasticStrain",
            ConversionCriterion::MinStretch(_) => "MinStretch",
            ConversionCriterion::JacobianRatio(_) => "JacobianRatio",
            ConversionCriterion::StableStepFraction(_) => "StableStepFraction",
            ConversionCriterion::StableStepBelow(_) => "StableStepBelow",
        }
    }

    /// An out-of-range value, as a message.
    pub fn check(&self) -> Result<(), String> {
        let (value, ok, range) = match *self {
            ConversionCriterion::Damage(d) => (d, d > 0.0 && d <= 1.0, "in (0, 1]"),
            ConversionCriterion::PlasticStrain(e) => (e, e > 0.0 && e.is_finite(), "positive"),
            ConversionCriterion::MinStretch(l) => (l, l > 0.0 && l < 1.0, "in (0, 1)"),
            ConversionCriterion::JacobianRatio(r) => (r, r > 0.0 && r < 1.0, "in (0, 1)"),
            ConversionCriterion::StableStepFraction(f) => (f, f > 0.0 && f < 1.0, "in (0, 1)"),
            ConversionCriterion::StableStepBelow(t) => (t, t > 0.0 && t.is_finite(), "a positive time (s)"),
        };
        if ok { Ok(()) } else { Err(format!("{}({value}) must be {range}", self.name())) }
    }
}

impl ConversionSpec {
    pub fn criteria(&self) -> &[ConversionCriterion] {
        match self {
            ConversionSpec::ToParticles { when, .. } => when,
        }
    }

    pub fn horizon_factor(&self) -> f64 {
        match self {
            ConversionSpec::ToParticles { horizon_factor, .. } => *horizon_factor,
        }
    }

    pub fn mesh_contact_distance(&self) -> f64 {
        match self {
            ConversionSpec::ToParticles { mesh_contact_distance, .. } => *mesh_contact_distance,
        }
    }
}

/// One FE body that converts: where its particles go and what it has converted.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ConvertingBody {
    /// Index of the FE body in `FeBodies` and of the scene body.
    pub fe: usize,
    pub body: usize,
    pub criteria: Vec<ConversionCriterion>,
    pub horizon_factor: f64,
    /// The material's dilatational wave speed at rest (for `StableStepBelow`).
    pub wave_speed: f64,
    /// The body that holds its particles, once the first element has converted.
    pub particles: Option<usize>,
    pub converted_elements: usize,
}

/// The converting bodies, and the elements chosen this step (element indices of each body
/// as they are now, ascending), which the change between steps takes.
#[derive(Resource, Debug, Clone, Default)]
pub struct Conversion {
    pub bodies: Vec<ConvertingBody>,
    pub chosen: Vec<Vec<u32>>,
}

/// Whether element `e` of `body` meets a criterion.
fn meets(
    criteria: &[ConversionCriterion],
    wave_speed: f64,
    fe: &super::FeBody,
    e: usize,
    deformation: &Deformation,
    position: &[glam::DVec3],
    plastic_strain: Option<&[f64]>,
    damage: Option<&[f64]>,
) -> bool {
    let nq = fe.quadrature_per_element();
    let rows = fe.rows.start + e * nq..fe.rows.start + (e + 1) * nq;
    criteria.iter().any(|c| match *c {
        ConversionCriterion::Damage(d) => damage.is_some_and(|dm| rows.clone().any(|r| dm[r] >= d)),
        ConversionCriterion::PlasticStrain(p) => plastic_strain.is_some_and(|ep| rows.clone().any(|r| ep[r] >= p)),
        ConversionCriterion::MinStretch(l) => rows.clone().any(|r| !(min_stretch(&deformation.f[r]) > l)),
        ConversionCriterion::JacobianRatio(limit) => {
            let j = rows.clone().map(|r| deformation.f[r].determinant() * deformation.volume[r]);
            let (lo, hi) = j.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
            // Written so that a non-finite J converts too.
            !(lo > 0.0 && lo / hi > limit)
        }
        ConversionCriterion::StableStepFraction(f) => !(fe.altitude(e, position) > f * fe.reference_altitude[e]),
        ConversionCriterion::StableStepBelow(t) => {
            !(fe.kind.stable_length_factor() * fe.altitude(e, position) / wave_speed > t)
        }
    })
}

/// Chooses the elements to convert from the end-of-step state (eroded elements stay: they
/// carry nothing to hand over).
pub fn choose_elements_to_convert(
    mut conversion: ResMut<Conversion>,
    fe: Res<FeBodies>,
    deformation: Res<Deformation>,
    points: Res<Points>,
    quantities: Option<Res<PointQuantities>>,
    damage: Option<Res<JohnsonCookDamageBodies>>,
    failure: Option<Res<ParticleFailure>>,
) {
    let plastic_strain = quantities.as_deref().and_then(|q| q.get(EQUIVALENT_PLASTIC_STRAIN));
    let damage = damage.as_deref().map(|d| d.damage.as_slice());
    let Conversion { bodies, chosen } = &mut *conversion;
    chosen.resize(bodies.len(), Vec::new());
    for (b, chosen) in bodies.iter().zip(chosen.iter_mut()) {
        let body = &fe.0[b.fe];
        let nq = body.quadrature_per_element();
        chosen.clear();
        chosen.extend((0..body.elements()).filter(|&e| {
            // A failed point in an element that is not eroded (yet) has no F to judge by.
            let failed = failure.as_deref().is_some_and(|f| (0..nq).any(|q| f.failed[body.rows.start + e * nq + q]));
            !body.eroded[e]
                && !failed
                && meets(&b.criteria, b.wave_speed, body, e, &deformation, &points.position, plastic_strain, damage)
        }).map(|e| e as u32));
    }
}

/// Whether any element was chosen this step (the change between steps runs only then).
pub fn conversion_pending(conversion: &Conversion) -> bool {
    conversion.chosen.iter().any(|c| !c.is_empty())
}

/// The conversion's systems and tables, for scenes with a converting FE body: the choice at
/// the end of the step, F composed with what the particles carry, and both in checkpoints
/// (the change between steps is added by the build, `run::conversion`).
pub struct ConversionPlugin(pub Vec<ConvertingBody>);

/// What a checkpoint keeps of the conversion: the bodies (their particle bodies and counts),
/// and the carried deformation's rows and F0.
type SavedConversion = (Vec<ConvertingBody>, Vec<std::ops::Range<usize>>, Vec<glam::DMat3>);

impl crate::stage::EnginePlugin for ConversionPlugin {
    fn name(&self) -> &'static str {
        "conversion"
    }

    fn build(&self, builder: &mut crate::stage::SimBuilder) {
        use crate::correspondence::{CarriedDeformation, compose_carried_deformation};
        use crate::stage::{DamagePhase, GradientPhase};
        let world = &mut builder.world;
        let rows = crate::correspondence::material_row_count(world);
        world.insert_resource(Conversion { bodies: self.0.clone(), chosen: Vec::new() });
        world.insert_resource(CarriedDeformation {
            rows: Vec::new(),
            f0: vec![glam::DMat3::IDENTITY; rows],
            pull: vec![glam::DMat3::IDENTITY; rows],
        });
        if self.0.iter().any(|b| b.criteria.iter().any(|c| matches!(c, ConversionCriterion::PlasticStrain(_)))) {
            crate::material_points::request_quantity(world, EQUIVALENT_PLASTIC_STRAIN);
        }
        // The elements chosen are those of the step just taken, so nothing per row is kept
        // past it; the carried deformation is per material row.
        crate::rows::follow(world, "conversion", |world, change| {
            world.resource_mut::<Conversion>().chosen.clear();
            let mut carried = world.resource_mut::<CarriedDeformation>();
            change.material.table(&mut carried.f0, glam::DMat3::IDENTITY);
            change.material.table(&mut carried.pull, glam::DMat3::IDENTITY);
            carried.rows = carried.rows.iter().map(|r| change.material.range(r.clone())).collect();
        });
        crate::checkpoint::register::<SavedConversion>(
            world,
            "conversion",
            |w| {
                let carried = w.resource::<CarriedDeformation>();
                (w.resource::<Conversion>().bodies.clone(), carried.rows.clone(), carried.f0.clone())
            },
            |w, (bodies, rows, f0)| {
                w.resource_mut::<Conversion>().bodies = bodies;
                let mut carried = w.resource_mut::<CarriedDeformation>();
                carried.rows = rows;
                for (i, f) in f0.into_iter().enumerate() {
                    carried.set(i, f);
                }
            },
        );
        builder.schedule.add_systems(compose_carried_deformation.in_set(GradientPhase::Carry));
        builder.schedule.add_systems(choose_elements_to_convert.in_set(DamagePhase::Convert));
    }
}
