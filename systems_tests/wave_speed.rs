//! Long-wavelength wave speed of an elastic bar against the closed form.

use crate::common::{assert_same_bits, shipped_sim, sim};
use perimpact::integrate::Clock;
use perimpact::material::EvaluateEveryRow;
use perimpact::points::{Bodies, Points};
use perimpact::sim::Simulation;

/// A free bar ringing in its first longitudinal mode has period T = 2 L / c with the bar
/// speed c = sqrt(E / rho) (Rayleigh-Love correction for radius r and wavelength 2L is
/// about nu^2 pi^2 (r/2L)^2 / 2 < 1e-4 here, negligible against the 2 % tolerance).
#[test]
fn bar_wave_speed_matches_sqrt_e_over_rho_within_two_percent() {
    // The bar of the point-probe tests, with no probe.
    let (e, rho, length) = (crate::point_probes::E, crate::point_probes::RHO, crate::point_probes::LENGTH);
    let src = crate::point_probes::ringing_bar("");
    let mut sim = sim(&src);
    let range = sim.world.resource::<Bodies>().0[0].points.clone();
    let end: Vec<usize> = {
        let points = sim.points();
        range.filter(|&i| points.reference[i].x.x < 2e-3).collect()
    };
    let end_velocity = |points: &Points| end.iter().map(|&i| points.velocity[i].x).sum::<f64>() / end.len() as f64;
    // v_end(t) = A cos(2 pi t / T): zero crossings at T/4 and 3T/4.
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
    assert_eq!(crossings.len(), 2, "expected two zero crossings of the end velocity");
    let period = 2.0 * (crossings[1] - crossings[0]);
    let measured = 2.0 * length / period;
    let theory = (e / rho).sqrt();
    let error = (measured - theory).abs() / theory;
    assert!(error < 0.02, "bar speed {measured:.1} m/s vs sqrt(E/rho) = {theory:.1} m/s: error {:.2} %", 100.0 * error);
}

/// The stable step's screen (README "Speed") skips the eigenvalues of the rows that cannot set
/// the step; it must choose exactly the steps of evaluating every row. The Taylor bar, where a
/// few squashed rows set the step, with mass scaling asking for mass at the face; and a ringing
/// bar, where every row is alike and the first screen lets them all through to the second:
/// every step and the final state bitwise equal, with the screen and with every row evaluated.
#[test]
fn the_stable_step_screen_gives_the_steps_of_evaluating_every_row() {
    fn steps(mut sim: Simulation, every_row: bool) -> (Vec<u64>, Simulation) {
        if every_row {
            sim.world.insert_resource(EvaluateEveryRow);
        }
        let mut dts = Vec::new();
        sim.run(|world| dts.push(world.resource::<Clock>().dt.to_bits())).unwrap();
        (dts, sim)
    }
    let taylor = || {
        shipped_sim(
            "taylor_copper.ron",
            &[
                "bodies.bar.spacing=0.0009",
                "solver.end_time=40e-6",
                "solver.mass_scaling=MassScaling(minimum_step: 2e-8)",
            ],
        )
    };
    let ringing = || sim(&crate::point_probes::ringing_bar(""));
    for (name, build) in [("taylor", &taylor as &dyn Fn() -> Simulation), ("ringing bar", &ringing)] {
        let (screened, a) = steps(build(), false);
        let (every, b) = steps(build(), true);
        assert!(screened.len() > 100, "{name}: {} steps", screened.len());
        let first = screened.iter().zip(&every).position(|(a, b)| a != b);
        assert!(first.is_none() && screened.len() == every.len(), "{name}: the steps differ from step {first:?} on");
        assert_same_bits(&a, &b);
    }
}
