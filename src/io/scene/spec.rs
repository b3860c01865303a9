//! The scene file's types: what a user writes, field by field (documented in docs/scenes.md).

pub use crate::damage::DamageSpec;
pub use crate::extension::PluginDecl;
use crate::family::Influence;
use crate::geometry::Shape;
use glam::DVec3;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A scene with materials held as `M`, damage laws as `D`, probes as `P` and stage plugins as
/// `X`: raw RON text while parsing (each may name a registered extension), typed after.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(rename = "Scene", deny_unknown_fields)]
pub struct SceneSpec<M, D = DamageSpec, P = ProbeSpec, X = PluginDecl> {
    /// Names the output folder (`out/<name>/`) and the files in it.
    pub name: String,
    /// Named materials: `"copper": LinearElastic(density: 8930.0, ...)`.
    pub materials: BTreeMap<String, M>,
    pub bodies: Vec<BodySpec<D>>,
    #[serde(default)]
    pub boundaries: Vec<Boundary>,
    /// Rigid frictionless planes.
    #[serde(default)]
    pub walls: Vec<WallSpec>,
    /// Rigid projectiles (rigid spheres) hitting the bodies.
    #[serde(default)]
    pub projectiles: Vec<ProjectileSpec>,
    pub solver: Solver,
    #[serde(default)]
    pub output: OutputSpec,
    #[serde(default = "Vec::new")]
    pub probes: Vec<P>,
    /// Penalty contact between particles (all bodies, broken bonds too); none if absent.
    #[serde(default)]
    pub contact: Option<ContactSpec>,
    /// Stage plugins registered from outside the engine, by name: `plugins: [Gravity(...)]`.
    #[serde(default = "Vec::new")]
    pub plugins: Vec<X>,
}

/// A material once its model is known: the registry name and its parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialDecl {
    pub model: String,
    pub params: serde_json::Value,
}

pub type Scene = SceneSpec<MaterialDecl>;

// The sections of optional plugins are their own types, kept where the plugin is; the scene
// names them here.
pub use crate::contact::ContactSpec;
pub use crate::projectile::{ContactResponse, ProjectileMotion, ProjectileSpec};
pub use crate::viscosity::ViscositySpec;
pub use crate::wall::WallSpec;

fn default_horizon_factor() -> f64 {
    3.0
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename = "Body", deny_unknown_fields)]
pub struct BodySpec<D = DamageSpec> {
    pub name: String,
    /// Key into `materials`.
    pub material: String,
    /// Region the body fills; may be left out only by an FE body read from a mesh file.
    #[serde(default)]
    pub shape: Option<Shape>,
    /// Lattice spacing dx (m); each particle has volume dx^3. For an FE body: the cube size of
    /// the built-in mesher, or the nominal element size of a mesh file (contact distances).
    pub spacing: f64,
    /// Horizon delta = horizon_factor * spacing.
    #[serde(default = "default_horizon_factor")]
    pub horizon_factor: f64,
    #[serde(default)]
    pub influence: Influence,
    #[serde(default)]
    pub partial_volumes: bool,
    /// Moves each particle off its lattice site by up to this fraction of the spacing along each
    /// axis (a fixed pseudo-random pattern, the same every run), so cracks need not follow the
    /// lattice's axes; in [0, 0.5). 0: the plain lattice.
    #[serde(default)]
    pub lattice_jitter: f64,
    /// Summed initial velocity fields.
    #[serde(default)]
    pub initial_velocity: Vec<InitialVelocity>,
    /// Artificial viscosity (thesis eqs. 2.6-2.8); none if absent.
    #[serde(default)]
    pub viscosity: Option<ViscositySpec>,
    /// Zero-energy-mode control of the correspondence force; none if absent.
    #[serde(default)]
    pub stabilisation: Option<StabilisationSpec>,
    /// Damage laws (bond breaking, particle failure); none if empty.
    #[serde(default = "Vec::new")]
    pub damage: Vec<D>,
    /// What a particle's deformation gradient does when damage takes bonds from its family:
    /// `KeepGradient` (default) or `Refit`.
    #[serde(default)]
    pub family_change: crate::correspondence::FamilyChange,
    /// Finite elements instead of particles: `Tet4` or `Tet10`; absent: peridynamic particles.
    #[serde(default)]
    pub elements: Option<crate::fe::TetKind>,
    /// Gmsh mesh (MSH 4.1, ASCII or binary) of an FE body, relative to the scene file; absent:
    /// the built-in mesher fills `shape` with cubes of size `spacing`, six tets each.
    #[serde(default)]
    pub mesh: Option<String>,
    /// What an FE body's elements become when they are about to fail: `ToParticles(when:
    /// [...])`; absent: they stay elements (and erode if a damage law fails them).
    #[serde(default)]
    pub conversion: Option<crate::fe::conversion::ConversionSpec>,
}

impl<D> BodySpec<D> {
    /// The same body with each damage law read by `read` (raw text to typed laws).
    pub fn try_map_damage<T, E>(self, read: impl FnMut(D) -> Result<T, E>) -> Result<BodySpec<T>, E> {
        let BodySpec {
            name,
            material,
            shape,
            spacing,
            horizon_factor,
            influence,
            partial_volumes,
            lattice_jitter,
            initial_velocity,
            viscosity,
            stabilisation,
            damage,
            family_change,
            elements,
            mesh,
            conversion,
        } = self;
        let damage = damage.into_iter().map(read).collect::<Result<_, _>>()?;
        Ok(BodySpec {
            name,
            material,
            shape,
            spacing,
            horizon_factor,
            influence,
            partial_volumes,
            lattice_jitter,
            initial_velocity,
            viscosity,
            stabilisation,
            damage,
            family_change,
            elements,
            mesh,
            conversion,
        })
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum StabilisationSpec {
    /// Silling (2017) style penalty on the non-affine bond deformation z = Y - F xi:
    /// T = w k_i z with k_i = coefficient x (P-wave modulus) / tr(K_i).
    Silling { coefficient: f64 },
}

/// What a geometric probe measures to: the points themselves, or the surface of the body they
/// make up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum MeasuredOn {
    /// Particle centres and FE nodes. A particle body's centres sit half a spacing inside its
    /// surface, so an undeformed bar of length L reads L - dx.
    #[default]
    Centres,
    /// The particles' cells: each particle's lattice cube (side `spacing`) mapped by its
    /// deformation gradient, so the probe reaches the body's surface as a mesh's nodes do (and
    /// as an experiment measures it). FE nodes are on the surface already and count as they are;
    /// a body that forms no deformation gradient (bond-based laws) counts its cells undeformed.
    Cells,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Axis {
    X,
    Y,
    Z,
}

impl Axis {
    pub fn index(self) -> usize {
        self as usize
    }

    pub fn unit(self) -> DVec3 {
        DVec3::AXES[self.index()]
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum InitialVelocity {
    /// The same velocity (m/s) everywhere.
    Uniform(DVec3),
    /// Rigid rotation: v = angular_velocity x (X - center), rad/s.
    Rotation { center: DVec3, angular_velocity: DVec3 },
    /// First longitudinal mode of a free bar along `axis`:
    /// v_axis = amplitude cos(pi (s - s_min) / (s_max - s_min)), over the body's own extent.
    LongitudinalMode { axis: Axis, amplitude: f64 },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum Boundary {
    /// Points of `body` inside `region` do not move.
    Fixed { body: String, region: Shape },
    /// Points of `body` inside `region` move with `velocity` (m/s) throughout, or with
    /// `velocity` times the load curve's value at each time when it has one.
    Velocity {
        body: String,
        region: Shape,
        velocity: DVec3,
        #[serde(default)]
        curve: Option<crate::load_curve::LoadCurve>,
    },
}

impl Boundary {
    pub fn body(&self) -> &str {
        match self {
            Boundary::Fixed { body, .. } | Boundary::Velocity { body, .. } => body,
        }
    }

    pub fn region(&self) -> &Shape {
        match self {
            Boundary::Fixed { region, .. } | Boundary::Velocity { region, .. } => region,
        }
    }

    /// The velocity at the start (the curve's value at t = 0 scales it).
    pub fn velocity(&self) -> DVec3 {
        match self {
            Boundary::Fixed { .. } => DVec3::ZERO,
            Boundary::Velocity { velocity, curve, .. } => *velocity * curve.as_ref().map_or(1.0, |c| c.value(0.0)),
        }
    }

    pub fn curve(&self) -> Option<&crate::load_curve::LoadCurve> {
        match self {
            Boundary::Fixed { .. } => None,
            Boundary::Velocity { curve, .. } => curve.as_ref(),
        }
    }
}

fn default_safety_factor() -> f64 {
    0.5
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename = "Solver", deny_unknown_fields)]
pub struct Solver {
    /// Simulated time to reach (s).
    pub end_time: f64,
    /// Fraction of the stable step (spacing / wave speed) taken each step.
    #[serde(default = "default_safety_factor")]
    pub safety_factor: f64,
    /// A fixed step (s); must not exceed safety_factor * stable step at the start.
    #[serde(default)]
    pub time_step: Option<f64>,
    /// Stop after this many steps even if end_time is not reached.
    #[serde(default)]
    pub max_steps: Option<u64>,
    /// Stop the run (with a message) if the energy balance error exceeds this fraction.
    #[serde(default)]
    pub max_balance_error: Option<f64>,
    /// Selective mass scaling: add mass where a point's own step would fall below a minimum.
    #[serde(default)]
    pub mass_scaling: Option<MassScalingSpec>,
}

/// `MassScaling(minimum_step: 2e-9)`: LS-DYNA's DT2MS < 0. Every material point (particle or
/// quadrature point) whose own stable step, times the safety factor, would fall below
/// `minimum_step` gives its points the mass that holds it there; velocities are kept, so the
/// added mass brings kinetic energy (booked as external work) and momentum.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename = "MassScaling", deny_unknown_fields)]
pub struct MassScalingSpec {
    /// The smallest step the run takes (s), the safety factor included.
    pub minimum_step: f64,
}

fn default_true() -> bool {
    true
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename = "Output", deny_unknown_fields)]
pub struct OutputSpec {
    /// Write the VTU/PVD series.
    #[serde(default = "default_true")]
    pub vtu: bool,
    /// Simulated time between VTU frames (default: end_time / 10).
    #[serde(default)]
    pub frame_interval: Option<f64>,
    /// Simulated time between rows of history.csv (default: end_time / 200).
    #[serde(default)]
    pub history_interval: Option<f64>,
    /// Write fracture.csv (every broken bond, failed particle and eroded element) and mark
    /// the entities (`Failed`, `Eroded`, `Broken`).
    #[serde(default)]
    pub fracture_log: bool,
    /// Write fragments.csv (the connected pieces) at every history row.
    #[serde(default)]
    pub fragments: Option<FragmentsSpec>,
}

impl Default for OutputSpec {
    fn default() -> Self {
        Self { vtu: true, frame_interval: None, history_interval: None, fracture_log: false, fragments: None }
    }
}

fn default_min_points() -> usize {
    2
}

fn default_sectors() -> usize {
    36
}

/// `Fragments(min_points: 2)`: fragments.csv lists the fragments of at least `min_points`
/// points (a lone particle is a fragment of one).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename = "Fragments", deny_unknown_fields)]
pub struct FragmentsSpec {
    #[serde(default = "default_min_points")]
    pub min_points: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum ProbeSpec {
    /// max - min of the body's current positions along `axis` (m).
    Extent {
        name: String,
        body: String,
        axis: Axis,
        #[serde(default)]
        measured_on: MeasuredOn,
    },
    /// Extent along `axis` now minus in the reference configuration (m).
    ExtentChange { name: String, body: String, axis: Axis },
    /// Largest distance of the body's points from the line through `origin` along `direction` (m).
    MaxRadialDistance {
        name: String,
        body: String,
        origin: DVec3,
        direction: DVec3,
        #[serde(default)]
        measured_on: MeasuredOn,
    },
    /// Largest value of a point field over the body.
    FieldMax { name: String, body: String, field: String },
    /// Volume-weighted mean of a point field over the body.
    FieldMean { name: String, body: String, field: String },
    /// Mass-weighted mean velocity component (m/s).
    MeanVelocity { name: String, body: String, axis: Axis },
    /// Velocity component of the body's point nearest `at` in the reference configuration (a
    /// rod's tip or tail, say) (m/s).
    PointVelocity { name: String, body: String, at: DVec3, axis: Axis },
    /// Radial cracks on a face: of the particles within `depth` of the plane through `center`
    /// normal to `normal` (reference positions) and between `inner_radius` and `outer_radius`
    /// of `center`, the number of separate runs of angular sectors whose volume-weighted mean
    /// of `field` reaches `threshold` (0 when every sector or none does).
    RadialCracks {
        name: String,
        body: String,
        field: String,
        center: DVec3,
        normal: DVec3,
        depth: f64,
        inner_radius: f64,
        outer_radius: f64,
        threshold: f64,
        #[serde(default = "default_sectors")]
        sectors: usize,
    },
    /// Angle (degrees) from the face plane of the cone of damage under an impact: in layers of
    /// `layer` from the plane through `center` along `normal` (into the body; reference
    /// positions), the largest distance from the axis of a particle whose `field` reaches
    /// `threshold`; the slope of depth on that radius, fitted by least squares, as an angle.
    /// NaN while fewer than three layers have damage.
    DamageConeAngle {
        name: String,
        body: String,
        field: String,
        center: DVec3,
        normal: DVec3,
        layer: f64,
        threshold: f64,
    },
    /// Normal force of a wall on the particles in the last step (N).
    WallForce { name: String, wall: String },
    /// Normal impulse a wall has given the particles so far (N s).
    WallImpulse { name: String, wall: String },
    /// How far a wall has moved along its normal, towards the particles (m): a platen's
    /// displacement in a crush test.
    WallDisplacement { name: String, wall: String },
    /// Fraction of the body's initial bond weight that is broken (needs a damage law).
    BrokenBondFraction { name: String, body: String },
    /// Centre of a projectile along `axis` (m).
    ProjectilePosition { name: String, projectile: String, axis: Axis },
    /// Velocity of a projectile along `axis` (m/s).
    ProjectileVelocity { name: String, projectile: String, axis: Axis },
    /// Contact force of a projectile on the particles over the last step (N): its component
    /// along `axis`, or its magnitude without one.
    ProjectileForce {
        name: String,
        projectile: String,
        #[serde(default)]
        axis: Option<Axis>,
    },
    /// Speed of a projectile once it has left the target (m/s); NaN before (see docs/scenes.md).
    ResidualVelocity { name: String, projectile: String },
    /// Number of fragments (connected pieces, all bodies) of at least `min_points` points.
    Fragments {
        name: String,
        #[serde(default = "default_min_points")]
        min_points: usize,
    },
    /// Mass of the largest fragment (kg).
    LargestFragmentMass { name: String },
    /// A probe registered from outside the engine (`MaterialRegistry::register_probe`), written
    /// in the scene by its own name: `kind` is that name, `params` its fields as its type parsed
    /// and checked them.
    Registered { kind: String, name: String, params: serde_json::Value },
}

impl ProbeSpec {
    pub fn name(&self) -> &str {
        match self {
            ProbeSpec::Extent { name, .. }
            | ProbeSpec::ExtentChange { name, .. }
            | ProbeSpec::MaxRadialDistance { name, .. }
            | ProbeSpec::FieldMax { name, .. }
            | ProbeSpec::FieldMean { name, .. }
            | ProbeSpec::MeanVelocity { name, .. }
            | ProbeSpec::RadialCracks { name, .. }
            | ProbeSpec::DamageConeAngle { name, .. }
            | ProbeSpec::PointVelocity { name, .. }
            | ProbeSpec::WallForce { name, .. }
            | ProbeSpec::WallImpulse { name, .. }
            | ProbeSpec::WallDisplacement { name, .. }
            | ProbeSpec::BrokenBondFraction { name, .. }
            | ProbeSpec::ProjectilePosition { name, .. }
            | ProbeSpec::ProjectileVelocity { name, .. }
            | ProbeSpec::ProjectileForce { name, .. }
            | ProbeSpec::ResidualVelocity { name, .. }
            | ProbeSpec::Fragments { name, .. }
            | ProbeSpec::LargestFragmentMass { name }
            | ProbeSpec::Registered { name, .. } => name,
        }
    }

    /// The body the probe reads, if it reads one.
    pub fn body(&self) -> Option<&str> {
        match self {
            ProbeSpec::Extent { body, .. }
            | ProbeSpec::ExtentChange { body, .. }
            | ProbeSpec::MaxRadialDistance { body, .. }
            | ProbeSpec::FieldMax { body, .. }
            | ProbeSpec::FieldMean { body, .. }
            | ProbeSpec::MeanVelocity { body, .. }
            | ProbeSpec::RadialCracks { body, .. }
            | ProbeSpec::DamageConeAngle { body, .. }
            | ProbeSpec::PointVelocity { body, .. }
            | ProbeSpec::BrokenBondFraction { body, .. } => Some(body),
            ProbeSpec::WallForce { .. }
            | ProbeSpec::WallImpulse { .. }
            | ProbeSpec::WallDisplacement { .. }
            | ProbeSpec::Fragments { .. }
            | ProbeSpec::LargestFragmentMass { .. } => None,
            ProbeSpec::ProjectilePosition { .. }
            | ProbeSpec::ProjectileVelocity { .. }
            | ProbeSpec::ProjectileForce { .. }
            | ProbeSpec::ResidualVelocity { .. } => None,
            ProbeSpec::Registered { .. } => None,
        }
    }

    /// The point field the probe reads, if it reads one.
    pub fn field(&self) -> Option<&str> {
        match self {
            ProbeSpec::FieldMax { field, .. }
            | ProbeSpec::FieldMean { field, .. }
            | ProbeSpec::RadialCracks { field, .. }
            | ProbeSpec::DamageConeAngle { field, .. } => Some(field),
            _ => None,
        }
    }

    /// Whether the probe reads the fragment analysis.
    pub fn reads_fragments(&self) -> bool {
        matches!(self, ProbeSpec::Fragments { .. } | ProbeSpec::LargestFragmentMass { .. })
    }

    /// The projectile the probe reads, if it reads one.
    pub fn projectile(&self) -> Option<&str> {
        match self {
            ProbeSpec::ProjectilePosition { projectile, .. }
            | ProbeSpec::ProjectileVelocity { projectile, .. }
            | ProbeSpec::ProjectileForce { projectile, .. }
            | ProbeSpec::ResidualVelocity { projectile, .. } => Some(projectile),
            _ => None,
        }
    }
}
