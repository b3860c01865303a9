//! The CSV time history: time, dt, step, energies and probes, one row per history interval.

use super::{OutputErrors, ProbeValues};
use crate::energy::EnergyLedger;
use crate::integrate::Clock;
use bevy_ecs::prelude::*;
use std::io::Write;
use std::path::PathBuf;

/// Appends rows to `history.csv.partial`; `finish` renames it to `history.csv`.
#[derive(Resource)]
pub struct HistoryWriter {
    pub dir: PathBuf,
    file: Option<std::io::BufWriter<std::fs::File>>,
}

impl HistoryWriter {
    pub fn new(dir: PathBuf) -> Self {
        Self { dir, file: None }
    }

    pub fn partial_path(&self) -> PathBuf {
        self.dir.join("history.csv.partial")
    }

    pub fn final_path(&self) -> PathBuf {
        self.dir.join("history.csv")
    }

    fn row(&mut self, header: impl FnOnce() -> String, row: String) -> std::io::Result<()> {
        if self.file.is_none() {
            let mut file = std::io::BufWriter::new(std::fs::File::create(self.partial_path())?);
            writeln!(file, "{}", header())?;
            self.file = Some(file);
        }
        let file = self.file.as_mut().expect("opened above");
        writeln!(file, "{row}")?;
        // Rows reach the disk as they are made, so a killed run keeps its history so far.
        file.flush()
    }

    /// Bytes of history written so far (all of it is flushed after every row).
    pub fn written_bytes(&self) -> u64 {
        std::fs::metadata(self.partial_path()).map_or(0, |m| m.len())
    }

    /// Continues a resumed run: the partial file is cut back to what the checkpoint had
    /// written and appended to from there.
    pub fn resume_at(&mut self, bytes: u64) -> std::io::Result<()> {
        self.file = None;
        let file = std::fs::OpenOptions::new().write(true).open(self.partial_path())?;
        file.set_len(bytes)?;
        drop(file);
        let file = std::fs::OpenOptions::new().append(true).open(self.partial_path())?;
        self.file = Some(std::io::BufWriter::new(file));
        Ok(())
    }

    /// Closes the partial file and gives it its final name.
    pub fn finish(&mut self) -> std::io::Result<()> {
        if let Some(mut file) = self.file.take() {
            file.flush()?;
            drop(file);
            std::fs::rename(self.partial_path(), self.final_path())?;
        }
        Ok(())
    }
}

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
    if let Err(e) = writer.row(header, row) {
        errors.0.push(format!("{}: {e}", writer.partial_path().display()));
    }
}
