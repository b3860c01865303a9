//! Energy bookkeeping: kinetic, internal (work of internal forces), external work and the
//! balance error, as the trusted explicit codes report them. Later dissipation channels
//! (plastic, viscous, stabilisation, contact, broken bonds) are named entries in `other`.

use bevy_ecs::prelude::*;
use std::collections::BTreeMap;

#[derive(Resource, Default, Debug, Clone, serde::Serialize)]
pub struct EnergyLedger {
    pub kinetic: f64,
    /// Energy taken up by the material: minus the work of the internal forces.
    pub internal: f64,
    /// Work done on the bodies by prescribed motion and other external agents.
    pub external_work: f64,
    /// Further named channels (each counted as energy held or dissipated by the model).
    pub other: BTreeMap<String, f64>,
    /// Kinetic + internal at the start.
    pub initial_total: f64,
}

impl EnergyLedger {
    pub fn total(&self) -> f64 {
        self.kinetic + self.internal + self.other.values().sum::<f64>()
    }

    /// (E_now - W_ext - E_0) over the largest energy seen in the balance, so that a body that
    /// starts at rest and is driven is measured against the work put in.
    pub fn balance_error(&self) -> f64 {
        let residual = self.total() - self.external_work - self.initial_total;
        let scale =
            self.initial_total.abs().max(self.kinetic.abs()).max(self.internal.abs()).max(self.external_work.abs());
        if scale > 0.0 { residual.abs() / scale } else { 0.0 }
    }
}
