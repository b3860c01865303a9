//! Tetrahedral meshes: the built-in mesher for scene shapes (so simple scenes need no external
//! tool) and the linear-to-quadratic conversion.
//!
//! The mesher fills the shape's bounding box with cubes of the requested size and splits every
//! cube whose centre lies in the shape into six tets around its main diagonal (the Kuhn /
//! Freudenthal split). All cubes share the same diagonal direction, so neighbouring cubes' faces
//! are split the same way and the mesh is conforming. Curved surfaces are staircased at the cube
//! size (as a voxel mesher does); Gmsh meshes are the route to body-fitted surfaces.

use super::element::{TET10_EDGES, TetKind, barycentric_gradients};
use crate::geometry::Shape;
use glam::DVec3;
use std::collections::HashMap;

#[derive(Debug, Clone, Default)]
pub struct TetMesh {
    pub nodes: Vec<DVec3>,
    /// Node indices of each element, `kind.nodes()` per element, in VTK order.
    pub elements: Vec<Vec<u32>>,
}

impl TetMesh {
    pub fn volume(&self) -> f64 {
        self.elements
            .iter()
            .map(|e| {
                let c = [0, 1, 2, 3].map(|k| self.nodes[e[k] as usize]);
                barycentric_gradients(&c).1
            })
            .sum()
    }
}

/// The six tets of the unit cube around the diagonal from corner 0 to corner 7 (corner k at
/// bits (x, y, z) of k), each right-handed (positive volume).
const KUHN: [[usize; 4]; 6] = [[0, 1, 3, 7], [0, 3, 2, 7], [0, 2, 6, 7], [0, 6, 4, 7], [0, 4, 5, 7], [0, 5, 1, 7]];

/// Linear tets filling the cubes of size `h` whose centres are in `shape`. Empty if none is.
pub fn mesh_shape(shape: &Shape, h: f64) -> TetMesh {
    let (lo, hi) = shape.bounds();
    let cells = ((hi - lo) / h).ceil().max(DVec3::ONE);
    let (nx, ny, nz) = (cells.x as usize, cells.y as usize, cells.z as usize);
    // Centre the grid on the shape's box so a box of whole cells is meshed exactly.
    let origin = 0.5 * (lo + hi) - 0.5 * h * DVec3::new(nx as f64, ny as f64, nz as f64);
    let mut ids: HashMap<(usize, usize, usize), u32> = HashMap::new();
    let mut mesh = TetMesh::default();
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let centre = origin + h * DVec3::new(i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5);
                if !shape.contains(centre) {
                    continue;
                }
                let corner: Vec<u32> = (0..8)
                    .map(|c| {
                        let key = (i + (c & 1), j + ((c >> 1) & 1), k + ((c >> 2) & 1));
                        *ids.entry(key).or_insert_with(|| {
                            mesh.nodes.push(origin + h * DVec3::new(key.0 as f64, key.1 as f64, key.2 as f64));
                            (mesh.nodes.len() - 1) as u32
                        })
                    })
                    .collect();
                for tet in KUHN {
                    mesh.elements.push(tet.iter().map(|c| corner[*c]).collect());
                }
            }
        }
    }
    mesh
}

/// The quadratic mesh of a linear one: a node at the middle of every edge, shared by the
/// elements around it.
pub fn to_quadratic(linear: &TetMesh) -> TetMesh {
    let mut mesh = TetMesh { nodes: linear.nodes.clone(), elements: Vec::with_capacity(linear.elements.len()) };
    let mut mid: HashMap<(u32, u32), u32> = HashMap::new();
    for e in &linear.elements {
        let mut nodes = e[..4].to_vec();
        for [a, b] in TET10_EDGES {
            let key = (e[a].min(e[b]), e[a].max(e[b]));
            let id = *mid.entry(key).or_insert_with(|| {
                mesh.nodes.push(0.5 * (linear.nodes[key.0 as usize] + linear.nodes[key.1 as usize]));
                (mesh.nodes.len() - 1) as u32
            });
            nodes.push(id);
        }
        mesh.elements.push(nodes);
    }
    mesh
}

/// The mesh of `shape` with elements of `kind` and size `h`: body-fitted for a cylinder (a
/// Taylor bar needs its true radius), cubes split in six for every other shape.
pub fn mesh(shape: &Shape, h: f64, kind: TetKind) -> TetMesh {
    if let Shape::Cylinder { base, axis, radius } = shape {
        let linear = mesh_cylinder(*base, *axis, *radius, h);
        return match kind {
            TetKind::Tet4 => linear,
            TetKind::Tet10 => {
                let mut quadratic = to_quadratic(&linear);
                snap_to_cylinder(&mut quadratic, *base, *axis, *radius);
                quadratic
            }
        };
    }
    let linear = mesh_shape(shape, h);
    match kind {
        TetKind::Tet4 => linear,
        TetKind::Tet10 => to_quadratic(&linear),
    }
}

/// Two unit vectors perpendicular to `axis` and to each other.
fn cross_section_frame(axis: DVec3) -> (DVec3, DVec3) {
    let a = axis.normalize();
    let helper = if a.x.abs() < 0.9 { DVec3::X } else { DVec3::Y };
    let u = a.cross(helper).normalize();
    (u, a.cross(u))
}

/// The disk of radius r, triangulated: an n x n grid over the square mapped onto the disk by
/// Shirley & Chiu's concentric map (concentric squares to concentric circles, so cells keep
/// their size from centre to rim), each cell cut along the diagonal that gives the larger
/// smallest angle (the cells at the square's corners, which the map opens to 180 degrees, are
/// cut through that corner). Cells are cut independently, so the triangulation is conforming.
fn disk_triangles(r: f64, h: f64) -> (Vec<[f64; 2]>, Vec<[u32; 3]>) {
    // About h across the radius: n/2 cells from centre to rim.
    let n = (2.0 * (r / h).ceil()).max(2.0) as usize;
    let map = |a: f64, b: f64| -> [f64; 2] {
        if a == 0.0 && b == 0.0 {
            return [0.0, 0.0];
        }
        let q = std::f64::consts::FRAC_PI_4;
        let (rho, phi) = if a.abs() > b.abs() { (a, q * (b / a)) } else { (b, 2.0 * q - q * (a / b)) };
        [r * rho * phi.cos(), r * rho * phi.sin()]
    };
    let id = |i: usize, j: usize| (j * (n + 1) + i) as u32;
    let mut nodes = Vec::with_capacity((n + 1) * (n + 1));
    for j in 0..=n {
        for i in 0..=n {
            nodes.push(map(-1.0 + 2.0 * i as f64 / n as f64, -1.0 + 2.0 * j as f64 / n as f64));
        }
    }
    let smallest_angle = |t: [u32; 3]| -> f64 {
        let p = t.map(|k| DVec3::new(nodes[k as usize][0], nodes[k as usize][1], 0.0));
        (0..3)
            .map(|k| {
                let (a, b) = (p[(k + 1) % 3] - p[k], p[(k + 2) % 3] - p[k]);
                a.angle_between(b)
            })
            .fold(f64::INFINITY, f64::min)
    };
    let mut triangles = Vec::with_capacity(2 * n * n);
    for j in 0..n {
        for i in 0..n {
            let (a, b, c, d) = (id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
            let first = [[a, b, c], [a, c, d]];
            let second = [[a, b, d], [b, c, d]];
            let quality = |pair: &[[u32; 3]; 2]| smallest_angle(pair[0]).min(smallest_angle(pair[1]));
            let pick = if quality(&first) >= quality(&second) { first } else { second };
            triangles.extend(pick);
        }
    }
    (nodes, triangles)
}

/// The three tets of a prism (bottom b, top t, t_k above b_k), split by the rule of Dompierre
/// et al. (1999, "How to subdivide pyramids, prisms and hexahedra into tetrahedra"): every
/// quadrilateral face is cut along the diagonal from its smallest global index, so two prisms
/// sharing a face cut it the same way and the mesh is conforming.
fn prism_tets(b: [u32; 3], t: [u32; 3]) -> [[u32; 4]; 3] {
    let all = [b[0], b[1], b[2], t[0], t[1], t[2]];
    let lowest = (0..6).min_by_key(|k| all[*k]).expect("six vertices");
    // Reflect so the lowest vertex is at the bottom, then rotate it to position 0.
    let (bottom, top) = if lowest < 3 { (b, t) } else { (t, b) };
    let k = lowest % 3;
    let v = [bottom[k], bottom[(k + 1) % 3], bottom[(k + 2) % 3], top[k], top[(k + 1) % 3], top[(k + 2) % 3]];
    if v[1].min(v[5]) < v[2].min(v[4]) {
        [[v[0], v[1], v[2], v[5]], [v[0], v[1], v[5], v[4]], [v[0], v[4], v[5], v[3]]]
    } else {
        [[v[0], v[1], v[2], v[4]], [v[0], v[4], v[2], v[5]], [v[0], v[4], v[5], v[3]]]
    }
}

/// A body-fitted tet mesh of a cylinder: the disk triangulation extruded in layers of about
/// `h` along the axis, each prism split in three.
pub fn mesh_cylinder(base: DVec3, axis: DVec3, radius: f64, h: f64) -> TetMesh {
    let (u, v) = cross_section_frame(axis);
    let layers = (axis.length() / h).ceil().max(1.0) as usize;
    let (disk, triangles) = disk_triangles(radius, h);
    let per_layer = disk.len() as u32;
    let mut mesh = TetMesh::default();
    for k in 0..=layers {
        let along = base + axis * (k as f64 / layers as f64);
        mesh.nodes.extend(disk.iter().map(|p| along + u * p[0] + v * p[1]));
    }
    for k in 0..layers as u32 {
        for tri in &triangles {
            let bottom = tri.map(|n| n + k * per_layer);
            let top = tri.map(|n| n + (k + 1) * per_layer);
            for mut tet in prism_tets(bottom, top) {
                let c = tet.map(|n| mesh.nodes[n as usize]);
                if barycentric_gradients(&c).1 < 0.0 {
                    tet.swap(1, 2);
                }
                mesh.elements.push(tet.to_vec());
            }
        }
    }
    mesh
}

/// Moves the mid-edge nodes of edges on the lateral surface onto it, so quadratic elements
/// follow the curved wall instead of its chords.
fn snap_to_cylinder(mesh: &mut TetMesh, base: DVec3, axis: DVec3, radius: f64) {
    let a = axis.normalize();
    let radial = |x: DVec3| {
        let d = x - base;
        d - a * d.dot(a)
    };
    let on_wall = |x: DVec3| (radial(x).length() - radius).abs() < 1e-9 * radius;
    let mut moved = vec![false; mesh.nodes.len()];
    for e in mesh.elements.clone() {
        for (m, [i, j]) in TET10_EDGES.iter().enumerate() {
            let mid = e[4 + m] as usize;
            let (xi, xj) = (mesh.nodes[e[*i] as usize], mesh.nodes[e[*j] as usize]);
            if !moved[mid] && on_wall(xi) && on_wall(xj) {
                let x = mesh.nodes[mid];
                let r = radial(x);
                if r.length() > 0.0 {
                    mesh.nodes[mid] = x + r * (radius / r.length() - 1.0);
                }
                moved[mid] = true;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fe::element::quadrature_data;

    /// A box of whole cubes is meshed exactly: volume to round-off, every tet right-handed,
    /// (n+1)^3 corner nodes, and for tet10 one node per edge.
    #[test]
    fn a_box_is_meshed_exactly_and_conformingly() {
        let shape = Shape::Box { min: DVec3::ZERO, max: DVec3::new(0.004, 0.003, 0.002) };
        let h = 0.001;
        let linear = mesh(&shape, h, TetKind::Tet4);
        assert_eq!(linear.nodes.len(), 5 * 4 * 3);
        assert_eq!(linear.elements.len(), 6 * 4 * 3 * 2);
        assert!((linear.volume() - 0.004 * 0.003 * 0.002).abs() < 1e-20);
        let quadratic = mesh(&shape, h, TetKind::Tet10);
        // Edges of the Kuhn mesh of a 4 x 3 x 2 grid: axis edges + face diagonals + cube
        // diagonals = (4*4*3 + 5*3*3 + 5*4*2) + (4*3*3 + 4*4*2 + 5*3*2) + 4*3*2 = 133 + 98 + 24.
        assert_eq!(quadratic.nodes.len(), 60 + 133 + 98 + 24);
        for e in &quadratic.elements {
            let nodes: Vec<DVec3> = e.iter().map(|n| quadratic.nodes[*n as usize]).collect();
            quadrature_data(TetKind::Tet10, &nodes).expect("every element right-handed");
        }
        // Conforming: every interior face is shared by exactly two tets.
        let mut faces: HashMap<[u32; 3], usize> = HashMap::new();
        for e in &linear.elements {
            for f in [[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]] {
                let mut face = f.map(|k| e[k]);
                face.sort_unstable();
                *faces.entry(face).or_default() += 1;
            }
        }
        let boundary = faces.values().filter(|c| **c == 1).count();
        assert!(faces.values().all(|c| *c <= 2), "a face shared by three tets: not a mesh");
        // Each boundary square splits in two: 2 (4*3 + 4*2 + 3*2) x 2 triangles.
        assert_eq!(boundary, 2 * 2 * (12 + 8 + 6));
    }

    /// The cylinder mesh is conforming (no face in three tets, boundary faces only on the
    /// surface), right-handed, has every rim node on the radius, and its volume converges to
    /// pi r^2 L: the chords of the linear mesh lose (1 - sin(2 pi/m)/(2 pi/m)) of the area of
    /// a polygon of m sides, the curved tet10 far less.
    #[test]
    fn a_cylinder_is_meshed_body_fitted_and_conformingly() {
        let (base, axis, r) = (DVec3::new(0.001, -0.002, 0.0), DVec3::new(0.0, 0.0, 0.0324), 0.0032);
        let h = 0.0008;
        let linear = mesh_cylinder(base, axis, r, h);
        let exact = std::f64::consts::PI * r * r * axis.length();
        let mut faces: HashMap<[u32; 3], usize> = HashMap::new();
        for e in &linear.elements {
            let c = [0, 1, 2, 3].map(|k| linear.nodes[e[k] as usize]);
            assert!(barycentric_gradients(&c).1 > 0.0, "left-handed tet");
            for f in [[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]] {
                let mut face = f.map(|k| e[k]);
                face.sort_unstable();
                *faces.entry(face).or_default() += 1;
            }
        }
        assert!(faces.values().all(|c| *c <= 2), "a face shared by three tets");
        let radial = |x: DVec3| ((x - base).truncate()).length();
        for (face, count) in &faces {
            if *count == 1 {
                let on_end = face.iter().all(|n| linear.nodes[*n as usize].z == 0.0)
                    || face.iter().all(|n| (linear.nodes[*n as usize].z - axis.z).abs() < 1e-15);
                let on_wall = face.iter().all(|n| (radial(linear.nodes[*n as usize]) - r).abs() < 1e-12);
                assert!(on_end || on_wall, "an open face inside the body: not conforming");
            }
        }
        let max_radius = linear.nodes.iter().map(|x| radial(*x)).fold(0.0, f64::max);
        assert!((max_radius - r).abs() < 1e-12, "rim at {max_radius}, not {r}");
        // 4 n rim segments with n = 2 ceil(r / h) = 8: the polygon of 32 sides.
        let m = 32.0;
        let polygon = exact * (2.0 * std::f64::consts::PI / m).sin() / (2.0 * std::f64::consts::PI / m);
        assert!(
            (linear.volume() - polygon).abs() < 0.02 * (exact - polygon),
            "{} vs polygon {polygon}",
            linear.volume()
        );
        let quadratic = mesh(&Shape::Cylinder { base, axis, radius: r }, h, TetKind::Tet10);
        let volume: f64 = quadratic
            .elements
            .iter()
            .map(|e| {
                let nodes: Vec<DVec3> = e.iter().map(|n| quadratic.nodes[*n as usize]).collect();
                quadrature_data(TetKind::Tet10, &nodes)
                    .expect("curved tet10 valid")
                    .iter()
                    .map(|q| q.volume)
                    .sum::<f64>()
            })
            .sum();
        assert!((volume - exact).abs() < 0.1 * (exact - polygon), "tet10 volume {volume} vs {exact}");
    }
}
