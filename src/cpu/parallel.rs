//! The threads of one world's CPU reference: a fixed partition of the work into chunks
//! that do not depend on the thread count, run on a private thread pool.
//!
//! A result must not depend on how many threads computed it (a run is identified by its
//! config and seed, never by the machine): every parallel loop here writes each chunk's
//! output into its own slot, the chunks are cut the same way for every thread count, and
//! whatever is summed across chunks is summed afterwards, serially, in chunk order. So one
//! thread and eight give the same bits (`tests/cpu_threads.rs` checks it for 1, 2, 3 and
//! 8 threads on a pour and a whole quick run).
//!
//! Each world owns its pool (not rayon's global one), so that a calibration can give the
//! last runs of a stage the threads that the finished ones left idle.

use std::sync::Arc;

/// The threads one world runs on (one: the calling thread, no pool). Cloning a world
/// shares its pool.
#[derive(Clone, Default)]
pub struct Threads {
    pool: Option<Arc<rayon::ThreadPool>>,
}

impl std::fmt::Debug for Threads {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Threads({})", self.count())
    }
}

impl Threads {
    /// `count` threads (at least 1; 1 runs on the calling thread).
    pub fn new(count: usize) -> anyhow::Result<Threads> {
        if count <= 1 {
            return Ok(Threads::default());
        }
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(count)
            .thread_name(|i| format!("gpudem-world-{i}"))
            .build()
            .map_err(|e| anyhow::anyhow!("cannot start {count} threads: {e}"))?;
        Ok(Threads {
            pool: Some(Arc::new(pool)),
        })
    }

    /// Run `f` on one of these threads, so that the parallel loops inside it start from
    /// a thread of the pool (the others stay awake between loops) instead of handing each
    /// loop over from outside: a run's steps are many short loops (about 0.1-1 ms each).
    pub fn install<R: Send>(&self, f: impl FnOnce() -> R + Send) -> R {
        match &self.pool {
            None => f(),
            Some(pool) => pool.install(f),
        }
    }

    /// `a()` and `b()`, on two of these threads where there are two.
    pub fn join<A: Send, B: Send>(
        &self,
        a: impl FnOnce() -> A + Send,
        b: impl FnOnce() -> B + Send,
    ) -> (A, B) {
        match &self.pool {
            None => (a(), b()),
            Some(pool) => pool.install(|| rayon::join(a, b)),
        }
    }

    /// How many threads.
    pub fn count(&self) -> usize {
        self.pool.as_ref().map_or(1, |p| p.current_num_threads())
    }

    /// `f(c, &mut slots[c])` for every chunk c, on these threads. Each call sees only its
    /// own slot, so what lands in a slot does not depend on the thread count.
    pub fn for_each_slot<T: Send>(&self, slots: &mut [T], f: impl Fn(usize, &mut T) + Sync) {
        match &self.pool {
            None => slots.iter_mut().enumerate().for_each(|(c, s)| f(c, s)),
            Some(pool) => {
                use rayon::prelude::*;
                pool.install(|| slots.par_iter_mut().enumerate().for_each(|(c, s)| f(c, s)))
            }
        }
    }

    /// `f(item)` for every item, on these threads: a loop whose iterations touch only
    /// their own item (the integration of one body).
    pub fn for_each<T: Send>(&self, items: &mut [T], f: impl Fn(usize, &mut T) + Sync) {
        match &self.pool {
            None => items.iter_mut().enumerate().for_each(|(i, x)| f(i, x)),
            Some(pool) => {
                use rayon::prelude::*;
                pool.install(|| {
                    items
                        .par_iter_mut()
                        .with_min_len(64)
                        .enumerate()
                        .for_each(|(i, x)| f(i, x))
                })
            }
        }
    }

    /// `f(i)` for i in 0..n collected in order, on these threads (one task each: give it
    /// chunks of work).
    pub fn map<T: Send>(&self, n: usize, f: impl Fn(usize) -> T + Sync) -> Vec<T> {
        match &self.pool {
            None => (0..n).map(f).collect(),
            Some(pool) => {
                use rayon::prelude::*;
                pool.install(|| (0..n).into_par_iter().map(&f).collect())
            }
        }
    }
}

/// Spheres per chunk of the force loop: fixed, so that the chunks (and the order their
/// contributions are summed in) are the same for every thread count. 256 spheres are
/// about 50 us of contact work in a seed bed: enough to hide the pool's hand-off (a few
/// us), small enough to balance 2-16 threads on a 1400-seed pile (about 28 chunks).
pub const SPHERES_PER_CHUNK: usize = 256;
