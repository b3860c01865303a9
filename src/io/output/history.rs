//! The CSV time history: time, dt, step, energies and probes, one row per history interval.
//!
//! The energy parts are columns `energy_<part>`, in name order. A part can first report
//! during the run (the first eroded element, a contact installed by the first conversion, a
//! body with viscosity arriving): the file is then rewritten with the new column, 0 in the rows
//! before (the part held no energy then), so every row has the header's columns.

use super::{OutputErrors, ProbeValues};
use crate::energy::EnergyLedger;
use crate::integrate::Clock;
use bevy_ecs::prelude::*;

super::csv::partial_csv_resource!(
    /// Appends rows to `history.csv.partial`; `finish` renames it to `history.csv`.
    HistoryWriter,
    "history.csv"
);

/// The energy parts the history's header has columns for (none before its first row), and
/// its rows so far.
#[derive(Resource, Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct HistoryColumns {
    pub parts: Option<Vec<String>>,
    pub rows: u64,
}

/// The columns before the energy parts.
const LEADING: [&str; 7] = ["time", "dt", "step", "kinetic", "internal", "external_work", "balance_error"];

fn header(parts: &[String], probes: &[String]) -> String {
    let mut h = LEADING.join(",");
    for name in parts {
        h.push_str(",energy_");
        h.push_str(name);
    }
    for name in probes {
        h.push(',');
        h.push_str(name);
    }
    h
}

/// The history text `text` (header `from` parts) with the energy columns of `to` instead:
/// a column `to` adds holds 0, one it drops goes; the first `rows` rows are kept (all: None).
fn recolumn(text: &str, from: &[String], to: &[String], rows: Option<usize>) -> String {
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let probes: Vec<String> = head.iter().skip(LEADING.len() + from.len()).map(|s| s.to_string()).collect();
    let mut out = header(to, &probes);
    out.push('\n');
    for line in lines.take(rows.unwrap_or(usize::MAX)) {
        // Our rows have the header's fields; a shorter (damaged) one is kept as far as it goes.
        let fields: Vec<&str> = line.split(',').collect();
        let split = (LEADING.len() + from.len()).min(fields.len());
        let value = |part: &String| {
            from.iter().position(|p| p == part).and_then(|k| fields.get(LEADING.len() + k).copied()).unwrap_or("0e0")
        };
        let mut row: Vec<&str> = fields[..LEADING.len().min(fields.len())].to_vec();
        row.extend(to.iter().map(value));
        row.extend(&fields[split..]);
        out.push_str(&row.join(","));
        out.push('\n');
    }
    out
}

pub fn write_history_row(
    clock: Res<Clock>,
    ledger: Res<EnergyLedger>,
    probes: Option<Res<ProbeValues>>,
    mut columns: ResMut<HistoryColumns>,
    mut writer: ResMut<HistoryWriter>,
    mut errors: ResMut<OutputErrors>,
) {
    let probes = probes.as_deref().map(|p| p.0.as_slice()).unwrap_or(&[]);
    let parts = ledger.parts();
    let reported: Vec<String> = parts.keys().map(|k| k.to_string()).collect();
    let mut failed = None;
    match &columns.parts {
        None => columns.parts = Some(reported),
        Some(known) if reported.iter().any(|p| !known.contains(p)) => {
            let mut grown = known.clone();
            grown.extend(reported.into_iter().filter(|p| !known.contains(p)));
            grown.sort();
            if columns.rows > 0 {
                failed = writer.rewrite(|text| recolumn(text, known, &grown, None)).err();
            }
            columns.parts = Some(grown);
        }
        Some(_) => {}
    }
    let known = columns.parts.as_deref().unwrap_or(&[]);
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
    for part in known {
        row.push_str(&format!(",{:e}", parts.get(part.as_str()).copied().unwrap_or(0.0)));
    }
    for (_, value) in probes {
        row.push_str(&format!(",{value:e}"));
    }
    row.push('\n');
    let probe_names: Vec<String> = probes.iter().map(|(n, _)| n.clone()).collect();
    let result = failed.map_or_else(|| writer.append(|| header(known, &probe_names), &row), Err);
    match result {
        Ok(()) => columns.rows += 1,
        Err(e) => errors.0.push(format!("{}: {e}", writer.partial_path().display())),
    }
}

/// Saves the history's length, rows and columns in checkpoints; on load the file is cut back
/// to them. When parts were added to it after the checkpoint, its rows are taken back to the
/// checkpoint's columns, so the resumed run rewrites it as the first run did.
pub fn register_checkpoint(world: &mut World) {
    world.init_resource::<HistoryColumns>();
    crate::checkpoint::register::<(u64, HistoryColumns)>(
        world,
        "history",
        |w| (w.resource::<HistoryWriter>().written_bytes(), w.resource::<HistoryColumns>().clone()),
        |w, (bytes, saved)| {
            let result = resume_history(&mut w.resource_mut::<HistoryWriter>(), bytes, &saved);
            if let Err(e) = result {
                let message = format!("resuming {}: {e}", w.resource::<HistoryWriter>().partial_path().display());
                w.resource_mut::<super::OutputErrors>().0.push(message);
            }
            w.insert_resource(saved);
        },
    );
}

fn resume_history(writer: &mut HistoryWriter, bytes: u64, saved: &HistoryColumns) -> std::io::Result<()> {
    let Some(saved_parts) = &saved.parts else { return writer.resume_at(0) };
    let text = std::fs::read_to_string(writer.partial_path())?;
    let head = text.lines().next().unwrap_or("");
    let now: Vec<String> = head.split(',').filter_map(|c| c.strip_prefix("energy_")).map(str::to_string).collect();
    if &now == saved_parts {
        return writer.resume_at(bytes);
    }
    writer.resume_at(text.len() as u64)?;
    writer.rewrite(|text| recolumn(text, &now, saved_parts, Some(saved.rows as usize)))
}
