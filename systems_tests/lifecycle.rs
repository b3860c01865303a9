//! Entities that carry the fracture story: the fracture log, the marks on entities, fragment
//! analysis, and that none of it runs (or changes a result) unless a scene asks for it.

use perimpact::build::{RunOptions, build};
use perimpact::correspondence::FamilyTable;
use perimpact::family::Bond;
use perimpact::lifecycle::{Broken, Failed};
use perimpact::material::MaterialRegistry;
use perimpact::points::PointId;
use perimpact::runner::{resume, run_scene};
use perimpact::scene::load_scene;
use std::path::{Path, PathBuf};

/// Half-length of the bar along x (m): the cut plane is x = HALF, between two lattice layers
/// (cells are centred at 0.5 mm, 1.5 mm, ...).
const HALF: f64 = 0.004;

/// A PMB bar 8 x 4 x 4 mm (128 particles) whose halves are driven apart at 5 m/s each, so
/// only the bonds across x = 4 mm stretch: the slowest of them (1 mm across the plane, 3 mm
/// long) reaches the critical stretch 1e-3 after 1e-3 x (3 mm)^2 / (1 mm x 10 m/s) = 0.9 us.
fn split_bar(output: &str, probes: &str) -> String {
    format!(
        r#"Scene(
    name: "split",
    materials: {{ "glass": PMB(density: 2440.0, youngs_modulus: 72e9) }},
    bodies: [Body(name: "bar", material: "glass", spacing: 1e-3, horizon_factor: 3.015,
        shape: Box(min: (0.0, 0.0, 0.0), max: (0.008, 0.004, 0.004)),
        damage: [CriticalStretch(critical_stretch: 1e-3)])],
    boundaries: [
        Velocity(body: "bar", region: Box(min: (-1.0, -1.0, -1.0), max: ({HALF}, 1.0, 1.0)), velocity: (-5.0, 0.0, 0.0)),
        Velocity(body: "bar", region: Box(min: ({HALF}, -1.0, -1.0), max: (1.0, 1.0, 1.0)), velocity: (5.0, 0.0, 0.0)),
    ],
    solver: Solver(end_time: 4e-6),
    output: Output(vtu: false{output}),
    probes: [{probes}],
)"#
    )
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("perimpact-lifecycle-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// Undirected bonds (i < j) of the family table, split into (intact, broken).
fn bond_counts(sim: &perimpact::Simulation) -> (usize, usize) {
    let fam = &sim.world.resource::<FamilyTable>().0;
    let (mut intact, mut broken) = (0, 0);
    for i in 0..fam.rows() {
        for b in fam.row(i) {
            if fam.neighbours[b] as usize > i {
                if fam.weight[b] > 0.0 { intact += 1 } else { broken += 1 }
            }
        }
    }
    (intact, broken)
}

#[test]
fn a_bar_cut_in_two_by_its_damage_law_is_two_fragments_with_the_masses_of_its_halves() {
    let probes = r#"Fragments(name: "pieces", min_points: 2), LargestFragmentMass(name: "largest")"#;
    let mut sim = crate::common::sim(&split_bar(", fragments: Fragments(min_points: 2)", probes));
    sim.run(|_| {}).unwrap();
    let points = sim.points().clone();
    let left = |i: usize| points.reference[i].x.x < HALF;
    // Every bond across the plane is broken and every other one intact, read from the table:
    // what the fragment analysis is given.
    let fam = &sim.world.resource::<FamilyTable>().0;
    let mut crossing = 0;
    for i in 0..fam.rows() {
        for b in fam.row(i) {
            let j = fam.neighbours[b] as usize;
            let across = left(i) != left(j);
            crossing += usize::from(across && j > i);
            assert_eq!(fam.weight[b] == 0.0, across, "bond {i}-{j}: broken exactly when it crosses the plane");
        }
    }
    assert!(crossing > 100, "the cut should cross many bonds, found {crossing}");

    let fragments = sim.fragments();
    assert_eq!(fragments.len(), 2, "{fragments:?}");
    // The sums the analysis makes, in the same (row) order: equal to the last bit, since both
    // add the same masses in the same order.
    let side_mass = |on_left: bool| (0..points.len()).filter(|&i| left(i) == on_left).map(|i| points.mass[i]).sum();
    let (m_left, m_right): (f64, f64) = (side_mass(true), side_mass(false));
    // Both halves hold 64 particles of one mass, so they tie and the one with the smaller first
    // row (the left half: x is the slowest lattice index) ranks first.
    assert_eq!(fragments[0].first_row, 0);
    assert_eq!((fragments[0].points, fragments[1].points), (64, 64));
    assert_eq!(fragments[0].mass.to_bits(), m_left.to_bits());
    assert_eq!(fragments[1].mass.to_bits(), m_right.to_bits());
    for (f, vx) in [(&fragments[0], -5.0), (&fragments[1], 5.0)] {
        // Every point of a half moves at its prescribed velocity: the centre of mass too (to
        // round-off of sum m v / sum m), and sum 1/2 m v^2 = 1/2 M v^2.
        assert!((f.velocity.x - vx).abs() < 1e-12 && f.velocity.y == 0.0 && f.velocity.z == 0.0, "{f:?}");
        let ke = 0.5 * f.mass * vx * vx;
        assert!((f.kinetic_energy - ke).abs() < 1e-12 * ke, "{} against {ke}", f.kinetic_energy);
    }
    // The probes read the same analysis, made by the plugin at the last output.
    assert_eq!(sim.probe("pieces"), Some(2.0));
    assert_eq!(sim.probe("largest").map(f64::to_bits), Some(m_left.to_bits()));
}

/// The check above can fail: a bar whose halves are not pulled apart stays one fragment.
#[test]
fn an_intact_bar_is_one_fragment() {
    let src = split_bar("", "").replace("velocity: (-5.0, 0.0, 0.0)", "velocity: (5.0, 0.0, 0.0)");
    let mut sim = crate::common::sim(&src);
    sim.run(|_| {}).unwrap();
    assert_eq!(bond_counts(&sim).1, 0);
    let fragments = sim.fragments();
    assert_eq!(fragments.len(), 1);
    assert_eq!(fragments[0].points, 128);
}

/// The brittle disk at twice its spacing (about 1,500 particles) over its first 40 us: the
/// indenter (60 m/s, 0.2 mm above the disk) cracks it.
fn small_disk(extra: &[&str]) -> perimpact::scene::Scene {
    let path = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/brittle_disk.ron"));
    let mut sets: Vec<String> = ["bodies.disk.spacing=0.0008", "solver.end_time=40e-6", "output.vtu=false"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    sets.extend(extra.iter().map(|s| s.to_string()));
    load_scene(path, &sets, &MaterialRegistry::with_builtin()).unwrap()
}

#[test]
fn the_fracture_log_of_a_brittle_disk_has_one_row_per_broken_bond() {
    let registry = MaterialRegistry::with_builtin();
    let scene = small_disk(&["output.fracture_log=true"]);
    let dir = temp_dir("log");
    std::fs::create_dir_all(&dir).unwrap();
    let options = RunOptions { output_dir: Some(dir.clone()), threads: 2, share: None };
    let mut sim = build("brittle_disk.ron", &scene, &registry, &options).unwrap();
    sim.run(|_| {}).unwrap();
    perimpact::output::finish_files(&mut sim.world).unwrap();
    let end = sim.clock().time;
    let text = std::fs::read_to_string(dir.join("fracture.csv")).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("time,kind,x,y,z,body"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let (_, broken) = bond_counts(&sim);
    assert!(broken > 100, "the indenter should crack the disk, {broken} bonds broken");
    // PMB particles never fail (no gradient to degenerate): every row is a bond, and there is
    // one per undirected bond the table holds as broken, none twice.
    assert!(rows.iter().all(|r| r.len() == 6 && r[1] == "bond" && r[5] == "disk"), "{:?}", rows.first());
    assert_eq!(rows.len(), broken, "rows against broken bonds in the table");
    // The marks on entities say the same: one Broken entity per broken bond, each on a bond
    // the table holds as broken, and no Failed particle.
    let world = sim.world_mut();
    let mut q = world.query::<(&Bond, &Broken)>();
    let marked: Vec<(u32, u32, f64)> = q
        .iter(world)
        .map(|(b, k)| (world.get::<PointId>(b.a).unwrap().0, world.get::<PointId>(b.b).unwrap().0, k.time))
        .collect();
    assert_eq!(marked.len(), broken);
    assert_eq!(world.query::<&Failed>().iter(world).count(), 0);
    let fam = &world.resource::<FamilyTable>().0;
    for &(a, b, _) in &marked {
        let slot = fam.reverse_slot(b, a).expect("a bond of the table");
        assert_eq!(fam.weight[slot], 0.0);
    }
    // Times: in (0, end], in the order the bonds broke. Positions: midpoints of two particles
    // of the disk, so inside the box that bounds its particles now (the midpoint of a bond
    // broken earlier has moved since, but stays inside the disk's current span only to within
    // how far it moved: the bound is widened by the indenter's travel).
    let points = &world.resource::<perimpact::points::Points>().position;
    let (lo, hi) =
        points.iter().fold((glam::DVec3::INFINITY, glam::DVec3::NEG_INFINITY), |(l, h), p| (l.min(*p), h.max(*p)));
    let travel = 60.0 * end;
    let mut previous = 0.0;
    for r in &rows {
        let time: f64 = r[0].parse().unwrap();
        assert!(time > 0.0 && time <= end && time >= previous, "time {time} after {previous}");
        previous = time;
        let x = glam::DVec3::new(r[2].parse().unwrap(), r[3].parse().unwrap(), r[4].parse().unwrap());
        assert!(
            x.cmpge(lo - glam::DVec3::splat(travel)).all() && x.cmple(hi + glam::DVec3::splat(travel)).all(),
            "{x} outside [{lo}, {hi}]"
        );
        // Inside the disk's radius (10 mm): its clamp holds the rim.
        assert!(x.truncate().length() < 0.01, "{x} outside the disk");
    }
    // The log's times are the marks' times.
    let mut times: Vec<f64> = marked.iter().map(|m| m.2).collect();
    let mut logged: Vec<f64> = rows.iter().map(|r| r[0].parse().unwrap()).collect();
    times.sort_by(f64::total_cmp);
    logged.sort_by(f64::total_cmp);
    for (t, l) in times.iter().zip(&logged) {
        assert_eq!(format!("{t:e}"), format!("{l:e}"));
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

fn has(names: &[String], system: &str) -> bool {
    names.iter().any(|n| n.contains(system))
}

const LIFECYCLE_SYSTEMS: [&str; 4] = ["mark_fracture", "write_fracture_log", "analyse_fragments", "write_fragments"];

#[test]
fn a_scene_without_fracture_log_or_fragments_runs_none_of_their_systems() {
    let registry = MaterialRegistry::with_builtin();
    let dir = temp_dir("schedule");
    let options = RunOptions { output_dir: Some(dir.clone()), threads: 1, share: None };
    let plain = build("brittle_disk.ron", &small_disk(&[]), &registry, &options).unwrap();
    let names = plain.system_names();
    assert!(has(&names, "break_stretched_bonds"), "{names:?}");
    for system in LIFECYCLE_SYSTEMS {
        assert!(!has(&names, system), "{system} in a scene that asks for none: {names:?}");
    }
    // Nothing records either: the damage systems keep no events without the resource.
    assert!(plain.world.get_resource::<perimpact::damage::FractureEvents>().is_none());

    let asked = small_disk(&["output.fracture_log=true", "output.fragments=(min_points: 2)"]);
    let with = build("brittle_disk.ron", &asked, &registry, &options).unwrap();
    let names = with.system_names();
    for system in LIFECYCLE_SYSTEMS {
        assert!(has(&names, system), "{system} missing: {names:?}");
    }
    // The marks are made in the output stage, after the damage was applied and the clock
    // moved on, and the writers run after them.
    let at = |s: &str| names.iter().position(|n| n.contains(s)).unwrap();
    assert!(at("apply_failures") < at("finalise") && at("finalise") < at("mark_fracture"));
    assert!(at("mark_fracture") < at("write_fracture_log") && at("analyse_fragments") < at("write_fragments"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn asking_for_the_fracture_log_and_fragments_changes_no_result() {
    let registry = MaterialRegistry::with_builtin();
    let dir = temp_dir("unchanged");
    let plain = run_scene("brittle_disk.ron", &small_disk(&[]), &registry, &dir.join("plain"), 2, None, |_| {});
    let asked = small_disk(&["output.fracture_log=true", "output.fragments=(min_points: 1)"]);
    let with = run_scene("brittle_disk.ron", &asked, &registry, &dir.join("with"), 2, None, |_| {});
    assert_eq!(plain.unwrap().summary.steps, with.unwrap().summary.steps);
    let history = |d: &str| std::fs::read_to_string(dir.join(d).join("history.csv")).unwrap();
    // Compared as text with a short message: the files are long.
    assert!(history("plain") == history("with"), "history.csv changed by asking for the fracture outputs");
    // fragments.csv: one block per history row; with min_points 1 every point is in one
    // fragment, so the points of each block add up to the disk's.
    let text = std::fs::read_to_string(dir.join("with").join("fragments.csv")).unwrap();
    let particles = asked_particles(&dir.join("with"));
    let mut per_time: std::collections::BTreeMap<String, usize> = Default::default();
    for line in text.lines().skip(1) {
        let cols: Vec<&str> = line.split(',').collect();
        *per_time.entry(cols[0].to_string()).or_default() += cols[3].parse::<usize>().unwrap();
    }
    let rows = std::fs::read_to_string(dir.join("with").join("history.csv")).unwrap().lines().count() - 1;
    assert_eq!(per_time.len(), rows, "one block of fragments per history row");
    assert!(per_time.values().all(|&n| n == particles), "{per_time:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

fn asked_particles(dir: &Path) -> usize {
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    summary["particles"].as_u64().unwrap() as usize
}

/// A checkpointed and resumed run writes the same fracture log and fragments as one that
/// never stopped. The Taylor bar with damage (as in restart.rs) fails particles as well as
/// breaking bonds, so both kinds of rows and marks go through the checkpoint.
#[test]
fn a_resumed_run_writes_the_same_fracture_log_and_fragments() {
    let registry = MaterialRegistry::with_builtin();
    let path = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/taylor_copper.ron"));
    let sets = [
        "bodies.bar.spacing=0.00108".to_string(),
        "solver.end_time=12e-6".into(),
        "output.vtu=false".into(),
        "output.fracture_log=true".into(),
        "output.fragments=(min_points: 1)".into(),
    ];
    let mut scene = load_scene(path, &sets, &registry).unwrap();
    scene.bodies[0].damage = crate::common::taylor_damage_laws(0.1);
    let base = temp_dir("restart");
    let (plain, checked) = (base.join("plain"), base.join("checked"));
    run_scene("taylor_copper.ron", &scene, &registry, &plain, 2, None, |_| {}).unwrap();
    run_scene("taylor_copper.ron", &scene, &registry, &checked, 1, Some(50), |_| {}).unwrap();
    let read = |d: &Path, f: &str| std::fs::read_to_string(d.join(f)).unwrap();
    let log = read(&plain, "fracture.csv");
    assert!(log.lines().any(|l| l.contains(",point,")), "no particle failed: the test would not cover them");
    assert!(log.lines().any(|l| l.contains(",bond,")));
    // As a run killed after its last checkpoint leaves it: partial files with rows past the
    // checkpoint, no summary.
    for f in ["history.csv", "fracture.csv", "fragments.csv"] {
        std::fs::rename(checked.join(f), checked.join(format!("{f}.partial"))).unwrap();
    }
    std::fs::remove_file(checked.join("summary.json")).unwrap();
    let saved: serde_json::Value = perimpact::runner::checkpoint_as_json(&checked, &registry).unwrap();
    let marks = &saved["state"]["lifecycle"];
    assert!(!marks["points"].as_array().unwrap().is_empty(), "no failed particle in the checkpoint: {marks}");
    resume(&checked, &registry, 2, None, |_| {}).unwrap();
    for f in ["history.csv", "fracture.csv", "fragments.csv"] {
        assert_eq!(read(&checked, f), read(&plain, f), "{f} differs after resume");
    }
    std::fs::remove_dir_all(&base).unwrap();
}

#[test]
fn bad_fragment_options_are_located_errors() {
    let registry = MaterialRegistry::with_builtin();
    let cases = [
        (split_bar(", fragments: Fragments(min_points: 0)", ""), "output, field 'fragments.min_points'"),
        (
            split_bar("", r#"Fragments(name: "pieces", min_points: 0)"#),
            "probe 'pieces' (probes[0]), field 'min_points'",
        ),
    ];
    for (src, place) in cases {
        let e = crate::common::scene(&src, &registry).expect_err("invalid").to_string();
        assert!(e.contains("test.ron") && e.contains(place) && e.contains("at least 1"), "{e}");
    }
}
