//! Many runs as one GPU job. Each run keeps its own sequential host logic (particle
//! factory, rest and lift tests, measurements: `run::run_repose_on`) in its own thread,
//! on its own mirror [`World`]; a driver advances all runs' worlds together in one
//! [`DemBatch`], chunk by chunk. A run that finishes leaves the batch and its world is
//! masked; one whose state blows up gets the error and is masked, the others go on.

use super::context::GpuContext;
use super::dem::{BatchProfile, Capacity, DemBatch, DemError, DemPipelines};
use crate::engine::{CHUNK, Sim};
use crate::state::{SimError, World};
use std::sync::mpsc::{Receiver, Sender, channel};

enum Msg {
    /// Run i's world, and the steps it asks for.
    Advance(usize, Box<World>, u32),
    Leave(usize),
}

type Reply = Result<World, (World, SimError)>;

/// One run's handle on the batch: a [`Sim`] whose `advance` waits for the whole batch.
pub struct BatchedSim {
    index: usize,
    world: Option<World>,
    tx: Sender<Msg>,
    rx: Receiver<Reply>,
}

impl Sim for BatchedSim {
    fn world(&mut self) -> &mut World {
        self.world
            .as_mut()
            .expect("the world is back between chunks")
    }

    /// Every run of a batch must ask for the same chunk (the driver advances all worlds
    /// together): [`CHUNK`] steps for the lifting cylinder, the meter's own chunk for a
    /// seed meter. A run that asks for another gets an error.
    fn advance(&mut self, steps: u32) -> Result<(), SimError> {
        let w = self.world.take().expect("world present");
        let lost = || SimError::Engine("the GPU batch driver stopped".into());
        // Keep a copy only if the driver is gone (then nothing else can be done anyway).
        if self
            .tx
            .send(Msg::Advance(self.index, Box::new(w), steps))
            .is_err()
        {
            return Err(lost());
        }
        match self.rx.recv() {
            Ok(Ok(w)) => {
                self.world = Some(w);
                Ok(())
            }
            Ok(Err((w, e))) => {
                self.world = Some(w);
                Err(e)
            }
            Err(_) => Err(lost()),
        }
    }

    fn backend(&self) -> &'static str {
        "gpu"
    }

    fn own_progress(&self) -> bool {
        false
    }
}

impl Drop for BatchedSim {
    fn drop(&mut self) {
        let _ = self.tx.send(Msg::Leave(self.index));
    }
}

/// One run of a batch: its world (with the capacity to reserve) and the host logic that
/// drives it through a [`BatchedSim`].
pub struct Job<'f, R> {
    /// The initial world.
    pub world: World,
    /// Slots to reserve (e.g. every seed the factory will insert).
    pub capacity: Capacity,
    /// The host logic; its result is returned in job order.
    pub body: Box<dyn FnOnce(&mut BatchedSim) -> R + Send + 'f>,
}

/// Run `jobs` as one batch on `ctx`. `max_radius` (m) bounds every sphere any job will
/// add; `skin` (m) is the Verlet margin; `time_stages`: time the GPU stages of sampled
/// steps ([`super::stage_timer`]). `progress(live, steps)` is called after each chunk.
pub fn run_batch<'f, R: Send>(
    ctx: &GpuContext,
    pipes: &DemPipelines,
    jobs: Vec<Job<'f, R>>,
    max_radius: f32,
    skin: f32,
    time_stages: bool,
    progress: &(dyn Fn(usize, u64) + Sync),
) -> Result<(Vec<R>, BatchProfile), DemError> {
    let k = jobs.len();
    let mut worlds = Vec::with_capacity(k);
    let mut caps = Vec::with_capacity(k);
    let mut bodies = Vec::with_capacity(k);
    for j in jobs {
        caps.push(j.capacity);
        worlds.push(j.world);
        bodies.push(j.body);
    }
    let placeholders: Vec<World> = worlds.iter().map(empty_like).collect();
    let mut batch = DemBatch::new(ctx, pipes, worlds, &caps, max_radius, skin)?;
    if time_stages && !batch.time_stages() {
        log::warn!("the adapter has no timestamp queries: no GPU stage times");
    }
    // The clients own their worlds between chunks; the batch keeps placeholders.
    let mut owned: Vec<Option<World>> = batch
        .worlds
        .iter_mut()
        .zip(placeholders)
        .map(|(w, p)| Some(std::mem::replace(w, p)))
        .collect();
    let (tx, rx) = channel::<Msg>();
    let mut replies = Vec::with_capacity(k);
    let mut sims = Vec::with_capacity(k);
    for (i, w) in owned.iter_mut().enumerate() {
        let (rtx, rrx) = channel::<Reply>();
        replies.push(rtx);
        sims.push(BatchedSim {
            index: i,
            world: w.take(),
            tx: tx.clone(),
            rx: rrx,
        });
    }
    drop(tx);
    let mut fatal: Option<DemError> = None;
    let started = std::time::Instant::now();
    let results = std::thread::scope(|sc| {
        let handles: Vec<_> = bodies
            .into_iter()
            .zip(sims)
            .map(|(body, mut sim)| {
                sc.spawn(move || {
                    let r = body(&mut sim);
                    drop(sim);
                    r
                })
            })
            .collect();
        let mut live = vec![true; k];
        let mut pending: Vec<Option<(World, u32)>> = (0..k).map(|_| None).collect();
        'driver: loop {
            // Wait until every live run has asked for the next chunk or left.
            while (0..k).any(|i| live[i] && pending[i].is_none()) {
                match rx.recv() {
                    Ok(Msg::Advance(i, w, n)) => pending[i] = Some((*w, n)),
                    Ok(Msg::Leave(i)) => live[i] = false,
                    Err(_) => break 'driver,
                }
            }
            if !live.iter().any(|l| *l) {
                break;
            }
            // The chunk: what the runs asked for (the same for all, or an error to all).
            let asked: Vec<u32> = pending.iter().flatten().map(|p| p.1).collect();
            let chunk = asked.first().copied().unwrap_or(CHUNK);
            let mixed = asked.iter().any(|n| *n != chunk);
            for i in 0..k {
                batch.active[i] = live[i];
                if let Some((w, _)) = pending[i].take() {
                    batch.worlds[i] = w;
                }
            }
            let res = if mixed {
                Err(DemError::World {
                    world: 0,
                    message: format!(
                        "the runs of one batch asked for chunks of {asked:?} steps: a batch advances all its worlds together (one scene kind per batch)"
                    ),
                })
            } else {
                batch.advance(chunk)
            };
            let mut bad: Vec<(usize, SimError)> = std::mem::take(&mut batch.failed);
            let global_err = match res {
                Ok(()) | Err(DemError::Unstable { .. }) => None,
                Err(e) => Some(e),
            };
            for i in 0..k {
                if !live[i] {
                    continue;
                }
                let empty = empty_like(&batch.worlds[i]);
                let w = std::mem::replace(&mut batch.worlds[i], empty);
                let reply = if let Some(e) = &global_err {
                    Err((w, SimError::Engine(e.to_string())))
                } else if let Some(pos) = bad.iter().position(|(wi, _)| *wi == i) {
                    batch.active[i] = false;
                    Err((w, bad.swap_remove(pos).1))
                } else {
                    Ok(w)
                };
                let _ = replies[i].send(reply);
            }
            if let Some(e) = global_err {
                fatal = Some(e);
                break;
            }
            progress(live.iter().filter(|l| **l).count(), batch.steps);
        }
        drop(replies);
        handles
            .into_iter()
            .map(|h| h.join().expect("a run thread panicked"))
            .collect::<Vec<R>>()
    });
    let (stage_ms, stage_samples) = batch.stage_times();
    let profile = BatchProfile {
        total_s: started.elapsed().as_secs_f64(),
        steps: batch.steps,
        rebuilds: batch.rebuilds,
        stage_ms,
        stage_samples,
        ..batch.profile.clone()
    };
    match fatal {
        Some(e) if results.is_empty() => Err(e),
        _ => Ok((results, profile)),
    }
}

fn empty_like(w: &World) -> World {
    World::new(w.gravity, w.dt, w.seed_seed, w.seed_wall, w.options)
}
