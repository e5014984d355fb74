//! The threads of one world's CPU reference: a fixed partition of the work into chunks
//! that do not depend on the thread count, run on a private thread pool.
//!
//! A result must not depend on how many threads computed it (a run is identified by its
//! config and seed, never by the machine): every parallel loop here writes each chunk's
//! output into its own slot, the chunks are cut the same way for every thread count, and
//! whatever is summed across chunks is summed afterwards, serially, in chunk order. So one
//! thread and eight give the same bits (`tests/cpu_threads.rs` checks it for 1, 2, 3 and
//! 8 threads on a pour, the seed meter and a whole quick run).
//!
//! Each world owns its pool (not rayon's global one), so that a calibration can give the
//! last runs of a stage the threads that the finished ones left idle.

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

/// The threads one world runs on (one: the calling thread, no pool). Cloning a world
/// shares its pool. A world of a [`RunQueue`] follows its share of the queue's threads.
#[derive(Clone, Default)]
pub struct Threads {
    pool: Option<Arc<rayon::ThreadPool>>,
    queue: Option<Arc<RunQueue>>,
}

impl std::fmt::Debug for Threads {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Threads({})", self.count())
    }
}

impl Threads {
    /// `count` threads (at least 1; 1 runs on the calling thread).
    pub fn new(count: usize) -> anyhow::Result<Threads> {
        Ok(Threads {
            pool: pool(count)?,
            queue: None,
        })
    }

    /// The threads of a run of `queue`: its share now, and later what
    /// [`Threads::rebalance`] finds.
    pub fn queued(queue: Arc<RunQueue>) -> anyhow::Result<Threads> {
        Ok(Threads {
            pool: pool(queue.share())?,
            queue: Some(queue),
        })
    }

    /// Follow the queue's share (a world of a [`RunQueue`]; called between chunks of
    /// steps): a new pool where the share has changed.
    pub fn rebalance(&mut self) -> anyhow::Result<()> {
        if let Some(q) = &self.queue {
            let want = q.share();
            if want != self.count() {
                self.pool = pool(want)?;
            }
        }
        Ok(())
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

/// The cores available to this process (1 where that cannot be read): every command's
/// default thread count.
pub fn available_threads() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

/// A pool of `count` threads (None for one: the calling thread).
fn pool(count: usize) -> anyhow::Result<Option<Arc<rayon::ThreadPool>>> {
    if count <= 1 {
        return Ok(None);
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(count)
        .thread_name(|i| format!("gpudem-world-{i}"))
        .build()
        .map_err(|e| anyhow::anyhow!("cannot start {count} threads: {e}"))?;
    Ok(Some(Arc::new(pool)))
}

/// The threads of a queue of runs that workers take one by one (a stage of `calibrate`,
/// `diagnose` or `doe run`): one per run while runs wait, then, once the queue is empty,
/// the threads shared among the runs still going, so that a stage's last runs take the
/// threads the finished ones leave idle (the last run all of them). A run follows its
/// share between chunks of steps (`engine::CpuSim`); its result does not depend on it.
#[derive(Debug)]
pub struct RunQueue {
    threads: usize,
    waiting: AtomicUsize,
    running: AtomicUsize,
}

impl RunQueue {
    /// `runs` runs on `threads` threads.
    pub fn new(threads: usize, runs: usize) -> Arc<RunQueue> {
        Arc::new(RunQueue {
            threads: threads.max(1),
            waiting: AtomicUsize::new(runs),
            running: AtomicUsize::new(0),
        })
    }

    /// A run starts; it has ended when the ticket is dropped.
    pub fn start(self: &Arc<Self>) -> RunTicket {
        let _ = self
            .waiting
            .fetch_update(Ordering::SeqCst, Ordering::SeqCst, |w| w.checked_sub(1));
        self.running.fetch_add(1, Ordering::SeqCst);
        RunTicket(self.clone())
    }

    /// The threads a running run should have now.
    pub fn share(&self) -> usize {
        let running = self.running.load(Ordering::SeqCst);
        if self.waiting.load(Ordering::SeqCst) > 0 || running == 0 {
            1
        } else {
            (self.threads / running).max(1)
        }
    }
}

/// A running run of a [`RunQueue`] (dropped: it has ended).
#[derive(Debug)]
pub struct RunTicket(Arc<RunQueue>);

impl Drop for RunTicket {
    fn drop(&mut self) {
        self.0.running.fetch_sub(1, Ordering::SeqCst);
    }
}

/// Spheres per chunk of the force loop: fixed, so that the chunks (and the order their
/// contributions are summed in) are the same for every thread count. 64 spheres are
/// about 12 us of contact work in a seed bed: enough to hide the pool's hand-off (a few
/// us), small enough that the last chunks of a loop keep both threads busy (a 1400-seed
/// pile has about 110). Measured on the 2-core VM (tall paper scene, 2 threads, three
/// rounds, December 2026): 18.1-18.8 s at 64, 18.5-21.1 s at 128, 19.6-24.6 s at 256;
/// 32 was slower again (18.9-21.9 s).
pub const SPHERES_PER_CHUNK: usize = 64;

/// Bodies per chunk of the passes over the bodies (`World::spheres_and`) and per group
/// of the force sums (`cpu::dem`): as [`SPHERES_PER_CHUNK`], small enough to balance.
pub const BODIES_PER_CHUNK: usize = 64;

#[cfg(test)]
mod tests {
    use super::*;

    /// A queue of 5 runs on 2 threads: one thread each while runs wait; once the last
    /// has started, 1 each while two run, both for the one left; 16 threads over 3 runs
    /// left: 5 each.
    #[test]
    fn the_last_runs_of_a_queue_take_the_idle_threads() {
        let q = RunQueue::new(2, 5);
        let mut going: Vec<RunTicket> = vec![q.start(), q.start()];
        assert_eq!(q.share(), 1);
        for _ in 0..3 {
            going.remove(0);
            going.push(q.start());
            assert_eq!(q.share(), 1, "runs wait or two run");
        }
        going.remove(0);
        assert_eq!(q.share(), 2, "the last run takes the idle thread");
        let mut t = Threads::queued(q.clone()).expect("threads");
        assert_eq!(t.count(), 2);
        going.push(q.start()); // a rerun of a failed one: the queue was empty
        t.rebalance().expect("rebalance");
        assert_eq!(t.count(), 1);
        drop(going);
        let q = RunQueue::new(16, 3);
        let _g = [q.start(), q.start(), q.start()];
        assert_eq!(q.share(), 5);
    }

    /// A pool has the threads it was asked for, one thread is no pool, and `map` keeps
    /// the order of its items.
    #[test]
    fn threads_are_what_was_asked_and_map_keeps_order() {
        assert_eq!(Threads::new(0).expect("one").count(), 1);
        assert_eq!(Threads::new(1).expect("one").count(), 1);
        let t = Threads::new(3).expect("three");
        assert_eq!(t.count(), 3);
        let v = t.map(1000, |i| i * 2);
        assert!(v.iter().enumerate().all(|(i, &x)| x == 2 * i));
        let (a, b) = t.join(|| 1, || 2);
        assert_eq!((a, b), (1, 2));
    }
}
