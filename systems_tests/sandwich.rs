//! The corrugated-core sandwich panel of thesis 5.3 crushed between rigid platens
//! (`scenes/sandwich_crush.ron`, issue 16).

use perimpact::build::{RunOptions, build};
use perimpact::material::MaterialRegistry;
use perimpact::scene::load_scene;
use perimpact::wall::Walls;
use std::path::Path;

/// The shipped crush scene widened to four cells (a triangular core of 45-degree webs, 1.5 mm
/// faces and webs, 20 mm high, a 4 mm slice, spacing 0.5 mm: three particles across a web),
/// run through the peak load into the softening (0.18 ms, the platen 0.54 mm down).
///
/// The peak of the platen's mean force (its impulse's rise over 5 us, the scene's history
/// interval) is checked against the plastic collapse of the webs, the closed form of Cote,
/// Deshpande, Fleck & Evans (2006) for a corrugated core whose webs yield before they buckle:
/// sigma_pk = rho_bar sigma_Y sin^2(w). These webs yield first: their clamped Euler stress
/// 4 pi^2 E t^2 / (12 l^2) (l = 28.3 mm) is 660 MPa, over twice the yield stress. rho_bar is the
/// core's share of the webs the lattice drew (the panel's mass less its faces'): a 45-degree
/// web 2.12 mm wide along y holds 4 or 5 sites a row at 0.5 mm, so its drawn thickness is
/// between 0.94 and 1.18 of the 1.5 mm asked (1.14 here). sigma_Y runs from the table-2.1 set's
/// first yield (250 MPa) to its flow stress at 0.2 % plastic strain (285 MPa: Y = sigma_0
/// (1 + eps/eps_0)^n, the webs' strain at the peak being of that order), widened by 5 % each
/// way for the staircase surfaces of the inclined webs. Four cells because the end webs, cut at
/// the panel's free edges, carry less: with two cells the same run peaks at 0.88 of the lower
/// end, with one at 0.58; and at 0.75 mm (two particles across a web, two cells) at 0.83.
#[test]
fn a_crushed_sandwich_panel_peaks_at_the_plastic_collapse_load_of_its_webs() {
    let registry = MaterialRegistry::with_builtin();
    let path = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/sandwich_crush.ron"));
    let sets = ["output.vtu=false", "solver.end_time=0.18e-3", "bodies.panel.shape.cells=4"].map(String::from);
    let scene = load_scene(path, &sets, &registry).unwrap();
    let mut sim =
        build("crush.ron", &scene, &registry, &RunOptions { output_dir: None, threads: 2, share: None }).unwrap();

    let (cells, pitch, length) = (4.0, 0.040, 0.004);
    let (face, web, height, angle) = (0.0015, 0.0015, 0.020, 45f64.to_radians());
    let area = length * cells * pitch;
    let mass: f64 = sim.points().mass.iter().sum();
    let drawn_webs = mass / 2700.0 - 2.0 * face * area;
    let density = drawn_webs / (area * height);
    let asked = web / (height * angle.cos());
    assert!(
        density > 0.9 * asked && density < 1.2 * asked,
        "the lattice drew a core of relative density {density} for the {asked} asked"
    );
    let collapse = |yield_stress: f64| density * yield_stress * angle.sin().powi(2) * area;
    let (sigma_0, b, n): (f64, f64, f64) = (250e6, 365e6, 0.04);
    let flow_at = |plastic_strain: f64| sigma_0 * (1.0 + plastic_strain / (sigma_0 / b).powf(1.0 / n)).powf(n);
    let (low, high) = (0.95 * collapse(sigma_0), 1.05 * collapse(flow_at(0.002)));

    let (mut last, mut peak, mut worst_balance) = ((0.0, 0.0), 0.0f64, 0.0f64);
    let floor_z = 0.00025;
    while !sim.clock().finished {
        sim.step();
        if let Some(trip) = sim.guard_trip() {
            panic!("{trip:?}");
        }
        // From the first history sample on: before it the platen has done micro-joules of work,
        // and the error is relative to that.
        if sim.clock().time >= 5e-6 {
            worst_balance = worst_balance.max(sim.energy().balance_error());
        }
        let (t, walls) = (sim.clock().time, &sim.world.resource::<Walls>().0);
        let (impulse, platen_z) = (walls[1].impulse, walls[1].point.z);
        assert!(
            sim.points().position.iter().all(|y| y.is_finite() && y.z >= floor_z - 1e-12 && y.z <= platen_z + 1e-12),
            "a particle passed a platen at t = {t}"
        );
        if t - last.0 >= 5e-6 {
            peak = peak.max((impulse - last.1) / (t - last.0));
            last = (t, impulse);
        }
    }
    let crushed = 0.02275 - sim.world.resource::<Walls>().0[1].point.z;
    assert!(crushed > 0.5e-3, "the platen moved {crushed} m");
    assert!(
        peak > low && peak < high,
        "peak platen force {peak} N outside the webs' plastic collapse load {low}-{high} N"
    );
    assert!(worst_balance < 1e-3, "energy balance error reached {worst_balance}");
}
