//! `gpudem run`: the lifting-cylinder repose test, phase by phase, and its measurements.
//!
//! Phases: (1) fill: the factory generates seeds just above the cylinder at the
//! configured rate; then settle until at rest; (2) measure the fill: fill height, seeds
//! spilled over the rim, bulk density; (3) lift the cylinder at the configured speed until
//! its lower rim clears the highest seed by one seed thickness; (4) settle until at rest or
//! the maximum simulated time; (5) measure the repose angle from side-view silhouettes
//! (the paper's image pipeline) and directly from particle positions.
//!
//! "At rest": mean translational kinetic energy per seed below
//! `simulation.rest_kinetic_energy_per_seed`,
//! checked every 100 steps, and at least 0.05 s after the phase began.
//!
//! Both engines run these phases through the [`Sim`] trait: the host looks at the world
//! every [`CHUNK`] steps (factory insertions, rest and lift tests, progress, snapshots).
//! On the GPU, [`run_repose_batch`] runs many such runs as one batch of worlds.

use crate::config::Config;
use crate::cpu::dem::{SimError, Wall, World};
use crate::scene::rig::{self, Rig};
use glam::Vec3;
use serde::Serialize;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

pub use crate::measure::bed::{FILL_HEIGHT_METHOD, STRUCK_METHOD, View};

/// `result.json` of a run that did not finish its phases: no angle, the reason, the phase
/// it ended in and what ended it. The run counts as failed everywhere (exit 1; calibrate
/// and diagnose rerun it once with another seed), never as data.
#[derive(Debug, Clone, Serialize)]
pub struct UnfinishedRun {
    /// Always false: the run has no result to use.
    pub valid: bool,
    /// Why, in words.
    pub reason: String,
    /// The phase the run ended in: "filling", "settling the fill", "lifting", "settling
    /// the pile".
    pub phase: String,
    /// What ended it: the phase's budget or `simulation.max_time`, with its value.
    pub ended_by: String,
    /// Simulated time spent in each phase begun, s.
    pub phase_times_s: std::collections::BTreeMap<String, f64>,
    /// Bulk density of the fill, kg/m^3, when the fill came to rest before the end.
    pub bulk_density_kg_m3: Option<f64>,
    /// Seeds placed by the factory.
    pub seeds_placed: u32,
    /// Seeds asked for and not placed (yet).
    pub seeds_not_placed: u32,
    /// Mean translational kinetic energy per seed at the end, J (the at-rest measure).
    pub mean_kinetic_energy_per_seed_j: f64,
    /// Steps.
    pub steps: u64,
    /// Simulated time, s.
    pub simulated_time_s: f64,
    /// Wall-clock time, s.
    pub wall_time_s: f64,
    /// Engine.
    pub backend: String,
    /// Adapter (or cpu-reference).
    pub adapter: String,
    /// Config hash.
    pub config_hash: String,
    /// Config source.
    pub config: String,
    /// Seed.
    pub seed: u64,
    /// Warnings.
    pub warnings: Vec<String>,
}

/// The error of a run that did not finish its phases (its `result.json` is written).
#[derive(Debug, Clone, thiserror::Error)]
#[error("run not valid, nothing measured: {}", .0.reason)]
pub struct RunInvalid(pub Box<UnfinishedRun>);

/// `result.json`.
#[derive(Debug, Clone, Serialize)]
pub struct RunResult {
    /// True: every phase finished (fill at rest, lift done, pile at rest).
    pub valid: bool,
    /// Simulated time spent in each phase, s.
    pub phase_times_s: std::collections::BTreeMap<String, f64>,
    /// The test run (`rig.test`): `lifting_cylinder` or `bulk_density`.
    pub test: crate::config::RigTest,
    /// Mean over views and flanks, degrees (lifting-cylinder test only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub repose_angle_deg: Option<f64>,
    /// Standard deviation over the views' angles, degrees (lifting-cylinder test only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub repose_angle_std_deg: Option<f64>,
    /// Angle from the radial surface profile of the particle positions, degrees
    /// (lifting-cylinder test only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub angle_from_positions_deg: Option<f64>,
    /// Bulk density, kg/m^3: of the fill before the lift by its height (lifting
    /// cylinder), or struck off at the rim (bulk-density test); see the method.
    pub bulk_density_kg_m3: f64,
    /// How the bulk density was measured.
    pub bulk_density_method: String,
    /// Bulk density struck off at the rim, kg/m^3: the seeds in the bore with their
    /// centre below the rim / (pi r_in^2 x height). Only when the fill reached the rim
    /// (seeds above it, the bed's top layer within one seed thickness of it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bulk_density_struck_kg_m3: Option<f64>,
    /// Fill height before the lift, m.
    pub fill_height_m: f64,
    /// The fill reached the rim: fill height above 95 % of the cylinder, seeds heaped
    /// above the rim, or seeds the factory could not place. (Seeds that bounced out of
    /// the cylinder are `seeds_spilled`, not overflow.)
    pub overflow: bool,
    /// Seeds placed by the factory.
    pub seeds_placed: u32,
    /// Seeds that could not be placed (no room in the factory region).
    pub seeds_not_placed: u32,
    /// Seeds outside the bore before the lift: they bounced over the rim during the fill
    /// and are not part of the bed.
    pub seeds_spilled: usize,
    /// Seeds inside the bore's radius but above the rim before the lift: the bed heaped
    /// over the top (overflow).
    pub seeds_above_rim: usize,
    /// Per-view results.
    pub views: Vec<View>,
    /// Clumps.
    pub particles: usize,
    /// Spheres.
    pub spheres: usize,
    /// Time step, s.
    pub time_step_s: f64,
    /// Steps.
    pub steps: u64,
    /// Simulated time, s.
    pub simulated_time_s: f64,
    /// How the pile's settling ended: "at rest", or "creeping" (its budget ended with the
    /// kinetic energy below [`CREEP_FACTOR`] x the rest criterion; a warning says so). A
    /// run that ends otherwise is not valid and writes an [`UnfinishedRun`] instead.
    pub stop_reason: String,
    /// Wall-clock time, s.
    pub wall_time_s: f64,
    /// Sphere-steps per second.
    pub sphere_steps_per_s: f64,
    /// Engine.
    pub backend: String,
    /// Adapter (or cpu-reference).
    pub adapter: String,
    /// Config hash.
    pub config_hash: String,
    /// Config source.
    pub config: String,
    /// Seed.
    pub seed: u64,
    /// Template sizing rule and the mean seed's mass, kg.
    pub template_match: String,
    /// Mass of the mean-size seed template, kg (measured: 52.5 mg).
    pub mean_seed_mass_kg: f64,
    /// The mean seed's clump against its shape and the measured seed: volume error, mass
    /// error, effective density.
    pub template: crate::scene::rig::TemplateFit,
    /// Warnings (overflow, not at rest...).
    pub warnings: Vec<String>,
}

struct Progress {
    bar: Option<indicatif::ProgressBar>,
}

impl Progress {
    fn new(total_time: f64, show: bool) -> Progress {
        let bar = (show && std::io::stderr().is_terminal()).then(|| {
            let b = indicatif::ProgressBar::new((total_time * 1000.0) as u64);
            b.set_style(
                indicatif::ProgressStyle::with_template("{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} ms simulated  {msg}  ETA {eta}")
                    .expect("template")
                    .progress_chars("=> "),
            );
            b
        });
        Progress { bar }
    }
    fn update(&self, w: &World, phase: &str) {
        if let Some(b) = &self.bar {
            b.set_position((w.time * 1000.0) as u64);
            b.set_message(format!(
                "{phase}, {} seeds, step {}",
                w.bodies.len(),
                w.steps
            ));
        }
    }
    fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

/// Mean translational kinetic energy per seed, J: the at-rest measure (see
/// `Simulation::rest_kinetic_energy_per_seed` for why rotation is left out).
fn mean_ke(w: &World) -> f64 {
    if w.bodies.is_empty() {
        0.0
    } else {
        w.translational_kinetic_energy() / w.bodies.len() as f64
    }
}

/// Legacy VTK polydata of every sphere (centres, radius and body id as point data).
pub fn write_vtk(w: &World, path: &Path) -> std::io::Result<()> {
    use std::fmt::Write as _;
    let s = w.spheres();
    let mut t = String::new();
    let _ = writeln!(
        t,
        "# vtk DataFile Version 3.0\ngpudem spheres t = {:.6} s\nASCII\nDATASET POLYDATA\nPOINTS {} float",
        w.time,
        s.len()
    );
    for (p, _, _) in &s {
        let _ = writeln!(t, "{} {} {}", p.x, p.y, p.z);
    }
    let _ = writeln!(t, "VERTICES {} {}", s.len(), 2 * s.len());
    for i in 0..s.len() {
        let _ = writeln!(t, "1 {i}");
    }
    let _ = writeln!(
        t,
        "POINT_DATA {}\nSCALARS radius float 1\nLOOKUP_TABLE default",
        s.len()
    );
    for (_, r, _) in &s {
        let _ = writeln!(t, "{r}");
    }
    let _ = writeln!(t, "SCALARS body int 1\nLOOKUP_TABLE default");
    for (_, _, b) in &s {
        let _ = writeln!(t, "{b}");
    }
    crate::util::write_atomically(path, t.as_bytes()).map_err(std::io::Error::other)
}

/// A settling phase whose budget ends with the mean translational kinetic energy per seed below this
/// many times the rest criterion is creeping, not flowing: the run moves on (the fill) or
/// measures the pile as it stands, with a warning. Above it the run is not valid.
/// (10 x 1e-9 J is a 52.5 mg seed moving at ~0.6 mm/s.)
pub const CREEP_FACTOR: f64 = 10.0;

/// How a settling phase of `what` ("fill", "pile") ended: at rest (`Ok(None)`), creeping
/// (`Ok(Some(warning))`: the run goes on and `then` says how), or still flowing (`Err`
/// with why: the run is not valid). `ke`: mean translational kinetic energy per seed, J; `rest`: the
/// rest criterion, J; `by`: what ended the phase.
fn settling_verdict(
    what: &str,
    then: &str,
    at_rest: bool,
    ke: f64,
    rest: f64,
    by: &str,
) -> Result<Option<String>, String> {
    if at_rest {
        Ok(None)
    } else if ke < CREEP_FACTOR * rest {
        Ok(Some(format!(
            "the {what} was still creeping when its settling ended ({by}): mean translational kinetic energy per seed {ke:.2e} J, above the rest criterion {rest:e} J but below {CREEP_FACTOR} x it; {then}"
        )))
    } else {
        Err(format!(
            "the {what} was still flowing (mean translational kinetic energy per seed {ke:.2e} J >= {CREEP_FACTOR} x the rest criterion {rest:e} J)"
        ))
    }
}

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

impl Sim for CpuSim {
    fn world(&mut self) -> &mut World {
        &mut self.0
    }
    fn advance(&mut self, steps: u32) -> Result<(), SimError> {
        for _ in 0..steps {
            self.0.step()?;
        }
        Ok(())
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

/// Run the rig on the CPU reference. Writes `result.json`, `pile_<view>.png` and optional
/// VTK snapshots into `out`.
pub fn run_repose(
    cfg: &Config,
    seed: u64,
    out: &Path,
    adapter_note: &str,
) -> anyhow::Result<RunResult> {
    let mut rig = rig::build(cfg, seed).map_err(|e| anyhow::anyhow!(e))?;
    let mut sim = CpuSim(rig.take_world());
    run_repose_on(cfg, seed, out, adapter_note, &mut sim, rig)
}

/// A CPU-reference estimate of one run's wall time, s, and the cost per sphere-step, s,
/// from a 300-step probe of the filling rig: spheres x (0.4 s fill + lift + 0.3 s settle)
/// / dt steps at the probed cost (the probe sees few spheres, so it is a rough figure).
pub fn estimate_run_seconds(cfg: &Config) -> anyhow::Result<(f64, f64)> {
    let s = cfg.scene();
    let mut rig = rig::build(cfg, 1).map_err(|e| anyhow::anyhow!(e))?;
    let t = std::time::Instant::now();
    for _ in 0..300 {
        rig.factory
            .update(&mut rig.world)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        rig.world.step()?;
    }
    let per_sphere_step =
        t.elapsed().as_secs_f64() / (300.0 * rig.world.sphere_count().max(1) as f64);
    let spheres = f64::from(s.rig.factory.count * s.effects.shape.spheres_per_seed);
    let sim_time = 0.4 + s.rig.cylinder_height / s.rig.lift_speed + 0.3;
    Ok((
        spheres * (sim_time / f64::from(rig.world.dt)) * per_sphere_step,
        per_sphere_step,
    ))
}

/// Run the rig's phases on any [`Sim`]; `rig` supplies the factory and geometry (its own
/// `world` field is ignored: the sim's world is the one stepped).
pub fn run_repose_on<S: Sim>(
    cfg: &Config,
    seed: u64,
    out: &Path,
    adapter_note: &str,
    sim: &mut S,
    rig: Rig,
) -> anyhow::Result<RunResult> {
    let s = cfg.scene();
    std::fs::create_dir_all(out)
        .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", out.display()))?;
    let Rig {
        world: _,
        mut factory,
        cylinder,
        inner_radius,
        height,
        size_scale,
        mean_seed_mass,
        shape_match,
        template,
        max_sphere_radius: _,
    } = rig;
    let sim_backend = sim.backend();
    let rest = s.simulation.rest_kinetic_energy_per_seed;
    let max_time = s.simulation.max_time;
    let start = std::time::Instant::now();
    let progress = Progress::new(max_time, sim.own_progress());
    let mut warnings = Vec::new();
    let vtk_dt = s.measurement.vtk_interval;
    let mut next_vtk = 0.0;
    let mut step = |sim: &mut S, phase: &str| -> Result<(), SimError> {
        sim.advance(CHUNK)?;
        let w = sim.world();
        if w.steps.is_multiple_of(200) {
            progress.update(w, phase);
        }
        if vtk_dt > 0.0 && w.time >= next_vtk {
            let _ = write_vtk(
                w,
                &out.join(format!(
                    "snapshot_{:06}.vtk",
                    (w.time * 1000.0).round() as u64
                )),
            );
            next_vtk += vtk_dt;
        }
        Ok(())
    };
    // A phase ends at its goal, at its own budget, or at simulation.max_time.
    let deadline = |t0: f64, budget: f64, field: &str| -> (f64, String) {
        if t0 + budget < max_time {
            (t0 + budget, format!("simulation.{field} = {budget} s"))
        } else {
            (max_time, format!("simulation.max_time = {max_time} s"))
        }
    };
    // A settling phase of `what` ("fill", "pile"): runs until at rest, its budget
    // (`field`, default DEFAULT_SETTLE_TIME) or max_time, records its duration, and
    // returns its verdict (see `settling_verdict`) with what ended it.
    let settle = |sim: &mut S,
                  step: &mut dyn FnMut(&mut S, &str) -> Result<(), SimError>,
                  what: &str,
                  then: &str,
                  (budget, field): (Option<f64>, &str),
                  phase_times: &mut std::collections::BTreeMap<String, f64>|
     -> Result<(Result<Option<String>, String>, String), SimError> {
        let phase = format!("settling the {what}");
        let t0 = sim.world().time;
        let (until, by) = deadline(
            t0,
            budget.unwrap_or(crate::config::DEFAULT_SETTLE_TIME),
            field,
        );
        let at_rest = loop {
            if sim.world().time >= until {
                break false;
            }
            let phase = phase.as_str();
            step(sim, phase)?;
            let w = sim.world();
            if w.steps.is_multiple_of(1000) {
                let fastest = w
                    .bodies
                    .iter()
                    .map(|b| b.vel.length())
                    .fold(0.0f32, f32::max);
                log::debug!(
                    "{phase}: t = {:.3} s, mean translational KE per seed {:.3e} J, fastest seed {fastest:.4} m/s",
                    w.time,
                    mean_ke(w),
                );
            }
            if w.steps.is_multiple_of(100) && w.time - t0 >= 0.05 && mean_ke(w) < rest {
                break true;
            }
        };
        phase_times.insert(phase, sim.world().time - t0);
        let ke = mean_ke(sim.world());
        Ok((settling_verdict(what, then, at_rest, ke, rest, &by), by))
    };
    let mut phase_times = std::collections::BTreeMap::new();
    // The record of a run that ends before its phases are done; written, then returned
    // as the run's error.
    let unfinished = |sim: &mut S,
                      phase: &str,
                      ended_by: String,
                      why: String,
                      phase_times: &std::collections::BTreeMap<String, f64>,
                      bulk: Option<f64>,
                      factory: &crate::scene::factory::Factory,
                      warnings: &[String]|
     -> anyhow::Error {
        let w = sim.world();
        let u = UnfinishedRun {
            valid: false,
            reason: format!("{why} ({phase}, ended by {ended_by})"),
            phase: phase.into(),
            ended_by,
            phase_times_s: phase_times.clone(),
            bulk_density_kg_m3: bulk,
            seeds_placed: factory.inserted,
            seeds_not_placed: factory.total - factory.inserted,
            mean_kinetic_energy_per_seed_j: mean_ke(w),
            steps: w.steps,
            simulated_time_s: w.time,
            wall_time_s: start.elapsed().as_secs_f64(),
            backend: sim_backend.into(),
            adapter: adapter_note.into(),
            config_hash: cfg.hash_hex(),
            config: cfg.source.clone(),
            seed,
            warnings: warnings.to_vec(),
        };
        progress.finish();
        match serde_json::to_string_pretty(&u)
            .map_err(anyhow::Error::from)
            .and_then(|t| crate::util::write_atomically(&out.join("result.json"), t.as_bytes()))
        {
            Ok(()) => anyhow::Error::new(RunInvalid(Box::new(u))),
            Err(e) => e.context("writing result.json of a run that did not finish"),
        }
    };
    // (1) Fill.
    let t_fill = sim.world().time;
    while !factory.finished() && sim.world().time < max_time {
        factory
            .update(sim.world())
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        step(sim, "filling")?;
    }
    phase_times.insert("filling".to_string(), sim.world().time - t_fill);
    if !factory.finished() {
        let why = format!(
            "the factory had placed {} of {} seeds",
            factory.inserted, factory.total
        );
        let by = format!("simulation.max_time = {max_time} s");
        return Err(unfinished(
            sim,
            "filling",
            by,
            why,
            &phase_times,
            None,
            &factory,
            &warnings,
        ));
    }
    let (verdict, by) = settle(
        sim,
        &mut step,
        "fill",
        "moved on to the lift",
        (s.simulation.fill_settle_time, "fill_settle_time"),
        &mut phase_times,
    )?;
    if let Ok(Some(w)) = &verdict {
        warnings.push(w.clone());
    }
    if let Err(why) = verdict {
        return Err(unfinished(
            sim,
            "settling the fill",
            by,
            why,
            &phase_times,
            None,
            &factory,
            &warnings,
        ));
    }
    let world = sim.world();
    // (2) Fill measurements.
    let seeds: Vec<(Vec3, f64)> = world
        .bodies
        .iter()
        .map(|b| (b.pos, f64::from(b.mass)))
        .collect();
    let fill = crate::measure::bed::read_fill(&seeds, f64::from(inner_radius), f64::from(height));
    let (spilled, above_rim, fill_height, bulk, outer_top) = (
        fill.spilled,
        fill.above_rim,
        fill.fill_height_m,
        fill.bulk_density_kg_m3,
        fill.outer_top_m,
    );
    let overflow =
        above_rim > 0 || factory.not_placed > 0 || fill_height > f64::from(height) * 0.95;
    if overflow {
        warnings.push(format!(
            "the fill overflows the cylinder: fill height {:.1} mm of {:.1} mm, {} seeds above the rim, {} could not be placed",
            fill_height * 1000.0,
            height * 1000.0,
            above_rim,
            factory.not_placed
        ));
    }
    if spilled > 0 {
        warnings.push(format!(
            "{spilled} seeds left the cylinder over its rim during the fill (bounced or rolled off a heap) and are not in the bed"
        ));
    }
    // The strike-off reading (GB/T 3543): meaningful when the container is full to the rim
    // all round (`FillReading::struck_kg_m3`).
    let struck = fill.struck_kg_m3(
        f64::from(inner_radius),
        f64::from(height),
        s.particles.thickness.max,
    );
    // The record of a finished run, either test: what the test measured (the angles as
    // (mean, sd over views, from positions), the bulk density and its method, the views)
    // with the fill's figures and the run's identity; written to result.json.
    let finished = |world: &crate::cpu::dem::World,
                    angles: Option<(f64, f64, f64)>,
                    bulk_density: f64,
                    method: &str,
                    views: Vec<View>,
                    stop_reason: String,
                    phase_times: std::collections::BTreeMap<String, f64>,
                    warnings: Vec<String>|
     -> anyhow::Result<RunResult> {
        let wall = start.elapsed().as_secs_f64();
        let result = RunResult {
            valid: true,
            test: s.rig.test,
            phase_times_s: phase_times,
            repose_angle_deg: angles.map(|a| a.0),
            repose_angle_std_deg: angles.map(|a| a.1),
            angle_from_positions_deg: angles.map(|a| a.2),
            bulk_density_kg_m3: bulk_density,
            bulk_density_method: method.into(),
            bulk_density_struck_kg_m3: struck,
            fill_height_m: fill_height,
            overflow,
            seeds_placed: factory.inserted,
            seeds_not_placed: factory.not_placed,
            seeds_spilled: spilled,
            seeds_above_rim: above_rim,
            views,
            particles: world.bodies.len(),
            spheres: world.sphere_count(),
            time_step_s: f64::from(world.dt),
            steps: world.steps,
            simulated_time_s: world.time,
            stop_reason,
            wall_time_s: wall,
            sphere_steps_per_s: world.sphere_count() as f64 * world.steps as f64 / wall,
            backend: sim_backend.into(),
            adapter: adapter_note.into(),
            config_hash: cfg.hash_hex(),
            config: cfg.source.clone(),
            seed,
            template_match: format!("{} (scale {size_scale:.4})", shape_match.name()),
            mean_seed_mass_kg: mean_seed_mass,
            template,
            warnings,
        };
        let text = serde_json::to_string_pretty(&result)?;
        crate::util::write_atomically(&out.join("result.json"), text.as_bytes())?;
        Ok(result)
    };
    if s.rig.test == crate::config::RigTest::BulkDensity {
        let Some(struck) = struck else {
            let why = format!(
                "the fill's outer half reached {:.1} mm of the {:.1} mm container, with {above_rim} seeds above the rim: striking off needs a container filled until it overflows all round (raise rig.factory.count)",
                outer_top * 1000.0,
                height * 1000.0
            );
            return Err(unfinished(
                sim,
                "striking off",
                "the fill did not overflow".into(),
                why,
                &phase_times,
                None,
                &factory,
                &warnings,
            ));
        };
        progress.finish();
        return finished(
            sim.world(),
            None,
            struck,
            STRUCK_METHOD,
            Vec::new(),
            "fill at rest, struck off".into(),
            phase_times,
            warnings,
        );
    }
    // (3) Lift until the lower rim clears the highest seed by one seed thickness.
    let clearance = s.particles.thickness.max as f32;
    if let Wall::Cylinder { start_time, .. } = &mut world.walls[cylinder] {
        *start_time = world.time as f32;
    }
    let lift_start = world.time;
    let (lift_until, lift_by) = deadline(
        lift_start,
        s.simulation
            .lift_time
            .unwrap_or(2.0 * (s.rig.cylinder_height + s.particles.length.max) / s.rig.lift_speed),
        "lift_time",
    );
    loop {
        if sim.world().time >= lift_until {
            phase_times.insert("lifting".to_string(), sim.world().time - lift_start);
            let why = "the cylinder's rim had not cleared the pile".to_string();
            return Err(unfinished(
                sim,
                "lifting",
                lift_by,
                why,
                &phase_times,
                Some(bulk),
                &factory,
                &warnings,
            ));
        }
        step(sim, "lifting")?;
        let world = sim.world();
        let rim = (world.time - lift_start) as f32 * s.rig.lift_speed as f32;
        // Seeds that spilled onto the top rim, or that cling to the inner wall (cohesion,
        // friction), ride up with the cylinder: they are not the pile (they drop when the
        // cylinder is removed). Riding: above the top rim's height, or rising at half
        // the lift speed or more.
        let riding = 0.5 * s.rig.lift_speed as f32;
        let top = world
            .spheres()
            .iter()
            .filter(|(p, _, b)| p.z < rim + height && world.bodies[*b as usize].vel.z < riding)
            .map(|(p, r, _)| p.z + r)
            .fold(0.0f32, f32::max);
        if rim > top + clearance {
            break;
        }
    }
    phase_times.insert("lifting".to_string(), sim.world().time - lift_start);
    sim.world().walls.remove(cylinder);
    // (4) Settle.
    let (verdict, by) = settle(
        sim,
        &mut step,
        "pile",
        "measured as it stood",
        (s.simulation.pile_settle_time, "pile_settle_time"),
        &mut phase_times,
    )?;
    let creeping = matches!(verdict, Ok(Some(_)));
    if let Ok(Some(w)) = &verdict {
        warnings.push(w.clone());
    }
    if let Err(why) = verdict {
        return Err(unfinished(
            sim,
            "settling the pile",
            by,
            why,
            &phase_times,
            Some(bulk),
            &factory,
            &warnings,
        ));
    }
    let world = sim.world();
    let stop_reason = if creeping { "creeping" } else { "at rest" }.to_string();
    progress.finish();
    // (5) Repose angle.
    let spheres: Vec<(Vec3, f32)> = world.spheres().iter().map(|(p, r, _)| (*p, *r)).collect();
    let settings = crate::measure::bed::ViewSettings::from(&s.measurement);
    let views = crate::measure::bed::measure_views(&spheres, &settings, Some(out))?;
    let (mean, std) = crate::measure::bed::mean_sd(&views);
    let from_pos = crate::measure::bed::angle_from_positions(
        &spheres,
        [0.0, 0.0],
        s.measurement.window_low,
        s.measurement.window_high,
    )
    .unwrap_or(f64::NAN);
    finished(
        world,
        Some((mean, std, from_pos)),
        bulk,
        FILL_HEIGHT_METHOD,
        views,
        stop_reason,
        phase_times,
        warnings,
    )
}

/// Default output folder of a run.
pub fn default_out(cfg: &Config) -> PathBuf {
    PathBuf::from("out").join(&cfg.scene().name)
}

/// Verlet skin of the GPU neighbour lists as a fraction of the largest sphere radius: a
/// list is rebuilt after some sphere moved skin/2 (10 % of a radius, ~0.2 mm for the
/// seeds), i.e. every ~10 steps for a seed falling at 1 m/s with dt = 2e-5 s (arithmetic),
/// and not at all in a resting bed (measured: 0 rebuilds in `gpudem bench`).
pub const SKIN_FRACTION: f32 = 0.2;

/// Several repose runs (config, seed, output folder) as one GPU batch of worlds. Each
/// run's `result.json` is written as soon as it finishes, and `done(i, result)` is called
/// then (from the run's thread). Results come back in input order.
pub fn run_repose_batch(
    ctx: &crate::gpu::GpuContext,
    pipes: &crate::gpu::dem::DemPipelines,
    runs: &[(Config, u64, PathBuf)],
    done: &(dyn Fn(usize, &anyhow::Result<RunResult>) + Sync),
) -> anyhow::Result<Vec<anyhow::Result<RunResult>>> {
    Ok(
        run_repose_batch_metered(ctx, pipes, runs, None, false, done)?
            .0
            .into_iter()
            .map(|(r, _)| r)
            .collect(),
    )
}

/// One run of a metered batch: its result and what it cost.
pub type MeteredRun = (anyhow::Result<RunResult>, Meter);

/// [`run_repose_batch`] with each run [`Metered`] (and cut at `stop_at` s simulated when
/// given), and the batch's own cost profile (with the GPU stages' times when
/// `time_stages`: see [`crate::gpu::stage_timer`]).
pub fn run_repose_batch_metered(
    ctx: &crate::gpu::GpuContext,
    pipes: &crate::gpu::dem::DemPipelines,
    runs: &[(Config, u64, PathBuf)],
    stop_at: Option<f64>,
    time_stages: bool,
    done: &(dyn Fn(usize, &anyhow::Result<RunResult>) + Sync),
) -> anyhow::Result<(Vec<MeteredRun>, crate::gpu::dem::BatchProfile)> {
    use crate::gpu::batch::{BatchedSim, Job, run_batch};
    use crate::gpu::dem::Capacity;
    let adapter = ctx.describe();
    let mut jobs: Vec<Job<'_, MeteredRun>> = Vec::new();
    let mut max_radius = 0.0f32;
    let mut total_time = 0.0f64;
    for (i, (cfg, seed, out)) in runs.iter().enumerate() {
        let mut rig = rig::build(cfg, *seed).map_err(|e| anyhow::anyhow!("run {i}: {e}"))?;
        max_radius = max_radius.max(rig.max_sphere_radius);
        total_time += cfg.scene().simulation.max_time;
        let capacity = Capacity {
            clumps: rig.factory.total as usize,
            spheres: rig.factory.total as usize * rig.factory.spheres_per_seed as usize,
        };
        let world = rig.take_world();
        let adapter = adapter.clone();
        jobs.push(Job {
            world,
            capacity,
            body: Box::new(move |sim: &mut BatchedSim| {
                let mut m = Metered::new(sim, stop_at);
                let r = run_repose_on(cfg, *seed, out, &adapter, &mut m, rig);
                done(i, &r);
                if i == 0 {
                    m.meter.contacts_per_sphere = contacts_per_sphere(m.inner.world());
                }
                (r, m.meter)
            }),
        });
    }
    let bar = std::io::stderr().is_terminal().then(|| {
        let b = indicatif::ProgressBar::new_spinner();
        b.set_style(
            indicatif::ProgressStyle::with_template("{spinner} [{elapsed_precise}] {msg}")
                .expect("template"),
        );
        b
    });
    let n = runs.len();
    let progress = |live: usize, steps: u64| {
        if let Some(b) = &bar {
            b.set_message(format!(
                "GPU batch: {live} of {n} runs still going, {steps} steps (up to {:.1} s simulated per run)",
                total_time / n.max(1) as f64
            ));
            b.tick();
        }
    };
    let skin = SKIN_FRACTION * max_radius;
    let out = run_batch(ctx, pipes, jobs, max_radius, skin, time_stages, &progress)
        .map_err(|e| anyhow::anyhow!("GPU batch: {e}"))?;
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    Ok(out)
}

#[cfg(test)]
mod settling_tests {
    use super::*;

    /// The three ways a settling phase ends, at the edges of the creep rule.
    #[test]
    fn settling_ends_at_rest_creeping_or_flowing() {
        let rest = 1e-9;
        assert_eq!(
            settling_verdict("pile", "x", true, 5e-8, rest, "b"),
            Ok(None)
        );
        let creep = settling_verdict("pile", "measured", false, 9.9e-9, rest, "b");
        assert!(
            creep
                .as_ref()
                .is_ok_and(|w| w.as_ref().is_some_and(|w| w.contains("creeping"))),
            "{creep:?}"
        );
        let flow = settling_verdict("fill", "x", false, 1.0e-8, rest, "b");
        assert!(
            flow.as_ref().is_err_and(|e| e.contains("still flowing")),
            "{flow:?}"
        );
    }
}
