//! Rows shared out between the processes of one run (`mpirun -n N perimpact run SCENE`).
//!
//! Every process holds the whole state and steps it alike (replicated data); what is shared
//! out is the work of the costly per-row passes: the bond passes of correspondence, PMB and
//! LPS (contiguous parts balanced by bonds, a row costing its bond count plus one) and the stress
//! update (blocks of rows dealt in turn, so that a zone of costly rows is spread). After each,
//! an all-gather gives every process every row before anything reads it. A row's value is the
//! same computation whichever process forms it, so the history is bitwise the same on any
//! number of processes, as it is on any number of threads; the other reductions (energies, the
//! stable step's final pass) are taken by every process over the same replicated rows.
//!
//! What this is not (yet): a domain decomposition. Memory does not shrink with the process
//! count, the exchange sends every row to every process rather than a ghost layer, and
//! contact, damage, FE element forces and integration run on every process
//! (docs/processes.md). The engine names no transport: `RowExchange` is MPI in the `mpi` build
//! (`run::mpi`) and threads of one process in `InProcessExchange` (tests, and a check of the
//! sharing without MPI).

use bevy_ecs::prelude::*;
use std::ops::Range;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};

/// The collective operations the shared passes need, over the processes of a run.
pub trait RowExchange: Send + Sync {
    /// This process's index, 0..size.
    fn rank(&self) -> usize;
    /// How many processes share the run.
    fn size(&self) -> usize;
    /// On entry `data[displs[p]..displs[p] + counts[p]]` is filled on process p; on return
    /// every process has every part (the other parts of `data` are overwritten).
    fn all_gather(&self, data: &mut [f64], counts: &[usize], displs: &[usize]);
    /// Every process's `own` bytes (parts of any length: serialised rows), one after the
    /// other in rank order in `all` (its allocation reused); returns where each part lies.
    fn all_gather_bytes(&self, own: &[u8], all: &mut Vec<u8>) -> Vec<Range<usize>>;
    /// Whether `flag` is true on any process (every process gets the same answer).
    fn any(&self, flag: bool) -> bool;
}

/// Present while a run is shared between processes (more than one): the shared passes compute
/// only this process's part of each range and gather the rest. A run on one process has no
/// `RowShare` and takes the plain path.
#[derive(Resource)]
pub struct RowShare {
    exchange: Arc<dyn RowExchange>,
    /// Buffers kept from one gather to the next: a step's gathers are the same sizes, and
    /// fresh buffers of that size are fresh pages (their faults cost a shared Taylor bar 1.3 ms
    /// a step).
    scratch: Mutex<Scratch>,
    /// Bytes this process received in gathers since the start.
    received: AtomicU64,
}

#[derive(Default)]
struct Scratch {
    words: Vec<f64>,
    own: Vec<u8>,
    all: Vec<u8>,
}

impl RowShare {
    pub fn new(exchange: Arc<dyn RowExchange>) -> Self {
        Self { exchange, scratch: Mutex::default(), received: AtomicU64::new(0) }
    }

    pub fn rank(&self) -> usize {
        self.exchange.rank()
    }

    pub fn size(&self) -> usize {
        self.exchange.size()
    }

    /// Whether `flag` is set on any process (a stop request seen by one process stops all).
    pub fn any(&self, flag: bool) -> bool {
        self.exchange.any(flag)
    }

    /// Bytes received in gathers so far.
    pub fn received_bytes(&self) -> u64 {
        self.received.load(Ordering::Relaxed)
    }

    /// This process's part of `rows` (a range of a bond table whose row i holds the bonds
    /// `offsets[i]..offsets[i + 1]`).
    pub fn part(&self, rows: &Range<usize>, offsets: &[u32]) -> Range<usize> {
        let parts = split_by_bonds(rows, offsets, self.size());
        parts[self.rank()].clone()
    }

    /// After each process has written its part of `rows` in `table` (split as `part` splits
    /// them), every process gets every row.
    pub fn gather<T: bytemuck::Pod>(&self, table: &mut [T], rows: &Range<usize>, offsets: &[u32]) {
        self.gather_parts(table, rows, &split_by_bonds(rows, offsets, self.size()));
    }

    /// `gather` for a table of one range's rows only (`table[k]` is row `rows.start + k`).
    pub fn gather_range<T: bytemuck::Pod>(&self, table: &mut [T], rows: &Range<usize>, offsets: &[u32]) {
        let parts: Vec<Range<usize>> = split_by_bonds(rows, offsets, self.size())
            .iter()
            .map(|p| p.start - rows.start..p.end - rows.start)
            .collect();
        self.gather_parts(table, &(0..table.len()), &parts);
    }

    /// Every process's `own` list, one after the other in rank order (verdicts of the parts of
    /// a pass: in rank order they are in row order, as one process would list them).
    pub fn gather_lists<T: serde::Serialize + serde::de::DeserializeOwned>(
        &self,
        own: Vec<T>,
    ) -> Result<Vec<T>, String> {
        let bytes = postcard::to_allocvec(&own).map_err(|e| e.to_string())?;
        let mut all = Vec::new();
        let parts = self.exchange.all_gather_bytes(&bytes, &mut all);
        let mut own = Some(own);
        let mut lists = Vec::new();
        for (p, part) in parts.into_iter().enumerate() {
            let mut list = match own.take_if(|_| p == self.rank()) {
                Some(own) => own,
                None => {
                    self.count(part.len());
                    postcard::from_bytes(&all[part])
                        .map_err(|e| format!("process {p} sent a list that does not read: {e}"))?
                }
            };
            lists.append(&mut list);
        }
        Ok(lists)
    }

    /// Whether this process updates block `b` of a table dealt out in blocks of
    /// `DEALT_BLOCK` rows (block b goes to process b % size): for work whose cost gathers in
    /// one place (the plastic zone at a bar's impact end), which contiguous parts would leave
    /// to one process.
    pub fn deals(&self, b: usize) -> bool {
        b % self.size() == self.rank()
    }

    /// After each process has written the blocks it `deals` of `table`, every process gets
    /// every row.
    pub fn gather_dealt<T: bytemuck::Pod>(&self, table: &mut [T]) {
        let (size, len) = (self.size(), table.len());
        let blocks = len.div_ceil(DEALT_BLOCK);
        let dealt = |p: usize| (p..blocks).step_by(size).map(move |b| block(b, len));
        // Each process's blocks packed one after the other, processes in rank order.
        let counts: Vec<usize> = (0..size).map(|p| dealt(p).map(|r| r.len()).sum()).collect();
        let displs: Vec<usize> = counts.iter().scan(0, |at, &n| Some(std::mem::replace(at, *at + n))).collect();
        let mut scratch = self.scratch.lock().unwrap_or_else(|e| e.into_inner());
        let words = std::mem::size_of::<T>() / std::mem::size_of::<f64>();
        scratch.words.resize(len * words, 0.0);
        let packed: &mut [T] = bytemuck::cast_slice_mut(&mut scratch.words[..]);
        let mut at = displs[self.rank()];
        for rows in dealt(self.rank()) {
            packed[at..at + rows.len()].copy_from_slice(&table[rows.clone()]);
            at += rows.len();
        }
        let parts: Vec<Range<usize>> = (0..size).map(|p| displs[p]..displs[p] + counts[p]).collect();
        self.gather_parts(packed, &(0..len), &parts);
        for p in (0..size).filter(|&p| p != self.rank()) {
            let mut at = displs[p];
            for rows in dealt(p) {
                let n = rows.len();
                table[rows].copy_from_slice(&packed[at..at + n]);
                at += n;
            }
        }
    }

    /// `gather_dealt` for rows that are not plain words (a material's history): each process
    /// sends its blocks serialised, and every process reads the others' into `table`.
    pub fn gather_dealt_serialised<T: serde::Serialize + serde::de::DeserializeOwned>(
        &self,
        table: &mut [T],
    ) -> Result<(), String> {
        let (size, blocks) = (self.size(), table.len().div_ceil(DEALT_BLOCK));
        let dealt = |p: usize, n: usize| (p..blocks).step_by(size).map(move |b| block(b, n));
        let mut guard = self.scratch.lock().unwrap_or_else(|e| e.into_inner());
        let Scratch { own, all, .. } = &mut *guard;
        // Rows one after the other (no vector of them on either side: no allocation a step).
        own.clear();
        for rows in dealt(self.rank(), table.len()) {
            for row in &table[rows] {
                *own = postcard::to_extend(row, std::mem::take(own)).map_err(|e| e.to_string())?;
            }
        }
        let parts = self.exchange.all_gather_bytes(own, all);
        let mut received = 0;
        for (p, part) in parts.into_iter().enumerate().filter(|&(p, _)| p != self.rank()) {
            received += part.len();
            let mut bytes = &all[part];
            for range in dealt(p, table.len()) {
                for slot in &mut table[range] {
                    let (row, rest) = postcard::take_from_bytes(bytes)
                        .map_err(|e| format!("process {p} sent rows that do not read: {e}"))?;
                    (*slot, bytes) = (row, rest);
                }
            }
            if !bytes.is_empty() {
                return Err(format!("process {p} sent {} bytes more than its rows", bytes.len()));
            }
        }
        self.count(received);
        Ok(())
    }

    /// Every process's `value` (one per process, in rank order).
    pub fn gather_one<T: bytemuck::Pod + Default>(&self, value: T) -> Vec<T> {
        let mut all = vec![T::default(); self.size()];
        all[self.rank()] = value;
        self.gather_parts(&mut all, &(0..self.size()), &(0..self.size()).map(|p| p..p + 1).collect::<Vec<_>>());
        all
    }

    fn gather_parts<T: bytemuck::Pod>(&self, table: &mut [T], rows: &Range<usize>, parts: &[Range<usize>]) {
        let words = std::mem::size_of::<T>() / std::mem::size_of::<f64>();
        debug_assert_eq!(words * std::mem::size_of::<f64>(), std::mem::size_of::<T>());
        let data: &mut [f64] = bytemuck::cast_slice_mut(&mut table[rows.clone()]);
        let counts: Vec<usize> = parts.iter().map(|p| p.len() * words).collect();
        let displs: Vec<usize> = parts.iter().map(|p| (p.start - rows.start) * words).collect();
        self.exchange.all_gather(data, &counts, &displs);
        self.count((data.len() - counts[self.rank()]) * std::mem::size_of::<f64>());
    }

    fn count(&self, bytes: usize) {
        self.received.fetch_add(bytes as u64, Ordering::Relaxed);
    }
}

/// Rows a block of a dealt table (`RowShare::deals`): small enough that a zone of costly rows
/// spreads over the processes, large enough that a block is a loop of its own.
pub const DEALT_BLOCK: usize = 256;

/// The rows of block `b` of a dealt table of `len` rows.
pub fn block(b: usize, len: usize) -> Range<usize> {
    b * DEALT_BLOCK..((b + 1) * DEALT_BLOCK).min(len)
}

/// `rows` cut into `n` contiguous parts of about equal work, a row's work being its bond count
/// plus one (the row's own products). Rows are in the order the lattice was built, so a
/// part is a slab of the body. Every process computes the same cut from the same table.
pub fn split_by_bonds(rows: &Range<usize>, offsets: &[u32], n: usize) -> Vec<Range<usize>> {
    let work_before = |i: usize| (offsets[i] - offsets[rows.start]) as u64 + (i - rows.start) as u64;
    let total = work_before(rows.end);
    let mut cuts = Vec::with_capacity(n + 1);
    cuts.push(rows.start);
    for p in 1..n {
        // The first row whose work before it reaches p / n of the total.
        let target = (total * p as u64).div_ceil(n as u64);
        let (mut lo, mut hi) = (*cuts.last().unwrap(), rows.end);
        while lo < hi {
            let mid = (lo + hi) / 2;
            if work_before(mid) < target { lo = mid + 1 } else { hi = mid }
        }
        cuts.push(lo);
    }
    cuts.push(rows.end);
    cuts.windows(2).map(|w| w[0]..w[1]).collect()
}

/// `size` replicas of a run in threads of one process, exchanging through shared memory: the
/// same sharing as MPI's without MPI (each replica is its own `Simulation` with its own thread
/// pool, and calls the collectives in the same order as the others).
pub struct InProcessExchange {
    rank: usize,
    shared: Arc<InProcessShared>,
}

struct InProcessShared {
    size: usize,
    barrier: PatientBarrier,
    buffer: Mutex<Vec<f64>>,
    bytes: Mutex<Vec<Vec<u8>>>,
    flags: Mutex<Vec<bool>>,
}

/// How long a replica waits for the others at a collective before it calls the run diverged.
const REPLICA_PATIENCE: std::time::Duration = std::time::Duration::from_secs(60);

/// A barrier that panics after `REPLICA_PATIENCE` instead of waiting for ever: replicas that
/// have diverged (one stopped at a guard the others did not trip, say) are a failure to
/// report, not a hang. `std::sync::Barrier` has no timeout.
struct PatientBarrier {
    size: usize,
    /// (replicas arrived in this round, round number)
    state: Mutex<(usize, u64)>,
    changed: Condvar,
}

impl PatientBarrier {
    fn new(size: usize) -> Self {
        Self { size, state: Mutex::new((0, 0)), changed: Condvar::new() }
    }

    fn wait(&self) {
        let mut state = self.state.lock().unwrap_or_else(|e| e.into_inner());
        let round = state.1;
        state.0 += 1;
        if state.0 == self.size {
            *state = (0, round + 1);
            self.changed.notify_all();
            return;
        }
        let (state, timeout) = self
            .changed
            .wait_timeout_while(state, REPLICA_PATIENCE, |s| s.1 == round)
            .unwrap_or_else(|e| e.into_inner());
        if timeout.timed_out() && state.1 == round {
            panic!("a replica waited {REPLICA_PATIENCE:?} for the others: the shared run's replicas diverged");
        }
    }
}

impl InProcessExchange {
    /// One exchange per replica, ranks 0..size.
    pub fn group(size: usize) -> Vec<Arc<dyn RowExchange>> {
        let shared = Arc::new(InProcessShared {
            size,
            barrier: PatientBarrier::new(size),
            buffer: Mutex::new(Vec::new()),
            bytes: Mutex::new(vec![Vec::new(); size]),
            flags: Mutex::new(vec![false; size]),
        });
        (0..size).map(|rank| Arc::new(Self { rank, shared: shared.clone() }) as Arc<dyn RowExchange>).collect()
    }
}

impl RowExchange for InProcessExchange {
    fn rank(&self) -> usize {
        self.rank
    }

    fn size(&self) -> usize {
        self.shared.size
    }

    fn all_gather(&self, data: &mut [f64], counts: &[usize], displs: &[usize]) {
        let own = displs[self.rank]..displs[self.rank] + counts[self.rank];
        {
            let mut buffer = self.shared.buffer.lock().unwrap();
            if buffer.len() < data.len() {
                buffer.resize(data.len(), 0.0);
            }
            buffer[own.clone()].copy_from_slice(&data[own.clone()]);
        }
        self.shared.barrier.wait();
        {
            let buffer = self.shared.buffer.lock().unwrap();
            for p in (0..self.shared.size).filter(|&p| p != self.rank) {
                let part = displs[p]..displs[p] + counts[p];
                data[part.clone()].copy_from_slice(&buffer[part]);
            }
        }
        // Nobody writes the next gather's parts before everybody has read this one's.
        self.shared.barrier.wait();
    }

    fn all_gather_bytes(&self, own: &[u8], all: &mut Vec<u8>) -> Vec<Range<usize>> {
        self.shared.bytes.lock().unwrap()[self.rank] = own.to_vec();
        self.shared.barrier.wait();
        all.clear();
        let mut parts = Vec::with_capacity(self.shared.size);
        for part in self.shared.bytes.lock().unwrap().iter() {
            parts.push(all.len()..all.len() + part.len());
            all.extend_from_slice(part);
        }
        self.shared.barrier.wait();
        parts
    }

    fn any(&self, flag: bool) -> bool {
        self.shared.flags.lock().unwrap()[self.rank] = flag;
        self.shared.barrier.wait();
        let any = self.shared.flags.lock().unwrap().iter().any(|&f| f);
        self.shared.barrier.wait();
        any
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Offsets of rows with the given bond counts.
    fn offsets(bonds: &[u32]) -> Vec<u32> {
        std::iter::once(0)
            .chain(bonds.iter().scan(0, |s, &b| {
                *s += b;
                Some(*s)
            }))
            .collect()
    }

    #[test]
    fn parts_cover_the_rows_in_order_and_balance_the_bonds() {
        // Rows 0..3 are outside the range; the rest have 0..40 bonds in a repeating ramp.
        let bonds: Vec<u32> = (0..1003).map(|i| (i * 7 % 41) as u32).collect();
        let offsets = offsets(&bonds);
        let rows = 3..1003;
        let work = |r: &Range<usize>| r.clone().map(|i| bonds[i] as u64 + 1).sum::<u64>();
        let total = work(&rows);
        for n in 1..=7 {
            let parts = split_by_bonds(&rows, &offsets, n);
            assert_eq!(parts.len(), n);
            assert_eq!(parts[0].start, rows.start);
            assert_eq!(parts[n - 1].end, rows.end);
            assert!(parts.windows(2).all(|w| w[0].end == w[1].start));
            // Each part's work is within one row's (at most 41) of the even share.
            for part in &parts {
                let share = total as f64 / n as f64;
                assert!((work(part) as f64 - share).abs() <= 41.0, "{n} parts: {part:?} has {}", work(part));
            }
        }
        // More parts than rows: the extra parts are empty, none is lost.
        let parts = split_by_bonds(&(5..7), &offsets, 4);
        assert_eq!(parts.iter().map(|p| p.len()).sum::<usize>(), 2);
    }

    #[test]
    fn a_gather_gives_every_replica_every_part() {
        let offsets = offsets(&[3; 20]);
        let rows = 2..19;
        let replicas = InProcessExchange::group(3);
        let tables: Vec<Vec<[f64; 2]>> = std::thread::scope(|s| {
            let handles: Vec<_> = replicas
                .iter()
                .map(|exchange| {
                    let (offsets, rows) = (&offsets, rows.clone());
                    s.spawn(move || {
                        let share = RowShare::new(exchange.clone());
                        // Each replica fills only its part; the rest holds its rank as junk.
                        let mut table = vec![[share.rank() as f64; 2]; 20];
                        for i in share.part(&rows, offsets) {
                            table[i] = [i as f64, -(i as f64)];
                        }
                        share.gather(&mut table, &rows, offsets);
                        assert!(share.received_bytes() > 0);
                        table
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap()).collect()
        });
        for (rank, table) in tables.iter().enumerate() {
            for (i, row) in table.iter().enumerate() {
                let want = if rows.contains(&i) { [i as f64, -(i as f64)] } else { [rank as f64; 2] };
                assert_eq!(*row, want, "replica {rank}, row {i}");
            }
        }
    }

    /// Runs `f` on each of `n` replicas in threads; their results in rank order.
    fn on_replicas<R: Send>(n: usize, f: impl Fn(RowShare) -> R + Sync) -> Vec<R> {
        std::thread::scope(|s| {
            let f = &f;
            let handles: Vec<_> =
                InProcessExchange::group(n).into_iter().map(|e| s.spawn(move || f(RowShare::new(e)))).collect();
            handles.into_iter().map(|h| h.join().unwrap()).collect()
        })
    }

    #[test]
    fn dealt_blocks_gathered_as_words_or_serialised_reach_every_replica() {
        // 3 replicas, a table of 5 full blocks and a short one: each fills the blocks it is
        // dealt, the rest holds junk (its rank), and both gathers must replace all of it.
        let len = 5 * DEALT_BLOCK + 17;
        let want = |i: usize| [i as f64, 0.5 * i as f64];
        for (rank, (words, serialised)) in on_replicas(3, |share| {
            let mut words = vec![[share.rank() as f64; 2]; len];
            let mut serialised = vec![(share.rank() as u32, String::from("junk")); len];
            let mut dealt = 0;
            for b in (0..len.div_ceil(DEALT_BLOCK)).filter(|&b| share.deals(b)) {
                for i in block(b, len) {
                    words[i] = want(i);
                    serialised[i] = (i as u32, i.to_string());
                    dealt += 1;
                }
            }
            assert!(dealt > 0 && dealt < len);
            share.gather_dealt(&mut words);
            share.gather_dealt_serialised(&mut serialised).unwrap();
            (words, serialised)
        })
        .into_iter()
        .enumerate()
        {
            for i in 0..len {
                assert_eq!(words[i], want(i), "replica {rank}, row {i}");
                assert_eq!(serialised[i], (i as u32, i.to_string()), "replica {rank}, row {i}");
            }
        }
    }

    #[test]
    fn any_is_true_on_every_replica_when_one_sets_it() {
        let replicas = InProcessExchange::group(3);
        let answers: Vec<(bool, bool)> = std::thread::scope(|s| {
            let handles: Vec<_> =
                replicas.iter().map(|e| s.spawn(move || (e.any(e.rank() == 2), e.any(false)))).collect();
            handles.into_iter().map(|h| h.join().unwrap()).collect()
        });
        assert!(answers.iter().all(|&a| a == (true, false)), "{answers:?}");
    }
}
