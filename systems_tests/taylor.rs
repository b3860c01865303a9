//! The Taylor impact of thesis table 5.2 (scenes/taylor_copper.ron): the CI-size variant in
//! the suite, the thesis-resolution run behind `--ignored`.

use perimpact::build::{RunOptions, build};
use perimpact::material::MaterialRegistry;
use perimpact::scene::load_scene;
use std::path::Path;

struct TaylorResult {
    length: f64,
    radius: f64,
    plastic_strain: f64,
    balance_error: f64,
    breakdown_error: f64,
}

fn run_taylor(layers: usize, horizon_factor: f64) -> TaylorResult {
    let registry = MaterialRegistry::with_builtin();
    let path = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/taylor_copper.ron"));
    let sets = [
        format!("bodies.bar.spacing={}", 0.0324 / layers as f64),
        format!("bodies.bar.horizon_factor={horizon_factor}"),
    ];
    let scene = load_scene(path, &sets, &registry).unwrap();
    let mut sim =
        build("taylor_copper.ron", &scene, &registry, &RunOptions { output_dir: None, threads: 2, share: None })
            .unwrap();
    // A non-finite value anywhere, or an energy balance error over the scene's limit, stops
    // the run with an error: finishing is the check that there was none.
    sim.run(|_| {}).unwrap_or_else(|e| panic!("{e}"));
    assert!(sim.clock().finished && (sim.clock().time - 80e-6).abs() < 1e-15);
    let e = sim.energy();
    TaylorResult {
        length: sim.probe("length").unwrap(),
        radius: sim.probe("radius").unwrap(),
        plastic_strain: sim.probe("max_plastic_strain").unwrap(),
        balance_error: e.balance_error(),
        breakdown_error: e.breakdown_error().unwrap(),
    }
}

fn within(name: &str, value: f64, centre: f64, half_width: f64) {
    assert!((value - centre).abs() <= half_width, "{name} = {value:.5} outside {centre:.5} +- {half_width:.5}");
}

/// The CI variant: 36 particle layers along the bar (1,332 particles), delta = 4.0 dx.
///
/// Bands from the resolution study of docs/validation.md (same scene, delta = 4.0 dx):
///   layers   length (mm)  radius (mm)  max eff. plastic strain
///   36       21.103       6.451        1.868
///   54       21.153       6.768        2.618
///   71       21.158       6.861        2.614   (thesis resolution; in the table 5.2 bands)
/// Each band is centred on the 36-layer value with a half-width equal to its change on the
/// next refinement (36 -> 54 layers): the discretisation uncertainty at this resolution. A
/// change to the engine that moves the coarse answer by more than refining the lattice does
/// fails here. The peak plastic strain is the most resolution-dependent: the horizon smooths
/// the strain concentration at the centre of the impact face until it is resolved.
#[test]
fn taylor_ci_variant_lands_in_the_resolution_study_bands() {
    let r = run_taylor(36, 4.0);
    within("final length (mm)", 1e3 * r.length, 21.103, 0.050);
    within("max radius (mm)", 1e3 * r.radius, 6.451, 0.317);
    within("max eff. plastic strain", r.plastic_strain, 1.868, 0.750);
    assert!(r.balance_error < 0.01, "energy balance error {:e}", r.balance_error);
    // Internal energy = stored elastic + plastic work, computed independently.
    assert!(r.breakdown_error < 0.01, "internal energy vs elastic + plastic work: {:e}", r.breakdown_error);
}

/// Thesis resolution (71 layers, about 10,850 particles) against the spread of thesis table
/// 5.2 (final length 21.05-21.66 mm, max radius 6.8-7.24 mm, max eff. plastic strain
/// 2.47-3.25), for delta = 4.0 dx. Minutes on two cores:
/// `cargo test --release --test systems taylor_thesis -- --ignored`.
#[test]
#[ignore]
fn taylor_thesis_resolution_lands_in_table_5_2_bands() {
    let r = run_taylor(71, 4.0);
    assert!((21.05..=21.66).contains(&(1e3 * r.length)), "length {} mm", 1e3 * r.length);
    assert!((6.8..=7.24).contains(&(1e3 * r.radius)), "radius {} mm", 1e3 * r.radius);
    assert!((2.47..=3.25).contains(&r.plastic_strain), "plastic strain {}", r.plastic_strain);
    assert!(r.balance_error < 0.01 && r.breakdown_error < 0.01);
}

/// The Johnson & Cook (1983) Taylor test (scenes/taylor_copper_jc.ron: OFHC copper, classic
/// Johnson-Cook with adiabatic heating, 25.4 mm x 7.62 mm at 190 m/s) at 30 layers (2,070
/// particles). Resolution study (docs/validation.md), centres:
///   layers   final length (mm)   mushroom diameter (mm)
///   30       16.800              13.354
///   40       16.815              13.094
/// Measured (Johnson & Cook 1983): 16.21 mm and 13.56 mm. On centres the diameter is within the
/// 7 % the fracture/contact issue asks and the length 3.6 % long, outside its 3 % (open);
/// measured to the bar's surface (the `_surface` probes) both are larger (17.46 and 15.16 mm
/// here, 17.33 and 14.40 at 50 layers: docs/validation.md). The bands below are the 30-layer
/// centre values with the 30 -> 40 layer change as half-width: a regression check, plus the
/// experimental 7 % on the centre diameter.
#[test]
fn johnson_cook_taylor_against_its_resolution_study_and_the_1983_diameter() {
    let registry = MaterialRegistry::with_builtin();
    let path = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/taylor_copper_jc.ron"));
    let scene = load_scene(path, &["bodies.bar.spacing=0.000847".to_string()], &registry).unwrap();
    let mut sim =
        build("taylor_copper_jc.ron", &scene, &registry, &RunOptions { output_dir: None, threads: 2, share: None })
            .unwrap();
    sim.run(|_| {}).unwrap_or_else(|e| panic!("{e}"));
    let (length, diameter) = (1e3 * sim.probe("length").unwrap(), 2e3 * sim.probe("radius").unwrap());
    within("final length (mm)", length, 16.800, 0.015);
    within("mushroom diameter (mm)", diameter, 13.354, 0.260);
    assert!((diameter - 13.56).abs() < 0.07 * 13.56, "mushroom diameter {diameter} mm against 13.56 mm");
    assert!(sim.energy().balance_error() < 0.01);
    // Adiabatic heating of the impact face: tens to a few hundred kelvin.
    let t = sim.probe("max_temperature").unwrap();
    assert!(t > 350.0 && t < 1356.0, "peak temperature {t} K");
}
