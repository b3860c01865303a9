//! Critical-stretch bond breaking (Silling & Askari 2005, with the compression toughening
//! s0 = s00 - alpha s_min). A bond breaks for good once its stretch exceeds
//! min(s0_i, s0_j). The threshold is the one of the previous step (as LAMMPS' PMB does) and
//! the decision reads only the current positions, so each row decides its own bonds, both
//! copies of a bond reach the same verdict, and the visit order cannot matter.

use super::{FractureEvents, PendingDamage};
use crate::correspondence::FamilyTable;
use crate::math::CHUNK;
use crate::points::Points;
use crate::stage::{DamagePhase, SimBuilder};
use bevy_ecs::prelude::*;
use rayon::prelude::*;
use std::ops::Range;

/// The bodies that break bonds by stretch, and every point's current threshold.
#[derive(Resource, Debug, Clone)]
pub struct CriticalStretchBodies {
    /// (rows, s00, alpha) per body.
    pub bodies: Vec<(Range<usize>, f64, f64)>,
    /// s0 of every point from the previous step; infinite for points without the law.
    pub threshold: Vec<f64>,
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
    builder.world.insert_resource(CriticalStretchBodies { bodies, threshold });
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

/// The rows of a chunk that broke a bond, and the (i, j) bonds they broke when recorded.
type ChunkBreaks = (Vec<u32>, Vec<(u32, u32)>);

/// Breaks the bonds stretched past their threshold and updates the thresholds.
pub fn break_stretched_bonds(
    mut law: ResMut<CriticalStretchBodies>,
    mut families: ResMut<FamilyTable>,
    points: Res<Points>,
    mut pending: ResMut<PendingDamage>,
    mut events: Option<ResMut<FractureEvents>>,
) {
    let record = events.is_some();
    let CriticalStretchBodies { bodies, threshold } = &mut *law;
    let previous = threshold.clone();
    let fam = &mut families.0;
    let (offsets, neighbours) = (&fam.offsets, &fam.neighbours);
    let (reference, position) = (&points.reference, &points.position);
    for (range, s00, alpha) in bodies.iter() {
        let (s00, alpha) = (*s00, *alpha);
        let bonds = offsets[range.start] as usize..offsets[range.end] as usize;
        // Rows of the body as disjoint slices of the weight table, so each row writes only its
        // own bonds.
        let mut rows: Vec<(usize, &mut [f32], &mut f64)> = Vec::with_capacity(range.len());
        let mut rest = &mut fam.weight[bonds];
        let mut thresholds = threshold[range.clone()].iter_mut();
        for i in range.clone() {
            let len = (offsets[i + 1] - offsets[i]) as usize;
            let (row, tail) = rest.split_at_mut(len);
            rows.push((i, row, thresholds.next().expect("one threshold per row")));
            rest = tail;
        }
        // Per chunk: the rows that broke a bond and, when recorded, the bonds they broke (each
        // undirected bond once, from its lower row: both copies reach the same verdict).
        let broke: Vec<ChunkBreaks> = rows
            .par_chunks_mut(CHUNK)
            .map(|chunk| {
                let mut broke = Vec::new();
                let mut pairs = Vec::new();
                for (i, weights, s0) in chunk.iter_mut() {
                    let i = *i;
                    let (x_i, y_i) = (reference[i].x, position[i]);
                    let start = offsets[i] as usize;
                    let mut s_min = f64::INFINITY;
                    let mut any = false;
                    for (k, w) in weights.iter_mut().enumerate() {
                        if *w == 0.0 {
                            continue;
                        }
                        let j = neighbours[start + k] as usize;
                        // |Y| / |xi| - 1 > s0 as |Y|^2 > (1 + s0)^2 |xi|^2: no square root
                        // unless the toughening needs the stretch itself.
                        let (length2, current2) =
                            ((reference[j].x - x_i).length_squared(), (position[j] - y_i).length_squared());
                        let limit = 1.0 + previous[i].min(previous[j]);
                        if current2 > limit * limit * length2 {
                            *w = 0.0;
                            any = true;
                            if record && j > i {
                                pairs.push((i as u32, j as u32));
                            }
                        } else if alpha > 0.0 {
                            s_min = s_min.min((current2 / length2).sqrt() - 1.0);
                        }
                    }
                    // s_min over the surviving bonds: compression (s_min < 0) toughens.
                    **s0 = if s_min.is_finite() { s00 - alpha * s_min } else { s00 };
                    if any {
                        broke.push(i as u32);
                    }
                }
                (broke, pairs)
            })
            .collect();
        for (rows, pairs) in broke {
            pending.touched.extend(rows);
            if let Some(events) = events.as_deref_mut() {
                events.bonds.extend(pairs);
            }
        }
    }
}
