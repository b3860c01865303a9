//! The two classic peridynamic models, bond-based PMB (Silling & Askari 2005) and ordinary
//! state-based LPS (Silling et al. 2007), against closed forms and conservation laws, and the
//! schedule they run in (no correspondence system for a body that does not need one).

use crate::common::{STEEL, box_scene, sim, sim_with};
use glam::{DMat3, DVec3};
use perimpact::correspondence::{Deformation, FamilyTable, StressTable};
use perimpact::material::bond_based::PmbBodies;
use perimpact::material::lps::LpsBodies;
use perimpact::material::{MaterialRegistry, StVenantKirchhoff, bond_based, lps, stored_energy};
use perimpact::output::FieldTable;
use perimpact::points::{Bodies, Points};
use perimpact::sim::Simulation;

/// Glass-like constants: K = 40 GPa (so E = 60 GPa with nu = 1/4), rho 2500 kg/m^3.
const K: f64 = 40e9;
const G_LPS: f64 = 25e9;
const RHO: f64 = 2500.0;

fn pmb() -> String {
    format!(r#""glass": PMB(density: {RHO}, bulk_modulus: {K})"#)
}

fn lps() -> String {
    format!(r#""alu": LPS(density: {RHO}, bulk_modulus: {K}, shear_modulus: {G_LPS})"#)
}

/// The two models, each as (materials text, material name, shear modulus).
fn models() -> [(String, &'static str, f64); 2] {
    [(pmb(), "glass", 0.6 * K), (lps(), "alu", G_LPS)]
}

fn block(materials: &str, material: &str, cells: usize, extra: &str) -> String {
    box_scene(materials, material, (cells, cells, cells), extra, "Solver(end_time: 1.0)")
}

/// Moves every particle to y = c + A (X - c), c the body's centroid, and evaluates forces,
/// energies and fields there.
fn deform(sim: &mut Simulation, map: impl Fn(DVec3) -> DVec3) {
    let points = &mut *sim.world.resource_mut::<Points>();
    for i in 0..points.len() {
        points.position[i] = map(points.reference[i].x);
    }
    sim.evaluate();
}

fn centroid(points: &Points) -> DVec3 {
    points.reference.iter().fold(DVec3::ZERO, |a, r| a + r.x) / points.len() as f64
}

fn nearest(points: &Points, x: DVec3) -> usize {
    (0..points.len())
        .min_by(|&a, &b| (points.reference[a].x - x).length().total_cmp(&(points.reference[b].x - x).length()))
        .unwrap()
}

fn field(sim: &Simulation, name: &str, i: usize) -> f64 {
    sim.world.resource::<FieldTable>().columns[name][i]
}

/// Bulk-lattice sums over the offsets of a full family (Gaussian influence, horizon 3.015 dx,
/// no partial volumes: the scene defaults), computed here independently of the engine:
/// (sum w |xi|, sum w |xi| nx^2 ny^2, sum w |xi|^2, sum w |xi|^2 nx^2 ny^2), in units of dx.
fn lattice_sums() -> [f64; 4] {
    let delta = 3.015;
    let mut sums = [0.0; 4];
    for a in -4i32..=4 {
        for b in -4i32..=4 {
            for c in -4i32..=4 {
                let r = ((a * a + b * b + c * c) as f64).sqrt();
                if r == 0.0 || r > delta {
                    continue;
                }
                let w = (-4.5 * r * r / (delta * delta)).exp() as f32 as f64;
                let q = (a as f64 / r).powi(2) * (b as f64 / r).powi(2);
                sums[0] += w * r;
                sums[1] += w * r * q;
                sums[2] += w * r * r;
                sums[3] += w * r * r * q;
            }
        }
    }
    sums
}

/// Homogeneous small strain of an interior particle (five spacings from every face, so its
/// family is full): isotropic expansion gives W = K theta^2 / 2 = 9/2 K s^2 for both models
/// (PMB: every bond stretches by s and c is calibrated on the bulk family, so this holds to
/// round-off; LPS: theta = 3 s and e^d = 0 on every bond, at every particle, surface included).
/// Pure shear eps_xy = g gives the continuum W = 2 G g^2 only up to the cubic lattice's
/// anisotropy: the discrete values are 2 G g^2 x 15 <nx^2 ny^2> with the average weighted by
/// w |xi| (PMB: its bond stretch is 2 g nx ny, and W = c/4 sum w s^2 |xi| V) or by w |xi|^2
/// (LPS: theta = 0 by symmetry, W = 15 G/(2m) sum w e^2 V), both summed independently here and
/// matched to 1e-5 (the O(g) = 1e-6 geometric nonlinearity of the stretch is the gap); the
/// lattice averages themselves are within 7 % (PMB) and 1 % (LPS) of the isotropic 1/15 for
/// the default Gaussian influence at 3.015 dx (0.940 and 0.994 of it).
#[test]
fn homogeneous_strain_of_an_interior_particle_gives_the_closed_form_energy() {
    let [s1, q1, s2, q2] = lattice_sums();
    for (materials, name, shear) in models() {
        let mut sim = sim(&block(&materials, name, 11, ""));
        let c = centroid(sim.points());
        let i = nearest(sim.points(), c);
        assert!((sim.points().reference[i].x - c).length() < 1e-9, "the centre is a particle");

        let s = 1e-4;
        deform(&mut sim, |x| c + (x - c) * (1.0 + s));
        let w = field(&sim, "strain_energy_density", i);
        let expected = 4.5 * K * s * s;
        assert!((w - expected).abs() < 1e-9 * expected, "{name}: isotropic W = {w:e}, 9/2 K s^2 = {expected:e}");
        // By symmetry the centre particle feels no net force.
        let scale = K * s * 1e-9; // stress x area of a 1 mm cell
        assert!(sim.points().force[i].length() < 1e-8 * scale, "{name}: force {:?}", sim.points().force[i]);
        if name == "alu" {
            // LPS: theta = 3 s at every particle, so W = 9/2 K s^2 everywhere.
            for k in 0..sim.points().len() {
                let theta = field(&sim, "dilatation", k);
                assert!((theta - 3.0 * s).abs() < 1e-9 * s, "theta {theta:e} at {k}");
                assert!((field(&sim, "strain_energy_density", k) - expected).abs() < 1e-9 * expected);
            }
        }

        let g = 1e-6;
        deform(&mut sim, |x| {
            let d = x - c;
            c + d + DVec3::new(g * d.y, g * d.x, 0.0)
        });
        let w = field(&sim, "strain_energy_density", i);
        let continuum = 2.0 * shear * g * g;
        let lattice = if name == "glass" { 15.0 * q1 / s1 } else { 15.0 * q2 / s2 };
        let discrete = continuum * lattice;
        assert!((w - discrete).abs() < 1e-5 * discrete, "{name}: shear W = {w:e}, lattice value {discrete:e}");
        let anisotropy = if name == "glass" { 0.07 } else { 0.01 };
        assert!((lattice - 1.0).abs() < anisotropy, "{name}: lattice average {lattice} of the isotropic 1/15");
        if name == "alu" {
            // Zero to first order by symmetry; what is left is the O(g^2) geometric term.
            let theta = field(&sim, "dilatation", i);
            assert!(theta.abs() < 10.0 * g * g, "pure shear has no dilatation to first order, got {theta:e}");
        }
    }
}

/// PMB's micromodulus is calibrated on the lattice; in the continuum limit it is Silling &
/// Askari's 18 K / (pi delta^4) for influence 1. With partial volumes the lattice sum
/// sum |xi| V approximates pi delta^4 to the quadrature error of the horizon edge: 5.9 % at
/// 3.015 dx, 2.7 % at 4 dx (the sums computed with the same formula in a few lines of Python);
/// so the calibrated constant must lie within 6 % of the closed form and move towards it.
#[test]
fn pmb_micromodulus_tends_to_silling_askari_for_constant_influence() {
    let mut errors = Vec::new();
    for factor in [3.015f64, 4.0] {
        let src = block(&pmb(), "glass", 6, "influence: Constant, partial_volumes: true,")
            .replace("horizon_factor: 3.015", &format!("horizon_factor: {factor}"));
        let sim = sim(&src);
        let c = sim.world.resource::<PmbBodies>().0[0].micromodulus;
        let delta = factor * 1e-3;
        let closed = 18.0 * K / (std::f64::consts::PI * delta.powi(4));
        errors.push((c - closed).abs() / closed);
    }
    assert!(errors[0] < 0.06 && errors[1] < errors[0], "relative errors {errors:?}");
}

fn momenta(points: &Points) -> (DVec3, DVec3, f64) {
    (0..points.len()).fold((DVec3::ZERO, DVec3::ZERO, 0.0), |(p, l, s), i| {
        let mv = points.velocity[i] * points.mass[i];
        (p + mv, l + points.position[i].cross(mv), s + mv.length())
    })
}

/// Forces are pairwise and central (along Y), so linear and angular momentum are conserved to
/// round-off whatever the deformation.
#[test]
fn momentum_is_conserved_in_a_free_deforming_body() {
    for (materials, name, _) in models() {
        let src = box_scene(
            &materials,
            name,
            (12, 8, 6),
            "initial_velocity: [LongitudinalMode(axis: X, amplitude: 30.0), Rotation(center: (0.006, 0.004, 0.003), angular_velocity: (0.0, 0.0, 2000.0)), Uniform((5.0, -3.0, 1.0))],",
            "Solver(end_time: 1.0)",
        );
        let mut sim = sim(&src);
        let (p0, l0, scale) = momenta(sim.points());
        sim.run_steps(400);
        let (p, l, _) = momenta(sim.points());
        assert!(
            (p - p0).length() / scale < 1e-10,
            "{name}: linear momentum drifted by {:e}",
            (p - p0).length() / scale
        );
        assert!((l - l0).length() / (scale * 0.012) < 1e-10, "{name}: angular momentum drifted");
        assert!(sim.energy().internal > 1e-3 * sim.energy().kinetic, "{name}: the block should store strain energy");
    }
}

/// Both models are objective: a rigid motion (a large rotation and a translation) stretches
/// no bond, so forces, dilatation and energy vanish to round-off -- against the forces of a
/// small strain of 1e-4, which the same check would see.
#[test]
fn rigid_motion_gives_no_force() {
    for (materials, name, _) in models() {
        let mut sim = sim(&block(&materials, name, 8, ""));
        let c = centroid(sim.points());
        deform(&mut sim, |x| c + DMat3::from_diagonal(DVec3::new(1.0 + 1e-4, 1.0, 1.0)) * (x - c));
        let reference = sim.points().force.iter().map(|f| f.length()).fold(0.0, f64::max);
        let strained_energy = sim.energy().parts()["elastic"];
        assert!(reference > 0.0 && strained_energy > 0.0);
        let rotation = DMat3::from_axis_angle(DVec3::new(1.0, 2.0, -0.5).normalize(), 0.9);
        deform(&mut sim, |x| DVec3::new(0.3, -0.1, 0.2) + rotation * x);
        let worst = sim.points().force.iter().map(|f| f.length()).fold(0.0, f64::max);
        assert!(worst < 1e-7 * reference, "{name}: rigid motion force {worst:e} vs strained {reference:e}");
        let energy = sim.energy().parts()["elastic"];
        assert!(energy.abs() < 1e-12 * strained_energy, "{name}: rigid motion stores {energy:e} J");
    }
}

/// Bonds with weight 0 carry no force and drop out of the dilatation. Every bond across the
/// plane x = 4 mm is cut (both copies), then the right half is moved away rigidly: no intact
/// bond changes length, so every force and every theta must be zero -- while the same motion
/// of the uncut block pulls hard. Then, for LPS, an isotropic stretch s of the cut block: each
/// particle's theta is 3 s m_intact / m with the reference weighted volume m (Peridigm's
/// convention), computed here from the table.
#[test]
fn broken_bonds_carry_no_force_and_drop_out_of_the_dilatation() {
    for (materials, name, _) in models() {
        let mut sim = sim(&block(&materials, name, 8, ""));
        let cut = 4e-3;
        let apart = |x: DVec3| if x.x > cut { x + DVec3::new(2e-4, 0.0, 0.0) } else { x };
        deform(&mut sim, apart);
        let uncut = sim.points().force.iter().map(|f| f.length()).fold(0.0, f64::max);
        {
            let points = sim.points().clone();
            let table = &mut sim.world.resource_mut::<FamilyTable>().0;
            for i in 0..points.len() {
                for b in table.row(i) {
                    let j = table.neighbours[b] as usize;
                    if (points.reference[i].x.x > cut) != (points.reference[j].x.x > cut) {
                        table.weight[b] = 0.0;
                    }
                }
            }
        }
        deform(&mut sim, apart);
        let worst = sim.points().force.iter().map(|f| f.length()).fold(0.0, f64::max);
        assert!(uncut > 0.0 && worst < 1e-9 * uncut, "{name}: force {worst:e} across cut bonds (uncut {uncut:e})");
        if name != "alu" {
            continue;
        }
        let n = sim.points().len();
        assert!((0..n).all(|i| field(&sim, "dilatation", i).abs() < 1e-12), "cut bonds still dilate");
        let s = 1e-4;
        let c = centroid(sim.points());
        deform(&mut sim, |x| c + (x - c) * (1.0 + s));
        let table = &sim.world.resource::<FamilyTable>().0;
        let m = &sim.world.resource::<LpsBodies>().0[0].weighted_volume;
        let points = sim.points();
        let mut reduced = 0;
        for i in 0..n {
            let intact: f64 = table
                .row(i)
                .map(|b| {
                    let r = points.reference[table.neighbours[b] as usize];
                    table.weight[b] as f64 * r.volume * (r.x - points.reference[i].x).length_squared()
                })
                .sum();
            let expected = 3.0 * s * intact / m[i];
            assert!((field(&sim, "dilatation", i) - expected).abs() < 1e-9 * s, "theta at {i}");
            reduced += usize::from(intact < 0.999 * m[i]);
        }
        assert!(reduced > n / 4, "the cut should shorten many families ({reduced} of {n})");
    }
}

/// Period of the first longitudinal mode of a free bar (length 0.1 m, square cross-section
/// `width`), from two zero crossings of its end's velocity, as systems_tests/wave_speed.rs:
/// the bar speed 2 L / period.
fn bar_speed(materials: &str, name: &str, width: f64) -> f64 {
    let length = 0.1;
    let src = format!(
        r#"Scene(
    name: "bar",
    materials: {{ {materials} }},
    bodies: [Body(
        name: "bar",
        material: "{name}",
        shape: Box(min: (0.0, 0.0, 0.0), max: ({length}, {width}, {width})),
        spacing: 1e-3,
        horizon_factor: 3.015,
        initial_velocity: [LongitudinalMode(axis: X, amplitude: 1.0)],
    )],
    solver: Solver(end_time: 80e-6),
    output: Output(vtu: false),
)"#
    );
    let mut sim = sim(&src);
    let range = sim.world.resource::<Bodies>().0[0].points.clone();
    let end: Vec<usize> = range.filter(|&i| sim.points().reference[i].x.x < 2e-3).collect();
    let end_velocity = |p: &Points| end.iter().map(|&i| p.velocity[i].x).sum::<f64>() / end.len() as f64;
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
    assert_eq!(crossings.len(), 2, "{name}: expected two zero crossings of the end velocity");
    2.0 * length / (2.0 * (crossings[1] - crossings[0]))
}

/// The long-wavelength bar speed against sqrt(E / rho). Two effects of the discretisation
/// are separated so that each can be checked:
/// - surface: particles within a horizon of a free face miss part of their family (PMB is
///   softer there, LPS stiffer); the layer has a fixed thickness, so the speed error is linear
///   in 1/width (measured: PMB -1.5 % at 8 mm, LPS +8.7 % at 8 mm, +5.6 % at 12, +4.3 % at 16,
///   error x width constant to 5 %), and the speeds at widths 8 and 16 mm extrapolate to an
///   infinitely wide bar as 2 c(16) - c(8);
/// - lattice: the bulk of a simple cubic lattice is cubic, not isotropic, and a bar along a
///   cube axis has Young's modulus E_100 = (C11 - C12)(C11 + 2 C12)/(C11 + C12), with
///   (from W above) PMB C11 = 9K (1/3 - 2q), C12 = 9K q, and LPS C11 = K - 5G/3 + 15G (1/3 - 2q),
///   C12 = K - 5G/3 + 15G q, where q = <nx^2 ny^2> over the bulk family (weights w |xi| and
///   w |xi|^2), summed here; q = 1/15 gives the isotropic E exactly.
///
/// The extrapolated speed must match sqrt(E_100 / rho) within 1 % (what is left: the 1/width^2
/// corner terms, Rayleigh-Love under 1e-3), and E_100 lies within 8 % (PMB) and 1 % (LPS) of
/// the isotropic E = 9KG/(3K + G).
#[test]
fn bar_wave_speed_matches_sqrt_e_over_rho() {
    let [s1, q1, s2, q2] = lattice_sums();
    for (materials, name, shear) in models() {
        let (narrow, wide) = (bar_speed(&materials, name, 0.008), bar_speed(&materials, name, 0.016));
        let extrapolated = 2.0 * wide - narrow;
        let (c11, c12) = if name == "glass" {
            let q = q1 / s1;
            (9.0 * K * (1.0 / 3.0 - 2.0 * q), 9.0 * K * q)
        } else {
            let (q, lambda) = (q2 / s2, K - 5.0 * shear / 3.0);
            (lambda + 15.0 * shear * (1.0 / 3.0 - 2.0 * q), lambda + 15.0 * shear * q)
        };
        let e_100 = (c11 - c12) * (c11 + 2.0 * c12) / (c11 + c12);
        let e = 9.0 * K * shear / (3.0 * K + shear);
        let theory = (e_100 / RHO).sqrt();
        let error = (extrapolated - theory).abs() / theory;
        eprintln!(
            "{name}: bar speed {narrow:.1} (8 mm), {wide:.1} (16 mm), extrapolated {extrapolated:.1} m/s; sqrt(E_100/rho) {theory:.1}, sqrt(E/rho) {:.1} m/s",
            (e / RHO).sqrt()
        );
        assert!(
            error < 0.01,
            "{name}: extrapolated bar speed {extrapolated:.1} vs {theory:.1} m/s: {:.2} %",
            100.0 * error
        );
        let anisotropy = if name == "glass" { 0.08 } else { 0.01 };
        assert!((e_100 / e - 1.0).abs() < anisotropy, "{name}: E_100 / E = {}", e_100 / e);
    }
}

/// The energies are exact potentials of the forces, so Verlet at a fixed fraction of the
/// Silling-Askari step keeps kinetic + stored energy within 0.5 % over 2000 steps of a
/// vibration (as systems_tests/conservation.rs for correspondence), the step is stable, and
/// the ledger's work-based internal energy matches the reported "elastic" part (the
/// breakdown closes).
#[test]
fn long_elastic_run_conserves_energy_and_the_breakdown_closes() {
    for (materials, name, _) in models() {
        let src = box_scene(
            &materials,
            name,
            (20, 5, 5),
            "initial_velocity: [LongitudinalMode(axis: X, amplitude: 20.0)],",
            "Solver(end_time: 1.0)",
        );
        let mut sim = sim(&src);
        let stored = |sim: &Simulation| {
            if name == "glass" { bond_based::stored_energy(&sim.world) } else { lps::stored_energy(&sim.world) }
                .expect("the model reports a stored energy")
        };
        let e0 = sim.energy().kinetic + stored(&sim);
        let (mut worst, mut peak): (f64, f64) = (0.0, 0.0);
        for _ in 0..200 {
            sim.run_steps(10);
            let w = stored(&sim);
            worst = worst.max((sim.energy().kinetic + w - e0).abs() / e0);
            peak = peak.max(w);
        }
        assert_eq!(sim.clock().step, 2000, "{name}: the run stopped early");
        assert!(peak > 0.3 * e0, "{name}: strain energy peaked at only {:.3} of the total", peak / e0);
        assert!(worst < 5e-3, "{name}: total energy drifted by {:.3} %", 100.0 * worst);
        sim.evaluate();
        let breakdown = sim.energy().breakdown_error().expect("the model reports its part");
        assert!(breakdown < 5e-3, "{name}: breakdown error {breakdown:e}");
        assert!(sim.energy().balance_error() < 5e-3);

        // The step bound is a real bound: at 0.99 of it, 3000 more steps stay bounded (an
        // unstable step grows the highest mode by orders of magnitude within a few hundred).
        let mut sim = sim_with(
            &src.replace("Solver(end_time: 1.0)", "Solver(end_time: 1.0, safety_factor: 0.99)"),
            &MaterialRegistry::with_builtin(),
            2,
        );
        let e0 = sim.energy().kinetic + stored(&sim);
        sim.run_steps(3000);
        assert_eq!(sim.clock().step, 3000, "{name}: the run at 0.99 of the stable step stopped early");
        let drift = (sim.energy().kinetic + stored(&sim) - e0).abs() / e0;
        assert!(drift < 0.02, "{name}: energy moved by {:.2} % at 0.99 of the stable step", 100.0 * drift);
    }
}

/// A PMB-only scene has no gradient, stress or correspondence force system, and no F or P
/// tables; the same scene with a LinearElastic body has them.
#[test]
fn a_bond_model_scene_runs_no_correspondence_system() {
    let registry = MaterialRegistry::with_builtin();
    for (materials, name, system) in [(pmb(), "glass", "pmb_force"), (lps(), "alu", "lps_force")] {
        let sim = sim_with(&block(&materials, name, 6, ""), &registry, 1);
        let names = sim.system_names();
        assert!(names.iter().any(|n| n.contains(system)), "missing {system} in {names:?}");
        for forbidden in ["gradient", "stress_update", "internal_force", "viscous", "stabilisation"] {
            assert!(!names.iter().any(|n| n.contains(forbidden)), "{name} scene runs {forbidden}: {names:?}");
        }
        assert!(sim.world.get_resource::<Deformation>().is_none() && sim.world.get_resource::<StressTable>().is_none());
    }
    let elastic = sim_with(&block(STEEL, "steel", 6, ""), &registry, 1);
    let names = elastic.system_names();
    assert!(["gradient", "stress_update", "internal_force"].iter().all(|s| names.iter().any(|n| n.contains(s))));
    assert!(!names.iter().any(|n| n.contains("pmb_force") || n.contains("lps_force")), "{names:?}");
}

/// Two bodies far apart: a PMB bar and a steel (correspondence) bar, at a fixed step below
/// both stable steps. In the mixed scene each kernel runs only over its own body's rows, and
/// each body moves bit for bit as it does alone in a scene of its own.
#[test]
fn a_mixed_scene_runs_each_pipeline_on_its_own_rows() {
    let body = |name: &str, material: &str, y: f64| {
        format!(
            r#"Body(name: "{name}", material: "{material}", shape: Box(min: (0.0, {y}, 0.0), max: (0.016, {}, 0.005)),
               spacing: 1e-3, horizon_factor: 3.015,
               initial_velocity: [LongitudinalMode(axis: X, amplitude: 20.0), Rotation(center: (0.008, {y}, 0.0), angular_velocity: (0.0, 0.0, 3000.0))])"#,
            y + 0.005
        )
    };
    let scene_of = |bodies: &[String]| {
        format!(
            r#"Scene(name: "mixed", materials: {{ {STEEL}, {} }}, bodies: [{}],
               solver: Solver(end_time: 1.0, time_step: 5e-8), output: Output(vtu: false))"#,
            pmb(),
            bodies.join(", ")
        )
    };
    let (glass, steel) = (body("plate", "glass", 0.0), body("bar", "steel", 0.05));
    let registry = MaterialRegistry::with_builtin();
    let run = |src: String| {
        let mut sim = sim_with(&src, &registry, 2);
        sim.run_steps(200);
        sim
    };
    let mixed = run(scene_of(&[glass.clone(), steel.clone()]));
    let names = mixed.system_names();
    assert!(
        ["pmb_force", "gradient", "stress_update", "internal_force"]
            .iter()
            .all(|s| names.iter().any(|n| n.contains(s)))
    );
    let rows = &mixed.world.resource::<perimpact::correspondence::CorrespondenceRows>().0;
    let bodies = &mixed.world.resource::<Bodies>().0;
    assert_eq!(rows, &vec![bodies[1].points.clone()], "correspondence runs over the steel rows only");
    // PMB rows keep F = I: the gradient never visited them.
    let f = &mixed.world.resource::<Deformation>().f;
    assert!(bodies[0].points.clone().all(|i| f[i] == DMat3::IDENTITY));
    assert!(bodies[1].points.clone().any(|i| f[i] != DMat3::IDENTITY));
    for (alone, index) in [(run(scene_of(&[glass])), 0), (run(scene_of(&[steel])), 1)] {
        let range = bodies[index].points.clone();
        let (a, b) = (&alone.points().position, &mixed.points().position[range.clone()]);
        assert_eq!(a.len(), range.len());
        assert!(a.iter().zip(b).all(|(p, q)| p == q), "body {index} moves differently in the mixed scene");
        assert!(a.iter().zip(&alone.points().reference).any(|(p, r)| (*p - r.x).length() > 1e-6), "it moved");
    }
    // Energy: the correspondence body's stored energy and the PMB body's add up to the
    // ledger's elastic part.
    let mut mixed = mixed;
    mixed.evaluate();
    let sum =
        stored_energy::<StVenantKirchhoff>(&mixed.world).unwrap() + bond_based::stored_energy(&mixed.world).unwrap();
    assert!((mixed.energy().parts()["elastic"] - sum).abs() < 1e-12 * sum.abs());
}
