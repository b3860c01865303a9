//! Critical-stretch bond breaking (Silling & Askari 2005, with the compression toughening
//! s0 = s00 - alpha s_min). A bond breaks for good once its stretch exceeds
//! min(s0_i, s0_j). The threshold is the one of the previous step (as LAMMPS' PMB does) and
//! the decision reads only the current positions, so each row decides its own bonds, both
//! copies of a bond reach the same verdict, and the visit order cannot matter.

use super::{FractureEvents, PendingDamage};
use crate::bond_pass::{BondRule, Bonds, Breaks, NothingSummed, Segment, bond_pass, cut, visit_row};
use crate::correspondence::FamilyTable;
use crate::family::Families;
use crate::points::Points;
use crate::stage::{DamagePhase, SimBuilder};
use bevy_ecs::prelude::*;
use glam::DVec3;
use rayon::prelude::*;
use std::ops::Range;

/// The bodies that break bonds by stretch, and every point's current threshold.
#[derive(Resource, Debug, Clone)]
pub struct CriticalStretchBodies {
    /// (rows, s00, alpha) per body.
    pub bodies: Vec<(Range<usize>, f64, f64)>,
    /// s0 of every point from the previous step; infinite for points without the law.
    pub threshold: Vec<f64>,
    /// Per body, the verdicts a bond model's pass reached this step (`judge_in`), waiting for
    /// the decide system; None between steps.
    judged: Vec<Option<Judged>>,
    /// The thresholds this step's passes computed, copied over `threshold` once all are done.
    next: Vec<f64>,
    /// Judge every body in a walk of its own, even where its bond model could judge inside its
    /// pass: a diagnostic (the same bits, another time; `systems_tests/damage.rs` compares).
    pub separate_walk: bool,
}

/// The law for `bodies` (rows, s00, alpha): installed with them, or joined by them where
/// another body has it already (a body added during a run: its rows start at s00).
pub(super) fn add(builder: &mut SimBuilder, bodies: Vec<(Range<usize>, f64, f64)>) {
    if let Some(mut law) = builder.world.get_resource_mut::<CriticalStretchBodies>() {
        for (range, s00, _) in &bodies {
            law.threshold[range.clone()].fill(*s00);
        }
        law.bodies.extend(bodies);
        return;
    }
    install(builder, bodies);
}

fn install(builder: &mut SimBuilder, bodies: Vec<(Range<usize>, f64, f64)>) {
    let n = builder.world.resource::<Points>().len();
    let mut threshold = vec![f64::INFINITY; n];
    for (range, s00, _) in &bodies {
        threshold[range.clone()].fill(*s00);
    }
    builder.world.insert_resource(CriticalStretchBodies {
        bodies,
        threshold,
        judged: Vec::new(),
        next: Vec::new(),
        separate_walk: false,
    });
    // Rows added have no law here until their body joins it (`add`).
    crate::rows::follow(&mut builder.world, "critical_stretch", |world, change| {
        let mut law = world.resource_mut::<CriticalStretchBodies>();
        change.points.table(&mut law.threshold, f64::INFINITY);
        for (range, _, _) in law.bodies.iter_mut() {
            *range = change.points.range(range.clone());
        }
    });
    // Rows without the law have an infinite threshold, which JSON cannot hold: saved as null.
    crate::checkpoint::register::<Vec<Option<f64>>>(
        &mut builder.world,
        "critical_stretch",
        |w| w.resource::<CriticalStretchBodies>().threshold.iter().map(|t| t.is_finite().then_some(*t)).collect(),
        |w, t| {
            w.resource_mut::<CriticalStretchBodies>().threshold =
                t.into_iter().map(|t| t.unwrap_or(f64::INFINITY)).collect()
        },
    );
    builder.schedule.add_systems(break_stretched_bonds.in_set(DamagePhase::Decide));
}

/// Critical stretch as a bond rule: a row's state is its previous threshold and the smallest
/// stretch of its surviving bonds; its next state is its next threshold.
pub struct StretchRule<'a> {
    s00: f64,
    alpha: f64,
    previous: &'a [f64],
}

impl BondRule for StretchRule<'_> {
    const BREAKS: bool = true;
    type Row = (f64, f64);
    type Next = f64;

    fn start(&self, i: usize) -> (f64, f64) {
        (self.previous[i], f64::INFINITY)
    }

    fn breaks(&self, (s0_i, s_min): &mut (f64, f64), j: usize, length2: f64, current2: f64) -> bool {
        // |Y| / |xi| - 1 > s0 as |Y|^2 > (1 + s0)^2 |xi|^2: no square root unless the
        // toughening needs the stretch itself.
        let limit = 1.0 + s0_i.min(self.previous[j]);
        if current2 > limit * limit * length2 {
            return true;
        }
        if self.alpha > 0.0 {
            *s_min = s_min.min((current2 / length2).sqrt() - 1.0);
        }
        false
    }

    fn finish(&self, (_, s_min): (f64, f64)) -> f64 {
        // s_min over the surviving bonds: compression (s_min < 0) toughens.
        if s_min.is_finite() { self.s00 - self.alpha * s_min } else { self.s00 }
    }
}

/// A body's verdicts from its bond model's pass, and the positions they were reached at.
#[derive(Debug, Clone)]
struct Judged {
    breaks: Vec<Breaks>,
    positions: Vec<DVec3>,
}

impl CriticalStretchBodies {
    /// The body of the law whose rows are exactly `rows` (a bond model's body), if any.
    pub fn body_with_rows(&self, rows: &Range<usize>) -> Option<usize> {
        if self.separate_walk {
            return None;
        }
        self.bodies.iter().position(|(r, _, _)| r == rows)
    }

    /// Lets a bond model's pass judge body k's bonds (`pass` gets the rule and the body's slice
    /// of next thresholds); its verdicts wait for this law's decide system.
    pub fn judge_in(
        &mut self,
        k: usize,
        position: &[DVec3],
        pass: impl FnOnce(&StretchRule, &mut [f64]) -> Vec<Breaks>,
    ) {
        let (range, s00, alpha) = self.bodies[k].clone();
        self.next.resize(self.threshold.len(), f64::INFINITY);
        self.judged.resize_with(self.bodies.len(), || None);
        let rule = StretchRule { s00, alpha, previous: &self.threshold };
        let breaks = pass(&rule, &mut self.next[range.clone()]);
        // The copy is a parallel one: on one thread it was a tenth of the step's serial time.
        let mut positions = Vec::with_capacity(range.len());
        position[range].par_iter().copied().collect_into_vec(&mut positions);
        self.judged[k] = Some(Judged { breaks, positions });
    }
}

/// Breaks the bonds stretched past their threshold and updates the thresholds. A body whose
/// bond model judged its bonds this step already (`judge_in`) has its verdicts applied; the
/// others are judged here by the same rule, so both give the same bits.
pub fn break_stretched_bonds(
    mut law: ResMut<CriticalStretchBodies>,
    mut families: ResMut<FamilyTable>,
    points: Res<Points>,
    mut pending: ResMut<PendingDamage>,
    mut events: Option<ResMut<FractureEvents>>,
) {
    let CriticalStretchBodies { bodies, threshold, judged, next, .. } = &mut *law;
    next.resize(threshold.len(), f64::INFINITY);
    judged.resize_with(bodies.len(), || None);
    let fam = &mut families.0;
    for ((range, s00, alpha), judged) in bodies.iter().zip(judged.iter_mut()) {
        let rule = StretchRule { s00: *s00, alpha: *alpha, previous: threshold };
        let breaks = match judged.take() {
            Some(judged) => {
                let moved = moved_rows(range.start, &judged.positions, &points.position[range.clone()]);
                if moved.is_empty() {
                    judged.breaks
                } else {
                    judge_again(&rule, fam, &points, range, &moved, judged.breaks, next)
                }
            }
            None => {
                let mut rows = vec![(); range.len()];
                let next = &mut next[range.clone()];
                let bonds = Bonds { fam, reference: &points.reference, position: &points.position };
                bond_pass(&NothingSummed, &rule, bonds, range.clone(), &mut rows, next)
            }
        };
        cut(&mut fam.weight, &breaks);
        for b in breaks {
            pending.touched.extend(b.rows);
            if let Some(events) = events.as_deref_mut() {
                events.bonds.extend(b.pairs);
            }
        }
    }
    // Every body judged against the thresholds of the previous step; now they move on.
    for (range, _, _) in bodies.iter() {
        threshold[range.clone()].par_iter_mut().zip(&next[range.clone()]).for_each(|(t, n)| *t = *n);
    }
}

/// The rows whose position changed since `judged` was taken (bit for bit).
fn moved_rows(first: usize, judged: &[DVec3], now: &[DVec3]) -> Vec<usize> {
    let same = |a: &DVec3, b: &DVec3| a.to_array().map(f64::to_bits) == b.to_array().map(f64::to_bits);
    judged.par_iter().zip(now).enumerate().filter(|(_, (a, b))| !same(a, b)).map(|(k, _)| first + k).collect()
}

/// The verdicts of a fused pass with the rows that moved after it, and their neighbours (bonds
/// are stored both ways), judged again at the current positions; in row order, as one pass
/// over the body would give them.
fn judge_again(
    rule: &StretchRule,
    fam: &Families,
    points: &Points,
    range: &Range<usize>,
    moved: &[usize],
    judged: Vec<Breaks>,
    next: &mut [f64],
) -> Vec<Breaks> {
    let mut again = vec![false; range.len()];
    for &i in moved {
        again[i - range.start] = true;
        for b in fam.row(i) {
            let j = fam.neighbours[b] as usize;
            if range.contains(&j) {
                again[j - range.start] = true;
            }
        }
    }
    let redo = |i: u32| again[i as usize - range.start];
    let mut merged = Breaks::default();
    for b in judged {
        merged.bonds.extend(b.bonds.into_iter().filter(|(i, _)| !redo(*i)));
        merged.rows.extend(b.rows.into_iter().filter(|i| !redo(*i)));
        merged.pairs.extend(b.pairs.into_iter().filter(|(i, _)| !redo(*i)));
    }
    let redo_rows: Vec<usize> = again.iter().enumerate().filter(|(_, a)| **a).map(|(k, _)| range.start + k).collect();
    let fresh: Vec<(Breaks, f64)> = redo_rows
        .par_iter()
        .map(|&i| {
            let (mut breaks, mut s0, mut segment) = (Breaks::default(), 0.0, Box::new(Segment::new()));
            let (reference, position) = (&points.reference, &points.position);
            visit_row(
                &NothingSummed,
                rule,
                Bonds { fam, reference, position },
                i,
                &mut (),
                &mut s0,
                &mut breaks,
                &mut segment,
            );
            (breaks, s0)
        })
        .collect();
    for (&i, (b, s0)) in redo_rows.iter().zip(fresh) {
        next[i] = s0;
        merged.bonds.extend(b.bonds);
        merged.rows.extend(b.rows);
        merged.pairs.extend(b.pairs);
    }
    // Stable sorts by row: each row's verdicts come from one source, in its own bond order.
    merged.bonds.sort_by_key(|(i, _)| *i);
    merged.rows.sort_unstable();
    merged.pairs.sort_by_key(|(i, _)| *i);
    vec![merged]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bond_pass::{BondSum, Unbreakable};
    use crate::points::RefPoint;

    /// A bond sum that sees every bond's data, so a fused pass that skipped or reordered a bond
    /// would change it: sum of w V_j (length2 + 3 current2) in visit order, folded non-linearly.
    struct Trace;
    impl BondSum for Trace {
        type Acc = f64;
        type Out = f64;
        fn start(&self, i: usize) -> f64 {
            i as f64
        }
        fn bond(&self, acc: &mut f64, seg: &Segment, k: usize) {
            let (w, volume, j) = (seg.w[k], seg.volume[k], seg.j[k]);
            let (length2, current2) = (seg.length2[k], seg.current2[k]);
            *acc = (*acc * 1.000_001 + w * volume * (length2 + 3.0 * current2)) + j as f64 * 1e-9;
        }
        fn finish(&self, acc: f64, _: usize, out: &mut f64) {
            *out = acc;
        }
    }

    /// A 6 x 6 x 6 lattice (spacing 1, bonds within 1.8, both ways, sorted by neighbour) whose
    /// current positions are the reference plus a pseudo-random displacement of up to
    /// `amplitude`, with some bonds broken already.
    fn lattice(amplitude: f64) -> (Families, Vec<RefPoint>, Vec<DVec3>) {
        let n = 6;
        let mut seed = 12345u64;
        let mut random = move || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let reference: Vec<RefPoint> = (0..n * n * n)
            .map(|k| RefPoint {
                x: DVec3::new((k % n) as f64, ((k / n) % n) as f64, (k / (n * n)) as f64),
                volume: 1.0 + 0.1 * random(),
            })
            .collect();
        let position = reference.iter().map(|r| r.x + DVec3::new(random(), random(), random()) * amplitude).collect();
        let rows = (0..reference.len())
            .map(|i| {
                (0..reference.len())
                    .filter(|&j| j != i && (reference[j].x - reference[i].x).length() < 1.8)
                    .map(|j| (j as u32, if (i + j) % 17 == 0 { 0.0 } else { 1.0 }))
                    .collect()
            })
            .collect();
        let mut fam = Families::default();
        fam.push_rows(rows);
        (fam, reference, position)
    }

    fn rule<'a>(previous: &'a [f64], alpha: f64) -> StretchRule<'a> {
        StretchRule { s00: 0.05, alpha, previous }
    }

    #[test]
    fn a_fused_pass_gives_the_sums_and_verdicts_of_the_two_separate_passes() {
        for alpha in [0.0, 0.25] {
            let (fam, reference, position) = lattice(0.12);
            let rows = 0..reference.len();
            // Thresholds that differ row to row, as after some steps of toughening.
            let previous: Vec<f64> = (0..rows.len()).map(|i| 0.03 + 0.002 * (i % 11) as f64).collect();
            let rule = rule(&previous, alpha);

            let (mut fused_sum, mut fused_next) = (vec![0.0; rows.len()], vec![0.0; rows.len()]);
            let fused = bond_pass(
                &Trace,
                &rule,
                Bonds { fam: &fam, reference: &reference, position: &position },
                rows.clone(),
                &mut fused_sum,
                &mut fused_next,
            );

            let mut plain_sum = vec![0.0; rows.len()];
            let mut none = vec![(); rows.len()];
            bond_pass(
                &Trace,
                &Unbreakable,
                Bonds { fam: &fam, reference: &reference, position: &position },
                rows.clone(),
                &mut plain_sum,
                &mut none,
            );
            let mut alone_next = vec![0.0; rows.len()];
            let alone = bond_pass(
                &NothingSummed,
                &rule,
                Bonds { fam: &fam, reference: &reference, position: &position },
                rows.clone(),
                &mut none,
                &mut alone_next,
            );

            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&fused_sum), bits(&plain_sum));
            assert_eq!(bits(&fused_next), bits(&alone_next));
            let flat = |b: &[Breaks]| {
                let bonds: Vec<_> = b.iter().flat_map(|b| b.bonds.clone()).collect();
                let rows: Vec<_> = b.iter().flat_map(|b| b.rows.clone()).collect();
                let pairs: Vec<_> = b.iter().flat_map(|b| b.pairs.clone()).collect();
                (bonds, rows, pairs)
            };
            let (bonds, broke, pairs) = flat(&fused);
            assert_eq!((bonds.clone(), broke, pairs.clone()), flat(&alone));
            // The case is not empty: bonds break, and both copies of each (the rule is symmetric).
            assert!(bonds.len() > 50, "{} bonds broke", bonds.len());
            assert_eq!(bonds.len(), 2 * pairs.len());
            // Bonds broken already are never judged again.
            assert!(bonds.iter().all(|(_, b)| fam.weight[*b as usize] != 0.0));
        }
    }

    #[test]
    fn rows_moved_after_the_fused_pass_are_judged_again_as_a_fresh_pass_would() {
        let (fam, reference, mut position) = lattice(0.1);
        let rows = 0..reference.len();
        let previous = vec![0.04; rows.len()];
        let rule = rule(&previous, 0.25);
        let mut sums = vec![0.0; rows.len()];
        let mut next = vec![0.0; rows.len()];
        let judged = bond_pass(
            &Trace,
            &rule,
            Bonds { fam: &fam, reference: &reference, position: &position },
            rows.clone(),
            &mut sums,
            &mut next,
        );
        let before = position.clone();
        // Contact moves a few particles (as the decomposition response projects them).
        for i in [0, 40, 41, 107, 215] {
            position[i] += DVec3::new(0.07, -0.05, 0.09);
        }
        let points = Points { reference: reference.clone(), position: position.clone(), ..Default::default() };
        let moved = moved_rows(0, &before, &position);
        assert_eq!(moved, vec![0, 40, 41, 107, 215]);
        let again = judge_again(&rule, &fam, &points, &rows, &moved, judged, &mut next);

        let mut none = vec![(); rows.len()];
        let mut fresh_next = vec![0.0; rows.len()];
        let fresh = bond_pass(
            &NothingSummed,
            &rule,
            Bonds { fam: &fam, reference: &reference, position: &position },
            rows.clone(),
            &mut none,
            &mut fresh_next,
        );
        let flat = |b: &[Breaks]| {
            (
                b.iter().flat_map(|b| b.bonds.clone()).collect::<Vec<_>>(),
                b.iter().flat_map(|b| b.rows.clone()).collect::<Vec<_>>(),
                b.iter().flat_map(|b| b.pairs.clone()).collect::<Vec<_>>(),
            )
        };
        assert_eq!(flat(&again), flat(&fresh));
        assert_eq!(
            next.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            fresh_next.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        );
        // The move changed some verdicts, so the test can tell a stale verdict from a fresh one.
        let mut stale_next = vec![0.0; rows.len()];
        let stale = bond_pass(
            &NothingSummed,
            &rule,
            Bonds { fam: &fam, reference: &reference, position: &before },
            rows.clone(),
            &mut none,
            &mut stale_next,
        );
        assert_ne!(flat(&stale), flat(&fresh));
    }
}
