//! `perimpact plot`: the history of a run (its `history.csv`, or the `.partial` one of a run
//! still going or stopped) drawn against time, to SVG and PNG.

use crate::plot::{Plot, PngRenderer, Series, write_svg_and_png};
use std::path::{Path, PathBuf};

/// What `plot` draws when no column is named: the energy balance's terms and every part of
/// the internal energy the run wrote.
fn is_energy(column: &str) -> bool {
    matches!(column, "kinetic" | "internal" | "external_work") || column.starts_with("energy_")
}

/// The history columns of run folder `dir` named in `columns` (all energies when empty) against
/// time, written as `<out>.svg` and `<out>.png` (default `<dir>/history_<columns>`); returns
/// the files. An unknown column is an error that lists the ones the history has.
pub fn plot_history(dir: &Path, columns: &[String], out: Option<&Path>) -> Result<Vec<PathBuf>, String> {
    let finished = dir.join("history.csv");
    let (path, running) = if finished.exists() { (finished, false) } else { (dir.join("history.csv.partial"), true) };
    let mut reader =
        csv::Reader::from_path(&path).map_err(|e| format!("{}: cannot read the history: {e}", dir.display()))?;
    let header: Vec<String> =
        reader.headers().map_err(|e| format!("{}: {e}", path.display()))?.iter().map(str::to_string).collect();
    let time =
        header.iter().position(|c| c == "time").ok_or_else(|| format!("{}: no 'time' column", path.display()))?;
    let wanted: Vec<usize> = if columns.is_empty() {
        header.iter().enumerate().filter(|(_, c)| is_energy(c)).map(|(k, _)| k).collect()
    } else {
        columns
            .iter()
            .map(|c| {
                header.iter().position(|h| h == c).ok_or_else(|| {
                    format!("{}: no column '{c}'; the history has: {}", path.display(), header[1..].join(", "))
                })
            })
            .collect::<Result<_, _>>()?
    };
    let mut series: Vec<Series> =
        wanted.iter().map(|&k| Series { name: header[k].clone(), points: Vec::new(), line: true }).collect();
    for (line, record) in reader.records().enumerate() {
        let record = record.map_err(|e| format!("{}: row {}: {e}", path.display(), line + 2))?;
        let number = |k: usize| record.get(k).and_then(|v| v.parse::<f64>().ok()).unwrap_or(f64::NAN);
        let t = number(time);
        for (s, &k) in series.iter_mut().zip(&wanted) {
            s.points.push((t, number(k)));
        }
    }
    let names: Vec<String> = series.iter().map(|s| s.name.clone()).collect();
    let all_energies = columns.is_empty();
    let run = dir.file_name().map_or_else(|| dir.display().to_string(), |n| n.to_string_lossy().into_owned());
    let plot = Plot {
        title: format!(
            "{run}: {}{}",
            if all_energies { "energies" } else { "history" },
            if running { " (not finished)" } else { "" }
        ),
        x_label: "time (s)".into(),
        y_label: if all_energies || names.iter().all(|n| is_energy(n)) {
            "energy (J)".into()
        } else {
            names.join(", ")
        },
        log_x: false,
        log_y: false,
        series,
    };
    let (out_dir, stem) = match out {
        Some(file) => (
            file.parent().filter(|p| !p.as_os_str().is_empty()).map_or_else(|| PathBuf::from("."), Path::to_path_buf),
            file.file_stem().map(|s| s.to_string_lossy().into_owned()).ok_or("--out needs a file name")?,
        ),
        None => (
            dir.to_path_buf(),
            if all_energies { "history_energies".into() } else { format!("history_{}", names.join("_")) },
        ),
    };
    write_svg_and_png(&plot, &out_dir, &stem, &PngRenderer::new())
}
