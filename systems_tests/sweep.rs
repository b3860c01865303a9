//! The sweep: a grid of runs, a CSV of all of them, the accuracy-cost plots, the fitted
//! convergence rate against a closed form, and resumption without redoing finished runs.

use perimpact::material::MaterialRegistry;
use perimpact::sweep::{SweepOptions, parse_reference, parse_vary, plan, run_sweep};
use std::path::PathBuf;

fn options(out: PathBuf) -> SweepOptions {
    SweepOptions {
        scene: PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/bar_wave.ron")),
        sets: vec![],
        varies: vec![parse_vary("bodies.bar.spacing=0.002,0.001").unwrap()],
        // Closed form of scenes/bar_wave.ron: -2 A L / (pi c) at t = T/4.
        references: vec![parse_reference("length_change=-2.5227e-4").unwrap()],
        out,
        threads: 2,
    }
}

#[test]
fn vary_values_split_outside_parentheses_and_form_a_product() {
    let v = parse_vary("walls.0.normal=(0,0,1),(0,1,0)").unwrap();
    assert_eq!(v.values, ["(0,0,1)", "(0,1,0)"]);
    let runs = plan(&[parse_vary("a=1,2").unwrap(), parse_vary("b=x,y,z").unwrap()]);
    assert_eq!(runs.len(), 6);
    assert_eq!(runs[4].values, [("a".to_string(), "2".to_string()), ("b".to_string(), "y".to_string())]);
    assert!(parse_vary("a=1,,2").is_err() && parse_vary("novalue").is_err() && parse_reference("x=abc").is_err());
}

#[test]
fn a_spacing_sweep_writes_its_table_plots_and_convergence_rate_and_resumes() {
    let out = std::env::temp_dir().join(format!("perimpact-sweep-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let registry = MaterialRegistry::with_builtin();
    let opts = options(out.clone());
    let result = run_sweep(&opts, &registry, |_, _, _| {}).unwrap();
    assert_eq!(result.rows.len(), 2);
    assert!(result.rows.iter().all(|r| !r.reused));
    // Halving the spacing must shrink the error against the closed form, at about second
    // order (this pair measures 1.78, the sweep to 0.5 mm of docs/validation.md 1.94; first
    // order, from the mode being set on particle centres, would be 1).
    let (coarse, fine) = (result.rows[0].errors["length_change"], result.rows[1].errors["length_change"]);
    assert!(fine < coarse, "error {coarse:e} -> {fine:e}");
    let (_, _, rate) = result.rates.iter().find(|(_, p, _)| p == "length_change").expect("a convergence rate");
    assert!(*rate > 1.5, "convergence rate {rate}");
    let csv = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    let header = csv.lines().next().unwrap();
    assert!(
        header.starts_with("run,bodies.bar.spacing,particles,bonds,steps,wall_seconds,threads,spacing,horizon"),
        "{header}"
    );
    assert!(header.ends_with("length_change,error_length_change"), "{header}");
    assert_eq!(csv.lines().count(), 3);
    for file in [
        "cost_length_change.svg",
        "convergence_length_change.svg",
        "length_change_vs_bodies_bar_spacing.svg",
        "convergence.csv",
    ] {
        let text = std::fs::read_to_string(out.join(file)).unwrap();
        assert!(!text.contains("NaN"), "{file}");
    }
    for file in ["cost_length_change.png", "convergence_length_change.png", "length_change_vs_bodies_bar_spacing.png"] {
        let png = std::fs::read(out.join(file)).unwrap();
        assert!(png.starts_with(b"\x89PNG\r\n\x1a\n") && png.len() > 1000, "{file} is not a PNG plot");
    }
    // Resuming: finished runs are reused; a run whose summary is gone (killed) is redone.
    std::fs::remove_file(out.join("runs/run_001/summary.json")).unwrap();
    let again = run_sweep(&opts, &registry, |_, _, _| {}).unwrap();
    assert!(again.rows[0].reused && !again.rows[1].reused);
    assert_eq!(again.rows[0].summary.steps, result.rows[0].summary.steps);
    // Different inputs never reuse a run.
    let mut changed = options(out.clone());
    changed.sets = vec!["solver.safety_factor=0.4".into()];
    let third = run_sweep(&changed, &registry, |_, _, _| {}).unwrap();
    assert!(third.rows.iter().all(|r| !r.reused));
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn a_sweep_with_a_bad_value_runs_nothing() {
    let out = std::env::temp_dir().join(format!("perimpact-sweep-bad-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let mut opts = options(out.clone());
    opts.varies = vec![parse_vary("bodies.bar.spacing=0.002,-1").unwrap()];
    let e = run_sweep(&opts, &MaterialRegistry::with_builtin(), |_, _, _| {}).err().expect("rejected");
    assert!(e.contains("field 'spacing'"), "{e}");
    assert!(!out.join("runs").exists(), "no run may start before every run's scene is valid");
}
