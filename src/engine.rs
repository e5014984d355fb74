//! The engine interface: what the host logic of a run needs from an engine (the CPU
//! reference or the GPU pipeline), the chunk schedule both follow, and a meter.

use crate::parallel::Threads;
use crate::state::{SimError, World};

/// Steps between two looks of the host at a run (factory insertions, rest and lift
/// tests, progress, snapshots): the GPU path syncs its mirror this often, and the CPU
/// reference follows the same schedule so both backends run the same host logic.
pub const CHUNK: u32 = 50;

/// An engine that advances one world in chunks and exposes it as a CPU-reference
/// [`World`] between chunks (the GPU path: a mirror refreshed after each chunk).
pub trait Sim {
    /// The world as of the last chunk; changes made here reach the engine before the next.
    fn world(&mut self) -> &mut World;
    /// Advance `steps` steps.
    fn advance(&mut self, steps: u32) -> Result<(), SimError>;
    /// `cpu` or `gpu`.
    fn backend(&self) -> &'static str;
    /// Whether this run draws its own progress bar (a batch draws one for all its runs).
    fn own_progress(&self) -> bool {
        true
    }
}

impl<S: Sim + ?Sized> Sim for &mut S {
    fn world(&mut self) -> &mut World {
        (**self).world()
    }
    fn advance(&mut self, steps: u32) -> Result<(), SimError> {
        (**self).advance(steps)
    }
    fn backend(&self) -> &'static str {
        (**self).backend()
    }
    fn own_progress(&self) -> bool {
        (**self).own_progress()
    }
}

/// The CPU reference as a [`Sim`].
pub struct CpuSim(pub World);

impl CpuSim {
    /// The CPU reference stepping `world` on `threads` (the same result for every count:
    /// `parallel`).
    pub fn on_threads(mut world: World, threads: Threads) -> CpuSim {
        world.threads = threads;
        CpuSim(world)
    }
}

impl Sim for CpuSim {
    fn world(&mut self) -> &mut World {
        &mut self.0
    }
    fn advance(&mut self, steps: u32) -> Result<(), SimError> {
        // A run of a queue follows its share of the queue's threads.
        self.0
            .threads
            .rebalance()
            .map_err(|e| SimError::Engine(format!("{e:#}")))?;
        let threads = self.0.threads.clone();
        threads.install(|| {
            for _ in 0..steps {
                self.0.step()?;
            }
            Ok(())
        })
    }
    fn backend(&self) -> &'static str {
        "cpu"
    }
}

/// What a run cost, counted by [`Metered`]: steps and sphere-steps (the spheres alive at
/// the start of each chunk times its steps).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Meter {
    /// Steps advanced.
    pub steps: u64,
    /// Sum over steps of the spheres alive.
    pub sphere_steps: u64,
    /// Spheres alive at the end.
    pub spheres: usize,
    /// Simulated time at the end, s.
    pub time: f64,
    /// The run was stopped by the meter's time limit (not by its own phases).
    pub stopped: bool,
    /// Contacts per sphere in the final state (pairs counted for both spheres, walls
    /// once); set only where a caller counts them (the first run of a metered batch).
    pub contacts_per_sphere: f64,
}

/// Contacts per sphere of `w` now (pairs counted for both spheres, walls once), by one
/// force evaluation of the CPU reference on a copy.
pub fn contacts_per_sphere(w: &World) -> f64 {
    let mut c = w.clone();
    c.compute_forces();
    2.0 * c.contacts as f64 / c.sphere_count().max(1) as f64
}

/// A [`Sim`] that counts what its engine does and, with `stop_at`, ends the run once
/// that much time is simulated (the scene benchmark: the real phases, cut at a time).
pub struct Metered<S> {
    /// The engine.
    pub inner: S,
    /// Simulated time after which `advance` refuses, s.
    pub stop_at: Option<f64>,
    /// The counts so far.
    pub meter: Meter,
}

/// The message of the error a [`Metered`] sim returns at its time limit.
pub const METER_STOP: &str = "stopped at the benchmark's simulated-time limit";

impl<S: Sim> Metered<S> {
    /// Wrap `inner`.
    pub fn new(inner: S, stop_at: Option<f64>) -> Metered<S> {
        Metered {
            inner,
            stop_at,
            meter: Meter::default(),
        }
    }
}

impl<S: Sim> Sim for Metered<S> {
    fn world(&mut self) -> &mut World {
        self.inner.world()
    }
    fn advance(&mut self, steps: u32) -> Result<(), SimError> {
        let w = self.inner.world();
        let (t, n) = (w.time, w.sphere_count());
        if self.stop_at.is_some_and(|s| t >= s) {
            self.meter.stopped = true;
            return Err(SimError::Engine(METER_STOP.into()));
        }
        self.inner.advance(steps)?;
        self.meter.steps += u64::from(steps);
        self.meter.sphere_steps += n as u64 * u64::from(steps);
        let w = self.inner.world();
        self.meter.spheres = w.sphere_count();
        self.meter.time = w.time;
        Ok(())
    }
    fn backend(&self) -> &'static str {
        self.inner.backend()
    }
    fn own_progress(&self) -> bool {
        self.inner.own_progress()
    }
}
