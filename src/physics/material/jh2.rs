//! The Johnson-Holmquist 2 ceramic (Johnson & Holmquist 1994, AIP Conf. Proc. 309:981; the
//! form of LS-DYNA *MAT_JOHNSON_HOLMQUIST_CERAMICS and OpenRadioss LAW79): a pressure- and
//! rate-dependent strength that falls from the intact to the fractured surface as damage
//! accumulates with plastic strain, a polynomial pressure with bulking, and a tensile
//! pressure limit.
//!
//! Normalised by the Hugoniot elastic limit: sigma* = sigma / sigma_HEL, P* = P / P_HEL,
//! T* = T / P_HEL, with sigma_HEL = 3/2 (HEL - P_HEL).
//! - intact  sigma_i* = A (P* + T*)^N (1 + C ln epsdot*), fractured sigma_f* = B P*^M
//!   (1 + C ln epsdot*) <= sigma_fmax*, current sigma* = sigma_i* - D (sigma_i* - sigma_f*);
//! - damage  D = sum d eps_p / eps_f, eps_f = D1 (P* + T*)^D2;
//! - pressure P = K1 mu + K2 mu^2 + K3 mu^3 + dP (mu = 1/J - 1 > 0), K1 mu in tension, never
//!   under -T (1 - D); bulking dP from the elastic energy the strength loss releases,
//!   dP' = -K1 mu + sqrt((K1 mu + dP)^2 + 2 beta K1 dU), dU = U(D) - U(D'), U = sigma^2 / 6G.
//!
//! Finite strain as in `j2`: Hencky elastic deviator and radial return (the flow stress
//! depends on the pressure, which depends on J alone, so the return stays one explicit step),
//! Kirchhoff stress tau = J sigma. The strain rate of the rate term is the plastic increment
//! over dt, its reference 1/s.

use super::j2::{LogStrain, pull_back};
use super::{Constitutive, MaterialError, MaterialModel, StressInput, check_density};
use glam::DMat3;
use serde::{Deserialize, Serialize};

fn default_beta() -> f64 {
    1.0
}

fn default_reference_rate() -> f64 {
    1.0
}

/// Parameters, in the names LS-DYNA and Radioss use.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JohnsonHolmquist2 {
    pub density: f64,
    pub shear_modulus: f64,
    /// Intact strength A, N; fractured strength B, M; rate coefficient C.
    pub a: f64,
    pub n: f64,
    pub b: f64,
    pub m: f64,
    pub c: f64,
    /// Largest normalised fractured strength sigma_fmax*; none: no cap.
    #[serde(default)]
    pub max_fractured_strength: Option<f64>,
    /// Hugoniot elastic limit and the pressure there (Pa).
    pub hel: f64,
    pub hel_pressure: f64,
    /// Tensile strength T (Pa): the most negative pressure is -T (1 - D).
    pub tensile_strength: f64,
    /// Damage constants D1, D2.
    pub d1: f64,
    pub d2: f64,
    /// Pressure polynomial K1 (the bulk modulus), K2, K3 (Pa).
    pub k1: f64,
    #[serde(default)]
    pub k2: f64,
    #[serde(default)]
    pub k3: f64,
    /// Fraction beta of the released elastic energy that goes into bulking pressure.
    #[serde(default = "default_beta")]
    pub beta: f64,
    #[serde(default = "default_reference_rate")]
    pub reference_strain_rate: f64,
}

/// History of a JH-2 point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Jh2State {
    pub cp_inv: DMat3,
    pub eps_p: f64,
    pub damage: f64,
    /// Bulking pressure dP (Pa).
    pub bulking: f64,
    /// The pressure and volume ratio of the last step, for the pressure work.
    pub pressure: f64,
    pub j: f64,
    /// Work of the pressure per reference volume, -int P dJ (J/m^3).
    pub pressure_work: f64,
    pub plastic_work: f64,
}

impl Default for Jh2State {
    fn default() -> Self {
        Self {
            cp_inv: DMat3::IDENTITY,
            eps_p: 0.0,
            damage: 0.0,
            bulking: 0.0,
            pressure: 0.0,
            j: 1.0,
            pressure_work: 0.0,
            plastic_work: 0.0,
        }
    }
}

impl JohnsonHolmquist2 {
    /// sigma_HEL = 3/2 (HEL - P_HEL).
    pub fn hel_strength(&self) -> f64 {
        1.5 * (self.hel - self.hel_pressure)
    }

    fn rate_factor(&self, rate: f64) -> f64 {
        let ratio = rate / self.reference_strain_rate;
        if ratio > 1.0 { 1.0 + self.c * ratio.ln() } else { 1.0 }
    }

    /// The strength sigma (Pa, von Mises) at pressure `p`, damage `d` and plastic rate `rate`.
    pub fn strength(&self, p: f64, d: f64, rate: f64) -> f64 {
        let ps = p / self.hel_pressure;
        let ts = self.tensile_strength / self.hel_pressure;
        let factor = self.rate_factor(rate);
        let intact = self.a * (ps + ts).max(0.0).powf(self.n) * factor;
        let mut fractured = self.b * ps.max(0.0).powf(self.m) * factor;
        if let Some(cap) = self.max_fractured_strength {
            fractured = fractured.min(cap);
        }
        (intact - d * (intact - fractured)).max(0.0) * self.hel_strength()
    }

    /// Plastic strain to fracture at pressure `p`, eps_f = D1 (P* + T*)^D2.
    pub fn fracture_strain(&self, p: f64) -> f64 {
        let sum = (p + self.tensile_strength) / self.hel_pressure;
        self.d1 * sum.max(0.0).powf(self.d2)
    }

    /// Pressure without bulking at volume ratio `j`.
    pub fn polynomial_pressure(&self, j: f64) -> f64 {
        let mu = 1.0 / j - 1.0;
        if mu > 0.0 { self.k1 * mu + self.k2 * mu * mu + self.k3 * mu * mu * mu } else { self.k1 * mu }
    }

    /// The pressure at `j` with bulking `bulking` and damage `d`: tension limited to -T (1 - D);
    /// bulking adds in compression, and in tension where the point is damaged.
    pub fn pressure(&self, j: f64, bulking: f64, d: f64) -> f64 {
        let p = self.polynomial_pressure(j) + if j < 1.0 || d > 0.0 { bulking } else { 0.0 };
        p.max(-self.tensile_strength * (1.0 - d))
    }
}

impl Constitutive for JohnsonHolmquist2 {
    type State = Jh2State;

    fn stress(&self, input: &StressInput, state: &mut Jh2State) -> DMat3 {
        let f = &input.f;
        let j = f.determinant();
        let g = self.shear_modulus;
        let p = self.pressure(j, state.bulking, state.damage);
        // Trial elastic deviator, from Fe.
        let trial = LogStrain::of(f, &state.cp_inv);
        let q_trial = 1.5f64.sqrt() * 2.0 * g * trial.deviator_norm();
        // The strength bounds the Cauchy von Mises stress, q / J. At the rate of a perfectly
        // plastic step; with C > 0 the rate factor is evaluated at the increment this strength
        // gives (one fixed-point pass).
        let mut strength = self.strength(p, state.damage, 0.0);
        let mut delta = 0.0;
        if q_trial > j * strength {
            delta = (q_trial - j * strength) / (3.0 * g);
            if self.c > 0.0 && input.dt > 0.0 {
                strength = self.strength(p, state.damage, delta / input.dt).min(q_trial / j);
                delta = (q_trial - j * strength) / (3.0 * g);
            }
        }
        let scale = if q_trial > 0.0 { 1.0 - 3.0 * g * delta / q_trial } else { 1.0 };
        if delta > 0.0 {
            state.cp_inv = pull_back(f, &trial.metric(scale));
            state.eps_p += delta;
            // Kirchhoff stress times the logarithmic plastic strain: work per reference volume.
            state.plastic_work += j * strength * delta;
            // Damage, and the bulking its loss of strength drives.
            let before = strength;
            let eps_f = self.fracture_strain(p);
            let d_next = if eps_f > 0.0 { (state.damage + delta / eps_f).min(1.0) } else { 1.0 };
            if d_next > state.damage {
                let after = self.strength(p, d_next, if input.dt > 0.0 { delta / input.dt } else { 0.0 });
                let released = (before * before - after * after).max(0.0) / (6.0 * g);
                let mu = (1.0 / j - 1.0).max(0.0);
                let k1mu = self.k1 * mu;
                state.bulking = -k1mu + ((k1mu + state.bulking).powi(2) + 2.0 * self.beta * self.k1 * released).sqrt();
                state.damage = d_next;
            }
        }
        let p_next = if delta > 0.0 { self.pressure(j, state.bulking, state.damage) } else { p };
        if input.dt > 0.0 || j != state.j {
            state.pressure_work += -0.5 * (state.pressure + p_next) * (j - state.j);
            state.pressure = p_next;
            state.j = j;
        }
        let tau = trial.kirchhoff_with_mean(g, scale, -j * p_next);
        tau * f.inverse().transpose()
    }

    fn wave_speed(&self, f: &DMat3, _state: &Jh2State) -> f64 {
        // The tangent of the pressure polynomial in compression, K1 at and under mu = 0.
        let mu = (1.0 / f.determinant() - 1.0).max(0.0);
        let bulk = self.k1 + 2.0 * self.k2 * mu + 3.0 * self.k3 * mu * mu;
        ((bulk.max(self.k1) + 4.0 * self.shear_modulus / 3.0) / self.density).sqrt()
    }

    fn density(&self) -> f64 {
        self.density
    }

    /// Hencky deviatoric energy plus the pressure's work.
    fn strain_energy_density(&self, f: &DMat3, state: &Jh2State) -> Option<f64> {
        let dev = LogStrain::of(f, &state.cp_inv).deviator_norm();
        Some(self.shear_modulus * dev * dev + state.pressure_work)
    }

    fn dissipated_energy_density(&self, state: &Jh2State) -> f64 {
        state.plastic_work
    }

    fn dissipates(&self) -> bool {
        true
    }

    fn field_names(&self) -> &'static [&'static str] {
        &["jh2_damage", "equivalent_plastic_strain"]
    }

    fn field(&self, state: &Jh2State, index: usize) -> f64 {
        if index == 0 { state.damage } else { state.eps_p }
    }

    fn published(&self) -> &'static [&'static str] {
        &[super::quantity::FAILURE_STATE, super::quantity::EQUIVALENT_PLASTIC_STRAIN]
    }

    fn quantity(&self, state: &Jh2State, index: usize) -> f64 {
        self.field(state, index)
    }
}

impl MaterialModel for JohnsonHolmquist2 {
    const NAME: &'static str = "JohnsonHolmquist2";

    fn validate(&self) -> Result<(), MaterialError> {
        check_density(self.density)?;
        let positive = super::check_positive;
        let non_negative = |field: &str, value: f64| {
            if value >= 0.0 && value.is_finite() {
                Ok(())
            } else {
                Err(MaterialError::field(field, format!("must be zero or positive, got {value}")))
            }
        };
        positive("shear_modulus", self.shear_modulus)?;
        positive("a", self.a)?;
        positive("n", self.n)?;
        non_negative("b", self.b)?;
        positive("m", self.m)?;
        non_negative("c", self.c)?;
        if let Some(cap) = self.max_fractured_strength {
            positive("max_fractured_strength", cap)?;
        }
        positive("hel_pressure", self.hel_pressure)?;
        if !(self.hel > self.hel_pressure && self.hel.is_finite()) {
            return Err(MaterialError::field(
                "hel",
                format!("must exceed hel_pressure ({}), got {}", self.hel_pressure, self.hel),
            ));
        }
        non_negative("tensile_strength", self.tensile_strength)?;
        positive("d1", self.d1)?;
        non_negative("d2", self.d2)?;
        positive("k1", self.k1)?;
        if !(self.k2.is_finite() && self.k3.is_finite()) {
            return Err(MaterialError::field("k2", "k2 and k3 must be finite".to_string()));
        }
        if !(0.0..=1.0).contains(&self.beta) {
            return Err(MaterialError::field("beta", format!("must lie in [0, 1], got {}", self.beta)));
        }
        positive("reference_strain_rate", self.reference_strain_rate)
    }
}
