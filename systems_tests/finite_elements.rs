//! Finite-element bodies in the engine (issue 6): patch tests, masses, wave speed, energy,
//! erosion, output and the schedule, all through scenes.

use crate::common::sim;
use glam::{DMat3, DVec3};
use perimpact::correspondence::{Deformation, StressTable};
use perimpact::fe::{FeBodies, TetKind};
use perimpact::points::{Bodies, Points};
use perimpact::sim::Simulation;

const STEEL: &str = r#""steel": LinearElastic(density: 7850.0, youngs_modulus: 200e9, poisson_ratio: 0.3)"#;

/// One FE box body of steel, `elements` of size `h`, with extra body fields and a solver.
fn fe_box(kind: &str, size: (f64, f64, f64), h: f64, extra: &str, solver: &str) -> String {
    format!(
        r#"Scene(
    name: "fe",
    materials: {{ {STEEL} }},
    bodies: [Body(
        name: "block",
        material: "steel",
        shape: Box(min: (0.0, 0.0, 0.0), max: ({}, {}, {})),
        spacing: {h},
        elements: {kind},
        {extra}
    )],
    solver: {solver},
    output: Output(vtu: false),
)"#,
        size.0, size.1, size.2
    )
}

/// Reference position of every quadrature point of the first FE body, in row order.
fn quadrature_positions(sim: &Simulation) -> Vec<(usize, DVec3)> {
    let fe = &sim.world.resource::<FeBodies>().0[0];
    let points = sim.points();
    let nn = fe.kind.nodes();
    let rule = fe.kind.quadrature();
    let mut out = Vec::new();
    for e in 0..fe.elements() {
        let nodes = &fe.connectivity[e * nn..(e + 1) * nn];
        for (q, qp) in rule.iter().enumerate() {
            let n = fe.kind.shape(qp.barycentric);
            let x = nodes.iter().zip(&n).fold(DVec3::ZERO, |s, (a, w)| s + points.reference[*a as usize].x * *w);
            out.push((fe.rows.start + e * rule.len() + q, x));
        }
    }
    out
}

/// Sets every node to y = phi(X) and evaluates the state without moving.
fn deform(sim: &mut Simulation, phi: impl Fn(DVec3) -> DVec3) {
    let mut points = sim.world.resource_mut::<Points>();
    for i in 0..points.len() {
        let x = points.reference[i].x;
        points.position[i] = phi(x);
    }
    sim.evaluate();
}

fn max_abs(m: DMat3) -> f64 {
    m.to_cols_array().iter().map(|e| e.abs()).fold(0.0, f64::max)
}

/// Quadratic patch test: nodes placed on any quadratic deformation y = X + u(X) give, at every
/// quadrature point of every tet10 of a mesh, F = I + grad u exactly (round-off only), because
/// the quadratic shape functions span the field.
#[test]
fn tet10_mesh_reproduces_a_quadratic_field_exactly() {
    let mut sim = sim(&fe_box("Tet10", (0.004, 0.003, 0.002), 0.001, "", "Solver(end_time: 1e-6)"));
    let (a, b) = (30.0, -20.0);
    let u = |x: DVec3| DVec3::new(a * x.x * x.y + 0.01 * x.z, b * x.z * x.z, a * x.x * x.x - b * x.y * x.z);
    // Columns du/dX, du/dY, du/dZ.
    let grad_u = |x: DVec3| {
        DMat3::from_cols(
            DVec3::new(a * x.y, 0.0, 2.0 * a * x.x),
            DVec3::new(a * x.x, 0.0, -b * x.z),
            DVec3::new(0.01, 2.0 * b * x.z, -b * x.y),
        )
    };
    deform(&mut sim, |x| x + u(x));
    let f = &sim.world.resource::<Deformation>().f;
    let positions = quadrature_positions(&sim);
    assert!(!positions.is_empty());
    for (row, x) in positions {
        let err = max_abs(f[row] - (DMat3::IDENTITY + grad_u(x)));
        assert!(err < 1e-12, "F off by {err} at the quadrature point {x}");
    }
}

/// Linear patch test for both kinds: an affine deformation gives exactly the same stress at
/// every quadrature point and no net force on any interior node (the uniform stress is in
/// equilibrium), to round-off against the nodal force scale |P| h^2.
#[test]
fn linear_field_gives_exactly_uniform_stress_and_no_interior_force() {
    let a = DMat3::from_cols_array(&[1.002, 0.0004, -0.0003, 0.0005, 0.998, 0.0001, -0.0002, 0.0004, 1.001]);
    for kind in ["Tet4", "Tet10"] {
        let h = 0.001;
        let mut sim = sim(&fe_box(kind, (0.004, 0.004, 0.004), h, "", "Solver(end_time: 1e-6)"));
        deform(&mut sim, |x| a * x + DVec3::new(1e-3, -2e-3, 0.5e-3));
        let fe = sim.world.resource::<FeBodies>().0[0].clone();
        let p = &sim.world.resource::<StressTable>().p;
        let reference = p[fe.rows.start];
        assert!(max_abs(reference) > 1e8, "{kind}: the deformation should stress the block");
        for row in fe.rows.clone() {
            assert!(max_abs(p[row] - reference) < 1e-9 * max_abs(reference), "{kind}: stress differs at row {row}");
        }
        let points = sim.points();
        let scale = max_abs(reference) * h * h;
        let mut interior = 0;
        for i in fe.nodes.clone() {
            let x = points.reference[i].x;
            if x.cmpgt(DVec3::splat(1e-9)).all() && x.cmplt(DVec3::splat(0.004 - 1e-9)).all() {
                interior += 1;
                assert!(
                    points.force[i].length() < 1e-9 * scale,
                    "{kind}: interior node at {x} has force {}",
                    points.force[i]
                );
            }
        }
        assert!(interior > 0, "{kind}: the block should have interior nodes");
    }
}

/// Lumped (HRZ for tet10) masses are positive and add up to rho V of the box, which the
/// mesher fills exactly.
#[test]
fn lumped_masses_are_positive_and_sum_to_the_body_mass() {
    for kind in ["Tet4", "Tet10"] {
        let sim = sim(&fe_box(kind, (0.005, 0.003, 0.002), 0.001, "", "Solver(end_time: 1e-6)"));
        let body = sim.world.resource::<Bodies>().0[0].clone();
        let points = sim.points();
        let masses = &points.mass[body.points.clone()];
        assert!(masses.iter().all(|m| *m > 0.0), "{kind}: a node without positive mass");
        let total: f64 = masses.iter().sum();
        let exact = 7850.0 * 0.005 * 0.003 * 0.002;
        assert!((total - exact).abs() < 1e-12 * exact, "{kind}: {total} vs {exact}");
    }
}

/// Long-wave speed of an FE bar: a free bar ringing in its first longitudinal mode has period
/// 2 L / c with c = sqrt(E / rho) = 5047.5 m/s (the Rayleigh-Love correction for the 6 mm
/// section, nu^2 pi^2 r_g^2 / (2L)^2 ~ 1e-4, is far below the 1 % asked).
#[test]
fn fe_bar_wave_speed_within_one_percent_of_sqrt_e_over_rho() {
    let length = 0.12;
    for kind in ["Tet4", "Tet10"] {
        let mut sim = sim(&fe_box(
            kind,
            (length, 0.006, 0.006),
            0.002,
            "initial_velocity: [LongitudinalMode(axis: X, amplitude: 1.0)],",
            "Solver(end_time: 60e-6, safety_factor: 0.9)",
        ));
        let range = sim.world.resource::<Bodies>().0[0].points.clone();
        let end: Vec<usize> = range.filter(|&i| sim.points().reference[i].x.x < 1e-9).collect();
        let end_velocity = |points: &Points| {
            end.iter().map(|&i| points.velocity[i].x * points.mass[i]).sum::<f64>()
                / end.iter().map(|&i| points.mass[i]).sum::<f64>()
        };
        let mut crossings = Vec::new();
        let (mut t_prev, mut v_prev) = (0.0, end_velocity(sim.points()));
        while !sim.clock().finished && crossings.len() < 2 {
            sim.step();
            let (t, v) = (sim.clock().time, end_velocity(sim.points()));
            if v.signum() != v_prev.signum() {
                crossings.push(t_prev + (t - t_prev) * v_prev / (v_prev - v));
            }
            (t_prev, v_prev) = (t, v);
        }
        assert_eq!(crossings.len(), 2, "{kind}: expected two zero crossings of the end velocity");
        let measured = 2.0 * length / (2.0 * (crossings[1] - crossings[0]));
        let theory = (200e9f64 / 7850.0).sqrt();
        let error = (measured - theory).abs() / theory;
        assert!(error < 0.01, "{kind}: bar speed {measured:.1} vs {theory:.1} m/s: {:.2} %", 100.0 * error);
    }
}

/// Energy of an elastic FE vibration over 2000 steps: kinetic plus the stored strain energy
/// the material computes from F (independent of the force-work bookkeeping) drifts by under
/// 0.5 % of the initial energy. Velocity Verlet is symplectic; only round-off and the step
/// changes (none at constant stable step) could make it drift.
#[test]
fn elastic_fe_vibration_keeps_its_energy_over_2000_steps() {
    let mut sim = sim(&fe_box(
        "Tet10",
        (0.03, 0.004, 0.004),
        0.001,
        "initial_velocity: [LongitudinalMode(axis: X, amplitude: 5.0), Rotation(center: (0.015, 0.002, 0.002), angular_velocity: (0.0, 0.0, 200.0))],",
        "Solver(end_time: 1.0, max_steps: 2000, safety_factor: 0.9)",
    ));
    let energy = |sim: &Simulation| {
        let ledger = sim.energy();
        ledger.kinetic + ledger.parts().get("elastic").copied().expect("elastic energy reported")
    };
    sim.evaluate();
    let initial = energy(&sim);
    let mut worst: f64 = 0.0;
    for _ in 0..20 {
        sim.run_steps(100);
        sim.evaluate();
        worst = worst.max((energy(&sim) - initial).abs() / initial);
    }
    assert_eq!(sim.clock().step, 2000);
    assert!(worst < 5e-3, "energy drifted by {:.3} %", 100.0 * worst);
    assert!(sim.energy().balance_error() < 5e-3, "balance error {}", sim.energy().balance_error());
}

/// The stable step follows the element altitude: a tet10 mesh at h gets
/// `stable_length_factor` x the smallest altitude (h / sqrt 2 for the Kuhn tets of a cube)
/// over the dilatational speed.
#[test]
fn stable_step_follows_the_smallest_element_altitude() {
    let h = 0.001;
    let sim = sim(&fe_box("Tet10", (0.004, 0.003, 0.002), h, "", "Solver(end_time: 1e-6)"));
    let (e, nu, rho): (f64, f64, f64) = (200e9, 0.3, 7850.0);
    let c = (e * (1.0 - nu) / ((1.0 + nu) * (1.0 - 2.0 * nu)) / rho).sqrt();
    let expected = TetKind::Tet10.stable_length_factor() * h / 2f64.sqrt() / c;
    let stable = sim.clock().stable_dt;
    assert!((stable - expected).abs() < 1e-9 * expected, "stable step {stable:e} vs {expected:e}");
}

/// Johnson-Cook damage on an FE body erodes elements: a bar pulled apart at its ends necks,
/// the elements whose quadrature points reach D = 0.99 erode (all their points stop carrying
/// stress), the eroded mass is exactly rho times their volume, and no node loses mass.
/// A tet4 copper bar with Johnson-Cook failure at a plastic strain of 0.1, pulled apart at
/// 60 m/s from each end, and a tet10 copper block ringing beside it: erosion, plasticity and
/// both element kinds in one small scene.
pub(crate) const PULLED_BAR: &str = r#"Scene(
    name: "erosion",
    materials: { "copper": J2Plasticity(density: 8930.0, youngs_modulus: 117e9, poisson_ratio: 0.35, yield_stress: 400e6, hardening_modulus: 100e6) },
    bodies: [
        Body(
            name: "bar",
            material: "copper",
            shape: Box(min: (0.0, 0.0, 0.0), max: (0.012, 0.002, 0.002)),
            spacing: 0.001,
            elements: Tet4,
            damage: [JohnsonCook(d1: 0.1, d2: 0.0, d3: 0.0)],
        ),
        Body(
            name: "block",
            material: "copper",
            shape: Box(min: (0.0, 0.004, 0.0), max: (0.006, 0.008, 0.002)),
            spacing: 0.001,
            elements: Tet10,
            initial_velocity: [LongitudinalMode(axis: X, amplitude: 100.0)],
        ),
    ],
    boundaries: [
        Velocity(body: "bar", region: Box(min: (-1, -1, -1), max: (0.0005, 1, 1)), velocity: (-60.0, 0.0, 0.0)),
        Velocity(body: "bar", region: Box(min: (0.0115, -1, -1), max: (1, 1, 1)), velocity: (60.0, 0.0, 0.0)),
    ],
    solver: Solver(end_time: 40e-6, safety_factor: 0.5),
    output: Output(vtu: false),
)"#;

#[test]
fn failed_quadrature_points_erode_their_elements_and_the_mass_is_reported() {
    let mut sim = sim(PULLED_BAR);
    let mass_before: f64 = sim.points().mass.iter().sum();
    sim.run(|_| {}).expect("the pulled bar runs to the end");
    let fe = sim.world.resource::<FeBodies>().0[0].clone();
    let eroded: Vec<usize> = (0..fe.elements()).filter(|e| fe.eroded[*e]).collect();
    assert!(!eroded.is_empty(), "a bar pulled to a strain of 0.4 with failure at 0.1 must erode");
    assert!(eroded.len() < fe.elements(), "not every element should erode");
    let volume = &sim.world.resource::<Deformation>().volume;
    let eroded_volume: f64 = eroded.iter().map(|e| volume[fe.rows.start + e]).sum();
    assert!((fe.eroded_mass - 8930.0 * eroded_volume).abs() < 1e-12 * fe.eroded_mass);
    let p = &sim.world.resource::<StressTable>().p;
    for e in &eroded {
        assert_eq!(p[fe.rows.start + e], DMat3::ZERO, "eroded element {e} still carries stress");
    }
    let mass_after: f64 = sim.points().mass.iter().sum();
    assert_eq!(mass_before, mass_after);
    assert!(fe.eroded_energy > 0.0, "eroded plastic elements took internal energy with them");
    assert_eq!(sim.energy().parts().get("eroded").copied(), Some(fe.eroded_energy));
    assert!(sim.energy().balance_error() < 0.01, "balance error {}", sim.energy().balance_error());
}

/// A scene without FE bodies runs no FE system; an FE scene without damage runs no erosion.
#[test]
fn fe_systems_run_only_where_a_scene_has_elements() {
    let particles = crate::common::box_scene(STEEL, "steel", (4, 4, 4), "", "Solver(end_time: 1e-6)");
    let names = sim(&particles).system_names();
    assert!(!names.iter().any(|n| n.contains("fe_")), "{names:?}");
    let elements = sim(&fe_box("Tet4", (0.004, 0.004, 0.004), 0.001, "", "Solver(end_time: 1e-6)")).system_names();
    for system in ["fe_gradient", "fe_internal_force"] {
        assert!(elements.iter().any(|n| n.ends_with(system)), "{system} missing: {elements:?}");
    }
    assert!(!elements.iter().any(|n| n.contains("erode") || n.contains("correspondence::")), "{elements:?}");
}

/// An FE body read from a Gmsh file (the shipped two-tet10 fixture, path relative to the
/// scene file): its nodes become points, its masses add up to rho times the volume of its two
/// tets (a^3/6 + a^3/3 = a^3/2, a = 1 cm, assets/meshes/README.md); a missing file is an
/// error naming the body's `mesh` field and the file.
#[test]
fn an_fe_body_can_come_from_a_gmsh_file() {
    let scene = |mesh: &str| {
        format!(
            r#"Scene(
    name: "gmsh",
    materials: {{ {STEEL} }},
    bodies: [Body(name: "tets", material: "steel", spacing: 0.005, elements: Tet10, mesh: "{mesh}")],
    solver: Solver(end_time: 1e-6),
    output: Output(vtu: false),
)"#
        )
    };
    let sim = sim(&scene("assets/meshes/two_tet10_sparse.msh"));
    let body = sim.world.resource::<Bodies>().0[0].clone();
    assert_eq!(body.points.len(), 14, "5 corners and 9 mid-edge nodes");
    assert_eq!(body.elements, Some((TetKind::Tet10, 2)));
    let total: f64 = sim.points().mass.iter().sum();
    let exact = 7850.0 * 0.5 * 0.01f64.powi(3);
    assert!((total - exact).abs() < 1e-12 * exact, "{total} vs {exact}");
    let registry = perimpact::material::MaterialRegistry::with_builtin();
    let missing = crate::common::scene(&scene("assets/meshes/no_such.msh"), &registry).expect("valid scene");
    let err =
        perimpact::build::build("test.ron", &missing, &registry, &Default::default()).err().expect("no mesh file");
    let text = err.to_string();
    assert!(text.contains("field 'mesh'") && text.contains("no_such.msh"), "{text}");
}

/// An elastic FE steel sphere (tet10) striking a free peridynamic steel plate (thesis 5.2's
/// FE-to-particle coupling, here the particle contact between FE nodes and particles):
/// - momentum of sphere + plate conserved at every step to 1e-9 of the initial momentum (the
///   pair forces are equal and opposite, the element forces sum to zero);
/// - no interpenetration beyond the contact distance: no sphere node comes closer to a plate
///   particle than half the contact distance delta_c (the penalty, 0.5 x M x spacing, holds
///   the overlap well inside it at this speed), and none passes below the plate's top layer;
/// - the sphere, 9 times lighter than the plate, bounces back and the plate moves on.
#[test]
fn fe_sphere_bounces_off_a_peridynamic_plate_with_momentum_conserved() {
    let src = format!(
        r#"Scene(
    name: "coupling",
    materials: {{ {STEEL} }},
    bodies: [
        Body(name: "plate", material: "steel", shape: Box(min: (-0.006, -0.006, 0.0), max: (0.006, 0.006, 0.002)),
            spacing: 0.0005, horizon_factor: 3.015),
        Body(name: "sphere", material: "steel", shape: Sphere(center: (0.0, 0.0, 0.0048), radius: 0.002),
            spacing: 0.0005, elements: Tet10, initial_velocity: [Uniform((0.0, 0.0, -100.0))]),
    ],
    contact: Contact(),
    solver: Solver(end_time: 14e-6, safety_factor: 0.5),
    output: Output(vtu: false),
    probes: [MeanVelocity(name: "sphere_vz", body: "sphere", axis: Z), MeanVelocity(name: "plate_vz", body: "plate", axis: Z)],
)"#
    );
    let mut sim = sim(&src);
    let bodies = sim.world.resource::<Bodies>().0.clone();
    let (plate, sphere) = (bodies[0].points.clone(), bodies[1].points.clone());
    let momentum =
        |points: &Points| (0..points.len()).fold(DVec3::ZERO, |p, i| p + points.velocity[i] * points.mass[i]);
    let initial = momentum(sim.points());
    let delta_c = 0.9 * 0.0005;
    let top_layer: Vec<usize> = plate.clone().filter(|&i| sim.points().reference[i].x.z > 0.0015).collect();
    let top_z = sim.points().reference[top_layer[0]].x.z;
    let (mut closest, mut lowest, mut worst_momentum) = (f64::INFINITY, f64::INFINITY, 0.0f64);
    while !sim.clock().finished {
        sim.step();
        let points = sim.points();
        worst_momentum = worst_momentum.max((momentum(points) - initial).length() / initial.length());
        for n in sphere.clone().filter(|&n| points.position[n].z < top_z + delta_c) {
            lowest = lowest.min(points.position[n].z);
            for &i in &top_layer {
                closest = closest.min((points.position[n] - points.position[i]).length());
            }
        }
    }
    assert!(worst_momentum < 1e-9, "momentum changed by {worst_momentum:e} of its initial value");
    assert!(closest.is_finite(), "the sphere never reached the plate");
    assert!(closest > 0.5 * delta_c, "a sphere node came within {closest:e} m of a plate particle");
    assert!(lowest > top_z - delta_c, "a sphere node sank to z = {lowest:e}, below the plate's top layer");
    let (sphere_vz, plate_vz) = (sim.probe("sphere_vz").unwrap(), sim.probe("plate_vz").unwrap());
    assert!(sphere_vz > 10.0, "the sphere should bounce back, moves at {sphere_vz} m/s");
    assert!(plate_vz < 0.0, "the plate should be pushed down, moves at {plate_vz} m/s");
    assert!(sim.energy().balance_error() < 0.01, "balance error {}", sim.energy().balance_error());
}

/// FE bodies in the VTU series: one VTK_QUADRATIC_TETRA (24) cell per element after the
/// particles' vertex cells, element values as CellData (the volume mean over the element's
/// quadrature points), and node values that are the mean of the elements around each node.
#[test]
fn fe_bodies_are_written_as_quadratic_tet_cells_with_element_and_node_values() {
    let dir = std::env::temp_dir().join(format!("perimpact-fe-vtu-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let src = fe_box(
        "Tet10",
        (0.003, 0.002, 0.002),
        0.001,
        "initial_velocity: [LongitudinalMode(axis: X, amplitude: 20.0)],",
        "Solver(end_time: 2e-7)",
    )
    .replace("output: Output(vtu: false)", "output: Output(vtu: true, frame_interval: 2e-7)");
    let registry = perimpact::material::MaterialRegistry::with_builtin();
    let scene = crate::common::scene(&src, &registry).unwrap();
    let options = perimpact::build::RunOptions { output_dir: Some(dir.clone()), threads: 1, share: None };
    let mut sim = perimpact::build::build("test.ron", &scene, &registry, &options).unwrap();
    sim.run(|_| {}).unwrap();
    let last = std::fs::read_dir(dir.join("frames")).unwrap().map(|e| e.unwrap().path()).max().unwrap();
    let text = std::fs::read_to_string(&last).unwrap();
    let fe = sim.world.resource::<FeBodies>().0[0].clone();
    let nodes = sim.points().len();
    assert!(
        text.contains(&format!("NumberOfPoints=\"{nodes}\" NumberOfCells=\"{}\"", fe.elements())),
        "{}",
        &text[..400]
    );
    assert!(text.contains("<CellData>"));
    let frame = perimpact::render::read_vtu(&last).unwrap();
    let von_mises = frame.scalar_field("von_mises").unwrap();
    let view = perimpact::output::FieldView::from_world(&sim.world);
    let volume = &sim.world.resource::<Deformation>().volume;
    let means = fe.element_means(volume, |r| view.scalar("von_mises", r).unwrap());
    let nodal = fe.nodal_means(&means);
    assert!(means.iter().any(|m| *m > 1e5), "the ringing block should be stressed");
    for (k, v) in nodal.iter().enumerate() {
        assert_eq!(von_mises[k].to_bits(), v.to_bits(), "node {k}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// FE gradient, force gather, erosion and plasticity give the same bits on 1 and 2 threads.
#[test]
fn fe_bodies_give_bitwise_identical_results_on_one_and_two_threads() {
    let registry = perimpact::material::MaterialRegistry::with_builtin();
    let run = |threads| {
        let mut sim = crate::common::sim_with(PULLED_BAR, &registry, threads);
        sim.run(|_| {}).unwrap();
        let fe = sim.world.resource::<FeBodies>();
        assert!(fe.0[0].eroded_count() > 0, "the bar must erode");
        let points = sim.points();
        let mut bits: Vec<u64> =
            points.position.iter().chain(&points.velocity).flat_map(|v| v.to_array()).map(f64::to_bits).collect();
        bits.extend(fe.0.iter().flat_map(|b| b.eroded.iter().map(|e| *e as u64)));
        bits.extend(sim.world.resource::<StressTable>().p.iter().flat_map(|p| p.to_cols_array()).map(f64::to_bits));
        let e = sim.energy();
        bits.extend([e.kinetic, e.internal, fe.0[0].eroded_energy, sim.clock().dt].map(f64::to_bits));
        bits
    };
    assert_eq!(run(1), run(2), "results differ between 1 and 2 threads");
}

/// A run of FE bodies resumed from a checkpoint taken after elements eroded ends bitwise where
/// the uninterrupted run ends (erosion flags, element energies and material history saved).
#[test]
fn a_resumed_fe_run_is_bitwise_identical() {
    use perimpact::runner::{resume, run_scene};
    let registry = perimpact::material::MaterialRegistry::with_builtin();
    let scene = crate::common::scene(PULLED_BAR, &registry).unwrap();
    let base = std::env::temp_dir().join(format!("perimpact-restart-fe-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let (plain, checked) = (base.join("plain"), base.join("checked"));
    let a = run_scene("bar.ron", &scene, &registry, &plain, 2, None, |_| {}).unwrap().summary;
    let b = run_scene("bar.ron", &scene, &registry, &checked, 1, Some(200), |_| {}).unwrap().summary;
    assert_eq!(a.steps, b.steps);
    let saved: serde_json::Value = perimpact::runner::checkpoint_as_json(&checked, &registry).unwrap();
    let eroded = &saved["state"]["finite_elements"][0][0];
    assert!(
        eroded.as_array().unwrap().iter().any(|e| e.as_bool() == Some(true)),
        "no element eroded by the checkpoint"
    );
    std::fs::rename(checked.join("history.csv"), checked.join("history.csv.partial")).unwrap();
    std::fs::remove_file(checked.join("summary.json")).unwrap();
    let c = resume(&checked, &registry, 2, None, |_| {}).unwrap().summary;
    assert_eq!(std::fs::read(checked.join("history.csv")).unwrap(), std::fs::read(plain.join("history.csv")).unwrap());
    for (x, y) in [(a.energy.kinetic, c.energy.kinetic), (a.energy.internal, c.energy.internal)] {
        assert_eq!(x.to_bits(), y.to_bits(), "energy differs after resume");
    }
    std::fs::remove_dir_all(&base).unwrap();
}

/// A hard case for elements: the tet10 Taylor bar (coarse, 4 elements across) at 400 m/s,
/// nearly twice the thesis speed, squashes its impact face to a quarter of its thickness in
/// 15 us; every value stays finite, no quadrature point inverts (J > 0), the stable step
/// follows the squashing, and the energy stays accounted for to 1 %.
#[test]
fn fe_taylor_bar_at_400_m_per_s_stays_stable_and_accounted() {
    let path = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/taylor_copper_fe.ron"));
    let registry = perimpact::material::MaterialRegistry::with_builtin();
    let sets = [
        "bodies.bar.spacing=0.0016".to_string(),
        "solver.end_time=15e-6".into(),
        "bodies.bar.initial_velocity.0.Uniform=(0.0, 0.0, -400.0)".into(),
    ];
    let scene = perimpact::scene::load_scene(path, &sets, &registry).unwrap();
    let mut sim = perimpact::build("taylor_fe.ron", &scene, &registry, &Default::default()).unwrap();
    let initial_step = sim.clock().stable_dt;
    let mut worst_balance: f64 = 0.0;
    sim.run(|world| {
        worst_balance = worst_balance.max(world.resource::<perimpact::energy::EnergyLedger>().balance_error())
    })
    .expect("no guard trips");
    let fe = sim.world.resource::<FeBodies>().0[0].clone();
    let f = &sim.world.resource::<Deformation>().f;
    let smallest_j = fe.rows.clone().map(|r| f[r].determinant()).fold(f64::INFINITY, f64::min);
    assert!(smallest_j > 0.0 && smallest_j.is_finite(), "a quadrature point inverted: J = {smallest_j}");
    let smallest_stretch = fe.rows.clone().map(|r| perimpact::math::min_stretch(&f[r])).fold(f64::INFINITY, f64::min);
    assert!(smallest_stretch < 0.5, "the impact face should be squashed, smallest stretch {smallest_stretch}");
    assert!(sim.clock().stable_dt < 0.6 * initial_step, "the step must follow the squashing");
    assert!(sim.points().position.iter().chain(&sim.points().velocity).all(|v| v.is_finite()));
    assert!(worst_balance < 0.01, "balance error reached {worst_balance}");
    let length = sim.probe("length").unwrap();
    assert!(length > 0.015 && length < 0.0324, "length {length}");
}

/// The rigid sphere's decomposition response (thesis eqs. 2.23-2.24, the ceramic-tile algorithm
/// of ch. 3.1) acts on FE boundary nodes as on particles: a free steel sphere dropped on a
/// tet10 steel block conserves the momentum of sphere + nodes at every step (to 1e-12 of the
/// initial), leaves no node inside it, and with restitution 1 bounces back off the block.
#[test]
fn a_rigid_sphere_strikes_fe_nodes_with_momentum_conserved_and_none_left_inside() {
    let src = fe_box("Tet10", (0.008, 0.008, 0.004), 0.001, "", "Solver(end_time: 30e-6, safety_factor: 0.5)").replace(
        "solver:",
        r#"projectiles: [RigidSphere(name: "ball", center: (0.004, 0.004, 0.00651), radius: 0.0025,
            velocity: (0.0, 0.0, -20.0), motion: Free(density: 7850.0), response: Decomposition(restitution: 1.0))],
    solver:"#,
    );
    let mut sim = sim(&src);
    let ball = |sim: &Simulation| sim.world.resource::<perimpact::projectile::Projectiles>().0[0].clone();
    let momentum = |sim: &Simulation| {
        let points = sim.points();
        let b = ball(sim);
        (0..points.len()).fold(b.state.velocity * b.mass, |p, i| p + points.velocity[i] * points.mass[i])
    };
    let initial = momentum(&sim);
    while !sim.clock().finished {
        sim.step();
        let change = (momentum(&sim) - initial).length() / initial.length();
        assert!(change < 1e-12, "momentum changed by {change:e} at step {}", sim.clock().step);
        let b = ball(&sim);
        for (i, y) in sim.points().position.iter().enumerate() {
            assert!((*y - b.state.center).length() >= b.radius * (1.0 - 1e-12), "node {i} inside the sphere");
        }
    }
    assert!(ball(&sim).state.velocity.z > 5.0, "the sphere should bounce, vz = {}", ball(&sim).state.velocity.z);
}

/// Artificial viscosity serves elements through the same plugin: an FE vibration with the
/// Newtonian and bulk viscosity loses a real share of its energy to it, and kinetic + stored +
/// dissipated is what it started with (the dissipation uses the force work's own trapezoid, so
/// what is left is Verlet's O(dt^2) error), as the particle test in viscosity.rs shows.
#[test]
fn viscosity_dissipates_in_elements_and_closes_the_energy_breakdown() {
    let mut sim = sim(&fe_box(
        "Tet10",
        (0.016, 0.005, 0.005),
        0.001,
        "initial_velocity: [LongitudinalMode(axis: X, amplitude: 30.0)], viscosity: Viscosity(newtonian: 2000.0, linear: 0.06, quadratic: 1.2),",
        "Solver(end_time: 1.0, max_steps: 1500)",
    ));
    let e0 = sim.energy().kinetic;
    sim.run_steps(1500);
    sim.evaluate();
    let e = sim.energy();
    let parts = e.parts();
    let (elastic, viscous) = (parts["elastic"], parts["viscous"]);
    assert!(viscous > 0.05 * e0, "viscous dissipation {viscous:e} J of {e0:e} J");
    let balance = (e.kinetic + elastic + viscous - e0).abs() / e0;
    assert!(balance < 1e-4, "kinetic {:e} + elastic {elastic:e} + viscous {viscous:e} vs {e0:e}", e.kinetic);
    assert!(e.breakdown_error().unwrap() < 1e-4, "internal energy vs its parts: {:?}", e.breakdown_error());
}

/// The tet10 Taylor bar of table 5.2 at the scene's mesh (h = 1.6 mm) lands in the table's
/// bands (final length 21.05-21.66 mm, radius 6.8-7.24 mm, peak plastic strain 2.47-3.25: the
/// spread of the codes in thesis table 5.2) with the energy balanced to 1 %. About 2.5 minutes
/// on one thread. (Finer meshes overshoot the strain band: docs/validation.md.)
#[test]
fn taylor_fe_at_the_scene_mesh_lands_in_table_5_2_bands() {
    let path = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/taylor_copper_fe.ron"));
    let registry = perimpact::material::MaterialRegistry::with_builtin();
    let scene = perimpact::scene::load_scene(path, &["output.vtu=false".to_string()], &registry).unwrap();
    assert_eq!(scene.bodies[0].spacing, 0.0016, "the mesh this check is about");
    let mut sim = perimpact::build("taylor_fe.ron", &scene, &registry, &Default::default()).unwrap();
    sim.run(|_| {}).expect("runs to 80 us");
    let (length, radius, strain) =
        (sim.probe("length").unwrap(), sim.probe("radius").unwrap(), sim.probe("max_plastic_strain").unwrap());
    assert!((0.02105..=0.02166).contains(&length), "length {length}");
    assert!((0.0068..=0.00724).contains(&radius), "radius {radius}");
    assert!((2.47..=3.25).contains(&strain), "peak plastic strain {strain}");
    assert!(sim.energy().balance_error() < 0.01);
}

/// With the fracture log, every element that erodes is marked `Eroded` on its entity, and no
/// other element is: the marks follow `FeBodies::eroded` element for element.
#[test]
fn eroded_elements_are_marked_on_their_entities() {
    use perimpact::lifecycle::{ElementEntities, Eroded};
    let src = PULLED_BAR.replace("output: Output(vtu: false)", "output: Output(vtu: false, fracture_log: true)");
    let mut sim = sim(&src);
    sim.run(|_| {}).expect("the pulled bar runs to the end");
    let fe = sim.world.resource::<FeBodies>().0[0].clone();
    let entities = sim.world.resource::<ElementEntities>().0[0].clone();
    assert_eq!(entities.len(), fe.elements());
    let marked: Vec<bool> = entities.iter().map(|e| sim.world.get::<Eroded>(*e).is_some()).collect();
    assert!(fe.eroded.iter().any(|e| *e), "the bar must erode (see the test above)");
    assert_eq!(marked, fe.eroded, "Eroded marks against FeBodies::eroded");
    let end = sim.clock().time;
    for e in entities.iter().filter_map(|e| sim.world.get::<Eroded>(*e)) {
        assert!(e.time > 0.0 && e.time <= end, "erosion time {} outside the run", e.time);
    }
}

/// The pulled bar of the erosion tests with its bar in elements `kind` and the given
/// `element_failure` rule.
fn pulled_bar(kind: &str, rule: &str) -> String {
    PULLED_BAR.replace(
        "elements: Tet4,\n            damage",
        &format!("elements: {kind},\n            element_failure: {rule},\n            damage"),
    )
}

/// The rows of FE body 0 that have failed.
fn failed_fe_rows(sim: &Simulation) -> Vec<usize> {
    let fe = &sim.world.resource::<FeBodies>().0[0];
    let failed = &sim.world.resource::<perimpact::damage::ParticleFailure>().failed;
    fe.rows.clone().filter(|r| failed[*r]).collect()
}

/// A linear tet has one quadrature point, so a failed point whose stress is zero leaves its
/// element with no force, as erosion does: the thesis' rule and erosion are the same motion
/// there (every node bitwise), and differ only in the books (no element is eroded, and the
/// energy the failed points held stays in the internal energy instead of an `eroded` part).
#[test]
fn on_linear_tets_zero_stress_moves_the_nodes_as_erosion_does() {
    let mut eroding = sim(&pulled_bar("Tet4", "Erode"));
    let mut kept = sim(&pulled_bar("Tet4", "ZeroStress"));
    eroding.run(|_| {}).expect("the eroding bar runs to the end");
    kept.run(|_| {}).expect("the bar with zero-stress points runs to the end");
    crate::common::assert_same_bits(&eroding, &kept);
    let (fe_eroding, fe_kept) =
        (eroding.world.resource::<FeBodies>().0[0].clone(), kept.world.resource::<FeBodies>().0[0].clone());
    let failed = failed_fe_rows(&kept);
    assert!(!failed.is_empty(), "the bar must fail (the erosion test above)");
    assert_eq!(
        failed.len(),
        fe_eroding.eroded_count(),
        "one point per linear tet: a failed point for each eroded element"
    );
    assert_eq!(fe_kept.eroded_count(), 0);
    assert_eq!(kept.energy().parts().get("eroded"), None);
    assert!(kept.energy().balance_error() < 0.01, "balance {}", kept.energy().balance_error());
}

/// Quadratic tets under the thesis' rule (ch. 5.2: "the stress at a material point is set to
/// zero" when its damage reaches 1): every element stays, the failed points carry no stress
/// while the other points of their elements still do, the mass and the energy balance hold,
/// and each failed point is logged where it is, its damage field 1.
#[test]
fn zero_stress_keeps_the_elements_and_the_stress_of_their_unfailed_points() {
    let dir = std::env::temp_dir().join(format!("perimpact-zero-stress-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let src = pulled_bar("Tet10", "ZeroStress")
        .replace("output: Output(vtu: false)", "output: Output(vtu: false, fracture_log: true)");
    let registry = perimpact::material::MaterialRegistry::with_builtin();
    let scene = crate::common::scene(&src, &registry).unwrap();
    let options = perimpact::build::RunOptions { output_dir: Some(dir.clone()), threads: 2, share: None };
    let mut sim = perimpact::build("bar.ron", &scene, &registry, &options).unwrap();
    let (mass_before, elements_before): (f64, usize) =
        (sim.points().mass.iter().sum(), sim.world.resource::<FeBodies>().0[0].elements());
    sim.run(|_| {}).expect("the bar runs to the end");
    let fe = sim.world.resource::<FeBodies>().0[0].clone();
    assert_eq!((fe.elements(), fe.eroded_count()), (elements_before, 0), "every element stays");
    let failed = failed_fe_rows(&sim);
    assert!(!failed.is_empty(), "a bar pulled to a strain of 0.4 with failure at 0.1 must fail");
    let p = &sim.world.resource::<StressTable>().p;
    for r in &failed {
        assert_eq!(p[*r], DMat3::ZERO, "failed row {r} carries stress");
    }
    let partly: Vec<usize> = (0..fe.elements())
        .filter(|e| {
            let rows = fe.rows.start + 4 * e..fe.rows.start + 4 * (e + 1);
            rows.clone().any(|r| failed.contains(&r)) && rows.clone().any(|r| !failed.contains(&r))
        })
        .collect();
    assert!(!partly.is_empty(), "some element has failed and unfailed points");
    let loaded = partly.iter().flat_map(|e| fe.rows.start + 4 * e..fe.rows.start + 4 * (e + 1));
    assert!(loaded.filter(|r| !failed.contains(r)).any(|r| p[r] != DMat3::ZERO), "unfailed points keep their stress");
    let mass_after: f64 = sim.points().mass.iter().sum();
    assert_eq!(mass_before, mass_after);
    assert!(sim.energy().balance_error() < 0.01, "balance {}", sim.energy().balance_error());
    let damage = &sim.world.resource::<perimpact::cadence::FieldTable>().columns["damage"];
    assert!(failed.iter().all(|r| damage[*r] == 1.0));
    perimpact::output::finish_files(&mut sim.world).unwrap();
    let log = std::fs::read_to_string(dir.join("fracture.csv")).unwrap();
    // The same run through the runner counts them in its summary.
    let again = dir.join("again");
    let report = perimpact::runner::run_scene("bar.ron", &scene, &registry, &again, 2, None, |_| {}).unwrap();
    assert_eq!(report.summary.bodies[0].failed_points, failed.len());
    assert_eq!(report.summary.bodies[0].eroded_elements, 0);
    let _ = std::fs::remove_dir_all(&dir);
    let logged: Vec<&str> = log.lines().filter(|l| l.contains(",quadrature_point,")).collect();
    assert_eq!(logged.len(), failed.len(), "one log row per failed point");
    assert!(!log.contains(",element,"), "no element eroded");
    // Each logged point lies inside the bar as it is now (x within its pulled length).
    let extent = sim.points().position[fe.nodes.clone()]
        .iter()
        .fold((f64::MAX, f64::MIN), |(lo, hi), p| (lo.min(p.x), hi.max(p.x)));
    for line in logged {
        let x: f64 = line.split(',').nth(2).unwrap().parse().unwrap();
        assert!(x > extent.0 && x < extent.1, "{line} outside {extent:?}");
    }
}

/// A run whose kept elements have failed points resumes bitwise from a checkpoint, their marks
/// with it; `element_failure` is refused on a particle body and on an FE body with no damage.
#[test]
fn zero_stress_elements_resume_bitwise_and_the_rule_is_checked() {
    let src = pulled_bar("Tet10", "ZeroStress")
        .replace("output: Output(vtu: false)", "output: Output(vtu: false, fracture_log: true)");
    let registry = perimpact::material::MaterialRegistry::with_builtin();
    let scene = crate::common::scene(&src, &registry).unwrap();
    let mut sim = perimpact::build("bar.ron", &scene, &registry, &Default::default()).unwrap();
    for _ in 0..20_000 {
        if !failed_fe_rows(&sim).is_empty() {
            break;
        }
        sim.step();
    }
    assert!(!failed_fe_rows(&sim).is_empty(), "the bar must fail within the run");
    let resumed = crate::common::assert_resumes_bitwise(&mut sim, "bar.ron", &scene, &registry, 200);
    use perimpact::lifecycle::{ElementEntities, FailedPoints};
    let marks = |s: &Simulation| -> Vec<Option<FailedPoints>> {
        s.world.resource::<ElementEntities>().0[0].iter().map(|e| s.world.get::<FailedPoints>(*e).cloned()).collect()
    };
    assert_eq!(marks(&sim), marks(&resumed));
    assert_eq!(marks(&sim).iter().flatten().map(|m| m.0.len()).sum::<usize>(), failed_fe_rows(&sim).len());
    let refusal = |src: &str| crate::common::scene(src, &registry).err().expect("refused").to_string();
    let particles = PULLED_BAR.replace("elements: Tet4,\n", "element_failure: ZeroStress,\n");
    let text = refusal(&particles);
    assert!(text.contains("(bodies[0]), field 'element_failure'") && text.contains("only an FE body"), "{text}");
    let undamaged = PULLED_BAR.replace("elements: Tet10,", "elements: Tet10, element_failure: ZeroStress,");
    let text = refusal(&undamaged);
    assert!(text.contains("(bodies[1]), field 'element_failure'") && text.contains("no damage law"), "{text}");
}

/// Kept elements with failed points after rows have moved: a particle block entering at 1 us
/// takes rows ahead of the FE bodies' quadrature points, and every failed point is still marked
/// at its own place in its element's rule (the FE tables follow the rows; the element entity's
/// build-time `quadrature_rows` do not).
#[test]
fn failed_points_are_marked_in_their_element_after_rows_move() {
    use perimpact::lifecycle::{ElementEntities, FailedPoints};
    let entering = r#"Body(name: "later", material: "copper", shape: Box(min: (0.0, 0.02, 0.0), max: (0.003, 0.023, 0.003)),
            spacing: 0.001, appears_at: 1e-6),
    ],
    boundaries"#;
    let src = pulled_bar("Tet10", "ZeroStress")
        .replace("output: Output(vtu: false)", "output: Output(vtu: false, fracture_log: true)")
        .replacen(
            "    ],
    boundaries",
            &format!("        {entering}"),
            1,
        );
    let mut sim = sim(&src);
    let first_row = sim.world.resource::<FeBodies>().0[0].rows.start;
    sim.run(|_| {}).expect("the bar runs to the end");
    let fe = sim.world.resource::<FeBodies>().0[0].clone();
    assert!(fe.rows.start > first_row, "the entering block's rows come before the quadrature points");
    let failure = sim.world.resource::<perimpact::damage::ParticleFailure>().failed.clone();
    let entities = sim.world.resource::<ElementEntities>().0[0].clone();
    let mut marked = 0;
    for (e, entity) in entities.iter().enumerate() {
        let points = sim.world.get::<FailedPoints>(*entity).map_or_else(Vec::new, |p| p.0.clone());
        for (q, _) in &points {
            assert!(
                *q < 4 && failure[fe.rows.start + 4 * e + *q as usize],
                "element {e}: point {q} is not a failed one"
            );
        }
        marked += points.len();
    }
    assert!(marked > 0, "some points of kept elements must fail");
    assert_eq!(marked, failed_fe_rows(&sim).len(), "every failed point marked once");
}
