//! Tetrahedral elements (thesis ch. 2.3): the linear 4-node and the quadratic 10-node tet, their
//! shape functions in barycentric coordinates, the quadrature rules that integrate them, and
//! the per-element kernels (deformation gradient, internal force, lumped mass).
//!
//! Node order is VTK's (`VTK_TETRA` = 10, `VTK_QUADRATIC_TETRA` = 24): corners 0-3, then the
//! mid-edge nodes of edges (0,1), (1,2), (0,2), (0,3), (1,3), (2,3), so output needs no reordering.

use crate::math::outer;
use glam::{DMat3, DVec3};

pub use crate::points::TetKind;

/// Corner pairs of the mid-edge nodes 4..9 of a quadratic tet, in VTK order.
pub const TET10_EDGES: [[usize; 2]; 6] = [[0, 1], [1, 2], [0, 2], [0, 3], [1, 3], [2, 3]];

/// One quadrature point: barycentric coordinates and weight on the reference tet (volume 1/6).
#[derive(Debug, Clone, Copy)]
pub struct QuadraturePoint {
    pub barycentric: [f64; 4],
    pub weight: f64,
}

impl TetKind {
    pub fn nodes(self) -> usize {
        match self {
            TetKind::Tet4 => 4,
            TetKind::Tet10 => 10,
        }
    }

    /// Quadrature points per element (the length of `quadrature`).
    pub fn quadrature_points(self) -> usize {
        match self {
            TetKind::Tet4 => 1,
            TetKind::Tet10 => 4,
        }
    }

    pub fn vtk_cell_type(self) -> u8 {
        match self {
            TetKind::Tet4 => 10,
            TetKind::Tet10 => 24,
        }
    }

    /// Rules exact for the element's stiffness integrand: constant gradients for the linear tet
    /// (one point), degree 2 for the quadratic tet (the symmetric 4-point rule, Keast 1986 /
    /// Zienkiewicz & Taylor table 5.4, a = (5 + 3 sqrt 5)/20, b = (5 - sqrt 5)/20).
    pub fn quadrature(self) -> Vec<QuadraturePoint> {
        match self {
            TetKind::Tet4 => vec![QuadraturePoint { barycentric: [0.25; 4], weight: 1.0 / 6.0 }],
            TetKind::Tet10 => {
                let a = (5.0 + 3.0 * 5f64.sqrt()) / 20.0;
                let b = (5.0 - 5f64.sqrt()) / 20.0;
                (0..4)
                    .map(|k| {
                        let mut l = [b; 4];
                        l[k] = a;
                        QuadraturePoint { barycentric: l, weight: 1.0 / 24.0 }
                    })
                    .collect()
            }
        }
    }

    /// Shape functions at barycentric coordinates `l` (sum 1).
    pub fn shape(self, l: [f64; 4]) -> Vec<f64> {
        let (n, count) = self.shape_fixed(l);
        n[..count].to_vec()
    }

    /// The shape functions at `l` in a fixed array, the first `nodes()` of it used: for
    /// passes that evaluate them every step (the ties) and must not allocate.
    pub fn shape_fixed(self, l: [f64; 4]) -> ([f64; 10], usize) {
        let mut n = [0.0; 10];
        match self {
            TetKind::Tet4 => n[..4].copy_from_slice(&l),
            TetKind::Tet10 => {
                for (k, li) in l.iter().enumerate() {
                    n[k] = li * (2.0 * li - 1.0);
                }
                for (k, [a, b]) in TET10_EDGES.iter().enumerate() {
                    n[4 + k] = 4.0 * l[*a] * l[*b];
                }
            }
        }
        (n, self.nodes())
    }

    /// The place of quadrature point `q` given the element's node positions `nodes` (in node
    /// order): sum N_a(xi_q) x_a, in the reference or the current configuration.
    pub fn at_quadrature_point(self, q: usize, nodes: impl IntoIterator<Item = DVec3>) -> DVec3 {
        let shape = self.shape(self.quadrature()[q].barycentric);
        nodes.into_iter().zip(shape).fold(DVec3::ZERO, |sum, (x, w)| sum + x * w)
    }

    /// Derivatives of the shape functions with respect to the barycentric coordinates
    /// (treated as independent; the chain rule through X removes the constraint).
    pub fn shape_barycentric_derivatives(self, l: [f64; 4]) -> Vec<[f64; 4]> {
        match self {
            TetKind::Tet4 => (0..4).map(unit).collect(),
            TetKind::Tet10 => {
                let mut d: Vec<[f64; 4]> = (0..4)
                    .map(|a| {
                        let mut g = [0.0; 4];
                        g[a] = 4.0 * l[a] - 1.0;
                        g
                    })
                    .collect();
                d.extend(TET10_EDGES.iter().map(|[a, b]| {
                    let mut g = [0.0; 4];
                    g[*a] = 4.0 * l[*b];
                    g[*b] = 4.0 * l[*a];
                    g
                }));
                d
            }
        }
    }
}

fn unit(a: usize) -> [f64; 4] {
    let mut g = [0.0; 4];
    g[a] = 1.0;
    g
}

/// Gradients of the barycentric coordinates of the straight tet with corners `x` (constant
/// over it), and its volume (positive for a right-handed corner order).
pub fn barycentric_gradients(x: &[DVec3; 4]) -> ([DVec3; 4], f64) {
    let j = DMat3::from_cols(x[1] - x[0], x[2] - x[0], x[3] - x[0]);
    let volume = j.determinant() / 6.0;
    // Rows of J^-1 are grad L1, grad L2, grad L3; grad L0 = -(their sum).
    let inv_t = j.inverse().transpose();
    let g1 = inv_t.x_axis;
    let g2 = inv_t.y_axis;
    let g3 = inv_t.z_axis;
    ([-(g1 + g2 + g3), g1, g2, g3], volume)
}

/// What one quadrature point needs in the step: the reference shape gradients dN_a/dX of every
/// node and its reference volume weight w |J| (curved, isoparametric geometry included).
#[derive(Debug, Clone)]
pub struct QuadratureData {
    pub gradients: Vec<DVec3>,
    pub volume: f64,
}

/// Isoparametric quadrature data of an element with reference node positions `nodes`.
/// Err if the map is inverted or degenerate at a quadrature point.
pub fn quadrature_data(kind: TetKind, nodes: &[DVec3]) -> Result<Vec<QuadratureData>, String> {
    kind.quadrature()
        .iter()
        .map(|q| {
            let d = kind.shape_barycentric_derivatives(q.barycentric);
            // dX/dxi with xi = (L1, L2, L3), L0 = 1 - L1 - L2 - L3.
            let dn_dxi: Vec<DVec3> = d.iter().map(|g| DVec3::new(g[1] - g[0], g[2] - g[0], g[3] - g[0])).collect();
            let jac = nodes.iter().zip(&dn_dxi).fold(DMat3::ZERO, |j, (x, g)| j + outer(*x, *g));
            let det = jac.determinant();
            if !(det > 0.0) {
                return Err(format!("inverted or degenerate element (det J = {det:e})"));
            }
            let inv = jac.inverse();
            let gradients = dn_dxi.iter().map(|g| inv.transpose() * *g).collect();
            Ok(QuadratureData { gradients, volume: q.weight * det })
        })
        .collect()
}

/// F = sum_a y_a (x) dN_a/dX at one quadrature point.
pub fn deformation_gradient(q: &QuadratureData, positions: &[DVec3]) -> DMat3 {
    positions.iter().zip(&q.gradients).fold(DMat3::ZERO, |f, (y, g)| f + outer(*y, *g))
}

/// Adds the internal force of one quadrature point, f_a -= P dN_a/dX w |J|, to `forces`.
pub fn add_internal_force(q: &QuadratureData, p: &DMat3, forces: &mut [DVec3]) {
    for (f, g) in forces.iter_mut().zip(&q.gradients) {
        *f -= (*p * *g) * q.volume;
    }
}

/// Lumped nodal masses of an element of density `rho`. Tet4: a quarter each. Tet10: HRZ
/// (Hinton, Rock & Zienkiewicz 1976): the diagonal of the consistent mass scaled to the element
/// mass, which keeps every mass positive where row sums give the corners negative masses; for a
/// straight tet that is M/36 at each corner and 4M/27 at each mid-edge node (diagonal entries
/// M/70 and 8M/105 of the consistent matrix). Computed here with a degree-4 rule on the actual
/// geometry so curved elements get their own diagonal.
pub fn lumped_masses(kind: TetKind, nodes: &[DVec3], rho: f64) -> Result<Vec<f64>, String> {
    match kind {
        TetKind::Tet4 => {
            let corners = [nodes[0], nodes[1], nodes[2], nodes[3]];
            let (_, volume) = barycentric_gradients(&corners);
            Ok(vec![rho * volume / 4.0; 4])
        }
        TetKind::Tet10 => {
            let mut diagonal = [0.0; 10];
            let mut mass = 0.0;
            for (l, w) in degree_four_rule() {
                let d = kind.shape_barycentric_derivatives(l);
                let dn_dxi: Vec<DVec3> = d.iter().map(|g| DVec3::new(g[1] - g[0], g[2] - g[0], g[3] - g[0])).collect();
                let jac = nodes.iter().zip(&dn_dxi).fold(DMat3::ZERO, |j, (x, g)| j + outer(*x, *g));
                let det = jac.determinant();
                if !(det > 0.0) {
                    return Err(format!("inverted or degenerate element (det J = {det:e})"));
                }
                let n = kind.shape(l);
                for a in 0..10 {
                    diagonal[a] += rho * n[a] * n[a] * w * det;
                }
                mass += rho * w * det;
            }
            let sum: f64 = diagonal.iter().sum();
            Ok(diagonal.iter().map(|d| d * mass / sum).collect())
        }
    }
}

/// The Keast (1986) 11-point rule, exact to degree 4 on the reference tet (weights sum to 1/6).
fn degree_four_rule() -> Vec<([f64; 4], f64)> {
    let mut rule = vec![([0.25; 4], -74.0 / 5625.0)];
    let (a, b) = (11.0 / 14.0, 1.0 / 14.0);
    for k in 0..4 {
        let mut l = [b; 4];
        l[k] = a;
        rule.push((l, 343.0 / 45000.0));
    }
    let (c, d) = (0.3994035761667992, 0.1005964238332008);
    for [i, j] in TET10_EDGES {
        let mut l = [d; 4];
        l[i] = c;
        l[j] = c;
        rule.push((l, 56.0 / 2250.0));
    }
    rule
}

/// Smallest altitude of the tet with these corners: the length in its stable time step.
pub fn smallest_altitude(x: &[DVec3; 4]) -> f64 {
    let (_, volume) = barycentric_gradients(x);
    let faces = [[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]];
    faces
        .iter()
        .map(|[a, b, c]| {
            let area = 0.5 * (x[*b] - x[*a]).cross(x[*c] - x[*a]).length();
            3.0 * volume.abs() / area
        })
        .fold(f64::INFINITY, f64::min)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reference_tet() -> [DVec3; 4] {
        [DVec3::new(0.1, -0.2, 0.05), DVec3::new(1.3, 0.1, -0.1), DVec3::new(0.2, 1.1, 0.2), DVec3::new(0.3, 0.2, 0.9)]
    }

    fn tet10_nodes(c: &[DVec3; 4]) -> Vec<DVec3> {
        let mut nodes = c.to_vec();
        nodes.extend(TET10_EDGES.iter().map(|[a, b]| 0.5 * (c[*a] + c[*b])));
        nodes
    }

    /// A quadratic field u(X) reproduced exactly by tet10 interpolation anywhere in the
    /// element, and its gradient at every quadrature point (the quadratic patch test).
    #[test]
    fn tet10_reproduces_any_quadratic_field_and_its_gradient() {
        let u = |x: DVec3| {
            DVec3::new(
                0.3 + 0.2 * x.x - 0.1 * x.y + 0.05 * x.x * x.x + 0.07 * x.y * x.z,
                -0.1 + 0.4 * x.z + 0.03 * x.y * x.y - 0.02 * x.x * x.z,
                0.2 * x.x * x.y + 0.1 * x.z * x.z - 0.3 * x.y,
            )
        };
        let grad_u = |x: DVec3| {
            // Columns are d u / d X, d u / d Y, d u / d Z.
            DMat3::from_cols(
                DVec3::new(0.2 + 0.1 * x.x, -0.02 * x.z, 0.2 * x.y),
                DVec3::new(-0.1 + 0.07 * x.z, 0.06 * x.y, 0.2 * x.x - 0.3),
                DVec3::new(0.07 * x.y, 0.4 - 0.02 * x.x, 0.2 * x.z),
            )
        };
        let corners = reference_tet();
        let nodes = tet10_nodes(&corners);
        let values: Vec<DVec3> = nodes.iter().map(|x| u(*x)).collect();
        for l in [[0.25; 4], [0.1, 0.2, 0.3, 0.4], [0.7, 0.1, 0.15, 0.05], [0.0, 0.5, 0.5, 0.0]] {
            let n = TetKind::Tet10.shape(l);
            let x = nodes.iter().zip(&n).fold(DVec3::ZERO, |s, (x, n)| s + *x * *n);
            let interpolated = values.iter().zip(&n).fold(DVec3::ZERO, |s, (v, n)| s + *v * *n);
            assert!((interpolated - u(x)).length() < 1e-14, "at {l:?}");
        }
        for (q, rule) in quadrature_data(TetKind::Tet10, &nodes).unwrap().iter().zip(TetKind::Tet10.quadrature()) {
            let n = TetKind::Tet10.shape(rule.barycentric);
            let x = nodes.iter().zip(&n).fold(DVec3::ZERO, |s, (x, n)| s + *x * *n);
            let g = values.iter().zip(&q.gradients).fold(DMat3::ZERO, |s, (v, d)| s + outer(*v, *d));
            let err = (g - grad_u(x)).to_cols_array().iter().map(|e| e.abs()).fold(0.0, f64::max);
            assert!(err < 1e-13, "gradient off by {err}");
        }
    }

    /// A linear motion y = A X + c gives F = A at every quadrature point of both elements, so a
    /// uniform stress; the quadrature weights add up to the element volume, and a uniform
    /// stress leaves no net force on the element (the shape gradients sum to zero).
    #[test]
    fn linear_motion_gives_exactly_uniform_f_and_self_equilibrated_forces() {
        let a = DMat3::from_cols_array(&[1.1, 0.02, -0.03, 0.05, 0.95, 0.01, -0.02, 0.04, 1.03]);
        let c = DVec3::new(0.3, -0.2, 0.1);
        let corners = reference_tet();
        for (kind, nodes) in [(TetKind::Tet4, corners.to_vec()), (TetKind::Tet10, tet10_nodes(&corners))] {
            let y: Vec<DVec3> = nodes.iter().map(|x| a * *x + c).collect();
            let mut forces = vec![DVec3::ZERO; nodes.len()];
            let p = DMat3::from_cols_array(&[2.0, 0.3, 0.1, 0.3, -1.0, 0.2, 0.1, 0.2, 0.5]);
            let data = quadrature_data(kind, &nodes).unwrap();
            let volume: f64 = data.iter().map(|q| q.volume).sum();
            let (_, exact_volume) = barycentric_gradients(&corners);
            assert!((volume - exact_volume).abs() < 1e-14, "{kind:?} volume");
            for q in &data {
                let f = deformation_gradient(q, &y);
                assert!((f - a).to_cols_array().iter().all(|e| e.abs() < 1e-13), "{kind:?}: F != A");
                add_internal_force(q, &p, &mut forces);
            }
            let total = forces.iter().fold(DVec3::ZERO, |s, f| s + *f);
            assert!(total.length() < 1e-13, "{kind:?}: uniform stress leaves a net force {total}");
        }
    }

    /// HRZ masses of the straight tet10: corners M/36, mid-edges 4M/27 (derived from the
    /// consistent diagonal M/70 and 8M/105), all positive, summing to the element mass.
    #[test]
    fn lumped_masses_are_positive_and_sum_to_the_element_mass() {
        let corners = reference_tet();
        let (_, volume) = barycentric_gradients(&corners);
        let rho = 7850.0;
        let m = rho * volume;
        let masses = lumped_masses(TetKind::Tet10, &tet10_nodes(&corners), rho).unwrap();
        for (a, mass) in masses.iter().enumerate() {
            let expected = if a < 4 { m / 36.0 } else { 4.0 * m / 27.0 };
            assert!((mass - expected).abs() < 1e-12 * m, "node {a}: {mass} vs {expected}");
        }
        let tet4 = lumped_masses(TetKind::Tet4, &corners, rho).unwrap();
        assert!((tet4.iter().sum::<f64>() - m).abs() < 1e-12 * m);
        // A curved element (one mid-edge node moved) keeps positive masses and the right total.
        let mut curved = tet10_nodes(&corners);
        curved[4] += DVec3::new(0.0, -0.08, 0.03);
        let masses = lumped_masses(TetKind::Tet10, &curved, rho).unwrap();
        let exact: f64 = quadrature_data(TetKind::Tet10, &curved).unwrap().iter().map(|q| q.volume).sum::<f64>() * rho;
        assert!(masses.iter().all(|m| *m > 0.0));
        assert!((masses.iter().sum::<f64>() - exact).abs() < 1e-12 * exact);
    }

    /// The degree-4 rule integrates monomials exactly: int L0^2 L1^2 over the reference tet is
    /// 2! 2! 3! / 7! = 1/210 (the Dirichlet integral, times the reference volume factor).
    #[test]
    fn degree_four_rule_is_exact_for_quartics() {
        let rule = degree_four_rule();
        let total: f64 = rule.iter().map(|(_, w)| w).sum();
        assert!((total - 1.0 / 6.0).abs() < 1e-15);
        let int = |f: &dyn Fn([f64; 4]) -> f64| rule.iter().map(|(l, w)| f(*l) * w).sum::<f64>();
        // int L0^a L1^b L2^c L3^d dV = a! b! c! d! 3! V / (a + b + c + d + 3)!, V = 1/6.
        assert!((int(&|l| l[0] * l[0] * l[1] * l[1]) - 2.0 * 2.0 * 6.0 / 5040.0 / 6.0 * 1.0).abs() < 1e-15);
        assert!((int(&|l| l[2].powi(4)) - 24.0 * 6.0 / 5040.0 / 6.0).abs() < 1e-15);
        assert!((int(&|l| l[0] * l[1] * l[2] * l[3]) - 6.0 / 5040.0 / 6.0).abs() < 1e-16);
    }

    /// A regular tet of edge s has altitude s sqrt(2/3).
    #[test]
    fn smallest_altitude_of_a_regular_tet() {
        let s = 2.0;
        let x = [
            DVec3::new(0.0, 0.0, 0.0),
            DVec3::new(s, 0.0, 0.0),
            DVec3::new(0.5 * s, 0.5 * s * 3f64.sqrt(), 0.0),
            DVec3::new(0.5 * s, s * 3f64.sqrt() / 6.0, s * (2.0f64 / 3.0).sqrt()),
        ];
        assert!((smallest_altitude(&x) - s * (2.0f64 / 3.0).sqrt()).abs() < 1e-14);
    }

    /// Largest omega^2 of the lumped-mass element of isotropic linear elasticity (Lame lambda,
    /// mu, density 1): power iteration on M^-1/2 K M^-1/2.
    fn largest_eigenvalue(kind: TetKind, nodes: &[DVec3], lambda: f64, mu: f64) -> f64 {
        let n = nodes.len();
        let data = quadrature_data(kind, nodes).unwrap();
        let masses = lumped_masses(kind, nodes, 1.0).unwrap();
        let mut k = vec![0.0; 9 * n * n];
        for q in &data {
            for a in 0..n {
                for b in 0..n {
                    let (ga, gb) = (q.gradients[a], q.gradients[b]);
                    for i in 0..3 {
                        for j in 0..3 {
                            let delta = if i == j { ga.dot(gb) } else { 0.0 };
                            k[(3 * a + i) * 3 * n + 3 * b + j] +=
                                q.volume * (lambda * ga[i] * gb[j] + mu * (ga[j] * gb[i] + delta));
                        }
                    }
                }
            }
        }
        let scale: Vec<f64> = (0..3 * n).map(|r| 1.0 / masses[r / 3].sqrt()).collect();
        let mut v: Vec<f64> = (0..3 * n).map(|r| 1.0 + 0.37 * (r as f64).sin()).collect();
        let mut lambda_max = 0.0;
        for _ in 0..3000 {
            let w: Vec<f64> =
                (0..3 * n).map(|r| (0..3 * n).map(|c| scale[r] * k[r * 3 * n + c] * scale[c] * v[c]).sum()).collect();
            let norm = w.iter().map(|x| x * x).sum::<f64>().sqrt();
            let vnorm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
            lambda_max = norm / vnorm;
            v = w.iter().map(|x| x / norm).collect();
        }
        lambda_max
    }

    /// The stable length factor is safe: for Poisson's ratios 0 to 0.49, on the Kuhn tet the
    /// built-in mesher makes and on a skewed one, the critical step 2 / omega_max of the
    /// lumped element (which bounds the mesh's, Irons 1970) is at least factor x h_min / c.
    /// And not wastefully small: within 25 % of the critical step somewhere.
    #[test]
    fn stable_length_factor_bounds_the_element_critical_step() {
        let kuhn = [DVec3::ZERO, DVec3::X, DVec3::new(1.0, 1.0, 0.0), DVec3::ONE];
        for kind in [TetKind::Tet4, TetKind::Tet10] {
            let mut tightest = f64::INFINITY;
            for corners in [kuhn, reference_tet()] {
                for nu in [0.0, 0.2, 0.3, 0.4, 0.45, 0.49] {
                    // P-wave modulus 1 and density 1: c = 1.
                    let mu = (1.0 - 2.0 * nu) / (2.0 * (1.0 - nu));
                    let lambda = 1.0 - 2.0 * mu;
                    let nodes = if kind == TetKind::Tet4 { corners.to_vec() } else { tet10_nodes(&corners) };
                    let critical = 2.0 / largest_eigenvalue(kind, &nodes, lambda, mu).sqrt();
                    let ratio = critical / smallest_altitude(&corners);
                    assert!(ratio >= kind.stable_length_factor(), "{kind:?}, nu {nu}: critical/h = {ratio}");
                    tightest = tightest.min(ratio);
                }
            }
            assert!(tightest < 1.25 * kind.stable_length_factor(), "{kind:?}: factor far below {tightest}");
        }
    }
}
