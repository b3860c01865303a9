//! The composition of bond models with the bond laws that can judge inside their walk
//! (`bond_pass`): which law a body's pass takes is chosen here, beside the laws, so that neither
//! the model nor the law names the other.

use super::CriticalStretchBodies;
use crate::bond_pass::{BondSum, Bonds, Unbreakable, bond_pass};
use crate::row_share::RowShare;
use std::ops::Range;

/// `sum` over the body's `rows`, fused with the body's bond-breaking law where it has one
/// (today: critical stretch), else with no verdicts. A new bond model calls this with its own
/// [`BondSum`] and gets the fusion; a new bond law adds its branch here. `out` holds the
/// body's rows. In a run shared between processes (`share`), each walks its part of the rows
/// (balanced by bonds) and the sums, next thresholds and verdicts of the others are gathered.
pub fn sum_and_judge<S: BondSum>(
    sum: &S,
    stretch: Option<&mut CriticalStretchBodies>,
    bonds: Bonds,
    rows: Range<usize>,
    out: &mut [S::Out],
    share: Option<&RowShare>,
) where
    S::Out: bytemuck::Pod,
{
    let offsets = &bonds.fam.offsets;
    let part = share.map_or(rows.clone(), |s| s.part(&rows, offsets));
    let local = part.start - rows.start..part.end - rows.start;
    if let Some(law) = stretch
        && let Some(k) = law.body_with_rows(&rows)
    {
        law.judge_in(k, bonds.position, |rule, next| {
            let breaks = bond_pass(sum, rule, bonds, part.clone(), &mut out[local.clone()], &mut next[local.clone()]);
            let Some(share) = share else { return breaks };
            share.gather_range(out, &rows, offsets);
            share.gather_range(next, &rows, offsets);
            share.gather_lists(breaks).unwrap_or_else(|e| panic!("bond verdicts that do not serialise: {e}"))
        });
        return;
    }
    bond_pass(sum, &Unbreakable, bonds, part.clone(), &mut out[local], &mut vec![(); part.len()]);
    if let Some(share) = share {
        share.gather_range(out, &rows, offsets);
    }
}
