//! Damage through the engine: critical-stretch breaking against the stretch of each bond,
//! correspondence (K, F, forces, zero-energy control) seeing the broken bonds, Johnson-Cook
//! damage accumulated from the plastic strain, and the thesis' failure rule.

use crate::common::sim;
use bevy_ecs::system::RunSystemOnce;
use glam::{DMat3, DVec3};
use perimpact::correspondence::{Deformation, FamilyTable, StressTable, shape_tensor};
use perimpact::damage::{
    BondDamage, CriticalStretchBodies, JohnsonCookDamageBodies, ParticleFailure, PendingDamage, apply_failures,
    broken_bond_fraction,
};
use perimpact::material::{J2Plasticity, StVenantKirchhoff, stored_energy};
use perimpact::output::FieldTable;
use perimpact::points::{Constraints, Points};

const STEEL: &str = r#""steel": LinearElastic(density: 7850.0, youngs_modulus: 200e9, poisson_ratio: 0.3)"#;

fn block(material: &str, cells: usize, extra: &str) -> String {
    let side = cells as f64 * 1e-3;
    format!(
        r#"Scene(
    name: "damage",
    materials: {{ {material} }},
    bodies: [Body(name: "block", material: "{}", shape: Box(min: (0, 0, 0), max: ({side}, {side}, {side})),
        spacing: 0.001, horizon_factor: 3.015, {extra})],
    solver: Solver(end_time: 1.0),
    output: Output(vtu: false),
    probes: [BrokenBondFraction(name: "broken", body: "block")],
)"#,
        material.split('"').nth(1).unwrap()
    )
}

/// Copper as a J2 solid with linear hardening, for the damage paths.
const COPPER: &str = r#""copper": J2Plasticity(density: 8930.0, youngs_modulus: 117e9, poisson_ratio: 0.35, yield_stress: 400e6, hardening_modulus: 100e6)"#;

/// Holds every particle on the affine motion v = L X for the rest of the run.
fn prescribe_affine_motion(sim: &mut perimpact::Simulation, l: DMat3) {
    let n = sim.points().len();
    let velocities: Vec<DVec3> = (0..n).map(|i| l * sim.points().reference[i].x).collect();
    let mut c = sim.world.resource_mut::<Constraints>();
    c.points = (0..n as u32).collect();
    c.velocity = velocities.clone();
    c.mask = vec![true; n];
    sim.world.resource_mut::<Points>().velocity = velocities;
}

fn impose(sim: &mut perimpact::Simulation, f: DMat3, offset: impl Fn(DVec3) -> DVec3) {
    let mut points = sim.world.resource_mut::<Points>();
    for i in 0..points.len() {
        let x = points.reference[i].x;
        points.position[i] = f * x + offset(x);
        points.velocity[i] = DVec3::ZERO;
    }
    drop(points);
    sim.evaluate();
}

fn stretch_of(points: &Points, i: usize, j: usize) -> f64 {
    (points.position[j] - points.position[i]).length() / (points.reference[j].x - points.reference[i].x).length() - 1.0
}

/// Under a uniaxial stretch lambda along x a bond along n has stretch
/// sqrt(lambda^2 n_x^2 + n_y^2 + n_z^2) - 1 (closed form): exactly those above s0 break, both
/// copies of each bond together, and the damage field and probe count what broke.
#[test]
fn critical_stretch_breaks_exactly_the_bonds_stretched_past_it() {
    let s0 = 0.01;
    let mut sim = sim(&block(STEEL, 8, &format!("damage: [CriticalStretch(critical_stretch: {s0})]")));
    let lambda = 1.012;
    impose(&mut sim, DMat3::from_diagonal(DVec3::new(lambda, 1.0, 1.0)), |_| DVec3::ZERO);
    let fam = &sim.world.resource::<FamilyTable>().0;
    let points = sim.world.resource::<Points>();
    let (mut broken, mut intact) = (0, 0);
    for i in 0..fam.rows() {
        for b in fam.row(i) {
            let j = fam.neighbours[b] as usize;
            let xi = points.reference[j].x - points.reference[i].x;
            let n = xi / xi.length();
            let expected = (lambda * lambda * n.x * n.x + n.y * n.y + n.z * n.z).sqrt() - 1.0;
            assert!((stretch_of(points, i, j) - expected).abs() < 1e-12);
            let reverse = fam.reverse_slot(i as u32, j as u32).unwrap();
            assert_eq!(fam.weight[b] == 0.0, fam.weight[reverse] == 0.0, "bond {i}-{j} broken one way only");
            if expected > s0 {
                assert_eq!(fam.weight[b], 0.0, "bond {i}-{j} at stretch {expected} survived s0 = {s0}");
                broken += 1;
            } else {
                assert!(fam.weight[b] > 0.0, "bond {i}-{j} at stretch {expected} broke under s0 = {s0}");
                intact += 1;
            }
        }
    }
    assert!(broken > 0 && intact > 0, "the stretch must break some bonds and keep others");
    // The damage field is the broken share of each particle's initial weight; the probe is the
    // body's share, computed here from the table independently.
    let bonds = sim.world.resource::<BondDamage>();
    let fields = sim.world.resource::<FieldTable>();
    let (mut w0_total, mut broken_total) = (0.0, 0.0);
    for i in 0..fam.rows() {
        let w0: f64 = bonds.initial_weight[i];
        let now: f64 = fam.row(i).map(|b| fam.weight[b] as f64).sum();
        assert!((fields.columns["damage"][i] - (1.0 - now / w0)).abs() < 1e-12);
        w0_total += w0;
        broken_total += w0 - now;
    }
    let fraction = broken_total / w0_total;
    assert!((sim.probe("broken").unwrap() - fraction).abs() < 1e-12);
    assert!((broken_bond_fraction(bonds, 0..fam.rows()) - fraction).abs() < 1e-12);
}

/// With compression toughening s0 = s00 - alpha s_min, a compressed particle (s_min < 0)
/// holds bonds that the plain law breaks: the threshold is the previous step's.
#[test]
fn compression_raises_the_critical_stretch_from_the_next_step_on() {
    let (s00, alpha) = (0.01, 0.25);
    let mut sim = sim(&block(STEEL, 6, &format!("damage: [CriticalStretch(critical_stretch: {s00}, alpha: {alpha})]")));
    // Step 1: compression by 4 % along x: s_min = -0.04, so s0 becomes s00 + alpha 0.04 = 0.02.
    impose(&mut sim, DMat3::from_diagonal(DVec3::new(0.96, 1.0, 1.0)), |_| DVec3::ZERO);
    let intact =
        |sim: &perimpact::Simulation| sim.world.resource::<FamilyTable>().0.weight.iter().filter(|w| **w > 0.0).count();
    let all = intact(&sim);
    assert_eq!(all, sim.world.resource::<FamilyTable>().0.bonds(), "compression breaks nothing");
    // Step 2: tension of 1.5 % along y, above s00 but below the toughened 0.02: nothing breaks.
    impose(&mut sim, DMat3::from_diagonal(DVec3::new(1.0, 1.015, 1.0)), |_| DVec3::ZERO);
    assert_eq!(intact(&sim), all, "toughened bonds broke");
    // Step 3: the threshold has fallen back (s_min of step 2 is ~0), so the same stretch breaks.
    impose(&mut sim, DMat3::from_diagonal(DVec3::new(1.0, 1.015, 1.0)), |_| DVec3::ZERO);
    assert!(intact(&sim) < all, "the plain threshold must break bonds at 1.5 %");
}

/// A block pre-cracked along x = 3 mm (its crossing bonds broken by a rigid separation of the
/// halves) then stretched homogeneously: K is rebuilt from the intact bonds, so every particle
/// still gets F = A exactly (the correspondence patch test survives damage), and moving the
/// halves apart rigidly costs no force at all, with or without the zero-energy control. The
/// families are refitted (`family_change: Refit`): kept, the particles at the cut would carry
/// the stretch their cut bonds had when they broke (see the test after this one).
#[test]
fn correspondence_sees_broken_bonds_in_k_f_forces_and_stabilisation() {
    for extra in ["", "stabilisation: Some(Silling(coefficient: 1.0)),"] {
        let law = format!("{extra} family_change: Refit, damage: [CriticalStretch(critical_stretch: 0.05)]");
        let mut sim = sim(&block(STEEL, 6, &law));
        let apart = |x: DVec3| if x.x > 0.003 { DVec3::new(2e-3, 0.0, 0.0) } else { DVec3::ZERO };
        impose(&mut sim, DMat3::IDENTITY, apart);
        // Bonds broken at the end of a step take effect from the next force evaluation on.
        sim.evaluate();
        let fam = sim.world.resource::<FamilyTable>().0.clone();
        let points = sim.world.resource::<Points>().clone();
        let crossing = |i: usize, j: usize| (points.reference[i].x.x > 0.003) != (points.reference[j].x.x > 0.003);
        for i in 0..fam.rows() {
            for b in fam.row(i) {
                let j = fam.neighbours[b] as usize;
                assert_eq!(fam.weight[b] == 0.0, crossing(i, j), "only the bonds across the cut break");
            }
        }
        let failure = sim.world.resource::<ParticleFailure>();
        assert_eq!(failure.count(), 0, "a half-space family is not degenerate");
        // K^-1 from the intact bonds.
        let deformation = sim.world.resource::<Deformation>();
        for i in 0..fam.rows() {
            let k = shape_tensor(&fam, &points, i);
            let err = (deformation.k_inv[i] * k - DMat3::IDENTITY)
                .to_cols_array()
                .iter()
                .map(|x| x.abs())
                .fold(0.0, f64::max);
            assert!(err < 1e-10, "K^-1 of row {i} is not that of its intact family ({err})");
        }
        // The separated halves feel no force: no bond spans the gap any more.
        let force = sim.world.resource::<Points>().force.iter().map(|f| f.length()).fold(0.0, f64::max);
        let scale = 200e9 * 1e-6 * 1e-3; // E x dx^2 x 1e-3 strain: a small-strain force.
        assert!(force < 1e-9 * scale, "rigidly separated halves feel {force} N {extra}");
        // Affine stretch of each half: F = A exactly everywhere.
        let a = DMat3::from_cols_array(&[1.01, 0.002, 0.0, -0.003, 0.995, 0.001, 0.0, 0.004, 1.002]);
        impose(&mut sim, a, apart);
        let f = &sim.world.resource::<Deformation>().f;
        for (i, fi) in f.iter().enumerate() {
            let err = (*fi - a).to_cols_array().iter().map(|x| x.abs()).fold(0.0, f64::max);
            assert!(err < 1e-12, "F of particle {i} off by {err} after the cut {extra}");
        }
    }
}

/// Cuts every bond of row `i` to the particles with a larger x and applies the change as the
/// damage stage does (both directions cut, the rows touched rebuilt).
fn cut_one_side(sim: &mut perimpact::Simulation, i: usize) {
    let touched: Vec<u32> = {
        let points = sim.world.resource::<Points>().clone();
        let mut families = sim.world.resource_mut::<FamilyTable>();
        let fam = &mut families.0;
        let mut touched = vec![i as u32];
        for b in fam.row(i) {
            let j = fam.neighbours[b];
            if points.reference[j as usize].x.x > points.reference[i].x.x {
                fam.weight[b] = 0.0;
                let back = fam.reverse_slot(i as u32, j).unwrap();
                fam.weight[back] = 0.0;
                touched.push(j);
            }
        }
        touched
    };
    sim.world.resource_mut::<PendingDamage>().touched.extend(touched);
    sim.world.run_system_once(apply_failures).unwrap();
}

/// A family that loses bonds in a non-uniform deformation (u_x = c x^2, strain 2 c x up to
/// 1.2 %): refitted to the remaining half of its family, the particle's F jumps by about
/// c delta / 2 = 1.5e-3 (the one-sided least-squares fit of a curved field: the half family's
/// centroid sits about delta / 4 off the particle) with no motion at all, and the stored
/// energy with it; kept (the default), F and the stored energy do not move, and the forces
/// stay the gradient of that energy: released, the block vibrates with kinetic plus stored
/// energy equal to the stored energy before the cut to the leapfrog's own error (1.7e-3 on
/// the same block left uncut, at this step).
#[test]
fn a_family_that_loses_bonds_keeps_its_gradient_and_the_energy() {
    let c = 1.0; // 1/m: u_x = c x^2 over a 6 mm block.
    let run = |family_change: &str| {
        let law = format!("family_change: {family_change}, damage: [CriticalStretch(critical_stretch: 10.0)]");
        // A short step, so the leapfrog's own energy error on the block's fastest modes
        // ((omega dt)^2 / 8) stays small against what a jump would show.
        let src = block(STEEL, 6, &law).replace("Solver(end_time: 1.0)", "Solver(end_time: 1.0, safety_factor: 0.1)");
        let mut sim = sim(&src);
        impose(&mut sim, DMat3::IDENTITY, |x| DVec3::new(c * x.x * x.x, 0.0, 0.0));
        let centre = DVec3::splat(0.0025);
        let i = (0..sim.points().len())
            .min_by(|&a, &b| {
                let d = |k: usize| (sim.points().reference[k].x - centre).length();
                d(a).total_cmp(&d(b))
            })
            .unwrap();
        let f_before = sim.world.resource::<Deformation>().f.clone();
        let w_before = stored_energy::<StVenantKirchhoff>(&sim.world).unwrap();
        cut_one_side(&mut sim, i);
        sim.evaluate();
        let f_after = sim.world.resource::<Deformation>().f.clone();
        let jump =
            f_before.iter().zip(&f_after).map(|(a, b)| (*a - *b).abs().to_cols_array()).flatten().fold(0.0, f64::max);
        let w_after = stored_energy::<StVenantKirchhoff>(&sim.world).unwrap();
        // Released from rest: kinetic + stored against the stored energy before the cut.
        let mut worst: f64 = 0.0;
        for _ in 0..40 {
            sim.run_steps(25);
            let e = sim.energy().kinetic + stored_energy::<StVenantKirchhoff>(&sim.world).unwrap();
            worst = worst.max((e - w_before).abs() / w_before);
        }
        (jump, (w_after - w_before) / w_before, worst, sim.energy().kinetic / w_before)
    };
    let (jump, w_change, drift, kinetic) = run("KeepGradient");
    println!(
        "kept: jump {jump:.2e}, stored energy change {w_change:.2e}, energy drift {drift:.2e}, kinetic/W0 {kinetic:.2e}"
    );
    assert!(jump < 1e-12, "F moved by {jump:e} when the family changed");
    assert!(w_change.abs() < 1e-10, "the stored energy moved by {w_change:e} of itself");
    assert!(kinetic > 1e-3, "the block should be vibrating: kinetic/W0 = {kinetic:e}");
    assert!(drift < 3e-3, "kinetic + stored energy drifted by {drift:e} of the stored energy");
    // The control: refitted, F jumps by ~ c delta / 2 at the cut particle and the energy moves.
    let (jump, w_change, _, _) = run("Refit");
    println!("refitted: jump {jump:.2e}, stored energy change {w_change:.2e}");
    let delta = 3.015e-3;
    assert!(jump > 0.3 * c * delta && jump < c * delta, "the refitted F should jump by ~ c delta / 2: {jump:e}");
    assert!(w_change.abs() > 1e-4, "the refit should change the stored energy: {w_change:e}");
}

/// Johnson-Cook damage with d2 = d4 = d5 = 0 has the constant failure strain d1, so on a
/// homogeneous path D = eps_p / d1 exactly; at D >= 0.99 the thesis rule fails the particle:
/// all bonds cut, stress zero, and it keeps moving with its velocity.
#[test]
fn johnson_cook_damage_accumulates_plastic_strain_and_fails_at_the_threshold() {
    let d1 = 0.05;
    let law = format!("damage: [JohnsonCook(d1: {d1}, d2: 0.0, d3: 0.0)]");
    let mut sim = sim(&block(COPPER, 6, &law));
    // Every particle moves with v = rate X_x e_x: the motion is affine, F = diag(1 + rate t, 1, 1).
    prescribe_affine_motion(&mut sim, DMat3::from_diagonal(DVec3::new(2000.0, 0.0, 0.0)));
    let mut failed_at = None;
    for step in 0..20_000 {
        sim.step();
        let damage = sim.world.resource::<JohnsonCookDamageBodies>().damage.clone();
        let failure = sim.world.resource::<ParticleFailure>();
        if failure.count() > 0 {
            failed_at = Some(step);
            assert_eq!(failure.count(), sim.points().len(), "a homogeneous path fails every particle at once");
            assert!(damage.iter().all(|d| *d >= 0.99 && *d < 0.99 + 0.01), "failure at D = 0.99: {:?}", &damage[..3]);
            break;
        }
        // D is summed from increments, eps_p / d1 formed once: they agree to round-off.
        let quantities = sim.world.resource::<perimpact::material_points::PointQuantities>();
        let eps_p = quantities.get(perimpact::material::quantity::EQUIVALENT_PLASTIC_STRAIN).expect("JC reads it");
        for (d, e) in damage.iter().zip(eps_p) {
            assert!((d - e / d1).abs() <= 1e-10 * (1.0 + d), "D = {d} but eps_p / d1 = {}", e / d1);
        }
    }
    let failed_at = failed_at.expect("the particles must fail by 20,000 steps");
    assert!(failed_at > 10, "failure must take a plastic path, not happen at once");
    // Failed: every bond cut, no stress, and still moving with the prescribed motion.
    let before: Vec<DVec3> = sim.points().position.clone();
    sim.step();
    assert!(sim.world.resource::<FamilyTable>().0.weight.iter().all(|w| *w == 0.0));
    assert!(sim.world.resource::<StressTable>().p.iter().all(|p| *p == DMat3::ZERO));
    // Carrying no stress, they store no energy: the plastic strain they keep is no elastic
    // strain at the F = I they see (read as one, it was 1/2 E eps_p^2 per unit volume).
    assert_eq!(stored_energy::<J2Plasticity>(&sim.world), Some(0.0));
    let moved = sim.points().position.iter().zip(&before).filter(|(a, b)| a != b).count();
    assert!(moved > sim.points().len() / 2, "failed particles must keep moving");
    assert!(sim.points().position.iter().all(|x| x.is_finite()));
}

/// A particle whose family is cut below what spans 3D fails (thesis rule, extended to a family
/// that can no longer give F): here one corner particle is pulled away so all its bonds
/// break; it fails, carries no stress, its F is the identity, and no other particle fails.
#[test]
fn a_particle_left_without_a_usable_family_fails_and_carries_no_stress() {
    let mut sim = sim(&block(STEEL, 6, "damage: [CriticalStretch(critical_stretch: 0.05)]"));
    let corner = (0..sim.points().len()).find(|&i| sim.points().reference[i].x.length() < 1e-3).unwrap();
    let pull = move |x: DVec3| if x.length() < 1e-3 { DVec3::new(-5e-3, -5e-3, -5e-3) } else { DVec3::ZERO };
    impose(&mut sim, DMat3::IDENTITY, pull);
    sim.evaluate();
    let failure = sim.world.resource::<ParticleFailure>();
    assert_eq!(failure.list, vec![corner as u32], "only the isolated corner fails");
    assert_eq!(sim.world.resource::<StressTable>().p[corner], DMat3::ZERO);
    assert_eq!(sim.world.resource::<Deformation>().f[corner], DMat3::IDENTITY);
    assert!(sim.world.resource::<Deformation>().k_inv[corner] == DMat3::ZERO);
    assert!(sim.points().force.iter().all(|f| f.is_finite()));
}

/// Runs a block of 4340-like steel with Johnson-Cook damage (the 4340 set of Johnson & Cook
/// 1985, whose failure strain depends on the triaxiality) along the prescribed affine motion
/// v = L X for `steps` steps; returns the damage and the last stress table.
fn prescribed_jc_path(extra: &str, law_options: &str, l: DMat3, steps: usize) -> (Vec<f64>, Vec<DMat3>) {
    let steel = r#""steel": J2Plasticity(density: 7850.0, youngs_modulus: 200e9, poisson_ratio: 0.3, yield_stress: 800e6, hardening_modulus: 500e6)"#;
    let law = format!("damage: [JohnsonCook(d1: 0.05, d2: 3.44, d3: -2.12{law_options})], {extra}");
    // One fixed step for every variant, so that all cover the same path in the same time
    // (viscosity would otherwise shorten the stable step).
    let scene = block(steel, 6, &law).replace("Solver(end_time: 1.0)", "Solver(end_time: 1.0, time_step: 2e-8)");
    let mut sim = sim(&scene);
    prescribe_affine_motion(&mut sim, l);
    for _ in 0..steps {
        sim.step();
    }
    let damage = sim.world.resource::<JohnsonCookDamageBodies>().damage.clone();
    (damage, sim.world.resource::<StressTable>().p.clone())
}

/// Compression at 3000 /s with shear: plastic flow at a negative triaxiality, in the range where
/// the bulk viscosity acts (tr D < 0).
fn compressive_shear() -> DMat3 {
    DMat3::from_cols(DVec3::new(-1000.0, 0.0, 0.0), DVec3::new(0.0, -1000.0, 0.0), DVec3::new(3000.0, 0.0, -1000.0))
}

/// The triaxiality of Johnson-Cook damage is that of the equilibrium stress (thesis eq. 2.6):
/// on the same prescribed motion, artificial viscosity (which adds its own stress, here tens of
/// MPa of shear and bulk stress) leaves the damage bit for bit as it is without it.
#[test]
fn johnson_cook_triaxiality_is_taken_from_the_equilibrium_stress_not_the_viscous_one() {
    let steps = 1000;
    let (plain, plain_stress) = prescribed_jc_path("", "", compressive_shear(), steps);
    let (viscous, viscous_stress) = prescribed_jc_path(
        "viscosity: Viscosity(newtonian: 2e4, linear: 0.5, quadratic: 2.0),",
        "",
        compressive_shear(),
        steps,
    );
    // The viscous stress is really there (2 eta |D| = 60 MPa of shear, q = 70 MPa of pressure)...
    let added = plain_stress
        .iter()
        .zip(&viscous_stress)
        .map(|(p, v)| (*v - *p).to_cols_array().iter().map(|x| x.abs()).fold(0.0, f64::max))
        .fold(0.0, f64::max);
    assert!(added > 3e7, "the viscous stress must be large for this test to mean anything: {added:e} Pa");
    // ...the path is plastic and damages (at this negative triaxiality the 4340 failure
    // strain is about 10, so D is small, but every bit of it depends on sigma*)...
    assert!(plain.iter().all(|d| *d > 1e-5), "the path must damage: {:?}", &plain[..3]);
    // ...and the damage does not see it.
    assert_eq!(plain, viscous, "Johnson-Cook damage read the viscous stress");
}

/// On a homogeneous path the family-averaged stress is the stress itself (the weights are
/// normalised), so `FamilyAverage` gives the damage of `Local` to round-off.
#[test]
fn family_averaged_triaxiality_equals_the_local_one_in_a_uniform_field() {
    let (local, _) = prescribed_jc_path("", "", compressive_shear(), 1000);
    let (averaged, _) = prescribed_jc_path("", ", triaxiality: FamilyAverage", compressive_shear(), 1000);
    assert!(local.iter().all(|d| *d > 1e-5));
    for (a, b) in local.iter().zip(&averaged) {
        assert!((a - b).abs() < 1e-10 * a, "local {a} averaged {b}");
    }
}

/// The regularised rule: with a fracture energy G_f, D reaching the threshold starts failure,
/// and the particle fails once it has dissipated G_f / horizon of plastic work per unit volume
/// since (the crack band of Hillerborg, one horizon wide). On a homogeneous stretch, the step of
/// failure is the first at which the work summed independently here, sigma_vm d eps_p with the
/// stress the engine holds, reaches G_f / (3.015 mm); the plastic strain that takes is that work
/// over the Cauchy flow stress ((400 MPa yield + 100 MPa hardening x eps_p) / J).
#[test]
fn johnson_cook_with_a_fracture_energy_fails_after_its_band_energy_is_dissipated() {
    let d1 = 0.05;
    let energy = 30e3;
    let horizon = 3.015e-3;
    let law = format!("damage: [JohnsonCook(d1: {d1}, d2: 0.0, d3: 0.0, fracture_energy: {energy})]");
    let mut sim = sim(&block(COPPER, 6, &law));
    prescribe_affine_motion(&mut sim, DMat3::from_diagonal(DVec3::new(2000.0, 0.0, 0.0)));
    let eps_p_of = |sim: &perimpact::Simulation| {
        let q = sim.world.resource::<perimpact::material_points::PointQuantities>();
        q.get(perimpact::material::quantity::EQUIVALENT_PLASTIC_STRAIN).unwrap()[0]
    };
    let (mut work, mut initiated_at, mut last_eps_p) = (0.0, None::<f64>, 0.0);
    let mut failed = false;
    for _ in 0..40_000 {
        sim.step();
        let eps_p = eps_p_of(&sim);
        let damage = sim.world.resource::<JohnsonCookDamageBodies>().damage[0];
        if sim.world.resource::<ParticleFailure>().count() > 0 {
            let sigma = perimpact::math::cauchy(
                &sim.world.resource::<StressTable>().p[0],
                &sim.world.resource::<Deformation>().f[0],
            );
            work += perimpact::math::von_mises(&sigma) * (eps_p - last_eps_p);
            assert!(work >= energy / horizon, "failed with {work} J/m^3 of {} dissipated", energy / horizon);
            let start = initiated_at.expect("failure must come after initiation");
            // The law's flow stress is a Kirchhoff stress; the Cauchy one is it over J.
            let j = sim.world.resource::<Deformation>().f[0].determinant();
            let flow = (400e6 + 100e6 * eps_p) / j;
            let expected = energy / horizon / flow;
            assert!(
                ((eps_p - start) - expected).abs() < 0.05 * expected,
                "plastic strain after initiation {} against G/(delta sigma) = {expected}",
                eps_p - start
            );
            failed = true;
            break;
        }
        if initiated_at.is_some() {
            let sigma = perimpact::math::cauchy(
                &sim.world.resource::<StressTable>().p[0],
                &sim.world.resource::<Deformation>().f[0],
            );
            work += perimpact::math::von_mises(&sigma) * (eps_p - last_eps_p);
            assert!(work < energy / horizon, "still intact with {work} J/m^3 dissipated");
        } else if damage >= 0.99 {
            initiated_at = Some(eps_p);
        }
        last_eps_p = eps_p;
    }
    assert!(failed, "the particles must fail");
    assert!(
        initiated_at.unwrap() < 0.0496 && initiated_at.unwrap() > 0.049,
        "initiation at D = 0.99: eps_p {initiated_at:?}"
    );
}

/// How many entries of two tables differ (bitwise, but for NaN, which none of these holds).
fn differing<T: PartialEq>(a: &[T], b: &[T]) -> usize {
    a.len().abs_diff(b.len()) + a.iter().zip(b).filter(|(x, y)| x != y).count()
}

/// Judging critical stretch inside PMB's force walk (`bond_pass`) must not change which bond
/// breaks when: the shipped brittle disk, coarsened to 0.8 mm (1,500 particles) so it runs in
/// seconds, is run with the verdicts fused and with the separate walk the engine had before, and
/// the bond tables, thresholds and positions must agree bit for bit all along, through the
/// indenter's projections (which move particles between the force walk and the verdicts).
#[test]
fn critical_stretch_judged_in_the_force_walk_breaks_the_same_bonds_at_the_same_steps() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/brittle_disk.ron");
    let text = std::fs::read_to_string(path).expect("shipped scene");
    let src = text.replace("spacing: 0.0004", "spacing: 0.0008").replacen(
        "output: Output(",
        "output: Output(vtu: false, ",
        1,
    );
    assert_ne!(src, text);
    let (mut fused, mut separate) = (sim(&src), sim(&src));
    separate.world_mut().resource_mut::<CriticalStretchBodies>().separate_walk = true;
    let weights = |s: &perimpact::Simulation| s.world().resource::<FamilyTable>().0.weight.clone();
    let broken = |s: &perimpact::Simulation| weights(s).iter().filter(|w| **w == 0.0).count();
    for _ in 0..12 {
        fused.run_steps(40);
        separate.run_steps(40);
        let step = fused.clock().step;
        let thresholds = |s: &perimpact::Simulation| s.world().resource::<CriticalStretchBodies>().threshold.clone();
        let (w, t) =
            (differing(&weights(&fused), &weights(&separate)), differing(&thresholds(&fused), &thresholds(&separate)));
        let p = differing(&fused.points().position, &separate.points().position);
        assert!(w == 0 && t == 0 && p == 0, "step {step}: {w} bond weights, {t} thresholds, {p} positions differ");
    }
    // Not an empty comparison: the indenter has cracked the disk.
    assert!(broken(&fused) > 1000, "{} bonds broken", broken(&fused));
}
