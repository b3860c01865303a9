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

/// The mesh of `shape` with elements of `kind` and cube size `h`.
pub fn mesh(shape: &Shape, h: f64, kind: TetKind) -> TetMesh {
    let linear = mesh_shape(shape, h);
    match kind {
        TetKind::Tet4 => linear,
        TetKind::Tet10 => to_quadratic(&linear),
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
}
