//! The composition of bond models with the bond laws that can judge inside their walk
//! (`bond_pass`): which law a body's pass takes is chosen here, beside the laws, so that neither
//! the model nor the law names the other.

use super::CriticalStretchBodies;
use crate::bond_pass::{BondSum, Bonds, Unbreakable, bond_pass};
use std::ops::Range;

/// `sum` over the body's `rows`, fused with the body's bond-breaking law where it has one
/// (today: critical stretch), else with no verdicts. A new bond model calls this with its own
/// [`BondSum`] and gets the fusion; a new bond law adds its branch here.
pub fn sum_and_judge<S: BondSum>(
    sum: &S,
    stretch: Option<&mut CriticalStretchBodies>,
    bonds: Bonds,
    rows: Range<usize>,
    out: &mut [S::Out],
) {
    if let Some(law) = stretch
        && let Some(k) = law.body_with_rows(&rows)
    {
        law.judge_in(k, bonds.position, |rule, next| bond_pass(sum, rule, bonds, rows, out, next));
        return;
    }
    bond_pass(sum, &Unbreakable, bonds, rows.clone(), out, &mut vec![(); rows.len()]);
}
