//! Small tensor helpers and deterministic parallel reductions.
//!
//! Every reduction in the step goes through `chunked_sum`/`chunked_min` so that a result does
//! not depend on how rayon splits the work: partial results are formed over fixed-size chunks
//! and combined in chunk order, which makes runs bitwise identical for any thread count.

use glam::{DMat3, DVec3};
use rayon::prelude::*;

/// Points per work item in the parallel loops that sum across points (energies, work) or
/// collect per-point lists. Fixed, so that reductions combine the same partial sums whatever
/// the thread count.
pub const CHUNK: usize = 1024;

/// The fewest rows rayon may hand one thread in the passes that write only their own rows (the
/// bond passes, the stress update, whose one reduction, the largest bound, breaks ties by row).
/// Their results cannot depend on the split, so rayon balances them adaptively: fixed
/// 1,024-row items left one of two threads idle for part of each pass on bars of a few
/// thousand particles (a third of the run on 1,332), and small fixed items cost several per
/// cent in task overhead.
pub const ROW_MIN_LEN: usize = 64;

/// Deterministic parallel sum of `term(i)` for `i in 0..n`.
pub fn chunked_sum(n: usize, term: impl Fn(usize) -> f64 + Sync) -> f64 {
    let partials: Vec<f64> = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let end = ((c + 1) * CHUNK).min(n);
            (c * CHUNK..end).map(&term).sum::<f64>()
        })
        .collect();
    partials.iter().sum()
}

/// Deterministic parallel sum of a vector-valued term.
pub fn chunked_sum_vec(n: usize, term: impl Fn(usize) -> DVec3 + Sync) -> DVec3 {
    let partials: Vec<DVec3> = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let end = ((c + 1) * CHUNK).min(n);
            (c * CHUNK..end).map(&term).fold(DVec3::ZERO, |a, b| a + b)
        })
        .collect();
    partials.iter().fold(DVec3::ZERO, |a, b| a + *b)
}

/// Parallel minimum; exact whatever the order.
pub fn par_min(n: usize, term: impl Fn(usize) -> f64 + Sync) -> f64 {
    (0..n).into_par_iter().map(&term).reduce(|| f64::INFINITY, f64::min)
}

/// Parallel maximum; exact whatever the order.
pub fn par_max(n: usize, term: impl Fn(usize) -> f64 + Sync) -> f64 {
    (0..n).into_par_iter().map(&term).reduce(|| f64::NEG_INFINITY, f64::max)
}

pub fn outer(a: DVec3, b: DVec3) -> DMat3 {
    DMat3::from_cols(a * b.x, a * b.y, a * b.z)
}

pub fn trace(m: &DMat3) -> f64 {
    m.x_axis.x + m.y_axis.y + m.z_axis.z
}

pub fn deviator(m: &DMat3) -> DMat3 {
    *m - DMat3::from_diagonal(DVec3::splat(trace(m) / 3.0))
}

/// Double contraction A : B.
pub fn ddot(a: &DMat3, b: &DMat3) -> f64 {
    a.x_axis.dot(b.x_axis) + a.y_axis.dot(b.y_axis) + a.z_axis.dot(b.z_axis)
}

pub fn sym(m: &DMat3) -> DMat3 {
    (*m + m.transpose()) * 0.5
}

/// Cauchy stress from the first Piola-Kirchhoff stress: sigma = P F^T / J.
pub fn cauchy(p: &DMat3, f: &DMat3) -> DMat3 {
    let j = f.determinant();
    (*p * f.transpose()) * (1.0 / j)
}

pub fn von_mises(sigma: &DMat3) -> f64 {
    let s = deviator(&sym(sigma));
    (1.5 * ddot(&s, &s)).sqrt()
}

/// Pressure, positive in compression.
pub fn pressure(sigma: &DMat3) -> f64 {
    -trace(sigma) / 3.0
}

pub fn mat_is_finite(m: &DMat3) -> bool {
    m.x_axis.is_finite() && m.y_axis.is_finite() && m.z_axis.is_finite()
}

/// Eigen-decomposition of a symmetric matrix: eigenvalues and the matrix whose columns are
/// the (orthonormal) eigenvectors, A = Q diag(l) Q^T, in closed form and without a loop.
///
/// Repeated and nearly repeated eigenvalues are the rule in plasticity (undeformed and uniaxial
/// states), where the textbook closed form (an eigenvector per eigenvalue from A - l I) breaks
/// down. So only the eigenvalue farthest from the other two is taken from the cubic
/// (`sym_eigenvalues`): its gap is at least half the spread, so the cross product of two rows of
/// A - l I gives its eigenvector to round-off over that gap. The other two come from the exact
/// 2 x 2 problem of A on the plane normal to it, diagonalised by one Jacobi rotation, which is
/// stable for any pair, equal ones included. A nearly isotropic A (spread under 1e-13 of its
/// size) is returned as its diagonal in the axes. The isolated eigenvalue alone costs one
/// cosine (`isolated_eigenvalue`) where all three cost two; 101 ns with all three against the
/// 179 of `sym_eigen_jacobi` on the J2 bench's states (benches/step.rs), to within 1e-13 of A in
/// the reconstruction (tests).
pub fn sym_eigen(a: &DMat3) -> (DVec3, DMat3) {
    let Some(isolated) = isolated_eigenvalue(a) else {
        return (DVec3::new(a.x_axis.x, a.y_axis.y, a.z_axis.z), DMat3::IDENTITY);
    };
    let shifted = *a - DMat3::from_diagonal(DVec3::splat(isolated));
    // Rows of the symmetric A - l I are its columns.
    let (r0, r1, r2) = (shifted.x_axis, shifted.y_axis, shifted.z_axis);
    let candidates = [r0.cross(r1), r0.cross(r2), r1.cross(r2)];
    let best =
        candidates.into_iter().fold(DVec3::ZERO, |b, c| if c.length_squared() > b.length_squared() { c } else { b });
    let n = best.normalize();
    // An orthonormal basis (u, w) of the plane normal to n: u from the axis least aligned with n.
    let axis = if n.x.abs() <= n.y.abs() && n.x.abs() <= n.z.abs() {
        DVec3::X
    } else if n.y.abs() <= n.z.abs() {
        DVec3::Y
    } else {
        DVec3::Z
    };
    let u = (axis - n * n.dot(axis)).normalize();
    let w = n.cross(u);
    let (au, aw) = (*a * u, *a * w);
    let (p, q, r) = (u.dot(au), w.dot(aw), u.dot(aw));
    // The rotation by theta in the (u, w) plane that annihilates r (Golub & Van Loan 8.4.2).
    let (c, s, t) = if r.abs() <= 1e-300 {
        (1.0, 0.0, 0.0)
    } else {
        let tau = (q - p) / (2.0 * r);
        let t = tau.signum() / (tau.abs() + (1.0 + tau * tau).sqrt());
        let t = if tau == 0.0 { 1.0 } else { t };
        let c = 1.0 / (1.0 + t * t).sqrt();
        (c, t * c, t)
    };
    let (e1, e2) = (u * c - w * s, u * s + w * c);
    // n's value as its Rayleigh quotient, to round-off of A whatever n's small error; the pair's
    // from the rotated 2 x 2 problem, p - t r and q + t r (Golub & Van Loan 8.4.2), whose
    // entries are already Rayleigh quotients of the orthonormal (u, w).
    let values = DVec3::new(n.dot(*a * n), p - t * r, q + t * r);
    (values, DMat3::from_cols(n, e1, e2))
}

/// The same decomposition by cyclic Jacobi rotations: slower, kept as the reference the closed
/// form is tested against.
pub fn sym_eigen_jacobi(a: &DMat3) -> (DVec3, DMat3) {
    let mut m = [[0.0f64; 3]; 3];
    for (c, col) in [a.x_axis, a.y_axis, a.z_axis].iter().enumerate() {
        for r in 0..3 {
            m[r][c] = col[r];
        }
    }
    let mut q = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let scale = m[0][0].abs() + m[1][1].abs() + m[2][2].abs() + 1e-300;
    for _sweep in 0..32 {
        let off = m[0][1].abs() + m[0][2].abs() + m[1][2].abs();
        if off <= 1e-17 * scale {
            break;
        }
        for (p, r) in [(0usize, 1usize), (0, 2), (1, 2)] {
            if m[p][r].abs() <= 1e-300 {
                continue;
            }
            // Rotation that annihilates m[p][r] (Golub & Van Loan, Algorithm 8.4.1).
            let theta = (m[r][r] - m[p][p]) / (2.0 * m[p][r]);
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let t = if theta == 0.0 { 1.0 } else { t };
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            for k in 0..3 {
                let (mkp, mkr) = (m[k][p], m[k][r]);
                m[k][p] = c * mkp - s * mkr;
                m[k][r] = s * mkp + c * mkr;
            }
            for k in 0..3 {
                let (mpk, mrk) = (m[p][k], m[r][k]);
                m[p][k] = c * mpk - s * mrk;
                m[r][k] = s * mpk + c * mrk;
            }
            for row in q.iter_mut() {
                let (qp, qr) = (row[p], row[r]);
                row[p] = c * qp - s * qr;
                row[r] = s * qp + c * qr;
            }
        }
    }
    let vectors = DMat3::from_cols(
        DVec3::new(q[0][0], q[1][0], q[2][0]),
        DVec3::new(q[0][1], q[1][1], q[2][1]),
        DVec3::new(q[0][2], q[1][2], q[2][2]),
    );
    (DVec3::new(m[0][0], m[1][1], m[2][2]), vectors)
}

/// Q diag(l) Q^T.
pub fn from_eigen(values: DVec3, vectors: &DMat3) -> DMat3 {
    let mut out = DMat3::ZERO;
    for a in 0..3 {
        let n = vectors.col(a);
        out += outer(n, n * values[a]);
    }
    out
}

/// The closed form's A = qI + pB (Smith 1961): q the mean of the eigenvalues, p = sqrt(tr((A -
/// qI)^2) / 6) their scale about it.
fn cubic_centre_and_scale(a: &DMat3) -> (f64, f64) {
    let (a00, a11, a22) = (a.x_axis.x, a.y_axis.y, a.z_axis.z);
    let (a01, a02, a12) = (a.y_axis.x, a.z_axis.x, a.z_axis.y);
    let p1 = a01 * a01 + a02 * a02 + a12 * a12;
    let q = (a00 + a11 + a22) / 3.0;
    let p2 = (a00 - q).powi(2) + (a11 - q).powi(2) + (a22 - q).powi(2) + 2.0 * p1;
    (q, (p2 / 6.0).sqrt())
}

/// r = det(B) / 2 (clamped against round-off) and phi = acos(r) / 3: the eigenvalues are
/// q + 2p cos(phi + 2 pi k / 3).
fn cubic_angle(a: &DMat3, q: f64, p: f64) -> (f64, f64) {
    let b = (*a - DMat3::from_diagonal(DVec3::splat(q))) * (1.0 / p);
    let r = (b.determinant() / 2.0).clamp(-1.0, 1.0);
    (r, r.acos() / 3.0)
}

/// The eigenvalue of a symmetric A farthest from the other two, by the closed form of
/// `sym_eigenvalues`: with A = qI + pB, the eigenvalues are q + 2p cos(phi + 2 pi k / 3),
/// phi = acos(det(B) / 2) / 3, and the middle one lies above the mean exactly when det(B) < 0,
/// which leaves the smallest farthest; otherwise the largest is. None when A is nearly
/// isotropic (a spread, at least 3p, under 1e-13 of its size).
pub fn isolated_eigenvalue(a: &DMat3) -> Option<f64> {
    let (q, p) = cubic_centre_and_scale(a);
    if !(3.0 * p > 1e-13 * (q.abs() + 2.0 * p)) || p <= 1e-300 {
        return None;
    }
    let (r, phi) = cubic_angle(a, q, p);
    Some(if r < 0.0 { q + 2.0 * p * (phi + 2.0 * std::f64::consts::PI / 3.0).cos() } else { q + 2.0 * p * phi.cos() })
}

/// Eigenvalues of a symmetric matrix in closed form (Smith 1961), smallest first. Cheap enough
/// for every particle every step; accurate to a few ulps of the largest eigenvalue, which is
/// all a time-step estimate needs.
pub fn sym_eigenvalues(a: &DMat3) -> [f64; 3] {
    let (q, p) = cubic_centre_and_scale(a);
    if p <= 1e-300 || p <= 1e-15 * q.abs() {
        return [q, q, q];
    }
    let (_, phi) = cubic_angle(a, q, p);
    let largest = q + 2.0 * p * phi.cos();
    let smallest = q + 2.0 * p * (phi + 2.0 * std::f64::consts::PI / 3.0).cos();
    [smallest, 3.0 * q - largest - smallest, largest]
}

/// Smallest principal stretch of F (smallest singular value): how much the lattice spacing has
/// shrunk in the most compressed direction, which shrinks the stable step with it.
pub fn min_stretch(f: &DMat3) -> f64 {
    sym_eigenvalues(&(f.transpose() * *f))[0].max(0.0).sqrt()
}

/// A lower bound on `min_stretch` without the eigenvalues (`StretchScreen::of`), the larger of two on the smallest
/// eigenvalue l1 of C = F^T F: Gershgorin's, min over i of C_ii - sum_(j != i) |C_ij|, tight
/// for a lattice barely strained or squashed along its own axes; and, with l1 <= l2 <= l3,
/// I3 / I2 (I3 = l1 l2 l3, I2 = l1 l2 + l1 l3 + l2 l3 >= l2 l3), which never falls to zero
/// while F is invertible. A few multiplications, so the stable step can screen out the
/// particles that cannot be its slowest before it pays for their eigenvalues. From C's entries
/// [c00, c11, c22, c01, c02, c12].
fn lower_bound_of(f: &DMat3, [c00, c11, c22, c01, c02, c12]: [f64; 6]) -> f64 {
    let i2 = c00 * c11 + c00 * c22 + c11 * c22 - c01 * c01 - c02 * c02 - c12 * c12;
    let j = f.determinant();
    let invariants = if i2 > 0.0 { j * j / i2 } else { 0.0 };
    let (a01, a02, a12) = (c01.abs(), c02.abs(), c12.abs());
    let gershgorin = (c00 - a01 - a02).min(c11 - a01 - a12).min(c22 - a02 - a12);
    gershgorin.max(invariants).max(0.0).sqrt()
}

/// What the stable step's screen knows of a row's lattice without its eigenvalues: a lower
/// bound on the smallest stretch and how far, relative, `min_stretch` may be off the true
/// stretch there. A row whose speed bound, raised by that error, stays under the largest exact
/// speed cannot change the step, so its eigenvalues are never needed; the step comes out as if
/// every row had been evaluated. `of` is the cheap first screen; `refined` a tighter second one
/// from the same products, for the rows near the step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StretchScreen {
    pub lower: f64,
    pub error: f64,
    /// C = F^T F's entries [c00, c11, c22, c01, c02, c12], for the second screen.
    c: [f64; 6],
}

/// Most Newton steps of `StretchScreen::refined`: from the starting bound, a separated smallest
/// eigenvalue converges to 1e-7 of itself in one to five.
const SCREEN_NEWTON_STEPS: usize = 8;

impl StretchScreen {
    /// The first screen, cheap enough for every row: the lower bound of
    /// `lower_bound_of`, and the closed form's error (`closed_form_error`) bounded from
    /// the trace alone: C is positive semi-definite, so p <= q, |q| + 2p <= 3q and
    /// p (p + q) <= 2 q^2 (looser than the second screen's where p is small).
    pub fn of(f: &DMat3) -> Self {
        let (a, b, c) = (f.x_axis, f.y_axis, f.z_axis);
        let (c00, c11, c22) = (a.dot(a), b.dot(b), c.dot(c));
        let (c01, c02, c12) = (a.dot(b), a.dot(c), b.dot(c));
        let c = [c00, c11, c22, c01, c02, c12];
        let lower = lower_bound_of(f, c);
        let q = (c00 + c11 + c22) / 3.0;
        let eps = f64::EPSILON;
        let error = q * (192.0 * eps + 8.0 * (2.0 * eps).sqrt());
        Self { lower, error: 0.5 * error / (lower * lower).max(1e-6), c }
    }

    /// The second screen: a lower bound from the deviatoric cubic of C = F^T F. With
    /// C = qI + B, the eigenvalues of B are the roots of h(m) = m^3 - J2 m - J3, all at or above
    /// -2 sqrt(J2/3) and at or above Gershgorin's bound on B; below its smallest root h is
    /// increasing and concave, so Newton's method from the larger of those climbs towards that
    /// root without passing it, for as long as the slope there stays clear of zero. The iterate
    /// is lowered by a slack that covers the rounding of C and q (a few ulps of q) and of the
    /// cubic's coefficients: J3 carries some ulps of p^3, and a root that is nearly double
    /// moves by the square root of that, about 4e-8 p (the slack is 2e-7 p; the worst seen in
    /// the test below is 1.4e-9 p). On a gently strained body, where the first screen's bound
    /// is as loose as the rows' speeds are spread and lets every row through, this one comes
    /// within 1e-6 of the stretch, at less than half the closed form's cost.
    pub fn refined(&self) -> Self {
        let [c00, c11, c22, c01, c02, c12] = self.c;
        let q = (c00 + c11 + c22) / 3.0;
        let (b00, b11, b22) = (c00 - q, c11 - q, c22 - q);
        let j2 = 0.5 * (b00 * b00 + b11 * b11 + b22 * b22) + c01 * c01 + c02 * c02 + c12 * c12;
        let j3 = b00 * (b11 * b22 - c12 * c12) - c01 * (c01 * b22 - c12 * c02) + c02 * (c01 * c12 - b11 * c02);
        let (a01, a02, a12) = (c01.abs(), c02.abs(), c12.abs());
        let gershgorin = (b00 - a01 - a02).min(b11 - a01 - a12).min(b22 - a02 - a12);
        let p = (j2 / 3.0).sqrt();
        let mut m = gershgorin.max(-2.0 * p);
        for _ in 0..SCREEN_NEWTON_STEPS {
            // Near a double root the slope vanishes with the distance to it, and h's rounding
            // (some ulps of p^3) over the slope would carry the step past the root: stop there,
            // within 5e-5 p of it (a slope of 1e-4 J2 keeps a step's rounding under 1e-10 p).
            let slope = 3.0 * m * m - j2;
            if !(slope > 1e-4 * j2) {
                break;
            }
            let step = ((m * m - j2) * m - j3) / slope;
            m -= step;
            // Converged relative to the eigenvalue itself (not to p): a squashed row's is small.
            if step.abs() <= 1e-7 * (q + m).abs() {
                break;
            }
        }
        let eps = f64::EPSILON;
        let size = q.abs() + 2.0 * p;
        let cubic = (q + m - (2e-7 * p + 16.0 * eps * size)).max(0.0);
        let lower = cubic.max(self.lower * self.lower);
        Self { lower: lower.sqrt(), error: closed_form_error(q, p, lower), c: self.c }
    }
}

/// The error of `min_stretch` at an eigenvalue of at least `lower`: that of the closed form
/// `sym_eigenvalues` on the smallest eigenvalue, a few ulps of |q| + 2p from the arithmetic
/// and, where two eigenvalues nearly coincide (r = det(B/p)/2 near +-1, where acos has an
/// infinite slope), the square root of r's rounding, about sqrt(eps p (p + |q|)); with factors
/// of 4 and 3 over the estimates (the test below measures it against Jacobi rotations), halved
/// for the square root. Under a stretch of 1e-3 the step's clamp holds the speed, so the error
/// is measured there.
fn closed_form_error(q: f64, p: f64, lower: f64) -> f64 {
    let eps = f64::EPSILON;
    let error = 64.0 * eps * (q.abs() + 2.0 * p) + 8.0 * (eps * p * (p + q.abs())).sqrt();
    0.5 * error / lower.max(1e-6)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The first screen's lower bound.
    fn lower_bound(f: &DMat3) -> f64 {
        StretchScreen::of(f).lower
    }

    /// A fixed xorshift stream of numbers in [-1, 1): the same cases every run.
    fn uniform(mut seed: u64) -> impl FnMut() -> f64 {
        move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        }
    }

    #[test]
    fn stretch_lower_bound_never_exceeds_the_smallest_stretch() {
        // Exact on the lattice's axes (Gershgorin's discs are points); for a shear the
        // invariants' bound takes over where Gershgorin's falls to zero.
        assert_eq!(lower_bound(&DMat3::IDENTITY), 1.0);
        let squashed = DMat3::from_diagonal(DVec3::new(1.0, 1.2, 0.1));
        assert!((lower_bound(&squashed) - 0.1).abs() < 1e-15);
        let sheared = DMat3::from_cols_array(&[1.0, 0.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
        // C = [[1, 2, 0], [2, 5, 0], [0, 0, 1]]: Gershgorin -1, I3 / I2 = 1 / (5 + 1 + 5 - 4),
        // under the exact 3 - sqrt(8).
        assert!((lower_bound(&sheared) - (1.0f64 / 7.0).sqrt()).abs() < 1e-15);
        let mut next = uniform(0x9e3779b97f4a7c15);
        for _ in 0..10_000 {
            let f = DMat3::from_cols_array(&std::array::from_fn(|_| next())) + DMat3::IDENTITY * 0.5;
            let (bound, exact) = (lower_bound(&f), min_stretch(&f));
            assert!(bound <= exact * (1.0 + 1e-12) + 1e-14, "bound {bound} above {exact} for {f}");
            assert!(bound >= 0.0);
        }
        assert_eq!(lower_bound(&DMat3::ZERO), 0.0);
    }

    /// Random deformations of every kind the screens meet (near the identity at strains from
    /// 1e-2 down to 1e-12, two or three stretches nearly equal, squashed to 1e-3, rotated):
    /// neither lower bound passes the smallest stretch from Jacobi rotations (accurate to a few
    /// ulps of |C|), the second is never looser than the first, and `min_stretch` stays within
    /// a quarter of the error the second allows for (the model's margin shows).
    #[test]
    fn stretch_screen_bounds_the_stretch_and_the_closed_forms_error() {
        let mut next = uniform(0x2545_f491_4f6c_dd1d);
        let mut tight = 0;
        for k in 0..200_000 {
            let scale = 10f64.powf(-2.0 - 10.0 * (next() * 0.5 + 0.5));
            let perturbation = DMat3::from_cols_array(&std::array::from_fn(|_| next() * scale));
            let stretches = match k % 4 {
                0 => DVec3::ONE,
                1 => DVec3::new(1.0, 1.0, 1.0 + 0.3 * next()),
                2 => DVec3::new(1e-3 + 0.01 * (next() + 1.0), 1.0 + 0.2 * next(), 1.0 + 0.2 * next()),
                _ => DVec3::new(1.0 + 0.5 * next(), 1.0 + 0.5 * next(), 1.0 + 0.5 * next()),
            };
            let axis = DVec3::new(next(), next(), next()).normalize_or(DVec3::Z);
            let rotation = DMat3::from_axis_angle(axis, 3.0 * next());
            let f = rotation * DMat3::from_diagonal(stretches) + perturbation;
            let c = f.transpose() * f;
            let (values, _) = sym_eigen_jacobi(&c);
            let smallest = values.min_element();
            let slack = 8.0 * f64::EPSILON * (c.x_axis.x + c.y_axis.y + c.z_axis.z);
            let first = StretchScreen::of(&f);
            assert!(first.lower.powi(2) <= smallest + slack && first.error >= 0.0);
            let screen = first.refined();
            assert!(screen.lower >= first.lower && screen.error <= first.error);
            assert!(
                screen.lower.powi(2) <= smallest + slack,
                "lower {} above {smallest} for {f}",
                screen.lower.powi(2)
            );
            let closed = min_stretch(&f);
            let truth = smallest.max(0.0).sqrt();
            let jacobi = slack / (2.0 * truth.max(1e-3).powi(2));
            let off = (closed.max(1e-3) - truth.max(1e-3)).abs() / truth.max(1e-3);
            assert!(
                off <= 0.25 * screen.error + jacobi,
                "closed form off by {off:e}, allowed {:e} for {f}",
                screen.error
            );
            if k % 4 != 2 && screen.lower >= truth * (1.0 - 1e-6) {
                tight += 1;
            }
        }
        // And the bound is tight where it matters, on lattices barely strained or stretched
        // whole, which are most of a body: nearly all come within 1e-6 of their stretch. (A
        // squashed row's is loose by the slack, 2e-7 p, over its small eigenvalue; such rows
        // are the few the step is made of, and are evaluated anyway.)
        assert!(tight > 148_000, "{tight} of 150,000");
    }

    /// The isolated eigenvalue is the one farthest from the other two (by Jacobi rotations),
    /// to round-off of the spread, on random symmetric matrices with a pair near each end.
    #[test]
    fn the_isolated_eigenvalue_is_the_farthest_from_the_other_two() {
        let mut next = uniform(0x9e37_79b9_7f4a_7c15);
        for k in 0..20_000 {
            // A pair near the bottom, near the top, or three apart; in random axes.
            let values = match k % 3 {
                0 => DVec3::new(1.0, 1.0 + 0.1 * next().abs(), 3.0),
                1 => DVec3::new(-2.0, 1.0, 1.0 + 0.1 * next().abs()),
                _ => DVec3::new(next(), next(), next()) * 5.0,
            };
            let axis = DVec3::new(next(), next(), next()).normalize_or(DVec3::X);
            let q = DMat3::from_axis_angle(axis, 3.0 * next());
            let a = q * DMat3::from_diagonal(values) * q.transpose();
            let a = (a + a.transpose()) * 0.5;
            let (l, _) = sym_eigen_jacobi(&a);
            let mut l = l.to_array();
            l.sort_by(f64::total_cmp);
            let spread = l[2] - l[0];
            let farthest = if l[1] - l[0] > l[2] - l[1] { l[0] } else { l[2] };
            let gap = ((l[1] - l[0]) - (l[2] - l[1])).abs();
            let isolated = isolated_eigenvalue(&a).expect("not isotropic");
            // Where the middle one sits halfway, either end is as far: both are right.
            if gap > 1e-6 * spread {
                assert!((isolated - farthest).abs() <= 1e-9 * spread, "{isolated} vs {farthest} of {l:?}");
            } else {
                assert!((isolated - l[0]).abs().min((isolated - l[2]).abs()) <= 1e-9 * spread);
            }
        }
        assert_eq!(isolated_eigenvalue(&(DMat3::IDENTITY * 2.0)), None);
    }

    #[test]
    fn closed_form_eigenvalues_match_jacobi() {
        let a = DMat3::from_cols_array(&[4.0, 1.0, -2.0, 1.0, 3.0, 0.5, -2.0, 0.5, 1.0]);
        let (l, _) = sym_eigen_jacobi(&a);
        let mut jac = l.to_array();
        jac.sort_by(f64::total_cmp);
        let closed = sym_eigenvalues(&a);
        for k in 0..3 {
            assert!((jac[k] - closed[k]).abs() < 1e-12, "{jac:?} vs {closed:?}");
        }
        assert_eq!(sym_eigenvalues(&DMat3::IDENTITY), [1.0, 1.0, 1.0]);
        let squash = DMat3::from_diagonal(DVec3::new(1.0, 0.3, 1.2));
        assert!((min_stretch(&(DMat3::from_rotation_z(0.4) * squash)) - 0.3).abs() < 1e-12);
    }

    /// Symmetric matrices that stress an eigen-solver: generic, double and triple eigenvalues,
    /// nearly repeated ones, and elastic left Cauchy-Green tensors near I (rotated uniaxial and
    /// general states), as the J2 return mapping sees them.
    fn hard_symmetric_cases() -> Vec<DMat3> {
        let rotation = DMat3::from_rotation_z(0.7) * DMat3::from_rotation_x(-1.1) * DMat3::from_rotation_y(0.3);
        let rotated = |d: DVec3| rotation * DMat3::from_diagonal(d) * rotation.transpose();
        let mut cases = vec![
            DMat3::from_cols_array(&[4.0, 1.0, -2.0, 1.0, 3.0, 0.5, -2.0, 0.5, 1.0]),
            DMat3::from_diagonal(DVec3::new(2.0, 2.0, 5.0)),
            DMat3::IDENTITY * 7.0,
            DMat3::from_cols_array(&[1.0, 1e-9, 0.0, 1e-9, 1.0, 0.0, 0.0, 0.0, 1.0]),
            rotated(DVec3::new(0.9, 1.05, 1.05)),
            rotated(DVec3::new(1.05, 1.05, 0.9)),
            rotated(DVec3::new(1.0 - 1e-4, 1.0, 1.0 + 1e-4)),
            rotated(DVec3::new(1.0, 1.0 + 1e-9, 1.0 + 2e-9)),
            rotated(DVec3::new(0.0049, 14.0, 14.0 + 1e-7)),
            rotated(DVec3::new(3.0, 3.0, 3.0)),
        ];
        // A pseudo-random spread (fixed, so the test is the same every run).
        let mut x = 0.123_456_789f64;
        for _ in 0..200 {
            let mut next = || {
                x = (x * 3.987_654_321 + 0.417_022_005).fract();
                x - 0.5
            };
            let b = DMat3::from_cols_array(&[next(), next(), next(), next(), next(), next(), next(), next(), next()]);
            cases.push(DMat3::IDENTITY + (b + b.transpose()) * 0.01);
        }
        cases
    }

    #[test]
    fn closed_form_decomposition_reconstructs_hard_cases_like_jacobi() {
        for a in hard_symmetric_cases() {
            let (l, q) = sym_eigen(&a);
            let size = a.to_cols_array().iter().map(|x| x.abs()).fold(0.0, f64::max);
            let back = from_eigen(l, &q);
            let err = (back - a).to_cols_array().iter().map(|x| x.abs()).fold(0.0, f64::max);
            assert!(err < 1e-13 * size, "{a} -> {back}: {err:e}");
            let orth =
                (q.transpose() * q - DMat3::IDENTITY).to_cols_array().iter().map(|x| x.abs()).fold(0.0, f64::max);
            assert!(orth < 1e-13, "{orth:e}");
            let (mut closed, mut jacobi) = (l.to_array(), sym_eigen_jacobi(&a).0.to_array());
            closed.sort_by(f64::total_cmp);
            jacobi.sort_by(f64::total_cmp);
            for k in 0..3 {
                assert!((closed[k] - jacobi[k]).abs() < 1e-13 * size, "{closed:?} vs {jacobi:?}");
            }
        }
    }

    #[test]
    fn jacobi_reconstructs_symmetric_matrices_including_repeated_eigenvalues() {
        let cases = [
            DMat3::from_cols_array(&[4.0, 1.0, -2.0, 1.0, 3.0, 0.5, -2.0, 0.5, 1.0]),
            DMat3::from_diagonal(DVec3::new(2.0, 2.0, 5.0)),
            DMat3::IDENTITY * 7.0,
            DMat3::from_cols_array(&[1.0, 1e-9, 0.0, 1e-9, 1.0, 0.0, 0.0, 0.0, 1.0]),
        ];
        for a in cases {
            let (l, q) = sym_eigen_jacobi(&a);
            let back = from_eigen(l, &q);
            let err = (back - a).to_cols_array().iter().map(|x| x.abs()).fold(0.0, f64::max);
            assert!(err < 1e-14 * 8.0, "{a} -> {back}");
            let orth =
                (q.transpose() * q - DMat3::IDENTITY).to_cols_array().iter().map(|x| x.abs()).fold(0.0, f64::max);
            assert!(orth < 1e-14);
        }
    }
}
