//! J2 plasticity through the engine: the closed-form uniaxial curve of linear hardening, and
//! objectivity of a plastically deformed state.

use crate::common::sim;
use glam::{DMat3, DVec3};
use perimpact::correspondence::{Deformation, StressTable};
use perimpact::output::FieldTable;
use perimpact::points::Points;

// Thesis table 5.1 copper.
const E: f64 = 117e9;
const NU: f64 = 0.35;
const SIGMA_Y: f64 = 400e6;
const H: f64 = 100e6;

fn copper_block() -> perimpact::Simulation {
    sim(r#"Scene(
    name: "j2",
    materials: { "copper": J2Plasticity(density: 8930.0, youngs_modulus: 117e9, poisson_ratio: 0.35, yield_stress: 400e6, hardening_modulus: 100e6) },
    bodies: [Body(name: "block", material: "copper", shape: Box(min: (0, 0, 0), max: (0.006, 0.006, 0.006)), spacing: 0.001, horizon_factor: 3.015)],
    solver: Solver(end_time: 1.0),
    output: Output(vtu: false),
)"#)
}

fn impose(sim: &mut perimpact::Simulation, f: DMat3) {
    let mut points = sim.world.resource_mut::<Points>();
    for i in 0..points.len() {
        points.position[i] = f * points.reference[i].x;
        points.velocity[i] = DVec3::ZERO;
    }
    drop(points);
    sim.evaluate();
}

/// Kirchhoff stress of every particle (all see the same F: the motion is affine).
fn kirchhoff(sim: &perimpact::Simulation) -> Vec<DMat3> {
    let p = &sim.world.resource::<StressTable>().p;
    let f = &sim.world.resource::<Deformation>().f;
    p.iter().zip(f).map(|(p, f)| *p * f.transpose()).collect()
}

/// Uniaxial Kirchhoff stress in logarithmic strains with linear hardening: for plastic strain
/// e_p the stress is tau = sigma_y + H e_p, the axial log strain tau/E + e_p and the lateral
/// -nu tau/E - e_p/2 (plastic flow is isochoric). Radial return is exact on this radial path.
#[test]
fn homogeneous_uniaxial_stretch_follows_the_closed_form_curve() {
    let mut sim = copper_block();
    let mut checked_plastic = 0;
    // Elastic states first (tau = E eps below yield), then plastic states up to e_p = 0.5.
    let elastic = (1..=4).map(|k| (k as f64 * 0.2 * SIGMA_Y, 0.0));
    let plastic = (0..=20).map(|k| {
        let e_p = 0.025 * k as f64;
        (SIGMA_Y + H * e_p, e_p)
    });
    for (tau, e_p) in elastic.chain(plastic) {
        let axial = tau / E + e_p;
        let lateral = -NU * tau / E - 0.5 * e_p;
        let f = DMat3::from_diagonal(DVec3::new(axial.exp(), lateral.exp(), lateral.exp()));
        impose(&mut sim, f);
        let taus = kirchhoff(&sim);
        let eps_p = &sim.world.resource::<FieldTable>().columns["equivalent_plastic_strain"];
        for (i, t) in taus.iter().enumerate() {
            assert!((t.x_axis.x - tau).abs() < 1e-6 * tau, "particle {i}: tau_xx {} vs {tau} at e_p {e_p}", t.x_axis.x);
            for off in [t.y_axis.y, t.z_axis.z, t.y_axis.x, t.z_axis.x, t.z_axis.y] {
                assert!(off.abs() < 1e-6 * tau, "particle {i}: lateral or shear stress {off} at e_p {e_p}");
            }
            assert!((eps_p[i] - e_p).abs() < 1e-6 * e_p.max(1e-3), "particle {i}: eps_p {} vs {e_p}", eps_p[i]);
        }
        checked_plastic += (e_p > 0.0) as usize;
    }
    assert_eq!(checked_plastic, 20);
}

/// A rigid rotation of a plastically deformed body rotates its stress (tau -> R tau R^T) and
/// leaves the plastic strain as it was.
#[test]
fn rigid_rotation_of_a_plastic_state_rotates_stress_and_keeps_plastic_strain() {
    let mut sim = copper_block();
    let f1 = DMat3::from_cols_array(&[1.3, 0.05, 0.0, 0.2, 0.85, 0.02, 0.0, -0.03, 0.9]);
    impose(&mut sim, f1);
    let tau1 = kirchhoff(&sim);
    let eps1 = sim.world.resource::<FieldTable>().columns["equivalent_plastic_strain"].clone();
    assert!(eps1.iter().all(|&e| e > 0.05), "the first state should be plastic");
    let r = DMat3::from_axis_angle(DVec3::new(0.3, -1.0, 0.6).normalize(), 2.0);
    impose(&mut sim, r * f1);
    let tau2 = kirchhoff(&sim);
    let eps2 = &sim.world.resource::<FieldTable>().columns["equivalent_plastic_strain"];
    for i in 0..tau1.len() {
        let expected = r * tau1[i] * r.transpose();
        let err = (tau2[i] - expected).to_cols_array().iter().map(|x| x.abs()).fold(0.0, f64::max);
        assert!(err < 1e-9 * SIGMA_Y, "particle {i}: rotated stress off by {err} Pa");
        assert!((eps2[i] - eps1[i]).abs() < 1e-12, "particle {i}: plastic strain changed under rotation");
    }
}
