//! Energy bookkeeping: kinetic, internal (minus the work of the internal forces, as LS-DYNA's
//! internal energy is the integrated stress power), external work and the balance error.
//!
//! The internal energy is also broken down, from the constitutive side, into named parts
//! (stored elastic energy, plastic work, viscous and stabilisation dissipation...), each
//! computed independently by the plugin that owns it. Their sum against `internal` is a
//! second check (`breakdown_error`): a stress update that is not work-conjugate to its
//! forces, or energy lost unbooked, shows there even when the force-side balance closes.

use bevy_ecs::prelude::*;
use std::collections::BTreeMap;

#[derive(Resource, Default, Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct EnergyLedger {
    pub kinetic: f64,
    /// Energy taken up by the material: minus the work of the internal forces.
    pub internal: f64,
    /// Work done on the bodies by supports, walls and other external agents.
    pub external_work: f64,
    /// Kinetic + internal at the start.
    pub initial_total: f64,
    /// Parts of the internal energy, keyed by (part, source), set by their owners at output
    /// cadence: several materials may each contribute "elastic".
    #[serde(skip)]
    pub contributions: BTreeMap<(&'static str, String), f64>,
    /// Some contributor (a material without a stored energy) cannot report its part.
    pub breakdown_incomplete: bool,
    /// Energy external agents bring that the ledger does not hold (a free projectile's
    /// kinetic energy): a floor on the balance's scale, so a target at rest is not judged
    /// against round-off before the projectile arrives.
    #[serde(default)]
    pub external_energy_scale: f64,
    /// Kinetic energy the rows added during the run brought in, minus what the rows retired
    /// took out (`topology`): energy that entered or left the world without work.
    #[serde(default)]
    pub with_rows: f64,
    /// Kinetic energy that converting elements into particles changed: the particles'
    /// velocities carry the element's momentum and angular momentum exactly, and its kinetic
    /// energy to what four points can (`fe::conversion`); the difference is booked here.
    #[serde(default)]
    pub converted: f64,
}

impl EnergyLedger {
    pub fn total(&self) -> f64 {
        self.kinetic + self.internal
    }

    fn scale(&self) -> f64 {
        self.initial_total
            .abs()
            .max(self.kinetic.abs())
            .max(self.internal.abs())
            .max(self.external_work.abs())
            .max(self.external_energy_scale)
            .max(self.with_rows.abs())
            .max(self.converted.abs())
    }

    /// |E_now - W_ext - E_0| over the largest energy in the balance, so that a body that
    /// starts at rest and is driven is measured against the work put in.
    pub fn balance_error(&self) -> f64 {
        let residual = self.total() - self.external_work - self.with_rows - self.converted - self.initial_total;
        let scale = self.scale();
        if scale > 0.0 { residual.abs() / scale } else { 0.0 }
    }

    /// Energy the internal forces have given out beyond what they took in, over the balance
    /// scale. Bodies start unstressed and their materials are passive, so their internal
    /// energy (stored plus dissipated) cannot fall below zero: a negative one is energy the
    /// discretisation made. The balance cannot see it, as kinetic and internal energy both come
    /// from the force work (a spring that appears compressed, a stress that jumps without
    /// motion, and give it back as motion).
    pub fn created_fraction(&self) -> f64 {
        let scale = self.scale();
        if scale > 0.0 { (-self.internal).max(0.0) / scale } else { 0.0 }
    }

    /// Sum of the contributions to each part of the internal energy.
    pub fn parts(&self) -> BTreeMap<&'static str, f64> {
        let mut parts = BTreeMap::new();
        for ((part, _), value) in &self.contributions {
            *parts.entry(*part).or_insert(0.0) += value;
        }
        parts
    }

    pub fn set_contribution(&mut self, part: &'static str, source: &str, value: f64) {
        self.contributions.insert((part, source.to_string()), value);
    }

    /// |internal - sum of parts| over the balance scale; None until parts are reported.
    pub fn breakdown_error(&self) -> Option<f64> {
        if self.contributions.is_empty() || self.breakdown_incomplete {
            return None;
        }
        let sum: f64 = self.contributions.values().sum();
        let scale = self.scale();
        Some(if scale > 0.0 { (self.internal - sum).abs() / scale } else { 0.0 })
    }
}
