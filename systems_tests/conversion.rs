//! Failing finite elements become peridynamic particles (issue 14).

use crate::common::sim;
use glam::DVec3;
use perimpact::Simulation;
use perimpact::fe::FeBodies;
use perimpact::fe::conversion::Conversion;
use perimpact::points::Bodies;

/// A copper bar (thesis table 5.1 J2, 12 mm long, 3.2 mm radius, tet10 of 1.6 mm) at `speed`
/// onto a rigid wall, with particle contact and conversion when `criteria` hold.
fn bar(speed: f64, criteria: &str) -> String {
    format!(
        r#"Scene(
    name: "converting_bar",
    materials: {{ "copper": J2Plasticity(density: 8930.0, youngs_modulus: 117e9, poisson_ratio: 0.35,
        yield_stress: 400e6, hardening_modulus: 100e6) }},
    bodies: [Body(name: "bar", material: "copper", elements: Tet10, spacing: 0.0016,
        shape: Cylinder(base: (0.0, 0.0, 0.0002), axis: (0.0, 0.0, 0.012), radius: 0.0032),
        initial_velocity: [Uniform((0.0, 0.0, -{speed}))],
        conversion: ToParticles(when: [{criteria}]))],
    walls: [Wall(name: "wall", point: (0.0, 0.0, 0.0), normal: (0.0, 0.0, 1.0), restitution: 0.0)],
    contact: Contact(),
    solver: Solver(end_time: 20e-6, safety_factor: 0.5),
    output: Output(vtu: false),
)"#
    )
}

/// Mass, linear momentum and angular momentum about the origin of every point.
fn totals(sim: &Simulation) -> (f64, DVec3, DVec3) {
    let p = sim.points();
    (0..p.len()).fold((0.0, DVec3::ZERO, DVec3::ZERO), |(m, q, l), i| {
        let mv = p.velocity[i] * p.mass[i];
        (m + p.mass[i], q + mv, l + p.position[i].cross(mv))
    })
}

/// One conversion event, made by hand on a bar in flight and spinning (so every node has its
/// own velocity): the elements' mass goes over exactly, and their linear and angular momentum
/// to round-off (1e-12 and 1e-10 of the totals, the issue's bounds), the elements and their
/// unused nodes leave, and four particles per element join the bar's particle body.
#[test]
fn a_conversion_event_keeps_mass_momentum_and_angular_momentum() {
    let mut sim = sim(&bar(100.0, "MinStretch(0.5)"));
    {
        let mut points = sim.world.resource_mut::<perimpact::points::Points>();
        for i in 0..points.len() {
            let x = points.position[i];
            points.velocity[i] += DVec3::new(0.0, 0.0, 3000.0).cross(x) + DVec3::new(5.0 * x.y / 0.003, 0.0, 0.0);
        }
    }
    for _ in 0..5 {
        sim.step();
    }
    let (elements, nodes) = {
        let fe = &sim.world.resource::<FeBodies>().0[0];
        (fe.elements(), fe.nodes.len())
    };
    let before = totals(&sim);
    let chosen: Vec<u32> = (0..40).collect();
    let time = sim.clock().time;
    perimpact::conversion::convert_elements(&mut sim, 0, &chosen, time);
    let after = totals(&sim);
    assert!((after.0 - before.0).abs() <= 1e-14 * before.0, "mass {} -> {}", before.0, after.0);
    let scale_p = before.1.length().max(1e-300);
    assert!((after.1 - before.1).length() <= 1e-12 * scale_p, "momentum {} -> {}", before.1, after.1);
    let scale_l = before.2.length();
    assert!((after.2 - before.2).length() <= 1e-10 * scale_l, "angular momentum {} -> {}", before.2, after.2);
    let fe = &sim.world.resource::<FeBodies>().0[0];
    assert_eq!(fe.elements(), elements - 40);
    assert!(fe.nodes.len() < nodes, "nodes only the converted elements used are retired");
    let bodies = sim.world.resource::<Bodies>();
    let (_, particles) = bodies.by_name("bar.particles").expect("the particle body");
    assert_eq!(particles.points.len(), 160);
    assert_eq!(sim.world.resource::<Conversion>().bodies[0].converted_elements, 40);
    // Every node left is used by an element that stays.
    let used: std::collections::BTreeSet<u32> = fe.connectivity.iter().copied().collect();
    assert_eq!(used.len(), fe.nodes.len());
    assert!(used.iter().all(|n| fe.nodes.contains(&(*n as usize))));
}

#[test]
#[ignore]
fn debug_conversion_run() {
    let src = std::fs::read_to_string("/tmp/conv/bar.ron").unwrap();
    let mut sim = sim(&src);
    for step in 0..60 {
        let before = sim.world.resource::<Conversion>().bodies[0].converted_elements;
        sim.step();
        let after = sim.world.resource::<Conversion>().bodies[0].converted_elements;
        let d = sim.world.resource::<perimpact::correspondence::Deformation>();
        let p = sim.points();
        let bad_k = d.k_inv.iter().position(|k| !k.is_finite());
        let bad_f = d.f.iter().position(|k| !k.is_finite());
        let bad_v = p.reference.iter().position(|r| !r.volume.is_finite() || r.volume < 0.0);
        let zero_k = sim.world.resource::<Bodies>().by_name("bar.particles").map(|(_, b)| b.points.clone().filter(|&i| d.k_inv[i] == glam::DMat3::ZERO).count());
        let c = sim.world.resource::<perimpact::correspondence::CarriedDeformation>();
        let bad_c = c.pull.iter().position(|k| !k.is_finite());
        eprintln!("step {step}: converted {before}->{after} bad k {bad_k:?} f {bad_f:?} vol {bad_v:?} zero_k {zero_k:?} pull {bad_c:?} rows {:?}", c.rows);
        if bad_f.is_some() { break; }
    }
}
