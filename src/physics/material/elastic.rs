//! Hyperelastic laws: St. Venant-Kirchhoff (the "LinearElastic" of scene files: linear in the
//! Green-Lagrange strain, hence exactly objective) and compressible Neo-Hookean.

use super::{Constitutive, MaterialError, MaterialModel, StressInput};
use crate::math::{ddot, deviator, trace};
use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};

/// Lame constants from Young's modulus and Poisson's ratio.
fn lame(e: f64, nu: f64) -> (f64, f64) {
    let mu = e / (2.0 * (1.0 + nu));
    let lambda = e * nu / ((1.0 + nu) * (1.0 - 2.0 * nu));
    (lambda, mu)
}

pub(super) fn check_elastic(density: f64, e: f64, nu: f64) -> Result<(), MaterialError> {
    if !(density > 0.0 && density.is_finite()) {
        return Err(MaterialError::field("density", format!("must be a positive density in kg/m^3, got {density}")));
    }
    if !(e > 0.0 && e.is_finite()) {
        return Err(MaterialError::field("youngs_modulus", format!("must be positive (Pa), got {e}")));
    }
    if !(nu > -1.0 && nu < 0.5) {
        return Err(MaterialError::field("poisson_ratio", format!("must lie in (-1, 0.5), got {nu}")));
    }
    Ok(())
}

/// St. Venant-Kirchhoff: S = lambda tr(E) I + 2 mu E, E = (F^T F - I)/2, P = F S.
/// Reduces to linear elasticity for small strains and gives zero stress in any rigid rotation.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(rename = "LinearElastic", deny_unknown_fields)]
pub struct StVenantKirchhoff {
    /// kg/m^3
    pub density: f64,
    /// Pa
    pub youngs_modulus: f64,
    pub poisson_ratio: f64,
}

impl StVenantKirchhoff {
    fn green_strain(f: &DMat3) -> DMat3 {
        (f.transpose() * *f - DMat3::IDENTITY) * 0.5
    }
}

impl Constitutive for StVenantKirchhoff {
    type State = ();

    fn stress(&self, input: &StressInput, _: &mut ()) -> DMat3 {
        let (lambda, mu) = lame(self.youngs_modulus, self.poisson_ratio);
        let e = Self::green_strain(&input.f);
        let s = DMat3::from_diagonal(DVec3::splat(lambda * trace(&e))) + e * (2.0 * mu);
        input.f * s
    }

    fn wave_speed(&self, _f: &DMat3, _: &()) -> f64 {
        let (lambda, mu) = lame(self.youngs_modulus, self.poisson_ratio);
        ((lambda + 2.0 * mu) / self.density).sqrt()
    }

    fn density(&self) -> f64 {
        self.density
    }

    fn strain_energy_density(&self, f: &DMat3, _: &()) -> Option<f64> {
        let (lambda, mu) = lame(self.youngs_modulus, self.poisson_ratio);
        let e = Self::green_strain(f);
        Some(0.5 * lambda * trace(&e).powi(2) + mu * ddot(&e, &e))
    }
}

impl MaterialModel for StVenantKirchhoff {
    const NAME: &'static str = "LinearElastic";

    fn validate(&self) -> Result<(), MaterialError> {
        check_elastic(self.density, self.youngs_modulus, self.poisson_ratio)
    }
}

/// Compressible Neo-Hookean: W = mu/2 (J^-2/3 tr C - 3) + kappa/2 (ln J)^2, chosen over
/// kappa/2 (J-1)^2 because its energy grows without bound as J -> 0, which resists the
/// element- or particle-inversion that impact compression drives towards.
/// Kirchhoff stress tau = mu dev(J^-2/3 b) + kappa ln J I, P = tau F^-T.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NeoHookean {
    pub density: f64,
    pub youngs_modulus: f64,
    pub poisson_ratio: f64,
}

impl NeoHookean {
    fn moduli(&self) -> (f64, f64) {
        let mu = self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio));
        let kappa = self.youngs_modulus / (3.0 * (1.0 - 2.0 * self.poisson_ratio));
        (mu, kappa)
    }
}

impl Constitutive for NeoHookean {
    type State = ();

    fn stress(&self, input: &StressInput, _: &mut ()) -> DMat3 {
        let (mu, kappa) = self.moduli();
        let f = input.f;
        let j = f.determinant();
        let b_bar = (f * f.transpose()) * j.powf(-2.0 / 3.0);
        let tau = deviator(&b_bar) * mu + DMat3::from_diagonal(DVec3::splat(kappa * j.ln()));
        tau * f.inverse().transpose()
    }

    fn wave_speed(&self, f: &DMat3, _: &()) -> f64 {
        let (mu, kappa) = self.moduli();
        // Tangent bulk modulus of the Cauchy pressure kappa ln J / J grows in compression.
        let j = f.determinant();
        let k_tangent = if j > 0.0 { kappa * (1.0 - j.ln()) / j } else { kappa };
        ((k_tangent.max(kappa) + 4.0 * mu / 3.0) / self.density).sqrt()
    }

    fn density(&self) -> f64 {
        self.density
    }

    fn strain_energy_density(&self, f: &DMat3, _: &()) -> Option<f64> {
        let (mu, kappa) = self.moduli();
        let j = f.determinant();
        let i1_bar = j.powf(-2.0 / 3.0) * trace(&(f.transpose() * *f));
        Some(0.5 * mu * (i1_bar - 3.0) + 0.5 * kappa * j.ln().powi(2))
    }
}

impl MaterialModel for NeoHookean {
    const NAME: &'static str = "NeoHookean";

    fn validate(&self) -> Result<(), MaterialError> {
        check_elastic(self.density, self.youngs_modulus, self.poisson_ratio)
    }
}
