//! Plots of a run's fragments.csv (the figures of docs/validation.md, brittle disk):
//! the fragment count and the largest fragment's mass over time, and the fragment-mass
//! distribution at the last output time, as SVG and PNG with the sweep's plot writer.
//!
//! `cargo run --release --example fragment_plots -- out/brittle_disk docs/studies/disk`

use perimpact::sweep::plot::{Plot, PngRenderer, Series};
use std::collections::BTreeMap;
use std::path::Path;

struct Row {
    points: usize,
    mass: f64,
}

fn write(plot: &Plot, dir: &Path, name: &str, png: &PngRenderer) -> Result<(), String> {
    let svg = plot.to_svg();
    std::fs::write(dir.join(format!("{name}.svg")), &svg).map_err(|e| e.to_string())?;
    std::fs::write(dir.join(format!("{name}.png")), png.render(&svg)?).map_err(|e| e.to_string())
}

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [run, target] = args.as_slice() else {
        return Err("usage: fragment_plots RUN_DIR TARGET_DIR".into());
    };
    let path = Path::new(run).join("fragments.csv");
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    // Times as written (the keys sort as numbers once parsed).
    let mut by_time: BTreeMap<u64, (f64, Vec<Row>)> = BTreeMap::new();
    for line in text.lines().skip(1) {
        let c: Vec<&str> = line.split(',').collect();
        let t: f64 = c[0].parse().map_err(|e| format!("{line}: {e}"))?;
        let row = Row { points: c[3].parse().map_err(|e| format!("{line}: {e}"))?, mass: c[4].parse().unwrap_or(0.0) };
        by_time.entry(t.to_bits()).or_insert((t, Vec::new())).1.push(row);
    }
    let png = PngRenderer::new();
    let target = Path::new(target);
    std::fs::create_dir_all(target).map_err(|e| e.to_string())?;
    let us = |t: f64| t * 1e6;
    let at_least = |n: usize| -> Vec<(f64, f64)> {
        by_time.values().map(|(t, rows)| (us(*t), rows.iter().filter(|r| r.points >= n).count() as f64)).collect()
    };
    let all = at_least(1);
    let mut series = vec![
        Series { name: "at least 2 points".into(), points: at_least(2), line: true },
        Series { name: "at least 10 points".into(), points: at_least(10), line: true },
    ];
    // With min_points 1 the file holds the lone particles too.
    if all != series[0].points {
        series.insert(0, Series { name: "all, lone particles too".into(), points: all, line: true });
    }
    write(
        &Plot {
            title: "Brittle disk: fragments over time".into(),
            x_label: "time (us)".into(),
            y_label: "fragments".into(),
            log_x: false,
            log_y: true,
            series,
        },
        target,
        "brittle_disk_fragment_count",
        &png,
    )?;
    let largest: Vec<(f64, f64)> =
        by_time.values().map(|(t, rows)| (us(*t), rows.first().map_or(0.0, |r| r.mass * 1e3))).collect();
    write(
        &Plot {
            title: "Brittle disk: largest fragment".into(),
            x_label: "time (us)".into(),
            y_label: "mass (g)".into(),
            log_x: false,
            log_y: false,
            series: vec![Series { name: "largest fragment".into(), points: largest, line: true }],
        },
        target,
        "brittle_disk_largest_fragment",
        &png,
    )?;
    // N(m >= M): how many fragments are at least as heavy as each one, at the end and when
    // the most fragments of two points or more were in flight.
    let cumulative = |rows: &[Row]| -> Vec<(f64, f64)> {
        let mut masses: Vec<f64> = rows.iter().map(|r| r.mass * 1e3).collect();
        masses.sort_by(|a, b| b.total_cmp(a));
        masses.iter().enumerate().map(|(k, m)| (*m, (k + 1) as f64)).collect()
    };
    let (t_end, last) = by_time.values().last().ok_or("no fragments in the file")?;
    let (t_peak, peak) = by_time
        .values()
        .max_by_key(|(t, rows)| (rows.iter().filter(|r| r.points >= 2).count(), std::cmp::Reverse(t.to_bits())))
        .expect("not empty");
    let series = vec![
        Series { name: format!("at {:.0} us", us(*t_peak)), points: cumulative(peak), line: true },
        Series { name: format!("at {:.0} us", us(*t_end)), points: cumulative(last), line: true },
    ];
    write(
        &Plot {
            title: "Brittle disk: fragment masses".into(),
            x_label: "fragment mass M (g)".into(),
            y_label: "fragments of mass >= M".into(),
            log_x: true,
            log_y: true,
            series,
        },
        target,
        "brittle_disk_fragment_masses",
        &png,
    )?;
    for (t, rows) in
        by_time.values().step_by((by_time.len() / 10).max(1)).chain(std::iter::once(by_time.values().last().unwrap()))
    {
        let of = |n: usize| rows.iter().filter(|r| r.points >= n).count();
        let largest = rows.first().map_or((0.0, 0), |r| (r.mass * 1e3, r.points));
        println!(
            "t = {:6.2} us: {:5} pieces, {:4} of >= 2 points, {:3} of >= 10, largest {:.4} g ({} points)",
            us(*t),
            of(1),
            of(2),
            of(10),
            largest.0,
            largest.1
        );
    }
    Ok(())
}
