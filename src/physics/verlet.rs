//! The Verlet list of particle contact: every pair closer than a cutoff, found with a cell list
//! over the current positions, in CSR form by chunks of rows, each entry with the bond slot of
//! a bonded pair and the state contact keeps for a broken one (`Candidate::broken_distance`).

use crate::family::Families;
use crate::math::CHUNK;
use glam::DVec3;
use rayon::prelude::*;

/// Slot value of a candidate pair with no bond between the particles.
pub const NO_BOND: u32 = u32::MAX;

/// One entry of the Verlet list: the neighbour and, if the two are bonded, the slot of the bond
/// i -> j. A bond counts as intact while either direction carries weight (so the pair force
/// stays exactly antisymmetric whatever a damage model does); the reverse slot is looked up
/// only for a pair inside the contact distance whose forward weight is zero.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    pub j: u32,
    pub bond: u32,
    /// For a bonded pair, where its contact acts from: `BOND_INTACT` while the bond held at the
    /// last look; once it is seen broken, the separation then if that was inside delta_c (the
    /// pair repels only when pushed closer), raised as the pair parts, and `APART` (delta_c
    /// itself) once it has parted to delta_c. Both rows of a pair see the same separations, so
    /// their two entries stay equal and the pair force antisymmetric.
    pub broken_distance: f32,
}

/// `Candidate::broken_distance` of a bonded pair whose bond was intact at the last look.
pub const BOND_INTACT: f32 = -1.0;
/// `Candidate::broken_distance` of an unbonded pair, or of a broken one that has parted: the
/// pair law's contact distance applies.
pub const APART: f32 = f32::INFINITY;

/// A symmetric Verlet list in CSR form, one block per `CHUNK` of rows (the force pass's work
/// items), so a rebuild fills the blocks in parallel and in place, with nothing to
/// concatenate; rows are sorted by neighbour.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct VerletList {
    pub chunks: Vec<ListChunk>,
}

/// Rows `c * CHUNK ..` of the list: row k is `entries[offsets[k]..offsets[k + 1]]`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ListChunk {
    pub offsets: Vec<u32>,
    pub entries: Vec<Candidate>,
}

impl ListChunk {
    fn row(&self, k: usize) -> &[Candidate] {
        &self.entries[self.offsets[k] as usize..self.offsets[k + 1] as usize]
    }
}

impl VerletList {
    pub fn row(&self, i: usize) -> &[Candidate] {
        self.chunks[i / CHUNK].row(i % CHUNK)
    }

    /// Row i, or nothing if the list has no such row (it was never built over it).
    fn row_or_empty(&self, i: usize) -> &[Candidate] {
        match self.chunks.get(i / CHUNK) {
            Some(chunk) if i % CHUNK + 1 < chunk.offsets.len() => chunk.row(i % CHUNK),
            _ => &[],
        }
    }

    /// Entries over all rows (each pair twice).
    pub fn len(&self) -> usize {
        self.chunks.iter().map(|c| c.entries.len()).sum()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Cells per axis a sparse key can address; particles beyond are clamped into the edge cells,
/// which only merges cells (the distance test still decides).
const CELLS_PER_AXIS: i64 = 1 << 21;

/// A dense grid is used while it has at most this many cells per particle (plus a floor), so
/// its memory stays in proportion to the particles; beyond (fragments flown far apart) the
/// occupied cells are found by binary search in the sorted keys instead.
const DENSE_CELLS_PER_PARTICLE: f64 = 8.0;

/// Particles binned into cubic cells of size `cutoff`, ordered by cell (x slowest, z fastest;
/// by index within a cell), so each (x, y) column of three z-cells is one contiguous range.
struct CellIndex {
    lo: DVec3,
    inv: f64,
    dims: [i64; 3],
    /// Particle rows in cell order, and their positions in the same order (scanned contiguously).
    order: Vec<u32>,
    sorted: Vec<DVec3>,
    lookup: CellLookup,
}

enum CellLookup {
    /// `start[cell]..start[cell + 1]` of `order` holds the cell.
    Dense(Vec<u32>),
    /// The cell key of each entry of `order`.
    Sparse(Vec<u64>),
}

impl CellIndex {
    fn new(positions: &[DVec3], cutoff: f64, allow_dense: bool) -> Self {
        let n = positions.len();
        let lo = positions.par_iter().copied().reduce(|| DVec3::splat(f64::INFINITY), DVec3::min);
        let hi = positions.par_iter().copied().reduce(|| DVec3::splat(f64::NEG_INFINITY), DVec3::max);
        let inv = 1.0 / cutoff;
        let extent = ((hi - lo) * inv).floor() + DVec3::ONE;
        let cells = extent.x * extent.y * extent.z;
        let dense = allow_dense && cells.is_finite() && cells <= DENSE_CELLS_PER_PARTICLE * n as f64 + 4096.0;
        let dims = if dense { [extent.x as i64, extent.y as i64, extent.z as i64] } else { [CELLS_PER_AXIS; 3] };
        let mut index =
            Self { lo, inv, dims, order: Vec::new(), sorted: Vec::new(), lookup: CellLookup::Sparse(Vec::new()) };
        if dense {
            let cell: Vec<u32> = positions.par_iter().map(|y| index.dense_id(index.cell_of(*y)) as u32).collect();
            let mut start = vec![0u32; cells as usize + 1];
            for &c in &cell {
                start[c as usize + 1] += 1;
            }
            for k in 1..start.len() {
                start[k] += start[k - 1];
            }
            // A counting sort in index order: within a cell, rows ascend.
            let mut fill = start.clone();
            let mut order = vec![0u32; n];
            for (i, &c) in cell.iter().enumerate() {
                order[fill[c as usize] as usize] = i as u32;
                fill[c as usize] += 1;
            }
            index.order = order;
            index.lookup = CellLookup::Dense(start);
        } else {
            let mut keyed: Vec<(u64, u32)> =
                positions.par_iter().enumerate().map(|(i, y)| (cell_key(index.cell_of(*y)), i as u32)).collect();
            keyed.par_sort_unstable();
            index.order = keyed.iter().map(|e| e.1).collect();
            index.lookup = CellLookup::Sparse(keyed.into_iter().map(|e| e.0).collect());
        }
        index.sorted = index.order.par_iter().map(|&i| positions[i as usize]).collect();
        index
    }

    fn cell_of(&self, y: DVec3) -> [i64; 3] {
        let c = ((y - self.lo) * self.inv).floor();
        // `as` saturates (NaN to 0), so a non-finite position lands in a cell and the guard
        // reports it after the step.
        [
            (c.x as i64).clamp(0, self.dims[0] - 1),
            (c.y as i64).clamp(0, self.dims[1] - 1),
            (c.z as i64).clamp(0, self.dims[2] - 1),
        ]
    }

    fn dense_id(&self, c: [i64; 3]) -> usize {
        ((c[0] * self.dims[1] + c[1]) * self.dims[2] + c[2]) as usize
    }

    /// Calls `visit(range)` for the ranges of `order` that hold the 27 cells around `c`.
    fn for_each_column(&self, c: [i64; 3], mut visit: impl FnMut(std::ops::Range<usize>)) {
        let (z0, z1) = ((c[2] - 1).max(0), (c[2] + 1).min(self.dims[2] - 1));
        for x in (c[0] - 1).max(0)..=(c[0] + 1).min(self.dims[0] - 1) {
            for y in (c[1] - 1).max(0)..=(c[1] + 1).min(self.dims[1] - 1) {
                match &self.lookup {
                    CellLookup::Dense(start) => {
                        let (a, b) = (self.dense_id([x, y, z0]), self.dense_id([x, y, z1]));
                        visit(start[a] as usize..start[b + 1] as usize);
                    }
                    CellLookup::Sparse(keys) => {
                        let (first, last) = (cell_key([x, y, z0]), cell_key([x, y, z1]));
                        let from = keys.partition_point(|k| *k < first);
                        visit(from..from + keys[from..].partition_point(|k| *k <= last));
                    }
                }
            }
        }
    }
}

fn cell_key(c: [i64; 3]) -> u64 {
    ((c[0] as u64) << 42) | ((c[1] as u64) << 21) | c[2] as u64
}

/// Every pair closer than `cutoff` at `positions` (bonded or not), found with a cell list of
/// cell size `cutoff`, into `list` (its blocks are reused). Rows are sorted, so the list is the
/// same for any thread count.
pub fn build_verlet_list(positions: &[DVec3], cutoff: f64, families: &Families, list: &mut VerletList) {
    build_list(positions, cutoff, families, None, list, true, &|_, _| true);
}

pub(crate) fn build_list(
    positions: &[DVec3],
    cutoff: f64,
    families: &Families,
    previous: Option<&VerletList>,
    list: &mut VerletList,
    allow_dense: bool,
    keep: &(dyn Fn(usize, usize) -> bool + Sync),
) {
    let n = positions.len();
    list.chunks.resize_with(n.div_ceil(CHUNK), ListChunk::default);
    if n == 0 {
        return;
    }
    let cells = CellIndex::new(positions, cutoff, allow_dense);
    let cutoff_sq = cutoff * cutoff;
    let bonded_rows = families.rows();
    list.chunks.par_iter_mut().enumerate().for_each(|(c, chunk)| {
        let (start, end) = (c * CHUNK, ((c + 1) * CHUNK).min(n));
        chunk.offsets.clear();
        chunk.offsets.push(0);
        chunk.entries.clear();
        let mut row: Vec<u32> = Vec::new();
        for i in start..end {
            let y = positions[i];
            row.clear();
            cells.for_each_column(cells.cell_of(y), |range| {
                for (&j, y_j) in cells.order[range.clone()].iter().zip(&cells.sorted[range]) {
                    if (y - *y_j).length_squared() < cutoff_sq && j as usize != i && keep(i, j as usize) {
                        row.push(j);
                    }
                }
            });
            row.sort_unstable();
            let bonds = if i < bonded_rows { families.row(i) } else { 0..0 };
            let neighbours = &families.neighbours[bonds.clone()];
            // Both rows sorted by neighbour: one forward walk finds what the old row knew.
            let mut before = previous.map_or(&[][..], |p| p.row_or_empty(i)).iter().peekable();
            for &j in &row {
                let bond = neighbours.binary_search(&j).map_or(NO_BOND, |k| (bonds.start + k) as u32);
                let mut broken_distance = if bond == NO_BOND { APART } else { BOND_INTACT };
                while let Some(old) = before.next_if(|old| old.j <= j) {
                    if old.j == j && bond != NO_BOND {
                        broken_distance = old.broken_distance;
                    }
                }
                chunk.entries.push(Candidate { j, bond, broken_distance });
            }
            chunk.offsets.push(chunk.entries.len() as u32);
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::contact::{ContactBody, ContactSpec, PairTable, build_contact_list};

    /// A jittered 12^3 lattice (deterministic pseudo-random offsets), bonded along x.
    fn cloud() -> (Vec<DVec3>, Families) {
        let mut positions = Vec::new();
        let mut seed = 12345u64;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for i in 0..12 {
            for j in 0..12 {
                for k in 0..12 {
                    let jitter = DVec3::new(next(), next(), next()) * 0.6;
                    positions.push(DVec3::new(i as f64, j as f64, k as f64) + jitter);
                }
            }
        }
        let n = positions.len();
        let mut families = Families::default();
        let rows: Vec<Vec<(u32, f32)>> = (0..n)
            .map(|i| {
                let mut row = Vec::new();
                if i % 12 != 0 {
                    row.push(((i - 1) as u32, 1.0));
                }
                if (i + 1) % 12 != 0 {
                    row.push(((i + 1) as u32, 1.0));
                }
                row
            })
            .collect();
        families.push_rows(rows);
        (positions, families)
    }

    fn check_against_brute_force(positions: &[DVec3], families: &Families, list: &VerletList, cutoff: f64) -> usize {
        let n = positions.len();
        let mut pairs = 0;
        for i in 0..n {
            let brute: Vec<u32> = (0..n)
                .filter(|&j| j != i && (positions[i] - positions[j]).length_squared() < cutoff * cutoff)
                .map(|j| j as u32)
                .collect();
            let row = list.row(i);
            assert_eq!(row.iter().map(|e| e.j).collect::<Vec<_>>(), brute, "row {i}");
            for e in row {
                let slot =
                    if i < families.rows() { families.row(i).find(|&b| families.neighbours[b] == e.j) } else { None };
                assert_eq!(e.bond, slot.map_or(NO_BOND, |b| b as u32), "bond slot of {i}-{}", e.j);
            }
            pairs += row.len();
        }
        pairs
    }

    /// The dense grid, the sparse keys and a brute-force search find the same pairs and bond
    /// slots; a far outlier sends the engine to the sparse keys.
    #[test]
    fn dense_sparse_and_brute_force_lists_agree() {
        let cutoff = 1.3;
        let (mut positions, families) = cloud();
        assert!(matches!(CellIndex::new(&positions, cutoff, true).lookup, CellLookup::Dense(_)));
        let (mut dense, mut sparse) = (VerletList::default(), VerletList::default());
        build_list(&positions, cutoff, &families, None, &mut dense, true, &|_, _| true);
        build_list(&positions, cutoff, &families, None, &mut sparse, false, &|_, _| true);
        assert_eq!(dense, sparse);
        let pairs = check_against_brute_force(&positions, &families, &dense, cutoff);
        assert!(pairs > 5 * positions.len(), "the test should see many pairs: {pairs}");

        positions.push(DVec3::new(1e4, -3e3, 7e2));
        assert!(matches!(CellIndex::new(&positions, cutoff, true).lookup, CellLookup::Sparse(_)));
        let mut far = VerletList::default();
        build_verlet_list(&positions, cutoff, &families, &mut far);
        check_against_brute_force(&positions, &families, &far, cutoff);
        assert!(far.row(positions.len() - 1).is_empty(), "the outlier has no partner");
        // Rebuilding into a used list gives the same list as into a fresh one.
        build_verlet_list(&positions[..positions.len() - 1], cutoff, &families, &mut far);
        assert_eq!(far, dense);
    }

    /// The contact list leaves out exactly the pairs whose law never acts: two nodes of one FE
    /// body (no self-contact); it keeps every pair across bodies and within a particle body.
    #[test]
    fn contact_list_leaves_out_pairs_of_one_fe_body() {
        let cutoff = 1.3;
        let (positions, families) = cloud();
        // The first half of the points is an FE body (0), the rest a particle body (1).
        let body: Vec<u16> = (0..positions.len()).map(|i| u16::from(i >= positions.len() / 2)).collect();
        let bodies = [
            ContactBody { spacing: 1.0, self_contact: false, p_wave_modulus: 1.0 },
            ContactBody { spacing: 1.0, self_contact: true, p_wave_modulus: 1.0 },
        ];
        let table = PairTable::new(&ContactSpec::default(), &bodies, 0.4);
        let (mut all, mut contact) = (VerletList::default(), VerletList::default());
        build_verlet_list(&positions, cutoff, &families, &mut all);
        build_contact_list(&positions, &body, &table, cutoff, &families, None, &mut contact);
        let (mut dropped, mut kept_fe) = (0, 0);
        for i in 0..positions.len() {
            let same_fe = |j: u32| body[i] == 0 && body[j as usize] == 0;
            let expected: Vec<Candidate> = all.row(i).iter().copied().filter(|e| !same_fe(e.j)).collect();
            assert_eq!(contact.row(i), expected.as_slice(), "row {i}");
            dropped += all.row(i).len() - expected.len();
            kept_fe += expected.iter().filter(|e| body[i] == 0 || body[e.j as usize] == 0).count();
        }
        assert!(dropped > 0 && kept_fe > 0, "the cloud must hold both kinds of pair: {dropped} {kept_fe}");
    }
}
