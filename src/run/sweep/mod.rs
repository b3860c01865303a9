//! `perimpact sweep`: one scene over a grid of `--vary path=v1,v2,...` values (several make a
//! product), each run in its own folder, then a CSV of every run and plots (SVG and PNG) of what the
//! accuracy costs: error against wall time, error against spacing with the fitted
//! convergence rate, and every probe against every varied parameter.
//!
//! Runs are independent; a run whose folder already holds a summary.json for the same inputs
//! is not repeated, so a killed sweep resumes where it stopped.

/// The plots, kept under their old path.
pub use crate::plot;

use crate::material::MaterialRegistry;
use crate::output::{Summary, write_atomically};
use crate::plot::{Plot, PngRenderer, Series, log_slope};
use crate::runner::run_scene;
use crate::scene::{Scene, load_scene};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One varied field and its values (as `--set` values).
#[derive(Debug, Clone, PartialEq)]
pub struct Vary {
    pub path: String,
    pub values: Vec<String>,
}

pub fn parse_vary(text: &str) -> Result<Vary, String> {
    let (path, values) = text.split_once('=').ok_or_else(|| format!("--vary {text}: expected path=v1,v2,..."))?;
    // Commas inside parentheses, brackets and quotes do not split: `(0,0,1),(0,1,0)` is two values.
    let values: Vec<String> = crate::scene::split_top_level(values)
        .ok_or_else(|| format!("--vary {text}: unbalanced brackets or quotes"))?
        .into_iter()
        .map(str::to_string)
        .collect();
    if path.trim().is_empty() || values.is_empty() || values.iter().any(String::is_empty) {
        return Err(format!("--vary {text}: expected path=v1,v2,... with no empty value"));
    }
    Ok(Vary { path: path.trim().to_string(), values })
}

pub fn parse_reference(text: &str) -> Result<(String, f64), String> {
    let (probe, value) = text.split_once('=').ok_or_else(|| format!("--reference {text}: expected probe=value"))?;
    let value: f64 = value.trim().parse().map_err(|_| format!("--reference {text}: '{value}' is not a number"))?;
    Ok((probe.trim().to_string(), value))
}

pub struct SweepOptions {
    pub scene: PathBuf,
    pub sets: Vec<String>,
    pub varies: Vec<Vary>,
    pub references: Vec<(String, f64)>,
    pub out: PathBuf,
    pub threads: usize,
}

/// One run of the grid: its varied values (path, value) in `--vary` order.
#[derive(Debug, Clone)]
pub struct SweepRun {
    pub index: usize,
    pub values: Vec<(String, String)>,
}

/// The cartesian product of the varied values, the first `--vary` slowest.
pub fn plan(varies: &[Vary]) -> Vec<SweepRun> {
    let mut runs = vec![Vec::new()];
    for v in varies {
        runs = runs
            .into_iter()
            .flat_map(|r: Vec<(String, String)>| {
                v.values.iter().map(move |x| {
                    let mut r = r.clone();
                    r.push((v.path.clone(), x.clone()));
                    r
                })
            })
            .collect();
    }
    runs.into_iter().enumerate().map(|(index, values)| SweepRun { index, values }).collect()
}

pub struct SweepRow {
    pub run: SweepRun,
    pub summary: Summary,
    /// Relative error of each referenced probe.
    pub errors: BTreeMap<String, f64>,
    pub reused: bool,
}

pub struct SweepResult {
    pub rows: Vec<SweepRow>,
    /// (group label, probe, fitted convergence rate of the error in the spacing).
    pub rates: Vec<(String, String, f64)>,
    pub files: Vec<PathBuf>,
}

fn run_assignments(options: &SweepOptions, run: &SweepRun) -> Vec<String> {
    options.sets.iter().cloned().chain(run.values.iter().map(|(p, v)| format!("{p}={v}"))).collect()
}

/// Runs the grid (checking every run's scene first, so bad input stops it before any work).
pub fn run_sweep(
    options: &SweepOptions,
    registry: &MaterialRegistry,
    mut progress: impl FnMut(usize, usize, &str),
) -> Result<SweepResult, String> {
    let runs = plan(&options.varies);
    let file = options.scene.display().to_string();
    let scenes = runs
        .iter()
        .map(|run| load_scene(&options.scene, &run_assignments(options, run), registry).map_err(|e| e.to_string()))
        .collect::<Result<Vec<_>, _>>()?;
    let probes: Vec<&str> = scenes[0].probes.iter().map(|p| p.name()).collect();
    for (probe, value) in &options.references {
        if !probes.contains(&probe.as_str()) {
            return Err(format!("--reference {probe}: the scene has no such probe; probes: {}", probes.join(", ")));
        }
        if !(value.is_finite() && *value != 0.0) {
            return Err(format!("--reference {probe}={value}: needs a finite, non-zero value (errors are relative)"));
        }
    }
    let mut rows = Vec::new();
    for (run, scene) in runs.iter().zip(&scenes) {
        let label: Vec<String> = run.values.iter().map(|(p, v)| format!("{p}={v}")).collect();
        progress(run.index, runs.len(), &label.join(" "));
        let dir = options.out.join("runs").join(format!("run_{:03}", run.index));
        let inputs = run_inputs(&file, scene, &run_assignments(options, run))?;
        let inputs_path = dir.join("inputs.json");
        let previous = std::fs::read_to_string(&inputs_path).ok();
        let done: Option<Summary> = (previous.as_deref() == Some(inputs.as_str()))
            .then(|| std::fs::read_to_string(dir.join("summary.json")).ok())
            .flatten()
            .and_then(|s| serde_json::from_str(&s).ok());
        let (summary, reused) = match done {
            Some(summary) => (summary, true),
            None => {
                std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
                write_atomically(&inputs_path, inputs.as_bytes())
                    .map_err(|e| format!("{}: {e}", inputs_path.display()))?;
                (run_scene(&file, scene, registry, &dir, options.threads, None, |_| {})?.summary, false)
            }
        };
        let errors = options
            .references
            .iter()
            .filter_map(|(probe, reference)| {
                let value = summary.probes.get(probe)?;
                Some((probe.clone(), ((value - reference) / reference).abs()))
            })
            .collect();
        rows.push(SweepRow { run: run.clone(), summary, errors, reused });
    }
    progress(runs.len(), runs.len(), "done");
    let mut result = SweepResult { rows, rates: Vec::new(), files: Vec::new() };
    write_outputs(options, &mut result)?;
    Ok(result)
}

/// What decides a run, as the text its folder keeps: reusing the folder is right only if this
/// is unchanged. The scene as loaded (overrides applied, material files read in, so an edited
/// material file counts), the digest of every mesh and point file it reads, and the
/// assignments.
fn run_inputs(file: &str, scene: &Scene, assignments: &[String]) -> Result<String, String> {
    let mut meshes = BTreeMap::new();
    for body in &scene.bodies {
        for (kind, input) in [("", &body.mesh), (" points", &body.points)] {
            if let Some(input) = input {
                let path = crate::build::scene_relative_path(file, input);
                let bytes = std::fs::read(&path).map_err(|e| format!("{}: {e}", path.display()))?;
                let digest = format!("{} bytes, fnv1a64 {:016x}", bytes.len(), fnv1a64(&bytes));
                meshes.insert(format!("{}{kind}", body.name), digest);
            }
        }
    }
    let scene = serde_json::to_value(scene).map_err(|e| format!("{file}: {e}"))?;
    Ok(serde_json::json!({ "scene": scene, "meshes": meshes, "assignments": assignments }).to_string())
}

/// FNV-1a, 64 bits: a digest that stays the same across builds and platforms (the standard
/// library's hasher promises neither), enough to notice an edited file.
fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3))
}

/// The varied path that sets the resolution, if any (a body's `spacing`).
fn spacing_path(options: &SweepOptions) -> Option<&str> {
    options.varies.iter().map(|v| v.path.as_str()).find(|p| p.ends_with(".spacing"))
}

/// Label of a row's group: its values of every varied path except `except`.
fn group_label(row: &SweepRow, except: Option<&str>) -> String {
    let parts: Vec<String> = row
        .run
        .values
        .iter()
        .filter(|(p, _)| Some(p.as_str()) != except)
        .map(|(p, v)| format!("{}={v}", short(p)))
        .collect();
    if parts.is_empty() { "all runs".into() } else { parts.join(" ") }
}

fn short(path: &str) -> &str {
    path.rsplit('.').next().unwrap_or(path)
}

fn grouped(rows: &[SweepRow], except: Option<&str>, point: impl Fn(&SweepRow) -> Option<(f64, f64)>) -> Vec<Series> {
    let mut groups: BTreeMap<String, Vec<(f64, f64)>> = BTreeMap::new();
    for row in rows {
        if let Some(p) = point(row) {
            groups.entry(group_label(row, except)).or_default().push(p);
        }
    }
    groups.into_iter().map(|(name, points)| Series { name, points, line: true }).collect()
}

fn write_outputs(options: &SweepOptions, result: &mut SweepResult) -> Result<(), String> {
    let out = &options.out;
    let write = |name: &str, text: &str, files: &mut Vec<PathBuf>| -> Result<(), String> {
        let path = out.join(name);
        write_atomically(&path, text.as_bytes()).map_err(|e| format!("{}: {e}", path.display()))?;
        files.push(path);
        Ok(())
    };
    let png = PngRenderer::new();
    // Every plot goes out twice: SVG (vector, for papers) and PNG (for viewers and docs).
    let write_plot = |stem: &str, plot: &Plot, files: &mut Vec<PathBuf>| -> Result<(), String> {
        files.extend(crate::plot::write_svg_and_png(plot, out, stem, &png)?);
        Ok(())
    };
    let rows = &result.rows;
    let probes: Vec<String> = rows.first().map(|r| r.summary.probes.keys().cloned().collect()).unwrap_or_default();
    let mut header = vec!["run".to_string()];
    header.extend(options.varies.iter().map(|v| v.path.clone()));
    header.extend(
        ["particles", "bonds", "steps", "wall_seconds", "threads", "spacing", "horizon", "balance_error"]
            .map(String::from),
    );
    header.extend(probes.iter().cloned());
    header.extend(options.references.iter().map(|(p, _)| format!("error_{p}")));
    let mut table = vec![header];
    for row in rows {
        let s = &row.summary;
        let mut record = vec![row.run.index.to_string()];
        record.extend(row.run.values.iter().map(|(_, v)| v.clone()));
        let body = s.bodies.first();
        record.extend([
            s.particles.to_string(),
            s.bonds.to_string(),
            s.steps.to_string(),
            format!("{:.3}", s.wall_seconds),
            s.threads.to_string(),
            format!("{:e}", body.map_or(f64::NAN, |b| b.spacing)),
            format!("{:e}", body.map_or(f64::NAN, |b| b.horizon)),
            format!("{:e}", s.energy.balance_error),
        ]);
        record.extend(probes.iter().map(|p| format!("{:e}", s.probes.get(p).copied().unwrap_or(f64::NAN))));
        record.extend(
            options.references.iter().map(|(p, _)| format!("{:e}", row.errors.get(p).copied().unwrap_or(f64::NAN))),
        );
        table.push(record);
    }
    let csv = csv_text(&table)?;
    let mut files = Vec::new();
    write("sweep.csv", &csv, &mut files)?;

    let spacing = spacing_path(options);
    for (probe, _) in &options.references {
        let error = |row: &SweepRow| row.errors.get(probe).copied();
        let cost = Plot {
            title: format!("What accuracy costs: {probe}"),
            x_label: "wall time (s)".into(),
            y_label: format!("relative error of {probe}"),
            log_x: true,
            log_y: true,
            series: grouped(rows, spacing, |r| Some((r.summary.wall_seconds, error(r)?))),
        };
        write_plot(&format!("cost_{probe}"), &cost, &mut files)?;
        if spacing.is_some() {
            let mut series = grouped(rows, spacing, |r| Some((r.summary.bodies.first()?.spacing, error(r)?)));
            for s in series.iter_mut() {
                if let Some(rate) = log_slope(&s.points) {
                    result.rates.push((s.name.clone(), probe.clone(), rate));
                    s.name = format!("{} (rate {rate:.2})", s.name);
                }
            }
            let conv = Plot {
                title: format!("Convergence of {probe} with spacing"),
                x_label: "particle spacing (m)".into(),
                y_label: format!("relative error of {probe}"),
                log_x: true,
                log_y: true,
                series,
            };
            write_plot(&format!("convergence_{probe}"), &conv, &mut files)?;
        }
    }
    for v in &options.varies {
        let numeric =
            |row: &SweepRow| row.run.values.iter().find(|(p, _)| p == &v.path).and_then(|(_, x)| x.parse::<f64>().ok());
        // A parameter that is no number (a name, a list of variants) has no axis to plot along.
        if !rows.iter().any(|r| numeric(r).is_some()) {
            continue;
        }
        for probe in &probes {
            let plot = Plot {
                title: format!("{probe} against {}", short(&v.path)),
                x_label: v.path.clone(),
                y_label: probe.clone(),
                log_x: false,
                log_y: false,
                series: grouped(rows, Some(&v.path), |r| Some((numeric(r)?, *r.summary.probes.get(probe)?))),
            };
            // The whole path in the name: two varied paths may end alike (two bodies' spacing).
            write_plot(&format!("{probe}_vs_{}", v.path.replace('.', "_")), &plot, &mut files)?;
        }
    }
    if !result.rates.is_empty() {
        let mut table = vec![["group", "probe", "rate"].map(String::from).to_vec()];
        for (group, probe, rate) in &result.rates {
            table.push(vec![group.clone(), probe.clone(), format!("{rate:.4}")]);
        }
        write("convergence.csv", &csv_text(&table)?, &mut files)?;
    }
    result.files = files;
    Ok(())
}

/// A table as CSV (RFC 4180 quoting, by the csv crate: a varied value may hold commas and
/// quotes).
fn csv_text(table: &[Vec<String>]) -> Result<String, String> {
    let mut writer = csv::Writer::from_writer(Vec::new());
    for record in table {
        writer.write_record(record).map_err(|e| e.to_string())?;
    }
    let bytes = writer.into_inner().map_err(|e| e.to_string())?;
    String::from_utf8(bytes).map_err(|e| e.to_string())
}

/// Default output folder of a sweep of `scene`.
pub fn default_out(scene_path: &Path) -> PathBuf {
    let stem = scene_path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "scene".into());
    PathBuf::from("out").join(format!("{stem}_sweep"))
}
