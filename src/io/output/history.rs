//! The CSV time history: time, dt, step, energies and probes, one row per history interval.

use super::{OutputErrors, ProbeValues};
use crate::energy::EnergyLedger;
use crate::integrate::Clock;
use bevy_ecs::prelude::*;

super::csv::partial_csv_resource!(
    /// Appends rows to `history.csv.partial`; `finish` renames it to `history.csv`.
    HistoryWriter,
    "history.csv"
);

pub fn write_history_row(
    clock: Res<Clock>,
    ledger: Res<EnergyLedger>,
    probes: Option<Res<ProbeValues>>,
    mut writer: ResMut<HistoryWriter>,
    mut errors: ResMut<OutputErrors>,
) {
    let probes = probes.as_deref().map(|p| p.0.as_slice()).unwrap_or(&[]);
    // Parts are known from the first row on (each owner reports at every output), so the
    // columns stay fixed.
    let parts = ledger.parts();
    let header = || {
        let mut h = String::from("time,dt,step,kinetic,internal,external_work,balance_error");
        for name in parts.keys() {
            h.push_str(",energy_");
            h.push_str(name);
        }
        for (name, _) in probes {
            h.push(',');
            h.push_str(name);
        }
        h
    };
    let mut row = format!(
        "{:e},{:e},{},{:e},{:e},{:e},{:e}",
        clock.time,
        clock.dt,
        clock.step,
        ledger.kinetic,
        ledger.internal,
        ledger.external_work,
        ledger.balance_error()
    );
    for value in parts.values() {
        row.push_str(&format!(",{value:e}"));
    }
    for (_, value) in probes {
        row.push_str(&format!(",{value:e}"));
    }
    row.push('\n');
    if let Err(e) = writer.append(header, &row) {
        errors.0.push(format!("{}: {e}", writer.partial_path().display()));
    }
}
