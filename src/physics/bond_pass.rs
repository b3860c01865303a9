//! One visit per bond: a bond model's sum and a bond damage law's verdict in the same loop.
//!
//! A bond-based body with a bond-breaking law used to walk its bonds twice a step: once for the
//! force, once more to check each bond's stretch (36-50 % of the step on the PMB scenes). Both
//! walks load the same neighbour, reference and current positions, so here they are one loop,
//! generic over both parts and monomorphised per pair: the model supplies what a bond adds to
//! its row ([`BondSum`]) and the law what it decides about the bond ([`BondRule`]). Neither
//! plugin knows the other; the coupling is this composition, chosen at run time per body
//! (`fused_rule`) and compiled once per pair.
//!
//! The verdicts are *deferred*: the loop records which bonds break and each row's next state,
//! and the law's own decide system applies them where the unfused pass would have decided
//! (`DamagePhase::Decide`, after contact, which reads the weights). Contact may also move
//! particles in between (the decomposition response projects them onto a projectile): the law
//! keeps the positions it judged and judges again the rows that moved and their neighbours.
//! Results are therefore bitwise those of the two separate passes: the same squared lengths
//! feed the same tests, the force still sees this step's weights, and a broken bond skipped by
//! the sum would have added a signed zero to a sum that cannot be -0.

use crate::damage::CriticalStretchBodies;
use crate::family::Families;
use crate::math::ROW_MIN_LEN;
use crate::points::RefPoint;
use glam::DVec3;
use rayon::prelude::*;
use std::ops::Range;

/// What a bond model adds up over a row's intact bonds.
pub trait BondSum: Sync {
    /// The running sum of a row.
    type Acc;
    /// What a row's sum is written into (one per row of the body).
    type Out: Send;
    fn start(&self, i: usize) -> Self::Acc;
    /// Bond i -> j of weight w; `y` is the current bond vector, `length2` and `current2` the
    /// squared reference and current lengths.
    fn bond(&self, acc: &mut Self::Acc, j: usize, w: f64, r_j: &RefPoint, y: DVec3, length2: f64, current2: f64);
    fn finish(&self, acc: Self::Acc, i: usize, out: &mut Self::Out);
}

/// What a bond damage law decides about each intact bond as the sum visits it.
pub trait BondRule: Sync {
    /// Whether this rule can break anything (an unbreakable pass keeps no records).
    const BREAKS: bool;
    /// A row's state across its bonds.
    type Row;
    /// A row's state after its last bond (the law applies it in its decide system).
    type Next: Send;
    fn start(&self, i: usize) -> Self::Row;
    fn breaks(&self, row: &mut Self::Row, j: usize, length2: f64, current2: f64) -> bool;
    fn finish(&self, row: Self::Row) -> Self::Next;
}

/// Bonds that never break: the model's sum alone.
pub struct Unbreakable;

impl BondRule for Unbreakable {
    const BREAKS: bool = false;
    type Row = ();
    type Next = ();
    fn start(&self, _: usize) {}
    fn breaks(&self, _: &mut (), _: usize, _: f64, _: f64) -> bool {
        false
    }
    fn finish(&self, _: ()) {}
}

/// The verdicts of one chunk of rows, in row order: bonds to cut (row and slot in the bond
/// table), the rows that cut one, and each cut undirected bond once (i < j) for the fracture log.
#[derive(Debug, Clone, Default)]
pub struct Breaks {
    pub bonds: Vec<(u32, u32)>,
    pub rows: Vec<u32>,
    pub pairs: Vec<(u32, u32)>,
}

/// Visits every intact bond of `rows` once: `sum` accumulates into `out` (one entry a row),
/// `rule` judges the bond and leaves each row's next state in `next`. Returns the verdicts per
/// chunk, in row order (empty for an unbreakable rule).
#[allow(clippy::too_many_arguments)]
pub fn bond_pass<S: BondSum, B: BondRule>(
    sum: &S,
    rule: &B,
    fam: &Families,
    reference: &[RefPoint],
    position: &[DVec3],
    rows: Range<usize>,
    out: &mut [S::Out],
    next: &mut [B::Next],
) -> Vec<Breaks> {
    let first = rows.start;
    out.par_chunks_mut(ROW_MIN_LEN)
        .zip(next.par_chunks_mut(ROW_MIN_LEN))
        .enumerate()
        .map(|(c, (out, next))| {
            let mut breaks = Breaks::default();
            for (k, (out, next)) in out.iter_mut().zip(next.iter_mut()).enumerate() {
                visit_row(sum, rule, fam, reference, position, first + c * ROW_MIN_LEN + k, out, next, &mut breaks);
            }
            breaks
        })
        .filter(|b| !b.bonds.is_empty())
        .collect()
}

/// One row of [`bond_pass`]: its sum into `out`, its next state into `next`, its verdicts
/// appended to `breaks`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub fn visit_row<S: BondSum, B: BondRule>(
    sum: &S,
    rule: &B,
    fam: &Families,
    reference: &[RefPoint],
    position: &[DVec3],
    i: usize,
    out: &mut S::Out,
    next: &mut B::Next,
    breaks: &mut Breaks,
) {
    let (offsets, neighbours, weights) = (&fam.offsets, &fam.neighbours, &fam.weight);
    let (s, e) = (offsets[i] as usize, offsets[i + 1] as usize);
    let (x_i, y_i) = (reference[i].x, position[i]);
    let mut acc = sum.start(i);
    let mut state = rule.start(i);
    let mut any = false;
    for b in s..e {
        let w = weights[b];
        if w == 0.0 {
            continue;
        }
        let j = neighbours[b] as usize;
        let r_j = &reference[j];
        let y = position[j] - y_i;
        let (length2, current2) = ((r_j.x - x_i).length_squared(), y.length_squared());
        sum.bond(&mut acc, j, w as f64, r_j, y, length2, current2);
        if B::BREAKS && rule.breaks(&mut state, j, length2, current2) {
            breaks.bonds.push((i as u32, b as u32));
            any = true;
            if j > i {
                breaks.pairs.push((i as u32, j as u32));
            }
        }
    }
    sum.finish(acc, i, out);
    *next = rule.finish(state);
    if any {
        breaks.rows.push(i as u32);
    }
}

/// Cuts the bonds a fused pass judged broken: weight 0 from now on.
pub fn cut(weights: &mut [f32], breaks: &[Breaks]) {
    for (_, b) in breaks.iter().flat_map(|b| &b.bonds) {
        weights[*b as usize] = 0.0;
    }
}

/// A pass that only judges bonds (a bond-breaking law on a body whose model does not fuse it).
pub struct NothingSummed;

impl BondSum for NothingSummed {
    type Acc = ();
    type Out = ();
    fn start(&self, _: usize) {}
    fn bond(&self, _: &mut (), _: usize, _: f64, _: &RefPoint, _: DVec3, _: f64, _: f64) {}
    fn finish(&self, _: (), _: usize, _: &mut ()) {}
}

/// The composition: `sum` over the body's `rows`, fused with the body's bond-breaking law where
/// it has one (today: critical stretch), else with no verdicts. A new bond model calls this
/// with its own [`BondSum`] and gets the fusion; a new bond law adds its branch here.
pub fn sum_and_judge<S: BondSum>(
    sum: &S,
    stretch: Option<&mut CriticalStretchBodies>,
    fam: &Families,
    reference: &[RefPoint],
    position: &[DVec3],
    rows: Range<usize>,
    out: &mut [S::Out],
) {
    if let Some(law) = stretch
        && let Some(k) = law.body_with_rows(&rows)
    {
        law.judge_in(k, position, |rule, next| bond_pass(sum, rule, fam, reference, position, rows, out, next));
        return;
    }
    bond_pass(sum, &Unbreakable, fam, reference, position, rows.clone(), out, &mut vec![(); rows.len()]);
}
