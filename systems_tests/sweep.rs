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
    // Lists of variants stay whole (an impact-speed sweep), and unbalanced brackets are refused.
    let v = parse_vary("bodies.bar.initial_velocity=[Uniform((0,0,-150))],[Uniform((0,0,-190))]").unwrap();
    assert_eq!(v.values, ["[Uniform((0,0,-150))]", "[Uniform((0,0,-190))]"]);
    assert!(parse_vary("a=(1,2").is_err() && parse_vary("a=").is_err());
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

/// A finished run is reused only while everything that decides it is unchanged, including the
/// files the scene reads: a material file (read into the scene) and an FE body's mesh file.
#[test]
fn a_sweep_redoes_runs_whose_material_or_mesh_file_changed() {
    use perimpact::fe::{element::TetKind, gmsh::write_msh, mesh::mesh};
    use perimpact::geometry::Shape;
    let dir = std::env::temp_dir().join(format!("perimpact-sweep-files-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let material = |e: &str| format!("LinearElastic(density: 7850.0, youngs_modulus: {e}, poisson_ratio: 0.3)");
    std::fs::write(dir.join("steel.ron"), material("200e9")).unwrap();
    let cube = Shape::Box { min: glam::DVec3::ZERO, max: glam::DVec3::splat(0.004) };
    let write_mesh =
        |h: f64| write_msh(&dir.join("block.msh"), &mesh(&cube, h, TetKind::Tet4), TetKind::Tet4, false).unwrap();
    write_mesh(0.002);
    std::fs::write(
        dir.join("scene.ron"),
        r#"Scene(
            name: "files",
            materials: { "steel": File("steel.ron") },
            bodies: [
                Body(name: "block", material: "steel", spacing: 0.002, elements: Tet4, mesh: "block.msh",
                     initial_velocity: [Uniform((1.0, 0.0, 0.0))]),
            ],
            solver: Solver(end_time: 1e-6, safety_factor: 0.5),
            output: Output(frame_interval: 1e-6, history_interval: 1e-6, vtu: false),
            probes: [MeanVelocity(name: "vx", body: "block", axis: X)],
        )"#,
    )
    .unwrap();
    let registry = MaterialRegistry::with_builtin();
    let opts = SweepOptions {
        scene: dir.join("scene.ron"),
        sets: vec![],
        varies: vec![parse_vary("solver.safety_factor=0.5").unwrap()],
        references: vec![],
        out: dir.join("sweep"),
        threads: 1,
    };
    let sweep = || run_sweep(&opts, &registry, |_, _, _| {}).unwrap().rows.remove(0);
    assert!(!sweep().reused);
    assert!(sweep().reused, "nothing changed: the finished run is reused");
    std::fs::write(dir.join("steel.ron"), material("100e9")).unwrap();
    let softer = sweep();
    assert!(!softer.reused, "the material file changed: the run is redone");
    assert!(sweep().reused);
    write_mesh(0.001);
    let finer = sweep();
    assert!(!finer.reused, "the mesh file changed: the run is redone");
    assert!(finer.summary.steps > softer.summary.steps, "the redone run used the finer mesh");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A varied value with quotes and commas (a RON string) reads back whole from sweep.csv, and a
/// parameter that is no number gets no plot against it.
#[test]
fn a_sweep_over_names_writes_valid_csv_and_no_plot_along_a_name() {
    let out = std::env::temp_dir().join(format!("perimpact-sweep-names-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let mut opts = options(out.clone());
    opts.varies = vec![parse_vary(r#"name="bar_a","bar_b""#).unwrap()];
    opts.sets = vec!["bodies.bar.spacing=0.002".into()];
    run_sweep(&opts, &MaterialRegistry::with_builtin(), |_, _, _| {}).unwrap();
    // Read back by the csv crate's reader, which holds every record to the header's length.
    let mut reader = csv::Reader::from_path(out.join("sweep.csv")).unwrap();
    assert_eq!(&reader.headers().unwrap()[1], "name");
    let names: Vec<String> = reader.records().map(|r| r.unwrap()[1].to_string()).collect();
    assert_eq!(names, [r#""bar_a""#, r#""bar_b""#]);
    let plots: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("_vs_"))
        .collect();
    assert!(plots.is_empty(), "plots along a name: {plots:?}");
    std::fs::remove_dir_all(&out).unwrap();
}
