//! One visit per bond: a bond model's sum and a bond damage law's verdict in the same loop.
//!
//! A bond-based body with a bond-breaking law used to walk its bonds twice a step: once for the
//! force, once more to check each bond's stretch (36-50 % of the step on the PMB scenes). Both
//! walks load the same neighbour, reference and current positions, so here they are one loop,
//! generic over both parts and monomorphised per pair: the model supplies what a bond adds to
//! its row ([`BondSum`]) and the law what it decides about the bond ([`BondRule`]). Neither
//! plugin knows the other; the coupling is the composition (`damage::fused::sum_and_judge`,
//! beside the laws it can fuse), chosen at run time per body and compiled once per pair.
//!
//! The verdicts are *deferred*: the loop records which bonds break and each row's next state,
//! and the law's own decide system applies them where the unfused pass would have decided
//! (`DamagePhase::Decide`, after contact, which reads the weights). Contact may also move
//! particles in between (the decomposition response projects them onto a projectile): the law
//! keeps the positions it judged and judges again the rows that moved and their neighbours.
//! Results are therefore bitwise those of the two separate passes: the same squared lengths
//! feed the same tests, the force still sees this step's weights, and a broken bond skipped by
//! the sum would have added a signed zero to a sum that cannot be -0.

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
    /// Bond k of a segment (its neighbour, weight, the neighbour's volume, the current bond
    /// vector and the squared reference and current lengths).
    fn bond(&self, acc: &mut Self::Acc, seg: &Segment, k: usize);
    /// The bonds of a segment of a row, in order: what `bond` does to each. A model overrides
    /// it to do the segment's arithmetic side by side (square roots and divisions four lanes
    /// at a time), and must then give the same bits as `bond`.
    #[inline(always)]
    fn segment(&self, acc: &mut Self::Acc, seg: &Segment) {
        for k in 0..seg.n {
            self.bond(acc, seg, k);
        }
    }
    fn finish(&self, acc: Self::Acc, i: usize, out: &mut Self::Out);
}

/// Bonds a segment holds: a whole row of the usual families (113 bonds at 3 dx, 256 at 4 dx
/// in two segments); 8 KiB, one per work item of the pass.
pub const SEGMENT: usize = 128;

/// Up to [`SEGMENT`] intact bonds of a row, as the pass loaded them (structure of arrays, so
/// a model reads four lanes with one load); entries from `n` up to the next multiple of four
/// hold a harmless bond of weight 0 and unit lengths, so a model may compute whole lanes.
pub struct Segment {
    pub n: usize,
    pub j: [u32; SEGMENT],
    pub slot: [u32; SEGMENT],
    pub w: [f64; SEGMENT],
    pub volume: [f64; SEGMENT],
    pub y: [DVec3; SEGMENT],
    pub length2: [f64; SEGMENT],
    pub current2: [f64; SEGMENT],
}

impl Default for Segment {
    fn default() -> Self {
        Self::new()
    }
}

impl Segment {
    pub fn new() -> Self {
        Segment {
            n: 0,
            j: [0; SEGMENT],
            slot: [0; SEGMENT],
            w: [0.0; SEGMENT],
            volume: [0.0; SEGMENT],
            y: [DVec3::ZERO; SEGMENT],
            length2: [1.0; SEGMENT],
            current2: [1.0; SEGMENT],
        }
    }

    /// Entries up to the end of the last four-lane group that holds a bond.
    pub fn lanes(&self) -> usize {
        self.n.div_ceil(4) * 4
    }

    /// Pads the last group with harmless bonds.
    pub fn pad(&mut self) {
        for k in self.n..self.lanes() {
            self.w[k] = 0.0;
            self.volume[k] = 0.0;
            self.length2[k] = 1.0;
            self.current2[k] = 1.0;
        }
    }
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

/// What a pass reads: the bond table and the points' reference and current positions.
#[derive(Clone, Copy)]
pub struct Bonds<'a> {
    pub fam: &'a Families,
    pub reference: &'a [RefPoint],
    pub position: &'a [DVec3],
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
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct Breaks {
    pub bonds: Vec<(u32, u32)>,
    pub rows: Vec<u32>,
    pub pairs: Vec<(u32, u32)>,
}

/// Visits every intact bond of `rows` once: `sum` accumulates into `out` (one entry a row),
/// `rule` judges the bond and leaves each row's next state in `next`. Returns the verdicts per
/// chunk, in row order (empty for an unbreakable rule). A model's `segment` chooses its own
/// instructions (PMB's: AVX2 where the CPU has it), with the same bits either way.
pub fn bond_pass<S: BondSum, B: BondRule>(
    sum: &S,
    rule: &B,
    bonds: Bonds,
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
            let mut segment = Box::new(Segment::new());
            for (k, (out, next)) in out.iter_mut().zip(next.iter_mut()).enumerate() {
                let i = first + c * ROW_MIN_LEN + k;
                visit_row(sum, rule, bonds, i, out, next, &mut breaks, &mut segment);
            }
            breaks
        })
        .filter(|b| !b.bonds.is_empty())
        .collect()
}

/// One row of [`bond_pass`]: its sum into `out`, its next state into `next`, its verdicts
/// appended to `breaks`, with `segment` as scratch.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub fn visit_row<S: BondSum, B: BondRule>(
    sum: &S,
    rule: &B,
    bonds: Bonds,
    i: usize,
    out: &mut S::Out,
    next: &mut B::Next,
    breaks: &mut Breaks,
    segment: &mut Segment,
) {
    let Bonds { fam, reference, position } = bonds;
    let (offsets, neighbours, weights) = (&fam.offsets, &fam.neighbours, &fam.weight);
    let (s, e) = (offsets[i] as usize, offsets[i + 1] as usize);
    let (x_i, y_i) = (reference[i].x, position[i]);
    let mut acc = sum.start(i);
    let mut state = rule.start(i);
    let mut any = false;
    let mut b = s;
    while b < e {
        // Gather the next segment of intact bonds, then sum it and judge it in bond order.
        let seg = &mut *segment;
        let mut n = 0;
        while b < e && n < SEGMENT {
            let w = weights[b];
            if w != 0.0 {
                let j = neighbours[b] as usize;
                let r_j = &reference[j];
                let y = position[j] - y_i;
                seg.j[n] = j as u32;
                seg.slot[n] = b as u32;
                seg.w[n] = w as f64;
                seg.volume[n] = r_j.volume;
                seg.y[n] = y;
                seg.length2[n] = (r_j.x - x_i).length_squared();
                seg.current2[n] = y.length_squared();
                n += 1;
            }
            b += 1;
        }
        seg.n = n;
        seg.pad();
        sum.segment(&mut acc, seg);
        if B::BREAKS {
            for k in 0..seg.n {
                let j = seg.j[k] as usize;
                if rule.breaks(&mut state, j, seg.length2[k], seg.current2[k]) {
                    breaks.bonds.push((i as u32, seg.slot[k]));
                    any = true;
                    if j > i {
                        breaks.pairs.push((i as u32, j as u32));
                    }
                }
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
    fn bond(&self, _: &mut (), _: &Segment, _: usize) {}
    fn finish(&self, _: (), _: usize, _: &mut ()) {}
}
