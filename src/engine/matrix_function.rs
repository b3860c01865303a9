//! The logarithm and exponential of symmetric 3 x 3 matrices near a multiple of the identity,
//! by series, without an eigen-decomposition.
//!
//! Hencky laws take the logarithm of the elastic left Cauchy-Green tensor b_e at every point
//! and step, and the exponential back when they flow. In metals b_e stays within a few per cent
//! of a multiple of the identity (the elastic strains are of the order of the yield strain,
//! 1e-3 to 1e-2; the pressure only scales it), where short series reach round-off in a handful
//! of products of commuting symmetric matrices: no trigonometric call and no chain of square
//! roots and divisions, which is what the closed-form eigen-decomposition (`math::sym_eigen`)
//! pays, together with a logarithm per eigenvalue. Matrices farther from isotropic give None,
//! and the caller takes the eigen-decomposition; both are functions of the matrix alone, so
//! the result is objective either way.

use glam::{DMat3, DVec3};

/// A symmetric 3 x 3 matrix by its six entries. Products are taken only between matrices that
/// commute (polynomials of one matrix), whose product is symmetric, so six entries of it are
/// formed instead of nine.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sym3 {
    pub xx: f64,
    pub yy: f64,
    pub zz: f64,
    pub xy: f64,
    pub xz: f64,
    pub yz: f64,
}

impl Sym3 {
    pub const ZERO: Sym3 = Sym3 { xx: 0.0, yy: 0.0, zz: 0.0, xy: 0.0, xz: 0.0, yz: 0.0 };

    pub fn diagonal(d: f64) -> Sym3 {
        Sym3 { xx: d, yy: d, zz: d, ..Sym3::ZERO }
    }

    /// The symmetric part of `m`.
    pub fn of(m: &DMat3) -> Sym3 {
        Sym3 {
            xx: m.x_axis.x,
            yy: m.y_axis.y,
            zz: m.z_axis.z,
            xy: 0.5 * (m.y_axis.x + m.x_axis.y),
            xz: 0.5 * (m.z_axis.x + m.x_axis.z),
            yz: 0.5 * (m.z_axis.y + m.y_axis.z),
        }
    }

    pub fn mat(&self) -> DMat3 {
        DMat3::from_cols(
            DVec3::new(self.xx, self.xy, self.xz),
            DVec3::new(self.xy, self.yy, self.yz),
            DVec3::new(self.xz, self.yz, self.zz),
        )
    }

    /// A B for B commuting with A (so that A B is symmetric).
    #[inline(always)]
    pub fn mul_commuting(&self, b: &Sym3) -> Sym3 {
        let a = self;
        Sym3 {
            xx: a.xx * b.xx + a.xy * b.xy + a.xz * b.xz,
            yy: a.xy * b.xy + a.yy * b.yy + a.yz * b.yz,
            zz: a.xz * b.xz + a.yz * b.yz + a.zz * b.zz,
            xy: a.xx * b.xy + a.xy * b.yy + a.xz * b.yz,
            xz: a.xx * b.xz + a.xy * b.yz + a.xz * b.zz,
            yz: a.xy * b.xz + a.yy * b.yz + a.yz * b.zz,
        }
    }

    #[inline(always)]
    pub fn add_diagonal(&self, d: f64) -> Sym3 {
        Sym3 { xx: self.xx + d, yy: self.yy + d, zz: self.zz + d, ..*self }
    }

    #[inline(always)]
    pub fn scale(&self, s: f64) -> Sym3 {
        Sym3 { xx: self.xx * s, yy: self.yy * s, zz: self.zz * s, xy: self.xy * s, xz: self.xz * s, yz: self.yz * s }
    }

    pub fn trace(&self) -> f64 {
        self.xx + self.yy + self.zz
    }

    /// The deviator, A - tr(A)/3 I.
    pub fn deviator(&self) -> Sym3 {
        self.add_diagonal(-self.trace() / 3.0)
    }

    /// The squared Frobenius norm.
    pub fn norm_squared(&self) -> f64 {
        self.xx * self.xx
            + self.yy * self.yy
            + self.zz * self.zz
            + 2.0 * (self.xy * self.xy + self.xz * self.xz + self.yz * self.yz)
    }

    /// The adjugate and the determinant: A^-1 = adj / det.
    fn adjugate_and_determinant(&self) -> (Sym3, f64) {
        let a = self;
        let adjugate = Sym3 {
            xx: a.yy * a.zz - a.yz * a.yz,
            yy: a.xx * a.zz - a.xz * a.xz,
            zz: a.xx * a.yy - a.xy * a.xy,
            xy: a.xz * a.yz - a.xy * a.zz,
            xz: a.xy * a.yz - a.xz * a.yy,
            yz: a.xy * a.xz - a.xx * a.yz,
        };
        let determinant = a.xx * adjugate.xx + a.xy * adjugate.xy + a.xz * adjugate.xz;
        (adjugate, determinant)
    }
}

/// The largest |Z| (Frobenius) the logarithm's series takes: eight terms at most reach
/// round-off there. Z = 0.1 is a deviatoric log strain of about 0.2, twenty times the yield
/// strain of a strong steel.
const LOG_SERIES_REACH_SQUARED: f64 = 0.01;

/// Where a series is cut: the first neglected term, relative to the first, under 2^-56.
const SERIES_TOLERANCE: f64 = 1.4e-17;

/// log(A) of a symmetric positive definite A near a multiple of the identity, or None when A is
/// too far from one (or not positive definite) for the series.
///
/// A = c B with c = tr(A)/3, so log A = ln(c) I + log B with B = I + E, E traceless; then
/// log B = 2 atanh(Z) = 2 (Z + Z^3/3 + Z^5/5 + ...) with Z = E (2I + E)^-1 (Z and E commute,
/// so Z is symmetric), which converges as |Z|^2, |Z| being about |E|/2: four terms at a
/// deviatoric strain of 1 %, eight at the reach. The terms are summed by Horner's rule in
/// W = Z^2.
pub fn log_near_isotropic(a: &Sym3) -> Option<Sym3> {
    let c = a.trace() / 3.0;
    if !(c > 0.0) || !c.is_finite() {
        return None;
    }
    let e = a.add_diagonal(-c).scale(1.0 / c);
    let (adjugate, determinant) = e.add_diagonal(2.0).adjugate_and_determinant();
    let z = e.mul_commuting(&adjugate).scale(1.0 / determinant);
    let zeta_squared = z.norm_squared();
    // Also refuses NaN, and a B that is not positive definite (|Z| >= 1 there).
    if !(zeta_squared <= LOG_SERIES_REACH_SQUARED) {
        return None;
    }
    // n terms: the first left out, zeta^(2n) / (2n + 1), under the tolerance.
    let mut terms = 1;
    let mut left_out = zeta_squared;
    while left_out > SERIES_TOLERANCE * (2 * terms + 1) as f64 {
        left_out *= zeta_squared;
        terms += 1;
    }
    let w = z.mul_commuting(&z);
    let mut sum = Sym3::diagonal(1.0 / (2 * terms - 1) as f64);
    for k in (0..terms - 1).rev() {
        sum = sum.mul_commuting(&w).add_diagonal(1.0 / (2 * k + 1) as f64);
    }
    Some(z.mul_commuting(&sum).scale(2.0).add_diagonal(c.ln()))
}

/// exp(X) of a symmetric X: exp(tr(X)/3) exp(dev X), the deviator's exponential by its Taylor
/// series in Horner's form, I + D (I + D/2 (I + D/3 (...))). Always converges; meant for the
/// deviators `log_near_isotropic` gives (|D| up to about 0.2: twelve terms), at which the
/// round-off of the terms stays at that of D.
pub fn exp_near_isotropic(x: &Sym3) -> Sym3 {
    let mean = x.trace() / 3.0;
    let d = x.add_diagonal(-mean);
    let delta = d.norm_squared().sqrt();
    // n terms after I: the first left out, delta^(n+1) / (n+1)!, under the tolerance.
    let mut terms = 1;
    let mut left_out = delta * delta / 2.0;
    while left_out > SERIES_TOLERANCE && terms < 40 {
        terms += 1;
        left_out *= delta / (terms + 1) as f64;
    }
    let mut sum = Sym3::diagonal(1.0);
    for k in (1..=terms).rev() {
        sum = d.mul_commuting(&sum).scale(1.0 / k as f64).add_diagonal(1.0);
    }
    sum.scale(mean.exp())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{from_eigen, sym_eigen_jacobi};

    /// log and exp through the eigenvalues: the reference.
    fn by_eigen(a: &DMat3, f: fn(f64) -> f64) -> DMat3 {
        let (l, q) = sym_eigen_jacobi(a);
        from_eigen(DVec3::new(f(l.x), f(l.y), f(l.z)), &q)
    }

    fn max_abs(m: &DMat3) -> f64 {
        m.to_cols_array().iter().map(|x| x.abs()).fold(0.0, f64::max)
    }

    /// xorshift, so the cases are the same every run.
    fn uniform(seed: &mut u64) -> f64 {
        *seed ^= *seed << 13;
        *seed ^= *seed >> 7;
        *seed ^= *seed << 17;
        (*seed >> 11) as f64 / (1u64 << 53) as f64
    }

    /// J^(2/3) R exp(2 e) R^T with deviatoric principal strains e of about `amplitude`: the
    /// elastic b_e of a Hencky point.
    fn elastic_metric(seed: &mut u64, amplitude: f64) -> DMat3 {
        let axis = DVec3::new(uniform(seed) - 0.5, uniform(seed) - 0.5, uniform(seed) - 0.5).normalize();
        let r = DMat3::from_axis_angle(axis, 6.0 * uniform(seed));
        let e = DVec3::new(uniform(seed) - 0.5, uniform(seed) - 0.5, uniform(seed) - 0.5) * (2.0 * amplitude);
        let e = e - DVec3::splat(e.element_sum() / 3.0);
        let j: f64 = 0.7 + 0.5 * uniform(seed);
        let stretches = DVec3::new((2.0 * e.x).exp(), (2.0 * e.y).exp(), (2.0 * e.z).exp()) * j.powf(2.0 / 3.0);
        Sym3::of(&(r * DMat3::from_diagonal(stretches) * r.transpose())).mat()
    }

    #[test]
    fn the_series_log_agrees_with_the_eigenvalues_logs_to_round_off() {
        let mut seed = 88172645463325252u64;
        for amplitude in [0.0, 1e-6, 1e-3, 1e-2, 3e-2, 6e-2] {
            for _ in 0..2000 {
                let a = elastic_metric(&mut seed, amplitude);
                let log = log_near_isotropic(&Sym3::of(&a)).expect("within the series' reach").mat();
                let reference = by_eigen(&a, f64::ln);
                // Round-off of the logarithm of eigenvalues near 1 is that of the eigenvalues: ~1e-16
                // of |a| over values of order 1.
                let err = max_abs(&(log - reference));
                assert!(err < 2e-14, "amplitude {amplitude}: {a} -> {log} vs {reference}: {err:e}");
            }
        }
    }

    #[test]
    fn the_series_exp_inverts_the_series_log_and_agrees_with_the_eigenvalues() {
        let mut seed = 1234567u64;
        for amplitude in [0.0, 1e-3, 1e-2, 6e-2] {
            for _ in 0..2000 {
                let a = elastic_metric(&mut seed, amplitude);
                let log = log_near_isotropic(&Sym3::of(&a)).unwrap();
                let back = exp_near_isotropic(&log).mat();
                let err = max_abs(&(back - a)) / max_abs(&a);
                assert!(err < 1e-14, "{a} -> {back}: {err:e}");
                let reference = by_eigen(&log.mat(), f64::exp);
                let err = max_abs(&(back - reference)) / max_abs(&a);
                assert!(err < 1e-14, "{back} vs {reference}: {err:e}");
            }
        }
    }

    #[test]
    fn the_series_is_exact_on_multiples_of_the_identity_and_commutes_with_rotation() {
        let log = log_near_isotropic(&Sym3::diagonal(2.5)).unwrap();
        assert_eq!(log, Sym3::diagonal(2.5f64.ln()));
        assert_eq!(exp_near_isotropic(&Sym3::diagonal(0.3)), Sym3::diagonal(0.3f64.exp()));
        let mut seed = 42u64;
        for _ in 0..500 {
            let a = elastic_metric(&mut seed, 0.02);
            let r = DMat3::from_axis_angle(DVec3::new(1.0, 2.0, -0.5).normalize(), 1.1);
            let rotated = log_near_isotropic(&Sym3::of(&(r * a * r.transpose()))).unwrap().mat();
            let expected = r * log_near_isotropic(&Sym3::of(&a)).unwrap().mat() * r.transpose();
            assert!(max_abs(&(rotated - expected)) < 1e-15, "{rotated} vs {expected}");
        }
    }

    #[test]
    fn matrices_beyond_the_reach_or_not_positive_definite_are_left_to_the_eigenvalues() {
        let mut seed = 7u64;
        // Deviatoric strains of 0.5: |Z| well past 0.1.
        assert!(log_near_isotropic(&Sym3::of(&elastic_metric(&mut seed, 0.5))).is_none());
        assert!(log_near_isotropic(&Sym3::of(&DMat3::from_diagonal(DVec3::new(1.0, 1.0, -0.1)))).is_none());
        assert!(log_near_isotropic(&Sym3::diagonal(-1.0)).is_none());
        assert!(log_near_isotropic(&Sym3 { xx: f64::NAN, ..Sym3::diagonal(1.0) }).is_none());
    }
}
