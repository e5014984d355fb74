//! `gpudem run` of a seed meter (`[meter]`): fill the hopper, turn the wheel, count the
//! seeds each cell carries past the release point, read their spacings on the belt.
//!
//! - **Fill**: the factory pours `meter.factory.count` seeds into the hopper while the
//!   wheel turns as its mesh's motion says.
//! - **Count**: a cell is counted when its leading edge reaches the release point (the
//!   guard's end), if that edge entered the fill zone at least `meter.settle_time` after
//!   the factory's last seed (so that every counted cell passed a settled hopper). Its
//!   seeds are the clumps whose centre of mass lies in its pocket's footprint, between the
//!   pocket's floor and the guard's reach (`scene::meter::cell_holding`).
//! - **Belt**: each counted seed's landing place is where it crosses `meter.belt_height`
//!   falling, on a belt that moves under the meter at `meter.forward_speed` (the sticky
//!   belt of a seed-meter test bench): position along the travel + speed x time.
//! - **Indices** (per cell, as the EDEM meter studies count them): qualified = cells with
//!   exactly one seed, multiple = two or more, missing = none, in % of the counted cells.
//!   **Spacing CV** (ISO 7256-1): the spacings X between consecutive landings, with the
//!   theoretical spacing Xref = forward speed x 60 / (rpm x cells); those in
//!   (0.5 Xref, 1.5 Xref] are the qualified spacings, and their coefficient of variation
//!   is `spacing_cv_percent` (the multiples' and misses' shares by spacing are reported
//!   too).
//! - The run ends when `meter.cells_counted` cells are counted and their seeds have
//!   reached the belt (or had a fall's time to); at `simulation.max_time` before that it is
//!   not valid (an [`UnfinishedRun`], exit 1).

use super::{Progress, RunInvalid, UnfinishedRun, mean_ke};
use crate::config::Config;
use crate::config::Meter;
use crate::engine::Sim;
use crate::parallel::Threads;
use crate::scene::meter::{MeterRig, WheelFrame, cell_holding, meter_of, turned};
use crate::state::World;

mod count;
use count::Count;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

/// One counted cell.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct CountedCell {
    /// Which cell (0-based, from `meter.first_cell_deg` in the sense of rotation).
    pub cell: u32,
    /// When its leading edge reached the release point, s.
    pub time_s: f64,
    /// Seeds it carried there.
    pub seeds: u32,
    /// Seeds whose centre was inside its pocket (below the rim) as its middle came
    /// [`BEFORE_STRIKE_OFF_DEG`] before the fill zone's end, on the same turn: a cell
    /// empty there was not filled; one that held a seed there and none at the release
    /// lost it at the strike-off or on the guard.
    pub seeds_before_strike_off: u32,
}

/// How far before the fill zone's end (deg) a cell's pocket is looked into for
/// [`CountedCell::seeds_before_strike_off`]: upstream of where the strike-off catches seeds
/// (1-5 deg before the end, benches/meter/README.md).
pub const BEFORE_STRIKE_OFF_DEG: f64 = 8.0;

/// `result.json` of a seed-meter run.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct MeterResult {
    /// True: every counted cell was counted and its seeds read on the belt.
    pub valid: bool,
    /// Always "seed_meter".
    pub test: String,
    /// Cells counted.
    pub cells_counted: u32,
    /// Cells that carried exactly one seed, % of the counted.
    pub qualified_index_percent: f64,
    /// Cells that carried two or more, %.
    pub multiple_index_percent: f64,
    /// Cells that carried none, %.
    pub missing_index_percent: f64,
    /// Where the misses arise: counted cells whose pocket held no seed before the
    /// strike-off (`cells[].seeds_before_strike_off` 0: not filled), %; the rest of the
    /// missing index is cells that held one there and lost it on the way to the release.
    pub missing_before_strike_off_percent: f64,
    /// Coefficient of variation of the qualified spacings on the belt, % (ISO 7256-1's
    /// precision); None with fewer than two qualified spacings.
    pub spacing_cv_percent: Option<f64>,
    /// Spacings at or below half the theoretical spacing, % of the spacings (ISO 7256-1's
    /// multiples index).
    pub spacing_multiple_percent: f64,
    /// Spacings above 1.5 x the theoretical spacing, % (ISO 7256-1's miss index).
    pub spacing_miss_percent: f64,
    /// The theoretical spacing Xref, m.
    pub theoretical_spacing_m: f64,
    /// Every spacing read on the belt, m, in order of landing.
    pub spacings_m: Vec<f64>,
    /// How the figures were read.
    pub method: String,
    /// Wheel speed, rpm.
    pub wheel_rpm: f64,
    /// Forward speed, m/s.
    pub forward_speed_m_s: f64,
    /// The counted cells in the order they passed the release point.
    pub cells: Vec<CountedCell>,
    /// Seeds of counted cells that reached the belt.
    pub seeds_on_belt: u32,
    /// Seeds of counted cells that had not reached the belt when the run ended.
    pub seeds_not_landed: u32,
    /// Seeds that crossed the belt's level without being in a counted cell (carried by a
    /// cell before counting began, or escaped another way).
    pub seeds_released_uncounted: u32,
    /// Seeds still in the hopper and the cells at the end.
    pub seeds_in_meter: u32,
    /// Seeds crushed at a jam (contact forces above `meter.crush_force`), taken out.
    pub seeds_crushed: u32,
    /// Where each was crushed, degrees from the top in the sense of rotation.
    pub crushed_at_deg: Vec<f64>,
    /// Each crushed seed's centre against the wheel when it was crushed: its height above
    /// the rim, mm (negative: inside a cell's pocket, whose floor is at minus the cell's
    /// depth).
    pub crushed_above_rim_mm: Vec<f64>,
    /// Each crushed seed's centre's offset along the rim from the nearest cell's middle,
    /// mm, positive ahead of it in the sense of rotation (within half the cell's length:
    /// over the pocket).
    pub crushed_from_cell_mm: Vec<f64>,
    /// Seeds placed by the factory.
    pub seeds_placed: u32,
    /// Seeds the factory could not place (no room in its region).
    pub seeds_not_placed: u32,
    /// Simulated time spent in each phase, s.
    pub phase_times_s: BTreeMap<String, f64>,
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
    /// Wall-clock time, s.
    pub wall_time_s: f64,
    /// Sphere-steps per second (spheres at the end x steps / wall).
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
    /// Template sizing rule and scale.
    pub template_match: String,
    /// The mean seed's clump against its shape and the measured seed.
    pub template: crate::scene::rig::TemplateFit,
    /// Warnings.
    pub warnings: Vec<String>,
}

/// Steps between the meter's looks at its world: cells, belt, crushed seeds. Shorter than
/// the engines' [`crate::engine::CHUNK`] (50): a seed wedged at the strike-off goes from
/// the crush force to 50 m/s in under 3 ms (measured: two runs of 10 ended so when it was
/// looked at every 50 steps and had to be crushed at 3 looks in a row).
pub const METER_CHUNK: u32 = 10;

/// Looks in a row at which a seed's contact forces exceed `meter.crush_force` before it
/// counts as crushed: 5 x 10 steps, about 1.1 ms at the meter's time step, against the
/// 0.4 ms a 2 m/s impact lasts (whose peak is under 0.5 N: Hertz, seed on seed).
pub const CRUSH_LOOKS: u32 = 5;

/// A seed this fast (m/s) under contact forces above `meter.crush_force` is crushed at
/// once: no seed of a working meter moves this fast (the fall from the hopper's top is
/// under 2 m/s), and a squeezed one accelerates at about 1e5 m/s^2.
pub const CRUSH_SPEED: f32 = 5.0;

/// What the counting method is, for `result.json`.
pub const METER_METHOD: &str = "per cell: seeds whose centre of mass is in the cell's pocket (footprint, floor to guard) when its leading edge reaches the release point; cells counted once their whole pass through the fill zone began after the hopper's fill had settled. Spacing: landing places on a belt at meter.belt_height moving at the forward speed; ISO 7256-1 zones 0.5/1.5 x Xref, Xref = v 60 / (rpm cells)";

/// The belt's figures: (CV of the qualified spacings %, multiples %, misses %) from the
/// spacings `x` and the theoretical spacing `xref` (m).
pub fn spacing_figures(x: &[f64], xref: f64) -> (Option<f64>, f64, f64) {
    if x.is_empty() {
        return (None, 0.0, 0.0);
    }
    let n = x.len() as f64;
    let multiple = x.iter().filter(|v| **v <= 0.5 * xref).count() as f64 / n * 100.0;
    let miss = x.iter().filter(|v| **v > 1.5 * xref).count() as f64 / n * 100.0;
    let q: Vec<f64> = x
        .iter()
        .copied()
        .filter(|v| *v > 0.5 * xref && *v <= 1.5 * xref)
        .collect();
    let cv = (q.len() >= 2).then(|| {
        let mean = q.iter().sum::<f64>() / q.len() as f64;
        let var = q.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (q.len() - 1) as f64;
        var.sqrt() / mean * 100.0
    });
    (cv, multiple, miss)
}

/// The per-cell indices (qualified, multiple, missing), % of `seeds.len()` cells.
pub fn cell_indices(seeds: &[u32]) -> (f64, f64, f64) {
    let n = seeds.len().max(1) as f64;
    let share =
        |f: &dyn Fn(u32) -> bool| seeds.iter().filter(|s| f(**s)).count() as f64 / n * 100.0;
    (share(&|s| s == 1), share(&|s| s >= 2), share(&|s| s == 0))
}

/// Run the meter of `cfg` on any [`Sim`] whose world `rig` built. Writes `result.json`
/// (an [`UnfinishedRun`] when the counting did not finish: the error is then
/// [`RunInvalid`]), `meter_side.png` and VTK snapshots when asked.
pub fn run_meter_on<S: Sim>(
    cfg: &Config,
    seed: u64,
    out: &Path,
    adapter_note: &str,
    sim: &mut S,
    mut rig: MeterRig,
) -> anyhow::Result<MeterResult> {
    let s = cfg.scene();
    let m = meter_of(cfg).map_err(|e| anyhow::anyhow!(e))?;
    std::fs::create_dir_all(out)
        .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", out.display()))?;
    let start = std::time::Instant::now();
    let progress = Progress::new(s.simulation.max_time, sim.own_progress());
    let max_time = s.simulation.max_time;
    let vtk_dt = s.measurement.vtk_interval;
    let mut next_vtk = 0.0;
    let mut snapshots = super::vtk::Snapshots::new();
    let mut phase_times = BTreeMap::new();
    let (frame, wheel) = (rig.frame, rig.wheel);
    let t_now = sim.world().time;
    let now_turned = turned(sim.world(), wheel, t_now);
    let mut count = Count::new(m, frame, now_turned, s.particles.thickness.max);
    let g = s.simulation.gravity;
    let g_len = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
    let fall = ((frame.center.z + m.wheel_radius - m.belt_height).max(0.0) * 2.0 / g_len).sqrt();
    let wait = 2.0 * fall + 0.1;
    let ended = loop {
        let w = sim.world();
        let t = w.time;
        if count.done(t, wait) {
            break None;
        }
        if t >= max_time {
            break Some(count.phase());
        }
        if count.fill_end.is_none() {
            rig.factory.update(w).map_err(|e| anyhow::anyhow!("{e}"))?;
            if rig.factory.finished() {
                count.fill_end = Some(t);
                phase_times.insert("filling the hopper".to_string(), t);
            }
        }
        if let Err(e) = sim.advance(METER_CHUNK) {
            return Err(anyhow::anyhow!(
                "{e}{}",
                fastest_seed(sim.world(), m, &frame, wheel)
            ));
        }
        let w = sim.world();
        let t = w.time;
        if w.steps.is_multiple_of(200) {
            progress.update(w, count.phase());
        }
        if vtk_dt > 0.0 && t >= next_vtk {
            if let Err(e) = snapshots.write(w, out) {
                log::warn!("VTK snapshot at t = {t:.3} s not written: {e}");
            }
            next_vtk += vtk_dt;
        }
        let th = turned(w, wheel, t);
        count.crush(w, th);
        if count.start_counting(t, th) {
            let t0 = count.fill_end.expect("counting starts after the fill");
            phase_times.insert("settling the hopper".to_string(), t - t0);
        }
        count.count_cells(w, th, t);
        count.land(w, t);
    };
    progress.finish();
    let run = Ended {
        cfg,
        seed,
        adapter_note,
        backend: sim.backend(),
        wall_time_s: start.elapsed().as_secs_f64(),
    };
    let w = sim.world();
    if vtk_dt > 0.0
        && snapshots.last_time() != Some(w.time)
        && let Err(e) = snapshots.write(w, out)
    {
        log::warn!("VTK snapshot at t = {:.3} s not written: {e}", w.time);
    }
    if let Some(phase) = ended {
        let u = run.unfinished(w, &rig, &count, phase, phase_times);
        let text = serde_json::to_string_pretty(&u)?;
        crate::util::write_atomically(&out.join("result.json"), text.as_bytes())?;
        return Err(anyhow::Error::new(RunInvalid(Box::new(u))));
    }
    if let Some(t0) = count.count_from.and(count.fill_end) {
        phase_times.insert("counting".to_string(), w.time - t0 - m.settle_time);
    }
    let result = run.finished(w, &rig, count, wait, phase_times, out);
    let text = serde_json::to_string_pretty(&result)?;
    crate::util::write_atomically(&out.join("result.json"), text.as_bytes())?;
    Ok(result)
}

/// Where in the meter a run blew up: the fastest seed's place about the wheel.
fn fastest_seed(w: &World, m: &Meter, frame: &WheelFrame, wheel: usize) -> String {
    let th = turned(w, wheel, w.time);
    w.bodies
        .iter()
        .max_by(|a, b| a.vel.length().total_cmp(&b.vel.length()))
        .map(|b| {
            let (psi, rho, x) = frame.polar(b.pos.as_dvec3());
            format!(
                "; the fastest seed was at {:.1} deg from the top, {:.2} mm from the axis (rim {:.2} mm), {:.2} mm along it, with the wheel turned {:.1} deg",
                psi.to_degrees(),
                rho * 1000.0,
                m.wheel_radius * 1000.0,
                x * 1000.0,
                th.to_degrees().rem_euclid(360.0)
            )
        })
        .unwrap_or_default()
}

/// What every meter outcome records of the run itself.
struct Ended<'a> {
    cfg: &'a Config,
    seed: u64,
    adapter_note: &'a str,
    backend: &'static str,
    wall_time_s: f64,
}

impl Ended<'_> {
    /// The record of a run that `simulation.max_time` ended in `phase`.
    fn unfinished(
        &self,
        w: &World,
        rig: &MeterRig,
        count: &Count,
        phase: &str,
        phase_times: BTreeMap<String, f64>,
    ) -> UnfinishedRun {
        let max_time = self.cfg.scene().simulation.max_time;
        let why = format!(
            "{} of {} cells counted by the end",
            count.cells.len(),
            meter_of(self.cfg).map_or(0, |m| m.cells_counted)
        );
        UnfinishedRun {
            valid: false,
            reason: format!("{why} ({phase}, ended by simulation.max_time = {max_time} s)"),
            phase: phase.into(),
            ended_by: format!("simulation.max_time = {max_time} s"),
            phase_times_s: phase_times,
            bulk_density_kg_m3: None,
            seeds_placed: rig.factory.inserted,
            seeds_not_placed: rig.factory.total - rig.factory.inserted,
            mean_kinetic_energy_per_seed_j: mean_ke(w),
            steps: w.steps,
            simulated_time_s: w.time,
            wall_time_s: self.wall_time_s,
            backend: self.backend.into(),
            adapter: self.adapter_note.into(),
            config_hash: self.cfg.hash_hex(),
            config: self.cfg.source.clone(),
            seed: self.seed,
            warnings: Vec::new(),
        }
    }

    /// The result of a run that counted every cell: indices, spacings, what was left in
    /// the meter, the warnings, and the side view written to `out`.
    fn finished(
        &self,
        w: &World,
        rig: &MeterRig,
        count: Count,
        wait: f64,
        phase_times: BTreeMap<String, f64>,
        out: &Path,
    ) -> MeterResult {
        let cfg = self.cfg;
        let m = meter_of(cfg).expect("checked when the run began");
        let mut warnings = Vec::new();
        let not_landed = count.tracked.iter().filter(|b| !count.crossed[**b]).count() as u32;
        if not_landed > 0 {
            warnings.push(format!(
                "{not_landed} seeds of counted cells had not reached the belt {wait:.2} s after the last count (stuck in a cell, or carried round again); they have no spacing"
            ));
        }
        if !count.parked.is_empty() {
            warnings.push(format!(
                "{} seeds were crushed (contact forces above meter.crush_force = {} N: wedged between wheel and housing) and taken out, at {} deg from the top",
                count.parked.len(),
                m.crush_force,
                count
                    .crushed_at
                    .iter()
                    .map(|a| format!("{a:.0}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
        }
        if rig.factory.not_placed > 0 {
            warnings.push(format!(
                "the factory could not place {} of {} seeds (the hopper's fill region was full)",
                rig.factory.not_placed, rig.factory.total
            ));
        }
        let tau = std::f64::consts::TAU;
        let rpm = match w.meshes[rig.wheel].motion {
            crate::state::MeshMotion::Rotate { omega, .. } => f64::from(omega) * 60.0 / tau,
            _ => 0.0,
        };
        let xref = m.forward_speed * 60.0 / (rpm * f64::from(m.cells));
        let seeds: Vec<u32> = count.cells.iter().map(|c| c.seeds).collect();
        let (qualified, multiple, missing) = cell_indices(&seeds);
        let mut landings = count.landings;
        landings.sort_by(f64::total_cmp);
        let spacings: Vec<f64> = landings.windows(2).map(|p| p[1] - p[0]).collect();
        let (cv, sp_multiple, sp_miss) = spacing_figures(&spacings, xref);
        let in_meter = w
            .bodies
            .iter()
            .enumerate()
            .filter(|(k, b)| f64::from(b.pos.z) >= m.belt_height && !count.parked.contains(k))
            .count() as u32;
        let picture = out.join("meter_side.png");
        if let Err(e) = side_view(w, rig, cfg, &picture) {
            warnings.push(format!("{}: not written: {e}", picture.display()));
        }
        let wall = self.wall_time_s;
        MeterResult {
            valid: true,
            test: "seed_meter".into(),
            cells_counted: count.cells.len() as u32,
            qualified_index_percent: qualified,
            multiple_index_percent: multiple,
            missing_index_percent: missing,
            missing_before_strike_off_percent: 100.0
                * count
                    .cells
                    .iter()
                    .filter(|c| c.seeds_before_strike_off == 0)
                    .count() as f64
                / count.cells.len().max(1) as f64,
            spacing_cv_percent: cv,
            spacing_multiple_percent: sp_multiple,
            spacing_miss_percent: sp_miss,
            theoretical_spacing_m: xref,
            spacings_m: spacings,
            method: METER_METHOD.into(),
            wheel_rpm: rpm,
            forward_speed_m_s: m.forward_speed,
            cells: count.cells,
            seeds_on_belt: landings.len() as u32,
            seeds_not_landed: not_landed,
            seeds_released_uncounted: count.uncounted,
            seeds_in_meter: in_meter,
            seeds_crushed: count.parked.len() as u32,
            crushed_at_deg: count.crushed_at,
            crushed_above_rim_mm: count.crushed_place.iter().map(|p| p.0 * 1e3).collect(),
            crushed_from_cell_mm: count.crushed_place.iter().map(|p| p.1 * 1e3).collect(),
            seeds_placed: rig.factory.inserted,
            seeds_not_placed: rig.factory.not_placed,
            phase_times_s: phase_times,
            particles: w.bodies.len(),
            spheres: w.sphere_count(),
            time_step_s: f64::from(w.dt),
            steps: w.steps,
            simulated_time_s: w.time,
            wall_time_s: wall,
            sphere_steps_per_s: w.sphere_count() as f64 * w.steps as f64 / wall,
            backend: self.backend.into(),
            adapter: self.adapter_note.into(),
            config_hash: cfg.hash_hex(),
            config: cfg.source.clone(),
            seed: self.seed,
            template_match: format!("{} (scale {:.4})", rig.shape_match.name(), rig.size_scale),
            template: rig.template.clone(),
            warnings,
        }
    }
}

/// Run the meter of `cfg` on the CPU reference.
pub fn run_meter(
    cfg: &Config,
    seed: u64,
    out: &Path,
    adapter_note: &str,
) -> anyhow::Result<MeterResult> {
    run_meter_threads(cfg, seed, out, adapter_note, Threads::default())
}

/// [`run_meter`] with the world stepped on `threads` (the same result for every count;
/// only the wall time differs).
pub fn run_meter_threads(
    cfg: &Config,
    seed: u64,
    out: &Path,
    adapter_note: &str,
    threads: Threads,
) -> anyhow::Result<MeterResult> {
    let mut rig = crate::scene::meter::build(cfg, seed).map_err(|e| anyhow::anyhow!(e))?;
    let mut sim = crate::engine::CpuSim::on_threads(rig.take_world(), threads);
    run_meter_on(cfg, seed, out, adapter_note, &mut sim, rig)
}

/// Seed-meter runs `(config, factory seed, output folder)` as one GPU batch, each
/// [`crate::engine::Metered`] (cut at `stop_at` s simulated when given; `done(i, result)`
/// called as run i ends), with the batch's cost profile.
pub fn run_meter_batch_metered(
    ctx: &crate::gpu::GpuContext,
    pipes: &crate::gpu::dem::DemPipelines,
    runs: &[(Config, u64, std::path::PathBuf)],
    stop_at: Option<f64>,
    time_stages: bool,
    done: &(dyn Fn(usize, &anyhow::Result<MeterResult>) + Sync),
) -> anyhow::Result<super::SceneBatch<MeterResult>> {
    let adapter = ctx.describe();
    let mut jobs = Vec::new();
    for (i, (cfg, seed, out)) in runs.iter().enumerate() {
        let mut rig =
            crate::scene::meter::build(cfg, *seed).map_err(|e| anyhow::anyhow!("run {i}: {e}"))?;
        let seeds = rig.factory.total as usize;
        let adapter = adapter.clone();
        jobs.push(super::SceneJob {
            seeds,
            spheres: seeds * rig.factory.spheres_per_seed as usize,
            max_radius: rig.max_sphere_radius,
            max_time: cfg.scene().simulation.max_time,
            world: rig.take_world(),
            body: Box::new(move |sim: &mut dyn Sim| {
                let mut sim = sim;
                let r = run_meter_on(cfg, *seed, out, &adapter, &mut sim, rig);
                done(i, &r);
                r
            }),
        });
    }
    super::run_scene_batch(ctx, pipes, jobs, stop_at, time_stages)
}

/// The meter seen along the wheel's axis (a PNG at `path`): the walls' outlines (every
/// triangle seen edge-on: rim, pockets, guard, throat, hopper), the seeds' spheres, those
/// in a cell in green, the others in brown.
fn side_view(
    w: &crate::state::World,
    rig: &MeterRig,
    cfg: &Config,
    path: &Path,
) -> anyhow::Result<()> {
    use std::fmt::Write as _;
    let m = meter_of(cfg).map_err(|e| anyhow::anyhow!(e))?;
    let f: &WheelFrame = &rig.frame;
    // View coordinates: (side, up) relative to the wheel's centre, m.
    let view = |p: glam::DVec3| {
        let d = p - f.center;
        (d.dot(f.side), d.dot(f.up))
    };
    let mut segs = Vec::new();
    let (mut lo, mut hi) = (
        (f64::INFINITY, f64::INFINITY),
        (f64::NEG_INFINITY, f64::NEG_INFINITY),
    );
    for mesh in &w.meshes {
        let v = mesh.posed_vertices(w.time);
        for t in &mesh.mesh.triangles {
            let p = t.map(|i| v[i as usize].as_dvec3());
            let n = (p[1] - p[0]).cross(p[2] - p[0]).normalize_or_zero();
            if n.dot(f.axis).abs() > 0.5 {
                continue; // facing the viewer: side plates, pockets' side walls
            }
            for (a, b) in [(0, 1), (1, 2), (2, 0)] {
                let (pa, pb) = (view(p[a]), view(p[b]));
                for q in [pa, pb] {
                    lo = (lo.0.min(q.0), lo.1.min(q.1));
                    hi = (hi.0.max(q.0), hi.1.max(q.1));
                }
                if (pa.0 - pb.0).hypot(pa.1 - pb.1) > 1e-6 {
                    segs.push((pa, pb));
                }
            }
        }
    }
    anyhow::ensure!(!segs.is_empty(), "no walls to draw");
    let belt = m.belt_height - f.center.z;
    lo.1 = lo.1.min(belt - 0.005);
    let px = 800.0 / (hi.0 - lo.0 + 0.01);
    let (width, height) = (800.0, ((hi.1 - lo.1 + 0.01) * px).ceil() + 40.0);
    let x = |s: f64| (s - lo.0 + 0.005) * px;
    let y = |u: f64| 40.0 + (hi.1 + 0.005 - u) * px;
    let mut svg = String::new();
    let _ = write!(
        svg,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}"><rect width="100%" height="100%" fill="white"/>"#
    );
    let th = turned(w, rig.wheel, w.time);
    let reach = m.guard_clearance + cfg.scene().particles.thickness.max;
    let spheres = w.spheres();
    // Spheres farther along the axis first, so the nearer ones are on top.
    let mut order: Vec<usize> = (0..spheres.len()).collect();
    order.sort_by(|a, b| {
        let da = spheres[*a].0.as_dvec3().dot(f.axis);
        let db = spheres[*b].0.as_dvec3().dot(f.axis);
        db.total_cmp(&da)
    });
    for i in order {
        let (c, r, b) = spheres[i];
        let held = cell_holding(m, f, w.bodies[b as usize].pos.as_dvec3(), th, reach).is_some();
        let (sx, sy) = view(c.as_dvec3());
        let _ = write!(
            svg,
            r##"<circle cx="{:.1}" cy="{:.1}" r="{:.1}" fill="{}" stroke="#333" stroke-width="0.5"/>"##,
            x(sx),
            y(sy),
            f64::from(r) * px,
            if held { "#3a9a3a" } else { "#c8a165" }
        );
    }
    for (a, b) in segs {
        let _ = write!(
            svg,
            r##"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="#223" stroke-width="1.2"/>"##,
            x(a.0),
            y(a.1),
            x(b.0),
            y(b.1)
        );
    }
    let _ = write!(
        svg,
        r##"<line x1="0" y1="{0:.1}" x2="{width}" y2="{0:.1}" stroke="#777" stroke-dasharray="6,4"/><text x="8" y="{1:.1}" font-size="12" fill="#555">belt</text>"##,
        y(belt),
        y(belt) - 4.0
    );
    let _ = write!(
        svg,
        r##"<text x="10" y="24" font-size="16">{} at t = {:.2} s: seeds in cells green, others brown</text></svg>"##,
        cfg.scene().name,
        w.time
    );
    crate::doe::charts::svg_to_png(&svg, path).map_err(|e| anyhow::anyhow!("{e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ISO 7256-1 zones on a worked set: Xref = 0.1 m; 0.04 is a multiple, 0.2 a miss, the
    /// other three are qualified (mean 0.1, sd 0.01: CV 10 %).
    #[test]
    fn spacing_figures_follow_the_iso_zones() {
        let (cv, mult, miss) = spacing_figures(&[0.09, 0.04, 0.10, 0.2, 0.11], 0.1);
        assert!((cv.unwrap() - 10.0).abs() < 1e-9, "{cv:?}");
        assert!((mult - 20.0).abs() < 1e-12 && (miss - 20.0).abs() < 1e-12);
        // The zone edges: 0.05 is a multiple, 0.15 qualified.
        let (_, mult, miss) = spacing_figures(&[0.05, 0.15], 0.1);
        assert_eq!((mult, miss), (50.0, 0.0));
        assert_eq!(spacing_figures(&[], 0.1), (None, 0.0, 0.0));
    }

    #[test]
    fn cell_indices_add_up() {
        let (q, mu, mi) = cell_indices(&[1, 1, 2, 0, 1, 3, 1, 1]);
        assert_eq!((q, mu, mi), (62.5, 25.0, 12.5));
    }
}
