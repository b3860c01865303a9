//! Ties between the particles an element became and the elements that remain beside it
//! (issue 14): what keeps a converted zone and its mesh one body.
//!
//! Without them the particles touch the mesh only at its nodes (node-to-particle penalty, thesis
//! ch. 5.2, and the push out of elements), and an interface that is a material surface inside
//! one bar behaves as a contact: the mesh slides into the particle zone and the particles leak
//! out between the nodes of a face (on the tet10 Taylor bar the particle zone thickened into a
//! pad the foot could not spread over: docs/validation.md). A tie is LS-DYNA's tied
//! node-to-surface contact with offset: each particle made from an element that shares a face
//! with a remaining element is held at the point of that element with the parametric
//! coordinates it had when it was made (outside the element, just across the shared face: the
//! isoparametric map extrapolated), by a spring k d, d = x_p - sum_a N_a(xi) x_a.
//!
//! Because the tied point is a fixed combination of the element's nodes with sum N_a = 1, the
//! spring keeps linear momentum and angular momentum exactly (the forces are k d on the nodes
//! in proportion N_a and -k d on the particle, and sum x_a N_a = x_t, so the torque is
//! (x_t - x_p) x k d = 0), its force is the gradient of 1/2 k |d|^2 (the `mesh_contact`
//! energy, "tie"), and it follows the element's rotation. A tie holds until its element
//! converts (the particle then has the element's particles in its family) or its particle fails.

use super::body::FeBodies;
use super::element::TetKind;
use crate::points::Points;
use bevy_ecs::prelude::*;
use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};

/// One particle held at a point of an element.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Tie {
    /// The particle's point row.
    pub particle: u32,
    /// The material row of the element's first quadrature point: the element is found from it,
    /// and it follows row changes as the element does (retired with it).
    pub element_row: u32,
    /// Barycentric (parametric) coordinates of the tied point; one is negative (across a face).
    pub at: [f64; 4],
}

/// The ties of each converting body (by its index in `Conversion::bodies`), sorted by particle.
#[derive(Resource, Debug, Clone, Default, Serialize, Deserialize)]
pub struct MeshTies(pub Vec<Vec<Tie>>);

/// The parametric coordinates of `x` in an element with node positions `nodes`: the straight
/// tet's barycentric coordinates, refined by Newton on the isoparametric map (a tet10's curved
/// edges). None where the map is folded or the iteration does not settle.
pub fn parametric_coordinates(kind: TetKind, nodes: &[DVec3], x: DVec3) -> Option<[f64; 4]> {
    let m = DMat3::from_cols(nodes[1] - nodes[0], nodes[2] - nodes[0], nodes[3] - nodes[0]);
    if !(m.determinant() > 0.0) {
        return None;
    }
    let l = m.inverse() * (x - nodes[0]);
    let mut at = [1.0 - l.x - l.y - l.z, l.x, l.y, l.z];
    if kind == TetKind::Tet4 {
        return Some(at);
    }
    let scale = (m.determinant()).cbrt();
    for _ in 0..20 {
        let (n, d) = (kind.shape(at), kind.shape_barycentric_derivatives(at));
        let mapped: DVec3 = nodes.iter().zip(&n).map(|(y, w)| *y * *w).sum();
        let residual = x - mapped;
        if residual.length() <= 1e-13 * scale {
            return Some(at);
        }
        // d x / d l_j for j = 1..3, with l_0 = 1 - l_1 - l_2 - l_3.
        let column = |j: usize| nodes.iter().zip(&d).map(|(y, g)| *y * (g[j] - g[0])).sum::<DVec3>();
        let jacobian = DMat3::from_cols(column(1), column(2), column(3));
        if !(jacobian.determinant() > 0.0) {
            return None;
        }
        let step = jacobian.inverse() * residual;
        at = [at[0] - step.x - step.y - step.z, at[1] + step.x, at[2] + step.y, at[3] + step.z];
    }
    None
}

/// The tied point of `tie` in `mesh` now, with the element's nodes and their weights (the
/// first `nodes.len()` of the array).
pub fn tied_point<'a>(mesh: &'a super::FeBody, points: &Points, tie: &Tie) -> (DVec3, &'a [u32], [f64; 10]) {
    let (nn, nq) = (mesh.kind.nodes(), mesh.quadrature_per_element());
    let e = (tie.element_row as usize - mesh.rows.start) / nq;
    let nodes = &mesh.connectivity[e * nn..(e + 1) * nn];
    let (weights, _) = mesh.kind.shape_fixed(tie.at);
    let x = nodes.iter().zip(&weights).map(|(a, w)| points.position[*a as usize] * *w).sum();
    (x, nodes, weights)
}

/// The tie springs' forces, energy and stable-step share. Ties are visited in particle order
/// and their forces added in that order, so the sums are the same on any thread count (there
/// are as many ties as particles on the interface: a serial pass).
pub fn tie_forces(
    ties: Res<MeshTies>,
    conversion: Res<super::conversion::Conversion>,
    fe: Res<FeBodies>,
    bodies: Res<crate::points::Bodies>,
    failure: Option<Res<crate::damage::ParticleFailure>>,
    mut points: ResMut<Points>,
    mut speeds: ResMut<crate::integrate::WaveSpeeds>,
    mut ledger: ResMut<crate::energy::EnergyLedger>,
) {
    let mut energy = 0.0;
    for (b, ties) in conversion.bodies.iter().zip(&ties.0) {
        let Some(particles) = b.particles else { continue };
        if ties.is_empty() {
            continue;
        }
        let (mesh, k) = (&fe.0[b.fe], b.mesh_stiffness);
        let mut discs = SpringDiscs::new(points.len());
        for tie in ties {
            let i = tie.particle as usize;
            if failure.as_deref().is_some_and(|f| f.failed[i]) {
                continue;
            }
            let (x, nodes, weights) = tied_point(mesh, &points, tie);
            let d = points.position[i] - x;
            energy += 0.5 * k * d.length_squared();
            points.force[i] -= d * k;
            for (a, w) in nodes.iter().zip(&weights) {
                points.force[*a as usize] += d * (k * w);
            }
            let rows = std::iter::once((i, -1.0)).chain(nodes.iter().zip(&weights).map(|(a, w)| (*a as usize, *w)));
            discs.add(k, rows, &points.mass);
        }
        // omega^2 <= the largest disc; in the engine's units a speed spacing omega / 2, added
        // to each side's material speed in quadrature (as the contact springs are). The step
        // is the smallest of the bodies', so each side may take its own rows' discs.
        let add = |speed: &mut f64, spacing: f64, omega_sq: f64| {
            *speed = (*speed * *speed + spacing * spacing * omega_sq / 4.0).sqrt()
        };
        let (particle, node) =
            (discs.widest(bodies.0[particles].points.clone()), discs.widest(bodies.0[mesh.body].points.clone()));
        add(&mut speeds.0[particles], bodies.0[particles].spacing, particle);
        add(&mut speeds.0[mesh.body], bodies.0[mesh.body].spacing, node);
    }
    ledger.set_contribution("mesh_contact", "tie", energy);
}

/// Gershgorin's discs of springs that each pull on a fixed combination of point rows,
/// energy 1/2 k (sum_j v_j x_j)^2, applied to the mass-scaled stiffness M^-1/2 K M^-1/2, whose
/// eigenvalues are the squared frequencies: row a's disc reaches
/// sum over springs of k |v_a| / sqrt(m_a) * sum_j |v_j| / sqrt(m_j).
///
/// Scaling before taking the discs, not after (k |v_a| sum_j |v_j| / m_a), matters where light
/// and heavy rows share a spring: a tie reaches a tet10's HRZ corner nodes, a fifth of the
/// weight of its mid-side ones, through extrapolated weights summing to 8 in absolute value,
/// and the unscaled bound made the ties set the 0.8 mm Taylor bar's step (docs/validation.md).
/// With equal masses the two are the same.
#[derive(Debug)]
pub struct SpringDiscs(Vec<f64>);

impl SpringDiscs {
    /// Discs for `rows` point rows, none touched yet.
    pub fn new(rows: usize) -> Self {
        Self(vec![0.0; rows])
    }

    /// Adds a spring of stiffness `k` on the rows and weights `rows`.
    pub fn add(&mut self, k: f64, rows: impl Iterator<Item = (usize, f64)> + Clone, mass: &[f64]) {
        let reach: f64 = rows.clone().map(|(r, v)| v.abs() / mass[r].sqrt()).sum();
        for (r, v) in rows {
            self.0[r] += k * v.abs() / mass[r].sqrt() * reach;
        }
    }

    /// The widest disc among `rows`: a bound on the squared frequencies the springs give them.
    pub fn widest(&self, rows: std::ops::Range<usize>) -> f64 {
        self.0[rows].iter().copied().fold(0.0, f64::max)
    }
}

/// Ties the particles `new_rows` of converting body `converting`, made `counts[k]` by element
/// `elements[k]` in that order (ascending, indices as they are now, not yet retired), to the remaining elements
/// that share a face with their element: each to the one across the shared face nearest to
/// it. Called between steps, after the particles are in their rows and before the elements go.
pub fn tie_new_particles(
    world: &mut World,
    converting: usize,
    elements: &[u32],
    counts: &[usize],
    new_rows: std::ops::Range<usize>,
) {
    let conversion = world.resource::<super::conversion::Conversion>();
    if !conversion.bodies[converting].mesh_tie {
        return;
    }
    let fe_index = conversion.bodies[converting].fe;
    let (mesh, points) = (&world.resource::<FeBodies>().0[fe_index], world.resource::<Points>());
    let failure = world.get_resource::<crate::damage::ParticleFailure>();
    let (nn, nq) = (mesh.kind.nodes(), mesh.quadrature_per_element());
    let corners = |e: usize| [0, 1, 2, 3].map(|c| mesh.connectivity[e * nn + c]);
    let face_key = |c: &[u32; 4], opposite: usize| {
        let mut f: Vec<u32> = (0..4).filter(|&k| k != opposite).map(|k| c[k]).collect();
        f.sort_unstable();
        [f[0], f[1], f[2]]
    };
    // The faces of the remaining elements that touch the chosen ones, by their corners.
    let chosen_nodes: std::collections::BTreeSet<u32> = elements.iter().flat_map(|&e| corners(e as usize)).collect();
    let mut faces = std::collections::HashMap::<[u32; 3], usize>::new();
    for e in 0..mesh.elements() {
        let c = corners(e);
        if mesh.eroded[e] || elements.binary_search(&(e as u32)).is_ok() {
            continue;
        }
        if c.iter().filter(|n| chosen_nodes.contains(n)).count() >= 3 {
            for k in 0..4 {
                faces.insert(face_key(&c, k), e);
            }
        }
    }
    let mut ties = Vec::new();
    let mut first = new_rows.start;
    for (slot, &e) in elements.iter().enumerate() {
        let made = first..first + counts[slot];
        first = made.end;
        let c = corners(e as usize);
        let across: Vec<(usize, usize)> =
            (0..4).filter_map(|k| faces.get(&face_key(&c, k)).map(|&other| (k, other))).collect();
        if across.is_empty() {
            continue;
        }
        let x: [DVec3; 4] = c.map(|n| points.position[n as usize]);
        let (gradients, _) = super::element::barycentric_gradients(&x);
        for i in made {
            if failure.is_some_and(|f| f.failed[i]) {
                continue;
            }
            let y = points.position[i];
            let l = [0, 1, 2, 3].map(|k| gradients[k].dot(y - x[0]) + if k == 0 { 1.0 } else { 0.0 });
            // The distance to the face opposite corner k is l_k / |grad l_k|.
            let Some(&(_, other)) = across.iter().min_by(|a, b| {
                let d = |k: usize| l[k] / gradients[k].length();
                d(a.0).total_cmp(&d(b.0))
            }) else {
                continue;
            };
            let nodes: Vec<DVec3> =
                mesh.connectivity[other * nn..(other + 1) * nn].iter().map(|n| points.position[*n as usize]).collect();
            if let Some(at) = parametric_coordinates(mesh.kind, &nodes, y) {
                ties.push(Tie { particle: i as u32, element_row: (mesh.rows.start + other * nq) as u32, at });
            }
        }
    }
    let mut all = world.resource_mut::<MeshTies>();
    all.0.resize(converting + 1, Vec::new());
    all.0[converting].extend(ties);
    all.0[converting].sort_by_key(|t| t.particle);
}

/// Follows a row change: ties move with their particle and element, and go with either.
fn follow_rows(world: &mut World, change: &crate::rows::RowChange) {
    let mut ties = world.resource_mut::<MeshTies>();
    for list in &mut ties.0 {
        list.retain_mut(|t| {
            match (change.points.row(t.particle as usize), change.material.row(t.element_row as usize)) {
                (Some(p), Some(e)) => {
                    (t.particle, t.element_row) = (p as u32, e as u32);
                    true
                }
                _ => false,
            }
        });
    }
}

/// Installs the ties' table, its row following and checkpoint part, and the spring pass.
pub fn install(builder: &mut crate::stage::SimBuilder) {
    builder.world.init_resource::<MeshTies>();
    crate::rows::follow(&mut builder.world, "mesh_tie", follow_rows);
    crate::checkpoint::register::<MeshTies>(
        &mut builder.world,
        "mesh_tie",
        |w| w.resource::<MeshTies>().clone(),
        |w, ties| *w.resource_mut::<MeshTies>() = ties,
    );
    // After the push: both add into the same forces, in a fixed order.
    builder.schedule.add_systems(
        tie_forces.in_set(crate::stage::ContactPhase::Mesh).after(super::conversion::push_particles_out_of_elements),
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The discs bound the largest squared frequency of a set of ties sharing light and heavy
    /// rows, found here by power iteration on M^-1/2 K M^-1/2 (the springs act alike in every
    /// direction, so one scalar per row carries the spectrum), and are tighter there than the
    /// unscaled bound; with equal masses the two agree.
    #[test]
    fn spring_discs_bound_the_frequencies_of_ties_on_light_and_heavy_rows() {
        // Rows 0-9: a tet10's nodes, HRZ-like (corners a fifth of the mid-side nodes); rows
        // 10-12: particles. Weights from the tet10's shape functions outside the element.
        let mut mass = vec![1.66e-8; 4];
        mass.extend([8.7e-8; 6]);
        mass.extend([1.5e-7; 3]);
        let k = 2.39e7;
        let ties: Vec<(usize, [f64; 4])> =
            vec![(10, [-0.4, 0.5, 0.5, 0.4]), (11, [-0.2, 0.3, 0.7, 0.2]), (12, [-0.5, 0.9, 0.3, 0.3])];
        let springs: Vec<Vec<(usize, f64)>> = ties
            .iter()
            .map(|(p, at)| {
                let n = TetKind::Tet10.shape(*at);
                std::iter::once((*p, -1.0)).chain(n.iter().enumerate().map(|(a, w)| (a, *w))).collect()
            })
            .collect();
        let largest = |mass: &[f64]| {
            let rows = mass.len();
            let mut scaled = vec![vec![0.0; rows]; rows];
            for spring in &springs {
                for (a, va) in spring {
                    for (b, vb) in spring {
                        scaled[*a][*b] += k * va * vb / (mass[*a] * mass[*b]).sqrt();
                    }
                }
            }
            let mut x = vec![1.0; rows];
            let mut lambda = 0.0;
            for _ in 0..2000 {
                let y: Vec<f64> = scaled.iter().map(|r| r.iter().zip(&x).map(|(a, b)| a * b).sum()).collect();
                lambda = y.iter().map(|v| v * v).sum::<f64>().sqrt() / x.iter().map(|v| v * v).sum::<f64>().sqrt();
                let norm = y.iter().map(|v| v * v).sum::<f64>().sqrt();
                x = y.iter().map(|v| v / norm).collect();
            }
            lambda
        };
        let discs = |mass: &[f64]| {
            let mut d = SpringDiscs::new(mass.len());
            for s in &springs {
                d.add(k, s.iter().copied(), mass);
            }
            d.widest(0..mass.len())
        };
        let unscaled = |mass: &[f64]| {
            let mut row = vec![0.0; mass.len()];
            for s in &springs {
                let spread: f64 = s.iter().map(|(_, v)| v.abs()).sum();
                for (a, v) in s {
                    row[*a] += k * v.abs() * spread / mass[*a];
                }
            }
            row.into_iter().fold(0.0, f64::max)
        };
        let (exact, bound, old) = (largest(&mass), discs(&mass), unscaled(&mass));
        assert!(bound >= exact * (1.0 - 1e-9), "disc {bound:e} under the largest omega^2 {exact:e}");
        assert!(bound < 0.7 * old, "scaled {bound:e} not tighter than unscaled {old:e}");
        let even = vec![1e-7; mass.len()];
        assert!((discs(&even) - unscaled(&even)).abs() <= 1e-12 * unscaled(&even));
        assert!(discs(&even) >= largest(&even) * (1.0 - 1e-9));
    }

    /// The Newton inversion of a curved tet10 map returns coordinates that map back to the
    /// point, outside the element as well as inside.
    #[test]
    fn parametric_coordinates_invert_a_curved_tet10() {
        let corners = [DVec3::ZERO, DVec3::X, DVec3::Y, DVec3::Z];
        let mut nodes: Vec<DVec3> = corners.to_vec();
        for (k, [a, b]) in crate::fe::element::TET10_EDGES.iter().enumerate() {
            // Bend every edge: the mid-edge nodes off the straight line.
            nodes.push((corners[*a] + corners[*b]) * 0.5 + DVec3::new(0.03, -0.02, 0.025) * (k as f64 + 1.0) * 0.3);
        }
        for x in [DVec3::new(0.2, 0.2, 0.2), DVec3::new(0.4, 0.4, -0.08), DVec3::new(0.1, 0.3, 0.05)] {
            let at = parametric_coordinates(TetKind::Tet10, &nodes, x).expect("settles");
            let back: DVec3 = nodes.iter().zip(TetKind::Tet10.shape(at)).map(|(y, w)| *y * w).sum();
            assert!((back - x).length() < 1e-12, "{x} maps back to {back}");
            assert!((at.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        }
    }
}
