//! Failing finite elements become peridynamic particles, between steps (issue 14; the criteria
//! and the choice, made in the step, are `fe::conversion`).
//!
//! One change per converting body and step:
//! 1. The chosen elements' mass leaves their nodes: each node gives its HRZ share of the
//!    element's mass (all it has left once no element uses it any more), with the momentum that
//!    mass carries, and the element's force on it (so the next half kick is the remaining
//!    mesh's).
//! 2. Four particles per element, at the points of the 4-point rule, take that mass in equal
//!    parts, with velocities interpolated from the nodes and corrected by one translation and
//!    one rotation, so the element's linear and angular momentum go over exactly; each takes the
//!    history, F and volume of its quadrature point (`Remap::sources`).
//! 3. The particles join the FE body's particle body (made at its first conversion, named
//!    `<body>.particles`), and every particle of it takes the configuration now as its
//!    reference, carrying the deformation it has (`CarriedDeformation`), so nothing springs
//!    apart: particles keep the bonds they had (broken ones stay broken) and each new particle
//!    bonds to every particle of the body within the horizon. A particle made from a failed
//!    point is failed: its bonds are broken from the start and it only collides (an element
//!    with a failed point converts rather than erodes).
//! 4. The elements and the nodes that no element uses any more are retired.
//!
//! What does not go over exactly is booked: the kinetic energy of four points against the
//! nodal shares they replace (`EnergyLedger::converted`).

use crate::contact::{ContactBody, ContactSpec, ParticleContact};
use crate::correspondence::{CarriedDeformation, CorrespondenceRows, Deformation, FamilyTable};
use crate::damage::{BondDamage, JohnsonCookDamage, JohnsonCookDamageBodies, ParticleFailure};
use crate::family::{FamilySpec, Influence};
use crate::fe::conversion::{Conversion, Placement, conversion_pending};
use crate::fe::element::lumped_masses;
use crate::fe::{FeBodies, TetKind};
use crate::integrate::WaveSpeeds;
use crate::lifecycle::{Converted, ElementEntities};
use crate::material::MaterialRegistry;
use crate::points::{Bodies, BodyInfo, Constraints, Points, RefPoint};
use crate::rereference::NewReference;
use crate::row_log::{Topology, TopologyEvent, apply_change, init_topology, move_engine_tables};
use crate::rows::{Remap, RowChange};
use crate::scene::MaterialDecl;
use crate::sim::Simulation;
use bevy_ecs::prelude::*;
use glam::{DMat3, DVec3};
use kiddo::{ImmutableKdTree, SquaredEuclidean};

/// What the particle body of one converting FE body is made of, kept from the scene at build.
#[derive(Debug, Clone)]
pub struct ParticleBodyPlan {
    pub name: String,
    pub material: String,
    pub decl: MaterialDecl,
    /// rho c^2 of the material at rest (contact stiffness).
    pub p_wave_modulus: f64,
    /// The cube root of a particle's reference volume (a quarter of the mean element volume).
    pub spacing: f64,
    pub horizon_factor: f64,
    /// Contact distance between the particles and the FE body's nodes (m).
    pub mesh_contact_distance: f64,
    /// The FE body's index among the bodies.
    pub mesh_body: usize,
    /// The FE body's Johnson-Cook damage, which its particles keep accumulating.
    pub johnson_cook: Option<JohnsonCookDamage>,
    /// The particle bodies of the same material the particles bond to where they are within
    /// both horizons (`conversion_hosts`).
    pub hosts: Vec<usize>,
    /// The particle body's zero-energy-mode control (`ConversionSpec::stabilisation`).
    pub stabilisation: Option<crate::stabilisation::StabilisationSpec>,
}

/// The plans of every converting body, the registry that installs their materials, and the
/// particle contact to install at the first conversion in a scene that has none (the
/// particles touch the remaining mesh through it, thesis ch. 5.2; a scene pays for it only
/// once something has converted).
#[derive(Resource, Clone)]
pub struct ConversionPlans {
    pub registry: MaterialRegistry,
    pub bodies: Vec<ParticleBodyPlan>,
    pub contact: (ContactSpec, Vec<ContactBody>),
}

/// The change between steps: converts what the step chose, and logs it.
pub fn convert_chosen_elements(sim: &mut Simulation) {
    let Some(conversion) = sim.world.get_resource::<Conversion>() else { return };
    if !conversion_pending(conversion) {
        return;
    }
    // At the end time the change would open a step that never comes: the last frame and the
    // fracture log were written by the step before it, so it would be counted in the summary
    // and nowhere else. (A run extended later resumes from a checkpoint written before its
    // last, shortened step, so nothing it would need is lost.)
    if sim.clock().reached_end() {
        return;
    }
    let chosen = std::mem::take(&mut sim.world.resource_mut::<Conversion>().chosen);
    let (time, step) = (sim.clock().time, sim.clock().step);
    for (converting, elements) in chosen.into_iter().enumerate() {
        if elements.is_empty() {
            continue;
        }
        convert_elements(sim, converting, &elements, time);
        sim.world.resource_mut::<Topology>().events.push(TopologyEvent::Converted { time, step, converting, elements });
    }
}

/// One particle to be made: where, how heavy and fast, and the quadrature row it comes from.
#[derive(Debug, Clone, Copy)]
struct NewParticle {
    position: DVec3,
    velocity: DVec3,
    mass: f64,
    /// Material row of the quadrature point whose history, F and stress it takes.
    source: usize,
    /// F at that point: what the particle carries.
    f0: DMat3,
    /// Its share of the point's reference volume (energies), and that volume now (its bonds).
    reference_volume: f64,
    volume: f64,
    /// Whether its point had failed: the particle is made failed (no bonds, F = I, it collides).
    failed: bool,
}

/// What the elements hand over, worked out before anything changes.
#[derive(Debug, Default)]
struct Handover {
    /// (node row, mass it gives).
    takes: Vec<(usize, f64)>,
    /// Node rows no element uses afterwards (they give all their mass, and are retired).
    orphans: Vec<usize>,
    /// (node row, the converted elements' force on it).
    forces: Vec<(usize, DVec3)>,
    particles: Vec<NewParticle>,
    /// Kinetic energy of the mass taken from the nodes.
    kinetic_taken: f64,
    /// How many particles each element made, in the order of the elements.
    counts: Vec<usize>,
}

/// Whether barycentric sites all lie in one plane (their spread has a null direction).
fn in_a_plane(sites: &[[f64; 4]]) -> bool {
    let point = |l: &[f64; 4]| DVec3::new(l[1], l[2], l[3]);
    let centre = sites.iter().map(point).sum::<DVec3>() / sites.len() as f64;
    let spread = sites.iter().fold(DMat3::ZERO, |m, l| {
        let r = point(l) - centre;
        m + crate::math::outer(r, r)
    });
    let scale = spread.x_axis.x + spread.y_axis.y + spread.z_axis.z;
    !(spread.determinant() > 1e-9 * scale.powi(3))
}

/// The points of the 4-point rule, in barycentric coordinates: where the particles sit.
fn particle_sites() -> [[f64; 4]; 4] {
    let rule = TetKind::Tet10.quadrature();
    [rule[0].barycentric, rule[1].barycentric, rule[2].barycentric, rule[3].barycentric]
}

/// Velocities u_q of points of masses `m` at `x` corrected by one translation a and one
/// rotation w about their centre of mass, so that they carry momentum `p` and angular momentum
/// `l` (about the origin): sum m (u + a) = p, and I w = l - sum m x x (u + a) with I the points'
/// inertia about their centre (with four or more points not in a plane, I is invertible).
fn carry_momentum(m: &[f64], x: &[DVec3], u: &[DVec3], p: DVec3, l: DVec3) -> Vec<DVec3> {
    let total: f64 = m.iter().sum();
    let centre = x.iter().zip(m).map(|(x, m)| *x * *m).sum::<DVec3>() / total;
    let a = (p - u.iter().zip(m).map(|(u, m)| *u * *m).sum::<DVec3>()) / total;
    let mut rest = l;
    let mut inertia = DMat3::ZERO;
    for q in 0..x.len() {
        rest -= x[q].cross(u[q] + a) * m[q];
        let r = x[q] - centre;
        inertia += (DMat3::IDENTITY * r.length_squared() - crate::math::outer(r, r)) * m[q];
    }
    let scale = inertia.x_axis.x + inertia.y_axis.y + inertia.z_axis.z;
    let w = if inertia.determinant().abs() > 1e-12 * scale.powi(3) { inertia.inverse() * rest } else { DVec3::ZERO };
    (0..x.len()).map(|q| u[q] + a + w.cross(x[q] - centre)).collect()
}

/// Which of an element's quadrature points each lattice site stands for. Every point gets at
/// least one site (first each point the nearest free site, nearest pairs first; then every
/// other site its nearest point), so that the sites of point q, sharing its mass and volume,
/// carry its history, its stored energy and its plastic work exactly: with each site taking
/// its nearest point and an equal share of the element, the points nearest more sites counted
/// more (23 mJ of plastic work made at the event of the test, 0.2 % of the bar's 12 J).
/// Needs at least as many sites as points.
fn sites_of_points(lattice: &[[f64; 4]], points: &[[f64; 4]]) -> Vec<usize> {
    let distance = |l: &[f64; 4], p: &[f64; 4]| (0..4).map(|k| (l[k] - p[k]).powi(2)).sum::<f64>();
    let mut pairs: Vec<(f64, usize, usize)> = (0..lattice.len())
        .flat_map(|s| (0..points.len()).map(move |q| (s, q)))
        .map(|(s, q)| (distance(&lattice[s], &points[q]), s, q))
        .collect();
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let mut of = vec![usize::MAX; lattice.len()];
    let mut served = vec![false; points.len()];
    for &(_, s, q) in &pairs {
        if of[s] == usize::MAX && !served[q] {
            (of[s], served[q]) = (q, true);
        }
    }
    for (s, point) in of.iter_mut().enumerate() {
        if *point == usize::MAX {
            *point = (0..points.len())
                .min_by(|&a, &b| distance(&lattice[s], &points[a]).total_cmp(&distance(&lattice[s], &points[b])))
                .unwrap_or(0);
        }
    }
    of
}

/// The sites of a lattice of spacing `spacing` through `origin`, laid over the FE body's
/// reference configuration, that lie strictly inside the straight tet of reference corners
/// `corners`, as barycentric coordinates. Converted neighbours' sites together are that one
/// lattice mapped by the mesh's continuous deformation, so the particles lie as a peridynamic
/// body's do, with no gaps or overlaps at the elements' faces.
fn lattice_sites(corners: &[DVec3; 4], origin: DVec3, spacing: f64) -> Vec<[f64; 4]> {
    let m = DMat3::from_cols(corners[1] - corners[0], corners[2] - corners[0], corners[3] - corners[0]);
    if !(m.determinant() > 0.0) {
        return Vec::new();
    }
    let inverse = m.inverse();
    let (lo, hi) = corners.iter().fold((corners[0], corners[0]), |(lo, hi), x| (lo.min(*x), hi.max(*x)));
    let first = ((lo - origin) / spacing).ceil();
    let last = ((hi - origin) / spacing).floor();
    let mut sites = Vec::new();
    for k in first.z as i64..=last.z as i64 {
        for j in first.y as i64..=last.y as i64 {
            for i in first.x as i64..=last.x as i64 {
                let x = origin + DVec3::new(i as f64, j as f64, k as f64) * spacing;
                let l = inverse * (x - corners[0]);
                let at = [1.0 - l.x - l.y - l.z, l.x, l.y, l.z];
                if at.iter().all(|w| *w > 0.0) {
                    sites.push(at);
                }
            }
        }
    }
    sites
}

fn hand_over(world: &World, converting: usize, elements: &[u32]) -> Handover {
    let conversion = &world.resource::<Conversion>().bodies[converting];
    let fe = &world.resource::<FeBodies>().0[conversion.fe];
    let points = world.resource::<Points>();
    let deformation = world.resource::<Deformation>();
    let failure = world.get_resource::<ParticleFailure>();
    let (kind, nn, nq) = (fe.kind, fe.kind.nodes(), fe.quadrature_per_element());
    let local = |n: u32| n as usize - fe.nodes.start;
    // How many elements use each node, and how many of them convert now.
    let mut uses = vec![0u32; fe.nodes.len()];
    for n in &fe.connectivity {
        uses[local(*n)] += 1;
    }
    let mut converting_uses = vec![0u32; fe.nodes.len()];
    for &e in elements {
        for n in &fe.connectivity[e as usize * nn..(e as usize + 1) * nn] {
            converting_uses[local(*n)] += 1;
        }
    }
    // A node all of whose elements convert now is left without one.
    let orphaned: Vec<bool> = uses.iter().zip(&converting_uses).map(|(u, c)| u == c).collect();
    let mut left: Vec<f64> = points.mass[fe.nodes.clone()].to_vec();
    let mut out = Handover::default();
    let sites = particle_sites();
    for &e in elements {
        let e = e as usize;
        let nodes = &fe.connectivity[e * nn..(e + 1) * nn];
        let reference: Vec<DVec3> = nodes.iter().map(|n| points.reference[*n as usize].x).collect();
        let unit = lumped_masses(kind, &reference, 1.0).unwrap_or_else(|_| vec![1.0; nn]);
        let scale = fe.element_mass[e] / unit.iter().sum::<f64>();
        let (mut mass, mut momentum, mut angular) = (0.0, DVec3::ZERO, DVec3::ZERO);
        for (a, n) in nodes.iter().enumerate() {
            let (row, k) = (*n as usize, local(*n));
            converting_uses[k] -= 1;
            // A node no element keeps gives all it has: the last of its elements takes it.
            let all_of_it = orphaned[k] && converting_uses[k] == 0;
            let take = if all_of_it { left[k] } else { (unit[a] * scale).min(left[k]) };
            left[k] -= take;
            if all_of_it {
                out.orphans.push(row);
            }
            let (y, v) = (points.position[row], points.velocity[row]);
            mass += take;
            momentum += v * take;
            angular += y.cross(v) * take;
            out.kinetic_taken += 0.5 * take * v.length_squared();
            out.takes.push((row, take));
            out.forces.push((row, fe.element_force[e * nn + a]));
        }
        // A failed or folded element is placed by its corners alone: a tet10's quadratic map
        // of a tangled element can put a site outside the element, through a wall or another
        // body, with a velocity no node has. Inside the corners' tet nothing is crossed.
        let sound = (0..nq).all(|q| {
            let r = fe.rows.start + e * nq + q;
            !failure.is_some_and(|f| f.failed[r]) && deformation.f[r].determinant() > 0.05
        });
        let (place, placed_by) = if sound { (kind, nn) } else { (TetKind::Tet4, 4) };
        // The lattice's sites where the element holds enough of them to carry its spin (four,
        // not in a plane); the 4-point rule's otherwise.
        let lattice = match conversion.placement {
            Placement::QuadraturePoints => Vec::new(),
            Placement::Lattice => {
                let corners = [0, 1, 2, 3].map(|a| reference[a]);
                lattice_sites(&corners, conversion.lattice_origin, conversion.lattice_spacing)
            }
        };
        let on_lattice = lattice.len() >= 4 && !in_a_plane(&lattice);
        let element_sites: &[[f64; 4]] = if on_lattice { &lattice } else { &sites };
        let count = element_sites.len();
        let mut x = vec![DVec3::ZERO; count];
        let mut u = vec![DVec3::ZERO; count];
        for (q, l) in element_sites.iter().enumerate() {
            let n = place.shape(*l);
            for (a, node) in nodes[..placed_by].iter().enumerate() {
                x[q] += points.position[*node as usize] * n[a];
                u[q] += points.velocity[*node as usize] * n[a];
            }
        }
        // Each site's quadrature point and its share of that point (of its mass and volume):
        // on the quadrature sites a tet10 particle takes its own point and a tet4's four share
        // the one; a lattice site shares its point with the other sites of that point.
        let volume_of = |q: usize| deformation.volume[fe.rows.start + e * nq + q];
        // (point, mass, reference volume) of each site.
        let shares: Vec<(usize, f64, f64)> = if on_lattice {
            let of = sites_of_points(&lattice, &sites[..nq]);
            let mut per_point = vec![0usize; nq];
            for q in &of {
                per_point[*q] += 1;
            }
            let element_volume: f64 = (0..nq).map(volume_of).sum();
            of.iter()
                .map(|q| {
                    let n = per_point[*q] as f64;
                    (*q, mass * volume_of(*q) / element_volume / n, volume_of(*q) / n)
                })
                .collect()
        } else {
            let share = if nq == 4 { 1.0 } else { 0.25 };
            (0..count)
                .map(|q| {
                    let point = if nq == 4 { q } else { 0 };
                    (point, mass / count as f64, volume_of(point) * share)
                })
                .collect()
        };
        let masses: Vec<f64> = shares.iter().map(|s| s.1).collect();
        let v = carry_momentum(&masses, &x, &u, momentum, angular);
        out.counts.push(count);
        for (q, &(point, _, reference_volume)) in shares.iter().enumerate() {
            let source = fe.rows.start + e * nq + point;
            let mut f0 = deformation.f[source];
            let failed = failure.is_some_and(|f| f.failed[source]);
            // An element folded past use (J near zero or inverted) hands over no deformation: its
            // particles start from where they are, unstressed, with the history they had. A
            // failed point carries none either.
            if failed || !(f0.determinant() > 0.05) {
                f0 = DMat3::IDENTITY;
            }
            let volume = reference_volume * f0.determinant();
            out.particles.push(NewParticle {
                position: x[q],
                velocity: v[q],
                mass: masses[q],
                source,
                f0,
                reference_volume,
                volume,
                failed,
            });
        }
    }
    out
}

/// The particle body of converting body `converting`, made (empty, its plugins' tables
/// registered with an empty range where its rows will go) at the first conversion.
fn particle_body(sim: &mut Simulation, converting: usize) -> usize {
    if let Some(body) = sim.world.resource::<Conversion>().bodies[converting].particles {
        return body;
    }
    let plan = sim.world.resource::<ConversionPlans>().bodies[converting].clone();
    let registry = sim.world.resource::<ConversionPlans>().registry.clone();
    let index = sim.world.resource::<Bodies>().0.len();
    let at = sim.points().len();
    let horizon = plan.horizon_factor * plan.spacing;
    sim.world.resource_mut::<Bodies>().0.push(BodyInfo {
        name: plan.name.clone(),
        material: plan.material.clone(),
        points: at..at,
        material_rows: at..at,
        elements: None,
        spacing: plan.spacing,
        horizon,
        family: FamilySpec { horizon, spacing: plan.spacing, influence: Influence::Constant, partial_volumes: false },
        stiffening: 1.0,
        part_of: Some(plan.mesh_body),
    });
    sim.world.resource_mut::<WaveSpeeds>().0.push(0.0);
    let kind = registry.get(&plan.decl.model).expect("validated model");
    sim.with_builder(|builder| (kind.install)(builder, &plan.decl.params, index, at..at))
        .expect("the FE body's material installs the same for its particles");
    {
        // The hosts' particles carry their deformation from the first conversion on (until
        // then they go by their own reference, and F0 = I changes nothing).
        let hosts: Vec<_> =
            plan.hosts.iter().map(|&h| sim.world.resource::<Bodies>().0[h].material_rows.clone()).collect();
        let mut carried = sim.world.resource_mut::<CarriedDeformation>();
        carried.rows.push(at..at);
        carried.rows.extend(hosts);
    }
    if let Some(law) = plan.johnson_cook {
        let law = JohnsonCookDamage { band_width: horizon, ..law };
        sim.world.resource_mut::<JohnsonCookDamageBodies>().bodies.push((at..at, law));
    }
    if let Some(mut bonds) = sim.world.get_resource_mut::<BondDamage>() {
        bonds.correspondence.push(at..at);
    }
    if !sim.world.contains_resource::<ParticleContact>() {
        let (spec, bodies) = sim.world.resource::<ConversionPlans>().contact.clone();
        sim.with_builder(|builder| {
            builder.add_plugin(crate::contact::ParticleContactPlugin { spec, bodies });
        });
    }
    if let Some(mut contact) = sim.world.get_resource_mut::<ParticleContact>() {
        contact.add_body(ContactBody {
            spacing: plan.spacing,
            self_contact: true,
            p_wave_modulus: plan.p_wave_modulus,
        });
        contact.set_pair_distance(index, plan.mesh_body, plan.mesh_contact_distance);
    }
    sim.world.resource_mut::<Conversion>().bodies[converting].particles = Some(index);
    index
}

/// Converts `elements` (indices as they are now, ascending) of converting body `converting`.
/// Also what a resumed run replays: the structure it makes depends on the element list only.
pub fn convert_elements(sim: &mut Simulation, converting: usize, elements: &[u32], time: f64) {
    init_topology(&mut sim.world);
    let control_before = crate::stabilisation::stored_energy(&sim.world);
    let handover = hand_over(&sim.world, converting, elements);
    {
        let mut points = sim.world.resource_mut::<Points>();
        for &(row, take) in &handover.takes {
            points.mass[row] -= take;
        }
        for &row in &handover.orphans {
            points.mass[row] = 0.0;
        }
        for &(row, f) in &handover.forces {
            points.force[row] -= f;
        }
    }
    let body = particle_body(sim, converting);
    let owner = sim.world.resource::<Bodies>().0[body].points.clone();
    let count = handover.particles.len();
    let (points_len, material_len) = (sim.points().len(), crate::correspondence::material_row_count(&sim.world));
    let sources = handover.particles.iter().enumerate().map(|(k, p)| (owner.end + k, p.source)).collect();
    let grow = RowChange {
        points: Remap::append(points_len, owner.clone(), count),
        material: Remap::append(material_len, owner.clone(), count).with_sources(sources),
    };
    move_engine_tables(&mut sim.world, &grow, time, body as u16);
    let new_rows = owner.end..owner.end + count;
    {
        let mut points = sim.world.resource_mut::<Points>();
        for (k, p) in handover.particles.iter().enumerate() {
            let i = new_rows.start + k;
            points.reference[i] = RefPoint { x: p.position, volume: p.volume };
            points.position[i] = p.position;
            points.velocity[i] = p.velocity;
            points.mass[i] = p.mass;
            points.body[i] = body as u16;
        }
    }
    crate::rows::apply(&mut sim.world, &grow);
    // The failed flag came over with the point's tables; the failure list (what the per-step
    // passes read) learns of the particles too.
    if let Some(mut failure) = sim.world.get_resource_mut::<ParticleFailure>() {
        for (k, p) in handover.particles.iter().enumerate() {
            if p.failed {
                failure.list.push((new_rows.start + k) as u32);
            }
        }
    }
    let rows = sim.world.resource::<Bodies>().0[body].points.clone();
    {
        let mut correspondence = sim.world.resource_mut::<CorrespondenceRows>();
        if !rows.clone().all(|i| correspondence.contains(i)) {
            correspondence.push(rows.clone());
        }
    }
    {
        let mut deformation = sim.world.resource_mut::<Deformation>();
        for (k, p) in handover.particles.iter().enumerate() {
            deformation.volume[new_rows.start + k] = p.reference_volume;
        }
    }
    let f0: Vec<DMat3> = handover.particles.iter().map(|p| p.f0).collect();
    let hosts = sim.world.resource::<ConversionPlans>().bodies[converting].hosts.clone();
    let bodies: Vec<usize> = std::iter::once(body).chain(hosts).collect();
    crate::rereference::take_current_reference(&mut sim.world, &bodies, new_rows.clone(), &f0, |world, infos| {
        NewReference { families: joined_families(world, infos, new_rows.clone()), intact: None }
    });
    crate::fe::mesh_tie::tie_new_particles(&mut sim.world, converting, elements, &handover.counts, new_rows.clone());
    retire_converted(sim, converting, elements, &grow, &handover.orphans, time);
    crate::rereference::apply_pending_failures(&mut sim.world);
    let plan = &sim.world.resource::<ConversionPlans>().bodies[converting];
    if let Some(crate::stabilisation::StabilisationSpec::Silling { coefficient }) = plan.stabilisation {
        // Every family of the body changed: its control stiffness is formed again.
        let modulus = plan.p_wave_modulus;
        let rows = sim.world.resource::<Bodies>().0[body].points.clone();
        sim.with_builder(|builder| crate::stabilisation::add_rows(builder, rows, coefficient, modulus));
    }
    // The body's bonds took the configuration now as their reference, so what the control
    // stored is released (0 before the control's first rows exist).
    crate::stabilisation::book_released_energy(&mut sim.world, control_before);
    let kinetic: f64 = handover.particles.iter().map(|p| 0.5 * p.mass * p.velocity.length_squared()).sum();
    sim.world.resource_mut::<crate::energy::EnergyLedger>().converted += kinetic - handover.kinetic_taken;
    sim.world.resource_mut::<Conversion>().bodies[converting].converted_elements += elements.len();
}

/// The families of the rows of `infos` (the particle body first, then its hosts) in the
/// configuration now, one list per body: each old particle keeps its bonds as they were and
/// gains the new particles within reach; each new particle bonds to every particle of its
/// body within its horizon, and to a host's within both horizons. A new bond's weight is that
/// of the particle body's influence, on both sides. Rows sorted by neighbour.
fn joined_families(world: &World, infos: &[BodyInfo], new_rows: std::ops::Range<usize>) -> Vec<Vec<Vec<(u32, f32)>>> {
    let points = world.resource::<Points>();
    let fam = &world.resource::<FamilyTable>().0;
    let failure = world.get_resource::<ParticleFailure>();
    let failed = |i: usize| failure.is_some_and(|f| f.failed[i]);
    let rows: Vec<(usize, usize)> =
        infos.iter().enumerate().flat_map(|(b, info)| info.points.clone().map(move |i| (b, i))).collect();
    let positions: Vec<[f64; 3]> = rows.iter().map(|&(_, i)| points.position[i].to_array()).collect();
    let tree: ImmutableKdTree<f64, 3> = ImmutableKdTree::new_from_slice(&positions).expect("a body with particles");
    let mut families: Vec<Vec<Vec<(u32, f32)>>> = infos
        .iter()
        .map(|info| {
            info.points
                .clone()
                .map(|i| {
                    if new_rows.contains(&i) {
                        Vec::new()
                    } else {
                        fam.row(i).map(|b| (fam.neighbours[b], fam.weight[b])).collect()
                    }
                })
                .collect()
        })
        .collect();
    let own = &infos[0];
    let reach = own.family.reach();
    for i in new_rows.clone() {
        let found = tree
            .query(&positions[i - own.points.start])
            .within::<SquaredEuclidean<f64>>(reach * reach)
            .unsorted()
            .execute();
        for n in found {
            let (b, j) = rows[n.item as usize];
            let r = (points.position[j] - points.position[i]).length();
            if j == i || (b > 0 && r > infos[b].family.reach()) {
                continue;
            }
            // One weight for both sides: the force gather sums each pair with the weight of the
            // row it visits, so unequal sides would not cancel. A pair with a failed particle is
            // a broken bond from the start (weight 0), as the bonds of a particle that fails in
            // place are: no force, and the contact of a pair made closer than the contact
            // distance starts where the pair is (`Candidate::broken_distance`) instead of
            // pushing it apart with energy it never had.
            let w = if failed(i) || failed(j) { 0.0 } else { own.family.bond_weight(r) };
            families[0][i - own.points.start].push((j as u32, w));
            // The old particle's side of the pair (a new one's side comes from its own query).
            if !new_rows.contains(&j) {
                families[b][j - infos[b].points.start].push((i as u32, w));
            }
        }
    }
    for row in families.iter_mut().flatten() {
        row.sort_unstable_by_key(|(j, _)| *j);
    }
    families
}

/// Retires the converted elements' quadrature rows and the nodes no element uses any more
/// (`orphans`, rows before `grow`), marks the elements' entities, and books what the nodes'
/// last forces would have given them in the next half kick.
fn retire_converted(
    sim: &mut Simulation,
    converting: usize,
    elements: &[u32],
    grow: &RowChange,
    orphans: &[usize],
    time: f64,
) {
    let fe_index = sim.world.resource::<Conversion>().bodies[converting].fe;
    let (quadrature, scene_body): (Vec<usize>, usize) = {
        let fe = &sim.world.resource::<FeBodies>().0[fe_index];
        let nq = fe.quadrature_per_element();
        let rows = elements.iter().flat_map(|&e| (0..nq).map(move |q| fe.rows.start + e as usize * nq + q));
        (rows.collect(), fe.body)
    };
    let mut keep_points = vec![true; sim.points().len()];
    let orphan_rows: Vec<usize> =
        orphans.iter().map(|&n| grow.points.row(n).expect("a node stays while growing")).collect();
    for &n in &orphan_rows {
        keep_points[n] = false;
    }
    // A node's material row is its point's (F = I, unused), and goes with it.
    let mut keep_material = vec![true; crate::correspondence::material_row_count(&sim.world)];
    for r in quadrature.into_iter().chain(orphan_rows.iter().copied()) {
        keep_material[r] = false;
    }
    let half = 0.5 * sim.clock().dt;
    let momentum: DVec3 = {
        let (points, mask) = (sim.points(), &sim.world.resource::<Constraints>().mask);
        orphan_rows.iter().filter(|&&n| !mask[n]).map(|&n| points.force[n] * half).sum()
    };
    sim.world.resource_mut::<Topology>().momentum_retired += momentum;
    let centroids: Vec<DVec3> = {
        let fe = &sim.world.resource::<FeBodies>().0[fe_index];
        let (nn, points) = (fe.kind.nodes(), sim.points());
        elements
            .iter()
            .map(|&e| {
                let corners = &fe.connectivity[e as usize * nn..e as usize * nn + 4];
                corners.iter().map(|n| points.position[*n as usize]).sum::<DVec3>() / 4.0
            })
            .collect()
    };
    if let Some(mut entities) = sim.world.get_resource_mut::<ElementEntities>() {
        let list = std::mem::take(&mut entities.0[fe_index]);
        let (gone, kept): (Vec<_>, Vec<_>) =
            list.into_iter().enumerate().partition(|(e, _)| elements.binary_search(&(*e as u32)).is_ok());
        entities.0[fe_index] = kept.into_iter().map(|(_, entity)| entity).collect();
        for ((_, entity), centroid) in gone.into_iter().zip(centroids) {
            sim.world.entity_mut(entity).insert(Converted { time, centroid, body: scene_body as u16 });
            // The fracture log, where there is one, writes it with this step's marks.
            if let Some(mut lifecycle) = sim.world.get_resource_mut::<crate::lifecycle::Lifecycle>() {
                lifecycle.newly_marked.push(entity);
            }
        }
    }
    let change = RowChange { points: Remap::keep(&keep_points), material: Remap::keep(&keep_material) };
    apply_change(&mut sim.world, &change, time);
    let count = sim.world.resource::<FeBodies>().0[fe_index].elements();
    if let Some((_, elements)) = sim.world.resource_mut::<Bodies>().0[scene_body].elements.as_mut() {
        *elements = count;
    }
}
