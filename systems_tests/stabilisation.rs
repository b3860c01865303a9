//! Zero-energy-mode control: zero for affine motion, and what it does to the checkerboard
//! mode that plain correspondence cannot see.

use crate::common::{STEEL, box_scene, sim};
use glam::{DMat3, DVec3};
use perimpact::correspondence::{Deformation, FamilyTable, GradientOffset, StabilisationStiffness};
use perimpact::material::{StVenantKirchhoff, stored_energy};
use perimpact::points::Points;
use perimpact::stabilisation::stabilisation_energy;

const CELLS: usize = 20;
const DX: f64 = 1e-3;

/// A quarter of the stable step: the checkerboard is the highest mode of the lattice, and
/// Verlet's energy error on a mode grows as (omega dt)^2 / 8.
fn block(stabilisation: &str) -> perimpact::Simulation {
    sim(&box_scene(STEEL, "steel", (CELLS, CELLS, CELLS), stabilisation, "Solver(end_time: 1.0, safety_factor: 0.25)"))
}

fn e_stab(sim: &perimpact::Simulation) -> f64 {
    let w = &sim.world;
    stabilisation_energy(
        w.resource::<FamilyTable>(),
        w.resource::<Points>(),
        w.resource::<Deformation>(),
        w.get_resource::<GradientOffset>(),
        w.get_resource::<perimpact::correspondence::CarriedDeformation>(),
        &w.resource::<StabilisationStiffness>().0,
    )
}

#[test]
fn stabilisation_leaves_affine_motion_untouched() {
    let a = DMat3::from_cols_array(&[1.01, 0.002, 0.0, -0.004, 0.995, 0.003, 0.001, 0.0, 1.02]);
    let forces = |stab: &str| {
        let mut sim = block(stab);
        let mut points = sim.world.resource_mut::<Points>();
        for i in 0..points.len() {
            points.position[i] = a * points.reference[i].x;
        }
        drop(points);
        sim.evaluate();
        let e = if stab.is_empty() { 0.0 } else { e_stab(&sim) };
        (sim.points().force.clone(), e)
    };
    let (plain, _) = forces("");
    let (stabilised, energy) = forces("stabilisation: Silling(coefficient: 1.0),");
    let scale = plain.iter().map(|f| f.length()).fold(0.0, f64::max);
    for (i, (p, s)) in plain.iter().zip(&stabilised).enumerate() {
        assert!((*p - *s).length() < 1e-10 * scale, "particle {i}: stabilisation changed an affine force");
    }
    // Stored energy of an affine state is round-off only (E ~ 1e-3 strain gives ~1e-2 J here).
    assert!(energy.abs() < 1e-12, "stabilisation energy {energy} J for an affine motion");
}

/// Displaces every particle by a (-1)^(i+j+k) e_z: in the interior, F sees nothing (pairs of
/// bonds +-xi see equal displacements), so plain correspondence has no restoring force.
fn excite_checkerboard(sim: &mut perimpact::Simulation, amplitude: f64) {
    let mut points = sim.world.resource_mut::<Points>();
    for i in 0..points.len() {
        let sign = parity(points.reference[i].x);
        points.position[i] = points.reference[i].x + DVec3::Z * (sign * amplitude);
    }
}

/// Interior particles: two horizons from every face, where families and their neighbours'
/// families are complete.
fn interior(sim: &perimpact::Simulation) -> Vec<usize> {
    let depth = 2.0 * 3.015 * DX;
    let size = CELLS as f64 * DX;
    let points = sim.points();
    (0..points.len())
        .filter(|&i| {
            let x = points.reference[i].x;
            x.cmpgt(DVec3::splat(depth)).all() && x.cmplt(DVec3::splat(size - depth)).all()
        })
        .collect()
}

fn parity(x: DVec3) -> f64 {
    let n = (x / DX - DVec3::splat(0.5)).round();
    if (n.x + n.y + n.z) as i64 % 2 == 0 { 1.0 } else { -1.0 }
}

/// The checkerboard component of the interior displacement: the mean of (-1)^(i+j+k) u_z.
/// Smooth motion (waves arriving from the surfaces) projects to nearly nothing on it.
fn checkerboard_amplitude(sim: &perimpact::Simulation, particles: &[usize]) -> f64 {
    let points = sim.points();
    let sum: f64 =
        particles.iter().map(|&i| parity(points.reference[i].x) * (points.position[i] - points.reference[i].x).z).sum();
    sum / particles.len() as f64
}

/// Documents the failure mode: without stabilisation the checkerboard is a zero-energy mode.
/// Interior particles feel no force at all, so the pattern is never resisted (it neither
/// oscillates nor decays; any excitation of it accumulates).
#[test]
fn without_stabilisation_the_checkerboard_costs_no_energy_in_the_interior() {
    let mut sim = block("");
    let amplitude = 1e-3 * DX;
    excite_checkerboard(&mut sim, amplitude);
    sim.evaluate();
    let inside = interior(&sim);
    assert!(!inside.is_empty());
    let points = sim.points();
    // A smooth strain of the same size (1e-3) would give forces of order E eps dx^2 = 200 N.
    let worst = inside.iter().map(|&i| points.force[i].length()).fold(0.0, f64::max);
    assert!(worst < 1e-6, "interior force {worst} N: the checkerboard should be invisible to F");
    // Over the 100 steps in which the stabilised pattern swings through zero (next test), the
    // unresisted one keeps its sign and nearly all of its size; what it loses is the surface
    // (where families are truncated and F does see it) reaching inwards.
    let mut smallest = f64::INFINITY;
    for _ in 0..10 {
        sim.run_steps(10);
        smallest = smallest.min(checkerboard_amplitude(&sim, &inside));
    }
    assert!(
        smallest > 0.9 * amplitude,
        "interior checkerboard fell to {smallest} from {amplitude} with no force on it"
    );
}

/// With the control on, the mode meets a restoring force, oscillates with bounded amplitude
/// over many periods, and the energy put into it stays accounted for.
#[test]
fn with_stabilisation_the_checkerboard_oscillates_bounded_and_conserves_energy() {
    let mut sim = block("stabilisation: Silling(coefficient: 1.0),");
    let amplitude = 1e-3 * DX;
    excite_checkerboard(&mut sim, amplitude);
    sim.evaluate();
    let inside = interior(&sim);
    {
        let points = sim.points();
        for &i in &inside {
            let u = points.position[i] - points.reference[i].x;
            assert!(points.force[i].dot(u) < 0.0, "particle {i}: the control should pull the pattern back");
        }
    }
    let total = |sim: &perimpact::Simulation| {
        sim.energy().kinetic + stored_energy::<StVenantKirchhoff>(&sim.world).unwrap() + e_stab(sim)
    };
    let e0 = total(&sim);
    let mut max_amplitude: f64 = 0.0;
    let mut min_amplitude = f64::INFINITY;
    // The checkerboard's own period here is a few tens of steps; 1000 steps is many periods.
    let mut worst_drift: f64 = 0.0;
    let mut first_swing = None;
    for block in 0..100 {
        sim.run_steps(10);
        let a = checkerboard_amplitude(&sim, &inside);
        max_amplitude = max_amplitude.max(a.abs());
        if a < 0.0 && first_swing.is_none() {
            first_swing = Some(10 * (block + 1));
        }
        min_amplitude = min_amplitude.min(a);
        worst_drift = worst_drift.max((total(&sim) - e0).abs() / e0);
    }
    assert!(max_amplitude < 1.5 * amplitude, "checkerboard grew to {max_amplitude} from {amplitude}");
    assert!(min_amplitude < -0.5 * amplitude, "the pattern should swing through zero, min {min_amplitude}");
    assert!(first_swing.is_some_and(|s| s <= 100), "first sign change after {first_swing:?} steps");
    assert!(worst_drift < 0.01, "kinetic + elastic + stabilisation energy drifted by {:.3} %", 100.0 * worst_drift);
}
