//! Finite-element bodies in the world (thesis ch. 2.3): what a tet mesh becomes when a scene
//! spawns it.
//!
//! The nodes are rows of `Points`, so integration, walls, rigid spheres, contact and output move
//! and read them like particles; their masses are the lumped element masses. Every quadrature
//! point is a material-point row (after all the points) of `Deformation` and `StressTable`, so
//! the material plugins compute its stress and keep its history exactly as for a particle, and
//! damage laws read and fail it the same way. The element kernels of `element.rs` are unrolled
//! here into flat tables: per (element, quadrature point, node) the reference shape gradient,
//! and per node the element slots it gathers its force from, so the force pass writes each
//! node once and gives the same bits on any thread count.

use super::element::{TetKind, lumped_masses, quadrature_data, smallest_altitude};
use super::mesh::TetMesh;
use bevy_ecs::prelude::*;
use glam::DVec3;
use std::ops::Range;

impl TetKind {
    /// Stable step length over the smallest altitude: the critical step 2 / omega_max of one
    /// lumped-mass element, which bounds the mesh's (Irons' element eigenvalue theorem), is at
    /// least this times h_min / c for Poisson's ratios 0 to 0.49 (computed in the tests from
    /// the element stiffness: 0.58-0.77 for tet4, 0.30-0.34 for tet10, whose light HRZ corner
    /// nodes vibrate fastest).
    pub fn stable_length_factor(self) -> f64 {
        match self {
            TetKind::Tet4 => 0.57,
            TetKind::Tet10 => 0.30,
        }
    }
}

/// A mesh ready to spawn: node masses, quadrature tables, the stable length.
#[derive(Debug, Clone)]
pub struct AssembledMesh {
    pub kind: TetKind,
    pub nodes: Vec<DVec3>,
    pub node_mass: Vec<f64>,
    /// Local node indices, `kind.nodes()` per element.
    pub connectivity: Vec<u32>,
    /// dN_a/dX per (element, quadrature point, node).
    pub gradients: Vec<DVec3>,
    /// w |J| per (element, quadrature point).
    pub quadrature_volume: Vec<f64>,
    pub element_mass: Vec<f64>,
    /// `stable_length_factor` x the smallest corner altitude of any element.
    pub stable_length: f64,
}

impl AssembledMesh {
    pub fn elements(&self) -> usize {
        self.element_mass.len()
    }

    pub fn quadrature_points(&self) -> usize {
        self.quadrature_volume.len()
    }
}

/// Assembles `mesh` (elements in VTK node order) for density `rho`. Err names the first bad
/// element (inverted or degenerate) by its index.
pub fn assemble(kind: TetKind, mesh: &TetMesh, rho: f64) -> Result<AssembledMesh, (usize, String)> {
    let nn = kind.nodes();
    let mut node_mass = vec![0.0; mesh.nodes.len()];
    let mut assembled = AssembledMesh {
        kind,
        nodes: Vec::new(),
        node_mass: Vec::new(),
        connectivity: Vec::with_capacity(mesh.elements.len() * nn),
        gradients: Vec::new(),
        quadrature_volume: Vec::new(),
        element_mass: Vec::with_capacity(mesh.elements.len()),
        stable_length: f64::INFINITY,
    };
    for (e, element) in mesh.elements.iter().enumerate() {
        if element.len() != nn || element.iter().any(|&n| n as usize >= mesh.nodes.len()) {
            return Err((e, format!("needs {nn} valid node indices, has {:?}", element)));
        }
        let x: Vec<DVec3> = element.iter().map(|&n| mesh.nodes[n as usize]).collect();
        let data = quadrature_data(kind, &x).map_err(|m| (e, m))?;
        let masses = lumped_masses(kind, &x, rho).map_err(|m| (e, m))?;
        for (n, m) in element.iter().zip(&masses) {
            node_mass[*n as usize] += m;
        }
        assembled.element_mass.push(masses.iter().sum());
        for q in &data {
            assembled.gradients.extend_from_slice(&q.gradients);
            assembled.quadrature_volume.push(q.volume);
        }
        assembled.connectivity.extend_from_slice(element);
        let altitude = smallest_altitude(&[x[0], x[1], x[2], x[3]]);
        assembled.stable_length = assembled.stable_length.min(kind.stable_length_factor() * altitude);
    }
    // Nodes no element uses (a mesh file with stray nodes) would have no mass: left out.
    let mut renumber = vec![u32::MAX; mesh.nodes.len()];
    for &n in &assembled.connectivity {
        if renumber[n as usize] == u32::MAX {
            renumber[n as usize] = 0;
        }
    }
    for (old, new) in renumber.iter_mut().enumerate() {
        if *new == 0 {
            *new = assembled.nodes.len() as u32;
            assembled.nodes.push(mesh.nodes[old]);
            assembled.node_mass.push(node_mass[old]);
        }
    }
    for n in assembled.connectivity.iter_mut() {
        *n = renumber[*n as usize];
    }
    Ok(assembled)
}

/// One spawned FE body: its rows and flat tables.
#[derive(Debug, Clone)]
pub struct FeBody {
    pub body: usize,
    pub kind: TetKind,
    /// Rows of its nodes in `Points`.
    pub nodes: Range<usize>,
    /// Material rows of its quadrature points: element e, point q is `rows.start + e nq + q`.
    pub rows: Range<usize>,
    /// `Points` rows of each element's nodes.
    pub connectivity: Vec<u32>,
    pub gradients: Vec<DVec3>,
    /// Per node (from `nodes.start`): its slots in `element_force` are
    /// `incidence[incidence_offsets[k]..incidence_offsets[k + 1]]`.
    pub incidence_offsets: Vec<u32>,
    pub incidence: Vec<u32>,
    /// Scratch: each element's force on each of its nodes, (element, node).
    pub element_force: Vec<DVec3>,
    pub element_mass: Vec<f64>,
    /// Stress power integrated over the run, per element (J): what an eroded element takes
    /// with it.
    pub element_energy: Vec<f64>,
    pub eroded: Vec<bool>,
    pub eroded_mass: f64,
    pub eroded_energy: f64,
    /// Each element's smallest corner altitude in the reference mesh (its stable step length
    /// at the start, which conversion criteria compare with the current one).
    pub reference_altitude: Vec<f64>,
}

impl FeBody {
    /// The smallest corner altitude of element `e` at the positions `position` (its stable
    /// step over the wave speed is `kind.stable_length_factor()` times this).
    pub fn altitude(&self, e: usize, position: &[DVec3]) -> f64 {
        let c = &self.connectivity[e * self.kind.nodes()..e * self.kind.nodes() + 4];
        smallest_altitude(&[0, 1, 2, 3].map(|k| position[c[k] as usize]))
    }

    /// Places an assembled mesh (of unit density) of a material of density `rho`, whose nodes
    /// are the points `nodes` and whose quadrature points start at material row `first_row`.
    pub fn new(body: usize, mesh: &AssembledMesh, rho: f64, nodes: Range<usize>, first_row: usize) -> Self {
        let nn = mesh.kind.nodes();
        let connectivity: Vec<u32> = mesh.connectivity.iter().map(|n| *n + nodes.start as u32).collect();
        let (counts, incidence) = incidence(&mesh.connectivity, mesh.nodes.len());
        let elements = mesh.elements();
        Self {
            body,
            kind: mesh.kind,
            nodes,
            rows: first_row..first_row + mesh.quadrature_points(),
            connectivity,
            gradients: mesh.gradients.clone(),
            incidence_offsets: counts,
            incidence,
            element_force: vec![DVec3::ZERO; elements * nn],
            element_mass: mesh.element_mass.iter().map(|m| m * rho).collect(),
            element_energy: vec![0.0; elements],
            eroded: vec![false; elements],
            eroded_mass: 0.0,
            eroded_energy: 0.0,
            reference_altitude: mesh
                .connectivity
                .chunks(nn)
                .map(|c| smallest_altitude(&[0, 1, 2, 3].map(|k| mesh.nodes[c[k] as usize])))
                .collect(),
        }
    }

    pub fn elements(&self) -> usize {
        self.element_mass.len()
    }

    pub fn quadrature_per_element(&self) -> usize {
        self.kind.quadrature_points()
    }

    /// Keeps the elements flagged in `keep` (in order) with their tables, and renumbers the
    /// nodes through `node_row` (old point row to new; every node of a kept element stays);
    /// `nodes` and `rows` are set by the caller.
    pub fn retain_elements(&mut self, keep: &[bool], node_row: impl Fn(usize) -> usize) {
        let (nn, nq) = (self.kind.nodes(), self.quadrature_per_element());
        let mut kept = 0;
        for e in 0..self.elements() {
            if !keep[e] {
                continue;
            }
            if kept != e {
                self.connectivity.copy_within(e * nn..(e + 1) * nn, kept * nn);
                self.gradients.copy_within(e * nq * nn..(e + 1) * nq * nn, kept * nq * nn);
                self.element_mass[kept] = self.element_mass[e];
                self.element_energy[kept] = self.element_energy[e];
                self.eroded[kept] = self.eroded[e];
                self.reference_altitude[kept] = self.reference_altitude[e];
            }
            kept += 1;
        }
        self.connectivity.truncate(kept * nn);
        self.gradients.truncate(kept * nq * nn);
        self.element_mass.truncate(kept);
        self.element_energy.truncate(kept);
        self.eroded.truncate(kept);
        self.reference_altitude.truncate(kept);
        self.element_force.truncate(kept * nn);
        for n in self.connectivity.iter_mut() {
            *n = node_row(*n as usize) as u32;
        }
    }

    /// Rebuilds the node-to-slot table from the connectivity (after elements or nodes went).
    pub fn rebuild_incidence(&mut self) {
        let local: Vec<u32> = self.connectivity.iter().map(|n| n - self.nodes.start as u32).collect();
        (self.incidence_offsets, self.incidence) = incidence(&local, self.nodes.len());
    }

    pub fn eroded_count(&self) -> usize {
        self.eroded.iter().filter(|e| **e).count()
    }

    /// Volume-weighted mean of a material-row value over each element.
    pub fn element_means(&self, volume: &[f64], value: impl Fn(usize) -> f64) -> Vec<f64> {
        let nq = self.quadrature_per_element();
        (0..self.elements())
            .map(|e| {
                let rows = self.rows.start + e * nq..self.rows.start + (e + 1) * nq;
                let (sum, v) = rows.fold((0.0, 0.0), |(s, v), r| (s + value(r) * volume[r], v + volume[r]));
                if v > 0.0 { sum / v } else { 0.0 }
            })
            .collect()
    }

    /// Mean of the element values over the elements around each node (output smoothing).
    pub fn nodal_means(&self, element_values: &[f64]) -> Vec<f64> {
        let nn = self.kind.nodes();
        (0..self.nodes.len())
            .map(|k| {
                let slots = &self.incidence[self.incidence_offsets[k] as usize..self.incidence_offsets[k + 1] as usize];
                let sum: f64 = slots.iter().map(|s| element_values[*s as usize / nn]).sum();
                if slots.is_empty() { 0.0 } else { sum / slots.len() as f64 }
            })
            .collect()
    }
}

/// Per node (local index), its slots in the element-node table, in element order, so each
/// node sums its elements' forces in a fixed order: (offsets, slots).
fn incidence(connectivity: &[u32], nodes: usize) -> (Vec<u32>, Vec<u32>) {
    let mut counts = vec![0u32; nodes + 1];
    for n in connectivity {
        counts[*n as usize + 1] += 1;
    }
    for k in 1..counts.len() {
        counts[k] += counts[k - 1];
    }
    let mut fill = counts.clone();
    let mut incidence = vec![0u32; connectivity.len()];
    for (slot, n) in connectivity.iter().enumerate() {
        incidence[fill[*n as usize] as usize] = slot as u32;
        fill[*n as usize] += 1;
    }
    (counts, incidence)
}

/// Every FE body of the scene.
#[derive(Resource, Debug, Clone, Default)]
pub struct FeBodies(pub Vec<FeBody>);

impl FeBodies {
    /// The FE body whose nodes include point `i`.
    pub fn owning_point(&self, i: usize) -> Option<&FeBody> {
        self.0.iter().find(|b| b.nodes.contains(&i))
    }
}
