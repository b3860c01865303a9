//! The `mpi` build's transport for shared runs (`engine/row_share.rs`): MPI_COMM_WORLD
//! through rsmpi, over the system's MPI (Open MPI from Debian's packages in CI).

use crate::build::SharedRows;
use crate::row_share::RowExchange;
use mpi::collective::SystemOperation;
use mpi::datatype::PartitionMut;
use mpi::environment::{Threading, Universe};
use mpi::topology::{Communicator, SimpleCommunicator};
use mpi::traits::*;
use std::sync::{Arc, Mutex};

/// MPI for this process: held for the whole run (MPI is finalised when it is dropped).
pub struct Processes {
    _universe: Universe,
    world: Arc<MpiExchange>,
}

impl Processes {
    /// Initialises MPI. A program started without `mpirun` is a group of one.
    pub fn start() -> Result<Self, String> {
        // The step's systems run on a thread of the run's pool, not on the main thread, and
        // one at a time: MPI must allow calls from any thread, never two at once.
        let (universe, threading) =
            mpi::initialize_with_threading(Threading::Serialized).ok_or("MPI was initialised already")?;
        if threading < Threading::Serialized {
            return Err(format!("this MPI offers thread support {threading:?}; a shared run needs Serialized or more"));
        }
        let world = Arc::new(MpiExchange { world: Mutex::new(universe.world()), own: Mutex::default() });
        Ok(Self { _universe: universe, world })
    }

    pub fn rank(&self) -> usize {
        self.world.rank()
    }

    pub fn size(&self) -> usize {
        self.world.size()
    }

    /// This process's share of the run (None in a group of one: it runs alone).
    pub fn share(&self) -> Option<SharedRows> {
        (self.size() > 1).then(|| SharedRows(self.world.clone()))
    }

    /// Ends every process of the run: one that failed alone (its output could not be written,
    /// say) would leave the others waiting for it in a collective.
    pub fn abort(&self, code: i32) -> ! {
        self.world.world.lock().unwrap_or_else(|e| e.into_inner()).abort(code)
    }
}

/// MPI_COMM_WORLD; the lock serialises the calls (MPI_THREAD_SERIALIZED) and lets the
/// communicator, a C handle, be shared with the run's threads.
struct MpiExchange {
    world: Mutex<SimpleCommunicator>,
    /// This process's part of the last gather (MPI's send buffer may not overlap the receive
    /// buffer), kept so that a step's gathers allocate nothing.
    own: Mutex<Vec<f64>>,
}

// SAFETY: the communicator is only used under the lock, so MPI sees one call at a time, which
// MPI_THREAD_SERIALIZED (checked at `Processes::start`) allows from any thread.
unsafe impl Send for MpiExchange {}
unsafe impl Sync for MpiExchange {}

impl RowExchange for MpiExchange {
    fn rank(&self) -> usize {
        self.world.lock().unwrap().rank() as usize
    }

    fn size(&self) -> usize {
        self.world.lock().unwrap().size() as usize
    }

    fn all_gather(&self, data: &mut [f64], counts: &[usize], displs: &[usize]) {
        let world = self.world.lock().unwrap();
        let rank = world.rank() as usize;
        let mut own = self.own.lock().unwrap();
        own.clear();
        own.extend_from_slice(&data[displs[rank]..displs[rank] + counts[rank]]);
        let counts: Vec<mpi::Count> = counts.iter().map(|&c| count(c)).collect();
        let displs: Vec<mpi::Count> = displs.iter().map(|&d| count(d)).collect();
        let mut parts = PartitionMut::new(data, counts, displs);
        world.all_gather_varcount_into(&own[..], &mut parts);
    }

    fn all_gather_bytes(&self, own: &[u8], all: &mut Vec<u8>) -> Vec<std::ops::Range<usize>> {
        let world = self.world.lock().unwrap();
        let size = world.size() as usize;
        let mut lengths = vec![0 as mpi::Count; size];
        world.all_gather_into(&count(own.len()), &mut lengths[..]);
        let displs: Vec<mpi::Count> = lengths.iter().scan(0, |at, &n| Some(std::mem::replace(at, *at + n))).collect();
        all.resize(lengths.iter().map(|&n| n as usize).sum(), 0);
        let mut parts = PartitionMut::new(&mut all[..], lengths.clone(), displs.clone());
        world.all_gather_varcount_into(own, &mut parts);
        (0..size).map(|p| displs[p] as usize..(displs[p] + lengths[p]) as usize).collect()
    }

    fn any(&self, flag: bool) -> bool {
        let world = self.world.lock().unwrap();
        let mut any = 0i32;
        world.all_reduce_into(&(flag as i32), &mut any, SystemOperation::max());
        any != 0
    }
}

/// An MPI count (a C int): a shared run's gathers hold every row of a body, so a body of more
/// than about 200 million words (22 million particles' deformation gradients) does not fit.
fn count(words: usize) -> mpi::Count {
    mpi::Count::try_from(words).expect("a gather of more than 2^31 words or bytes: too large for an MPI count")
}
