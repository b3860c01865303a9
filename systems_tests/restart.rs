//! Checkpoints and restart: a resumed run continues bitwise identically to one that never
//! stopped, and checkpointing itself changes nothing.

use perimpact::material::MaterialRegistry;
use perimpact::runner::{resume, run_scene};
use perimpact::scene::load_scene;
use std::path::Path;

#[test]
fn a_resumed_run_is_bitwise_identical_to_an_uninterrupted_one() {
    let registry = MaterialRegistry::with_builtin();
    let path = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/taylor_copper.ron"));
    // J2 history, the wall, output cadence: every kind of evolving state in one small run.
    let sets =
        ["bodies.bar.spacing=0.00108".to_string(), "solver.end_time=12e-6".into(), "output.frame_interval=4e-6".into()];
    let mut scene = load_scene(path, &sets, &registry).unwrap();
    // Damage too: broken bonds, failed particles, thresholds and Johnson-Cook damage.
    scene.bodies[0].damage = crate::common::taylor_damage_laws(0.1);
    let base = std::env::temp_dir().join(format!("perimpact-restart-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let (plain, checked) = (base.join("plain"), base.join("checked"));
    let a = run_scene("taylor_copper.ron", &scene, &registry, &plain, 2, None, |_| {}).unwrap().summary;
    let b = run_scene("taylor_copper.ron", &scene, &registry, &checked, 1, Some(50), |_| {}).unwrap().summary;
    let history_a = std::fs::read(plain.join("history.csv")).unwrap();
    assert_eq!(std::fs::read(checked.join("history.csv")).unwrap(), history_a, "checkpointing changed the run");
    assert!(b.steps > 100 && checked.join("checkpoint.bin").exists());

    // As a run killed after its last checkpoint leaves it: history still partial (with rows
    // past the checkpoint), no summary. Resuming continues from the checkpoint's step.
    std::fs::rename(checked.join("history.csv"), checked.join("history.csv.partial")).unwrap();
    std::fs::remove_file(checked.join("summary.json")).unwrap();
    let saved: serde_json::Value = perimpact::runner::checkpoint_as_json(&checked, &registry).unwrap();
    let checkpoint_step = saved["state"]["clock"]["step"].as_u64().unwrap();
    assert!(checkpoint_step > 0 && checkpoint_step % 50 == 0);
    let (weights, failed) = (&saved["state"]["bonds"][0], &saved["state"]["bonds"][1]["list"]);
    assert!(weights.as_array().unwrap().iter().any(|w| w.as_f64() == Some(0.0)), "no bond broken by the checkpoint");
    assert!(!failed.as_array().unwrap().is_empty(), "no particle failed by the checkpoint");
    let mut stepped = 0;
    let c = resume(&checked, &registry, 2, None, |_| stepped += 1).unwrap().summary;
    assert_eq!(stepped, c.steps - checkpoint_step, "the resumed run must start from the checkpoint");
    assert_eq!(std::fs::read(checked.join("history.csv")).unwrap(), history_a, "resumed history differs");
    assert_eq!(c.steps, a.steps);
    for (name, value) in &a.probes {
        assert_eq!(c.probes[name].to_bits(), value.to_bits(), "probe {name}");
    }
    for (x, y) in [
        (a.energy.kinetic, c.energy.kinetic),
        (a.energy.internal, c.energy.internal),
        (a.energy.external_work, c.energy.external_work),
    ] {
        assert_eq!(x.to_bits(), y.to_bits(), "energy differs after resume");
    }
    let pvd_a = std::fs::read_to_string(plain.join("taylor_copper.pvd")).unwrap();
    assert_eq!(std::fs::read_to_string(checked.join("taylor_copper.pvd")).unwrap(), pvd_a);
    let last = pvd_a.rsplit("file=\"").next().unwrap().split('"').next().unwrap().to_string();
    assert_eq!(
        std::fs::read(plain.join(&last)).unwrap(),
        std::fs::read(checked.join(&last)).unwrap(),
        "last frame differs"
    );
    std::fs::remove_dir_all(&base).unwrap();
}

#[test]
fn resuming_without_a_checkpoint_is_a_clear_error() {
    let dir = std::env::temp_dir().join(format!("perimpact-nocheckpoint-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let e = resume(&dir, &MaterialRegistry::with_builtin(), 1, None, |_| {}).err().expect("no checkpoint");
    assert!(e.contains("checkpoint.bin") && e.contains("cannot read the checkpoint"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A checkpoint another build wrote, one of the JSON format before the binary one, and a
/// damaged one are each refused with an error that says which; none panics or loads a
/// misread state.
#[test]
fn checkpoints_of_other_builds_and_damaged_ones_are_clear_errors() {
    let registry = MaterialRegistry::with_builtin();
    let path = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/elastic_bar.ron"));
    let scene = load_scene(path, &["solver.max_steps=40".to_string()], &registry).unwrap();
    let dir = std::env::temp_dir().join(format!("perimpact-checkpoint-errors-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    run_scene("elastic_bar.ron", &scene, &registry, &dir, 1, Some(20), |_| {}).unwrap();
    let file = dir.join("checkpoint.bin");
    let good = std::fs::read(&file).unwrap();
    let try_resume = |bytes: &[u8]| {
        std::fs::write(&file, bytes).unwrap();
        resume(&dir, &registry, 1, None, |_| {}).err().expect("the checkpoint must be refused")
    };
    // The build identity is the first text after the magic (8 bytes) and the format version
    // (4): its length (8 bytes), then the text. Same length, another revision.
    let build = perimpact::checkpoint::build_identity();
    assert_eq!(&good[20..20 + build.len()], build.as_bytes());
    let mut other = good.clone();
    other[20 + build.len() - 1] ^= 0x01;
    let e = try_resume(&other);
    assert!(e.contains("written by") && e.contains("resume it with that build"), "{e}");
    let mut format = good.clone();
    format[8] = 99;
    let e = try_resume(&format);
    assert!(e.contains("checkpoint format 99"), "{e}");
    let e = try_resume(b"{\"state\": {}}");
    assert!(e.contains("not a perimpact checkpoint"), "{e}");
    let e = try_resume(&good[..good.len() - good.len() / 3]);
    assert!(e.contains("truncated or damaged checkpoint"), "{e}");
    // A JSON checkpoint of an earlier build alone in the folder is named as such.
    std::fs::remove_file(&file).unwrap();
    std::fs::write(dir.join("checkpoint.json"), "{}").unwrap();
    let e = resume(&dir, &registry, 1, None, |_| {}).err().unwrap();
    assert!(e.contains("checkpoint.json") && e.contains("before the binary format"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The binary checkpoint is compact: several times smaller than the same state as JSON text
/// (what checkpoints were before), and it reads back to the same JSON.
#[test]
fn a_binary_checkpoint_is_several_times_smaller_than_its_json() {
    let registry = MaterialRegistry::with_builtin();
    let path = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/brittle_disk.ron"));
    let scene = load_scene(path, &["solver.max_steps=60".to_string(), "output.vtu=false".into()], &registry).unwrap();
    let dir = std::env::temp_dir().join(format!("perimpact-checkpoint-size-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    run_scene("brittle_disk.ron", &scene, &registry, &dir, 1, Some(50), |_| {}).unwrap();
    let binary = std::fs::metadata(dir.join("checkpoint.bin")).unwrap().len();
    let saved = perimpact::runner::checkpoint_as_json(&dir, &registry).unwrap();
    assert_eq!(saved["state"]["clock"]["step"].as_u64(), Some(50));
    let json = saved.to_string().len() as u64;
    assert!(binary * 4 < json, "binary checkpoint {binary} bytes against {json} as JSON");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A run with a free decomposition sphere and a free penalty sphere, stopped in mid-contact,
/// resumes bitwise: the
/// projectiles' state (position, velocity, forces, impulse, work, contact history, the penalty
/// forces of the step before) is in the checkpoint.
#[test]
fn a_resumed_run_with_projectiles_is_bitwise_identical() {
    let registry = MaterialRegistry::with_builtin();
    let src = crate::common::box_scene(
        crate::common::STEEL,
        "steel",
        (12, 8, 4),
        "",
        "Solver(end_time: 6e-6)",
    )
    .replace(
        "solver:",
        r#"projectiles: [
        RigidSphere(name: "dcr", center: (0.0035, 0.0035, 0.00651), radius: 0.003, velocity: (0.0, 0.0, -40.0),
            motion: Free(density: 7850.0), response: Decomposition(restitution: 1.0), release_gap: 1e-4),
        RigidSphere(name: "pen", center: (0.0085, 0.0045, 0.00651), radius: 0.003, velocity: (0.0, 0.0, -40.0),
            motion: Free(density: 7850.0), response: Penalty(stiffness: 2e8)),
    ],
    solver:"#,
    )
    .replace(
        "output: Output(vtu: false),",
        r#"output: Output(vtu: false),
    probes: [ProjectileVelocity(name: "dcr_vz", projectile: "dcr", axis: Z), ProjectileForce(name: "pen_f", projectile: "pen"),
        ResidualVelocity(name: "dcr_residual", projectile: "dcr")],"#,
    );
    let scene = crate::common::scene(&src, &registry).unwrap();
    let base = std::env::temp_dir().join(format!("perimpact-restart-projectile-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let (plain, checked) = (base.join("plain"), base.join("checked"));
    let a = run_scene("sphere.ron", &scene, &registry, &plain, 2, None, |_| {}).unwrap().summary;
    run_scene("sphere.ron", &scene, &registry, &checked, 1, Some(30), |_| {}).unwrap();
    // The last checkpoint (step 60 of about 70) falls inside both contacts.
    let saved: serde_json::Value = perimpact::runner::checkpoint_as_json(&checked, &registry).unwrap();
    let state = &saved["state"]["projectiles"];
    assert!(state[0]["contacts"].as_u64().unwrap() > 0, "{}", state[0]);
    assert!(!state[1]["penalty_forces"].as_array().unwrap().is_empty(), "{}", state[1]);
    std::fs::rename(checked.join("history.csv"), checked.join("history.csv.partial")).unwrap();
    std::fs::remove_file(checked.join("summary.json")).unwrap();
    let c = resume(&checked, &registry, 2, None, |_| {}).unwrap().summary;
    assert_eq!(std::fs::read(checked.join("history.csv")).unwrap(), std::fs::read(plain.join("history.csv")).unwrap());
    assert!(a.probes.contains_key("dcr_vz") && a.probes["pen_f"].is_finite());
    assert_eq!(a.probes.len(), c.probes.len());
    for (name, value) in &a.probes {
        assert_eq!(c.probes[name].to_bits(), value.to_bits(), "probe {name}");
    }
    assert_eq!(a.energy.external_work.to_bits(), c.energy.external_work.to_bits());
    std::fs::remove_dir_all(&base).unwrap();
}

/// The energy of eroded elements is a part that first reports during the run: the history
/// gains its column then, with 0 in the rows before, so every row has the header's columns;
/// and a run resumed from a checkpoint written before the first erosion rewrites it the same
/// way, bitwise.
#[test]
fn a_history_gains_the_eroded_column_mid_run_and_resumes_bitwise_across_it() {
    use perimpact::runner::{resume, run_scene};
    let registry = perimpact::material::MaterialRegistry::with_builtin();
    let scene = crate::common::scene(crate::finite_elements::PULLED_BAR, &registry).unwrap();
    let base = std::env::temp_dir().join(format!("perimpact-history-columns-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let (plain, checked) = (base.join("plain"), base.join("checked"));
    run_scene("bar.ron", &scene, &registry, &plain, 2, None, |_| {}).unwrap();
    let text = std::fs::read_to_string(plain.join("history.csv")).unwrap();
    let head: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let (eroded, step) = (head.iter().position(|c| *c == "energy_eroded").unwrap(), 2);
    let rows: Vec<Vec<f64>> =
        text.lines().skip(1).map(|l| l.split(',').map(|v| v.parse().unwrap()).collect()).collect();
    assert!(rows.iter().all(|r| r.len() == head.len()), "a row without the header's columns");
    let first = rows.iter().position(|r| r[eroded] > 0.0).expect("an element erodes");
    assert!(first > 2 && rows[..first].iter().all(|r| r[eroded] == 0.0));
    // One checkpoint, before the first erosion: at half its step, and the run ends before
    // twice that.
    let first_step = rows[first][step] as u64;
    let every = (first_step + 3) / 2;
    let mut short = scene.clone();
    short.solver.max_steps = Some(2 * every - 1);
    assert!(2 * every - 1 > first_step && every < rows[first - 1][step] as u64);
    run_scene("bar.ron", &short, &registry, &plain, 2, None, |_| {}).unwrap();
    run_scene("bar.ron", &short, &registry, &checked, 1, Some(every), |_| {}).unwrap();
    let saved = perimpact::runner::checkpoint_as_json(&checked, &registry).unwrap();
    assert_eq!(saved["state"]["clock"]["step"].as_u64(), Some(every));
    let parts = &saved["state"]["history"][1]["parts"];
    assert!(
        parts.as_array().is_some_and(|p| !p.is_empty() && p.iter().all(|p| p != "eroded")),
        "{}",
        saved["state"]["history"]
    );
    std::fs::rename(checked.join("history.csv"), checked.join("history.csv.partial")).unwrap();
    std::fs::remove_file(checked.join("summary.json")).unwrap();
    resume(&checked, &registry, 2, None, |_| {}).unwrap();
    let resumed = std::fs::read_to_string(checked.join("history.csv")).unwrap();
    assert!(resumed.lines().next().unwrap().contains("energy_eroded"));
    assert_eq!(resumed, std::fs::read_to_string(plain.join("history.csv")).unwrap());
    std::fs::remove_dir_all(&base).unwrap();
}
