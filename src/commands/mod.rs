//! Command bodies behind the CLI. `main.rs` only parses arguments and calls these.
//!
//! Exit codes: 0 success; 1 a check failed or a run failed; 2 bad input (config, CSV,
//! arguments) with nothing run; 3 the command is not implemented yet.

use crate::backend::BackendChoice;
use crate::config::{Config, ConfigError};
use crate::gpu::{GpuContext, GpuError, context};
use serde::Serialize;
use std::path::Path;

pub mod diagnose;
pub mod doe;
pub mod measure_pile;
pub mod templates;

/// Why a command did not succeed.
#[derive(Debug, thiserror::Error)]
pub enum CmdError {
    /// The config was refused (exit 2).
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// Other bad input (exit 2).
    #[error("{0}")]
    BadInput(String),
    /// No usable GPU for `--backend gpu` (exit 1).
    #[error(transparent)]
    Gpu(#[from] GpuError),
    /// A check ran and failed (exit 1).
    #[error("{0}")]
    CheckFailed(String),
    /// Not built yet (exit 3): says what is missing.
    #[error("`gpudem {command}` is not implemented yet: {detail}")]
    NotImplemented {
        /// The command.
        command: String,
        /// What is missing.
        detail: String,
    },
    /// Anything else that went wrong while running (exit 1).
    #[error(transparent)]
    Other(#[from] anyhow::Error),
}

impl CmdError {
    /// The process exit code for this error.
    pub fn exit_code(&self) -> u8 {
        match self {
            CmdError::Config(_) | CmdError::BadInput(_) => 2,
            CmdError::NotImplemented { .. } => 3,
            CmdError::Gpu(_) | CmdError::CheckFailed(_) | CmdError::Other(_) => 1,
        }
    }
}

/// Result of a command.
pub type CmdResult = Result<(), CmdError>;

pub(crate) fn print_json<T: Serialize>(v: &T) -> CmdResult {
    println!(
        "{}",
        serde_json::to_string_pretty(v).map_err(|e| CmdError::Other(e.into()))?
    );
    Ok(())
}

/// `gpudem adapters [--json]`.
pub fn adapters(json: bool) -> CmdResult {
    let list = context::list_adapters();
    if json {
        #[derive(Serialize)]
        struct Out {
            adapters: Vec<context::AdapterReport>,
        }
        return print_json(&Out { adapters: list });
    }
    if list.is_empty() {
        println!("no adapters found: {}", GpuError::NoAdapter);
        return Ok(());
    }
    for a in &list {
        let l = &a.limits;
        println!(
            "{}{} [{} / {}]\n    driver: {}\n    storage binding {} MiB, buffer {} MiB, {} storage buffers/stage, \
             {} invocations/workgroup (x <= {}), {} workgroups/dim, {} KiB shared",
            if a.preferred { "* " } else { "  " },
            a.name,
            a.backend,
            a.device_type,
            a.driver,
            l.max_storage_buffer_binding_size >> 20,
            l.max_buffer_size >> 20,
            l.max_storage_buffers_per_shader_stage,
            l.max_compute_invocations_per_workgroup,
            l.max_compute_workgroup_size_x,
            l.max_compute_workgroups_per_dimension,
            l.max_compute_workgroup_storage_size >> 10,
        );
    }
    println!("(* = chosen by default; pick another with --adapter <substring> or GPUDEM_ADAPTER)");
    Ok(())
}

/// Options shared by the simulating commands.
#[derive(Debug, Clone, Default)]
pub struct SimOptions {
    /// `--backend`.
    pub backend: BackendChoice,
    /// `--adapter`.
    pub adapter: Option<String>,
}

/// `gpudem run <config>`: the lifting-cylinder repose test, on the WGSL pipeline (a
/// batch of one world) or the CPU reference.
pub fn run(
    config: &Path,
    sim: &SimOptions,
    seed: Option<u64>,
    out: Option<&Path>,
    json: bool,
) -> CmdResult {
    let cfg = Config::load(config)?;
    let seed = seed.unwrap_or(cfg.scene().simulation.seed);
    let out = out
        .map(Path::to_path_buf)
        .unwrap_or_else(|| crate::run::default_out(&cfg));
    // A run whose results cannot be written is refused before it simulates.
    crate::util::ensure_writable_dir(&out, "--out").map_err(CmdError::BadInput)?;
    let backend = crate::backend::select(sim.backend, sim.adapter.as_deref())?;
    let r = match &backend {
        crate::backend::Backend::Gpu(ctx) => {
            let pipes =
                crate::gpu::dem::DemPipelines::new(ctx).map_err(|e| CmdError::Other(e.into()))?;
            let runs = [(cfg.clone(), seed, out.clone())];
            crate::run::run_repose_batch(ctx, &pipes, &runs, &|_, _| {})?
                .pop()
                .expect("one run")
        }
        crate::backend::Backend::Cpu { .. } => {
            crate::run::run_repose(&cfg, seed, &out, "cpu-reference")
        }
    };
    // A run that did not finish its phases has no angle: exit 1 with its record.
    let r = match r {
        Ok(r) => r,
        Err(e) => {
            if let Some(u) = e.downcast_ref::<crate::run::RunInvalid>() {
                if json {
                    print_json(&u.0)?;
                }
                return Err(CmdError::CheckFailed(format!(
                    "{u}; see {}",
                    out.join("result.json").display()
                )));
            }
            return Err(CmdError::Other(e));
        }
    };
    if json {
        return print_json(&r);
    }
    let measured = match (
        r.repose_angle_deg,
        r.repose_angle_std_deg,
        r.angle_from_positions_deg,
    ) {
        (Some(a), Some(sd), Some(p)) => format!(
            "repose angle {a:.2} +/- {sd:.2} deg over {} views (from positions {p:.2} deg); bulk density {:.0} kg/m^3 (fill height {:.1} mm{})",
            r.views.len(),
            r.bulk_density_kg_m3,
            r.fill_height_m * 1000.0,
            r.bulk_density_struck_kg_m3
                .map(|b| format!("; struck off at the rim {b:.0} kg/m^3"))
                .unwrap_or_default()
        ),
        _ => format!(
            "bulk density {:.0} kg/m^3 (struck off at the rim, fill height {:.1} mm)",
            r.bulk_density_kg_m3,
            r.fill_height_m * 1000.0
        ),
    };
    println!(
        "{}: {measured}; {} seeds placed, {} not placed, {} spilled, {} above the rim; {} steps of {:.3e} s = {:.3} s simulated ({}), wall {:.1} s, {:.3e} sphere-steps/s",
        cfg.scene().name,
        r.seeds_placed,
        r.seeds_not_placed,
        r.seeds_spilled,
        r.seeds_above_rim,
        r.steps,
        r.time_step_s,
        r.simulated_time_s,
        r.stop_reason,
        r.wall_time_s,
        r.sphere_steps_per_s
    );
    for w in &r.warnings {
        println!("warning: {w}");
    }
    println!("results in {}", out.display());
    Ok(())
}

/// Calibrate and diagnose fit the lifting-cylinder test's angle: a config of another test
/// is refused before anything runs.
pub(crate) fn refuse_non_repose(cfg: &Config, command: &str) -> Result<(), CmdError> {
    let t = cfg.scene().rig.test;
    if t == crate::config::RigTest::LiftingCylinder {
        return Ok(());
    }
    Err(CmdError::BadInput(format!(
        "{}: rig.test = {:?}: `gpudem {command}` runs the lifting-cylinder repose test (rig.test = \"lifting_cylinder\"); run a {} config with `gpudem run`",
        cfg.source,
        t.name(),
        t.name()
    )))
}

/// The step pipelines of a GPU backend (None on the CPU reference).
pub(crate) fn pipelines_for(
    backend: &crate::backend::Backend,
) -> Result<Option<crate::gpu::dem::DemPipelines>, CmdError> {
    Ok(match backend {
        crate::backend::Backend::Gpu(ctx) => {
            Some(crate::gpu::dem::DemPipelines::new(ctx).map_err(|e| CmdError::Other(e.into()))?)
        }
        crate::backend::Backend::Cpu { .. } => None,
    })
}

/// The engine batched workflows (calibrate, diagnose) run their stages on: GPU worlds, or
/// None for the CPU reference's threads.
pub(crate) fn gpu_engine<'a>(
    backend: &'a crate::backend::Backend,
    pipes: &'a Option<crate::gpu::dem::DemPipelines>,
) -> Option<crate::calibrate::GpuEngine<'a>> {
    match (backend, pipes) {
        (crate::backend::Backend::Gpu(ctx), Some(p)) => Some(crate::calibrate::GpuEngine {
            ctx: ctx.as_ref(),
            pipes: p,
        }),
        _ => None,
    }
}

/// Calibration profiles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Profile {
    /// The quick rig (src/scene/quick.rs: 100 seeds, 16.3 x 48.5 mm): the main job, two
    /// responses, in about 38 min on 2 cores.
    Quick,
    /// The config's scene as written (the paper's 1400 seeds).
    Paper,
}

/// `gpudem calibrate [config]`: the chain, each stage batched as GPU worlds (or on the
/// CPU reference's threads), resumable in `out`.
pub fn calibrate(
    config: Option<&Path>,
    sim: &SimOptions,
    profile: Profile,
    out: Option<&Path>,
    threads: Option<usize>,
) -> CmdResult {
    let cfg = Config::load_or_default(config)?;
    refuse_non_repose(&cfg, "calibrate")?;
    if cfg.scene().calibration.factors.len() < 2 {
        return Err(CmdError::BadInput(format!(
            "calibration.factors has {} factors: the chain needs at least 2",
            cfg.scene().calibration.factors.len()
        )));
    }
    if cfg.scene().calibration.factors.len() + cfg.scene().calibration.dummies.len() > 11 {
        return Err(CmdError::BadInput("calibration: factors + dummies must fit the 12-run Plackett-Burman design (at most 11)".into()));
    }
    let run_cfg = match profile {
        Profile::Quick => crate::calibrate::quick_scene(&cfg)?,
        Profile::Paper => cfg.clone(),
    };
    let out = out
        .map(Path::to_path_buf)
        .unwrap_or_else(|| std::path::PathBuf::from("out/calibration"));
    crate::util::ensure_writable_dir(&out, "--out").map_err(CmdError::BadInput)?;
    let hash_file = out.join("config_hash");
    let backend = crate::backend::select(sim.backend, sim.adapter.as_deref())?;
    let pipes = pipelines_for(&backend)?;
    let gpu = gpu_engine(&backend, &pipes);
    // The backend is part of the identity: GPU and CPU runs are the same physics but not
    // the same bits, and one calibration must not mix them.
    let hash = format!("{} {:?} {}", run_cfg.hash_hex(), profile, backend.name());
    let held = if hash_file.exists() {
        Some(
            crate::util::read_text_bounded(&hash_file, 4096, "calibration identity")
                .map_err(|e| CmdError::BadInput(format!("--out: {e}")))?,
        )
    } else {
        None
    };
    match held {
        Some(h) if h.trim() != hash => {
            return Err(CmdError::BadInput(format!(
                "{} holds a calibration of another config, profile or backend ({}); use another --out folder",
                out.display(),
                h.trim()
            )));
        }
        Some(_) => eprintln!("gpudem: resuming the calibration in {}", out.display()),
        None => {
            crate::util::write_atomically(&hash_file, hash.as_bytes()).map_err(CmdError::Other)?
        }
    }
    let threads = threads.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    // Plan, with an estimate from a short throughput probe (300 steps of the filling rig).
    let s = run_cfg.scene();
    let spheres = (s.rig.factory.count * s.effects.shape.spheres_per_seed) as f64;
    let (per_run, per_sphere_step) =
        crate::run::estimate_run_seconds(&run_cfg).map_err(CmdError::Other)?;
    let (fewest, most) = crate::calibrate::planned_runs(&run_cfg);
    let cal = &s.calibration;
    let bulk = match (
        &cal.bulk_density_rig,
        cal.responses
            .contains(&crate::config::ResponseKind::BulkDensity),
    ) {
        (Some(rig), true) => {
            let b = run_cfg.modified(|s| s.rig = rig.clone())?;
            let (t, _) = crate::run::estimate_run_seconds(&b).map_err(CmdError::Other)?;
            Some((t, rig.factory.count))
        }
        _ => None,
    };
    let per_point = 1 + usize::from(bulk.is_some());
    let point_s = per_run + bulk.map_or(0.0, |b| b.0);
    let engine = match &gpu {
        Some(g) => format!(
            "each stage as one GPU batch of worlds on {} (the estimate below is from a CPU-reference probe: on lavapipe the GPU chain measured ~4x slower than the CPU one on the 30-seed fixture; a hardware GPU was not measured)",
            g.ctx.describe()
        ),
        None => format!("the CPU reference with {threads} threads"),
    };
    eprintln!(
        "gpudem: the chain runs on {engine}\n\
         responses: {}\n\
         plan ({profile:?} profile): screening 13 design points, steepest ascent 5, central composite {}-{} (two or three factors kept) per replicate, up to {} replicates while a surface is not supported, verification 4 = {}-{} design points of {} seeds ({} spheres){} = {fewest}-{most} runs;\n\
         estimate (CPU reference probe): ~{:.0} s per design point, ~{:.0} min in all on {threads} threads ({:.2e} s per sphere-step)",
        cal.responses
            .iter()
            .map(|r| r.name())
            .collect::<Vec<_>>()
            .join(", "),
        crate::calibrate::ccd_runs(2),
        crate::calibrate::ccd_runs(cal.factors.len().min(3)),
        cal.max_ccd_replicates,
        fewest / per_point,
        most / per_point,
        s.rig.factory.count,
        spheres,
        match bulk {
            Some((_, n)) => format!(", each with a bulk-density run of {n} seeds"),
            None => String::new(),
        },
        point_s,
        point_s * (most / per_point) as f64 / threads as f64 / 60.0,
        per_sphere_step
    );
    let rep = crate::calibrate::calibrate(
        &run_cfg,
        &crate::calibrate::CalibrateOptions {
            out: out.clone(),
            threads,
            gpu,
        },
    )?;
    println!(
        "calibrated: {}",
        rep.final_parameters
            .iter()
            .map(|(k, v)| format!("{k} = {v:.4}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    for c in &rep.verification.responses {
        println!(
            "verification: {} {:.2} +/- {:.2} {} ({:.2} % from the measured {}; predicted {:.2})",
            c.response, c.mean, c.std, c.unit, c.relative_error_percent, c.measured, c.predicted
        );
    }
    let cal = &cfg.scene().calibration;
    if !cal
        .responses
        .contains(&crate::config::ResponseKind::ReposeAngle)
    {
        println!(
            "angle (not calibrated): {:.2} +/- {:.2} deg (measured {})",
            rep.verification.mean_angle_deg, rep.verification.std_angle_deg, rep.target_angle_deg
        );
    }
    if !cal
        .responses
        .contains(&crate::config::ResponseKind::BulkDensity)
    {
        println!(
            "bulk density (not calibrated; {}): {:.0} kg/m^3 (measured {})",
            rep.bulk_density_method,
            rep.verification.bulk_density_kg_m3,
            cfg.scene().measured.bulk_density
        );
    }
    for w in &rep.warnings {
        println!("warning: {w}");
    }
    println!(
        "evidence: {} of {} checks passed\nreport: {}",
        rep.evidence.len() - rep.warnings.len(),
        rep.evidence.len(),
        out.join("report.md").display()
    );
    Ok(())
}

/// `gpudem parity --stage free-fall`: the stages that exist so far.
pub fn parity_free_fall(
    count: usize,
    steps: u32,
    seed: u64,
    adapter: Option<&str>,
    json: bool,
) -> CmdResult {
    if count == 0 {
        return Err(CmdError::BadInput("--count = 0: must be >= 1".into()));
    }
    let ctx = crate::gpu::GpuContext::new(adapter)?;
    let report = crate::parity::free_fall(&ctx, count, steps, 1.0e-4, seed);
    if json {
        print_json(&report)?;
    } else {
        println!(
            "parity of stage {} on {}: {} spheres, {} steps",
            report.stage, report.adapter, report.count, report.steps
        );
        println!(
            "{:<16} {:>12} {:>12} {:>12}  pass",
            "quantity", "max_abs", "max_rel", "tolerance"
        );
        for c in &report.checks {
            println!(
                "{:<16} {:>12.3e} {:>12.3e} {:>12.3e}  {}",
                c.quantity, c.max_abs, c.max_rel, c.tolerance, c.pass
            );
        }
    }
    if report.pass {
        Ok(())
    } else {
        Err(CmdError::CheckFailed("parity failed".into()))
    }
}

/// `gpudem validate [--json]`: the analytic cases of the CPU reference.
pub fn validate(json: bool) -> CmdResult {
    let start = std::time::Instant::now();
    let (cases, pour) = crate::validate::run_all(500, 0.4);
    let pass = cases.iter().all(|c| c.pass);
    if json {
        print_json(&serde_json::json!({
            "cases": cases,
            "pass": pass,
            "pour": pour,
            "wall_time_s": start.elapsed().as_secs_f64(),
        }))?;
    } else {
        for c in &cases {
            println!(
                "{} {}
      measured {:.6e}  expected {:.6e}  tolerance {:.3e}  ({})",
                if c.pass { "PASS" } else { "FAIL" },
                c.name,
                c.measured,
                c.expected,
                c.tolerance,
                c.detail
            );
        }
        println!(
            "{} of {} cases pass in {:.1} s; CPU reference on the 500-clump pour: {:.3e} sphere-steps/s ({} spheres, {} steps)",
            cases.iter().filter(|c| c.pass).count(),
            cases.len(),
            start.elapsed().as_secs_f64(),
            pour.sphere_steps_per_s,
            pour.spheres,
            pour.steps
        );
    }
    if pass {
        Ok(())
    } else {
        Err(CmdError::CheckFailed("validation failed".into()))
    }
}

/// Parse a height window "low:high".
pub fn parse_window(s: &str) -> Result<(f64, f64), CmdError> {
    let bad = || {
        CmdError::BadInput(format!(
            "--window {s:?}: expected low:high with 0 <= low < high <= 1, e.g. 0.2:0.8"
        ))
    };
    let (a, b) = s.split_once(':').ok_or_else(bad)?;
    let (a, b): (f64, f64) = (
        a.trim().parse().map_err(|_| bad())?,
        b.trim().parse().map_err(|_| bad())?,
    );
    if !(0.0..1.0).contains(&a) || b <= a || b > 1.0 {
        return Err(bad());
    }
    Ok((a, b))
}

/// Read a picture (PNG or JPEG) within the size limits: the file's bytes, then its
/// pixel count from the header, before anything is decoded.
pub fn read_picture(path: &Path) -> Result<::image::DynamicImage, CmdError> {
    let bytes = crate::util::read_bounded(path, crate::util::limits::IMAGE_BYTES, "picture")
        .map_err(|e| CmdError::BadInput(e.to_string()))?;
    decode_picture(&bytes, &path.display().to_string())
}

/// Decode a picture's bytes (PNG or JPEG, told apart by their content), refusing one of
/// more than [`crate::measure::repose::MAX_PIXELS`] pixels from its header before it is
/// decoded. `name` names it in messages.
pub fn decode_picture(bytes: &[u8], name: &str) -> Result<::image::DynamicImage, CmdError> {
    use crate::measure::repose::MAX_PIXELS;
    let cannot = |e: &dyn std::fmt::Display| {
        CmdError::BadInput(format!("cannot read the picture {name} (PNG or JPEG): {e}"))
    };
    let reader = || {
        ::image::ImageReader::new(std::io::Cursor::new(bytes))
            .with_guessed_format()
            .map_err(|e| cannot(&e))
    };
    let (w, h) = reader()?.into_dimensions().map_err(|e| cannot(&e))?;
    if u64::from(w) * u64::from(h) > MAX_PIXELS {
        return Err(CmdError::BadInput(format!(
            "{name}: {w} x {h} pixels; a picture may have at most {MAX_PIXELS} pixels (downscale it)"
        )));
    }
    reader()?.decode().map_err(|e| cannot(&e))
}

/// `gpudem measure <image>`: the repose angle of a pile in a picture.
pub fn measure(
    image: &Path,
    light_pile: bool,
    window: &str,
    overlay: Option<&Path>,
    json: bool,
) -> CmdResult {
    use crate::measure::repose::{MeasureError, MeasureOptions};
    let (lo, hi) = parse_window(window)?;
    let overlay_format = match overlay {
        Some(p) => {
            let format = match p
                .extension()
                .and_then(|e| e.to_str())
                .map(str::to_ascii_lowercase)
                .as_deref()
            {
                Some("png") => ::image::ImageFormat::Png,
                Some("jpg" | "jpeg") => ::image::ImageFormat::Jpeg,
                _ => {
                    return Err(CmdError::BadInput(format!(
                        "--overlay {}: the name must end in .png, .jpg or .jpeg (the format written)",
                        p.display()
                    )));
                }
            };
            crate::util::ensure_writable_file(p, "--overlay").map_err(CmdError::BadInput)?;
            Some(format)
        }
        None => None,
    };
    let img = read_picture(image)?;
    let opt = MeasureOptions {
        window_low: lo,
        window_high: hi,
        dark_pile: !light_pile,
        ..MeasureOptions::default()
    };
    let (m, ov) =
        crate::measure::repose::measure(&img, &opt, overlay.is_some()).map_err(|e| match e {
            MeasureError::Options(m) => CmdError::BadInput(m),
            // A picture with no measurable pile is input that cannot be used (exit 2).
            other => CmdError::BadInput(format!("{}: {other}", image.display())),
        })?;
    if let (Some(p), Some(ov), Some(format)) = (overlay, ov, overlay_format) {
        let rgba = ::image::DynamicImage::ImageRgb8(ov).to_rgba8();
        crate::doe::charts::write_image_atomically(&rgba, p, format)
            .map_err(|e| CmdError::Other(anyhow::anyhow!("{e}")))?;
    }
    if json {
        return print_json(&m);
    }
    println!(
        "{}: repose angle {:.2} deg (left {:.2}, right {:.2}); Otsu level {:.3}; fit window {:.0}-{:.0} % of the pile height; {} + {} edge points; {} plate rows removed, {} stray components ignored",
        image.display(),
        m.angle_deg,
        m.left_deg,
        m.right_deg,
        m.threshold,
        lo * 100.0,
        hi * 100.0,
        m.left.points,
        m.right.points,
        m.plate_rows,
        m.dropped_components
    );
    Ok(())
}

/// Engines `gpudem bench` times.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BenchBackend {
    /// The WGSL pipeline.
    Gpu,
    /// The CPU reference.
    Cpu,
    /// Both, side by side.
    Both,
}

/// `gpudem bench`: sphere-steps per second on the dense bed, per size and engine.
pub fn bench(
    backend: BenchBackend,
    sizes: &[usize],
    steps: u32,
    cpu_max: usize,
    batch: Option<usize>,
    batch_config: Option<&Path>,
    adapter: Option<&str>,
    json: bool,
) -> CmdResult {
    let batch_scene = match batch_config {
        Some(p) => Some(Config::load(p)?),
        None => None,
    };
    if batch == Some(0) {
        return Err(CmdError::BadInput(
            "--batch = 0: must be at least 1 world".into(),
        ));
    }
    if sizes.is_empty() || sizes.contains(&0) {
        return Err(CmdError::BadInput(format!(
            "--spheres = {sizes:?}: every size must be a positive number of spheres"
        )));
    }
    if steps == 0 {
        return Err(CmdError::BadInput("--steps = 0: must be at least 1".into()));
    }
    let ctx = if backend != BenchBackend::Cpu {
        Some(GpuContext::new(adapter)?)
    } else {
        None
    };
    let pipes = match &ctx {
        Some(c) => {
            Some(crate::gpu::dem::DemPipelines::new(c).map_err(|e| CmdError::Other(e.into()))?)
        }
        None => None,
    };
    let mut results = Vec::new();
    let mut skipped = Vec::new();
    for &n in sizes {
        if let (Some(c), Some(p)) = (&ctx, &pipes) {
            match crate::bench::bench_gpu(c, p, n, 1, (steps / 10).max(10), steps) {
                Ok(r) => {
                    if !json {
                        print_bench_row(&r);
                    }
                    results.push(r);
                }
                Err(e) => {
                    let msg = format!("gpu, {n} spheres: {e}");
                    if !json {
                        println!("skipped: {msg}");
                    }
                    skipped.push(msg);
                }
            }
        }
        if backend != BenchBackend::Gpu && n <= cpu_max {
            let r = crate::bench::bench_cpu(n, (steps / 10).max(10), steps);
            if !json {
                print_bench_row(&r);
            }
            results.push(r);
        }
    }
    let batch_report = match (batch, &ctx, &pipes) {
        (Some(k), Some(c), Some(p)) => {
            let r = crate::bench::bench_batch(c, p, k, batch_scene.as_ref())
                .map_err(CmdError::Other)?;
            if !json {
                println!(
                    "batch: {k} repose worlds in one job {:.1} s vs {k} separate jobs {:.1} s: {:.2}x (mean angles {:.2} and {:.2} deg)",
                    r.batched_s,
                    r.separate_s,
                    r.speedup,
                    r.batched_mean_angle_deg,
                    r.separate_mean_angle_deg
                );
            }
            Some(r)
        }
        (Some(_), _, _) => {
            return Err(CmdError::BadInput(
                "--batch needs the GPU backend (--backend gpu or both)".into(),
            ));
        }
        _ => None,
    };
    if json {
        return print_json(&serde_json::json!({
            "results": results,
            "skipped": skipped,
            "batch": batch_report,
        }));
    }
    Ok(())
}

/// `gpudem bench --scene CONFIG`: the real scene on either or both engines.
pub fn bench_scene(
    backend: BenchBackend,
    scene: &Path,
    worlds: usize,
    sim_time: Option<f64>,
    threads: Option<usize>,
    adapter: Option<&str>,
    json: bool,
) -> CmdResult {
    let cfg = Config::load(scene)?;
    if worlds == 0 {
        return Err(CmdError::BadInput(
            "--batch = 0: must be at least 1 world".into(),
        ));
    }
    if let Some(t) = sim_time
        && !(t.is_finite() && t > 0.0)
    {
        return Err(CmdError::BadInput(format!(
            "--sim-time = {t}: must be a positive number of seconds"
        )));
    }
    let threads = threads.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    let mut results = Vec::new();
    if backend != BenchBackend::Cpu {
        let ctx = GpuContext::new(adapter)?;
        let pipes =
            crate::gpu::dem::DemPipelines::new(&ctx).map_err(|e| CmdError::Other(e.into()))?;
        let r = crate::bench::bench_scene_gpu(&ctx, &pipes, &cfg, worlds, sim_time)?;
        if !json {
            print_scene_row(&r);
        }
        results.push(r);
    }
    if backend != BenchBackend::Gpu {
        let r = crate::bench::bench_scene_cpu(&cfg, worlds, threads, sim_time)?;
        if !json {
            print_scene_row(&r);
        }
        results.push(r);
    }
    if let [g, c] = &results[..]
        && !json
    {
        println!(
            "gpu / cpu-reference: {:.2}x",
            g.sphere_steps_per_s / c.sphere_steps_per_s
        );
    }
    let failed = results.iter().any(|r| !r.failures.is_empty());
    if json {
        print_json(&serde_json::json!({ "results": results }))?;
    } else {
        for r in &results {
            for f in &r.failures {
                println!("failed ({}): {f}", r.backend);
            }
        }
    }
    if failed {
        return Err(CmdError::CheckFailed(
            "a benchmark run failed (see above)".into(),
        ));
    }
    Ok(())
}

fn print_scene_row(r: &crate::bench::SceneBench) {
    let mut stages: Vec<String> = r
        .stage_ms
        .iter()
        .map(|(k, v)| format!("{k}={v:.3}"))
        .collect();
    if !r.gpu_stage_ms.is_empty() {
        let gpu: Vec<String> = crate::gpu::dem::STEP_STAGES
            .iter()
            .filter_map(|k| r.gpu_stage_ms.get(*k).map(|v| format!("{k}={v:.3}")))
            .collect();
        stages.push(format!(
            "(GPU stages, {} sampled steps: {})",
            r.gpu_stage_samples,
            gpu.join(" ")
        ));
    }
    println!(
        "{:<4} {} x{} ({}): {} spheres, {} steps, {:.3} s simulated in {:.1} s wall: {:.3e} sphere-steps/s, {:.2} contacts/sphere{}; ms/step: {}{}",
        r.backend,
        r.scene,
        r.worlds,
        r.adapter,
        r.spheres,
        r.steps,
        r.simulated_time_s,
        r.wall_s,
        r.sphere_steps_per_s,
        r.contacts_per_sphere,
        r.rebuilds_per_1000_steps
            .map(|k| format!(", {k:.1} rebuilds/1000 steps"))
            .unwrap_or_default(),
        stages.join(" "),
        if r.finished_angles_deg.is_empty() {
            String::new()
        } else {
            format!("; finished runs' angles {:?} deg", r.finished_angles_deg)
        }
    );
}

fn print_bench_row(r: &crate::bench::BenchResult) {
    let stages: Vec<String> = r
        .stage_ms
        .iter()
        .map(|(k, v)| format!("{}={v:.2}", k.trim_start_matches("dem_")))
        .collect();
    println!(
        "{:<4} {:>8} spheres {:>7} clumps: {:>10.3e} sphere-steps/s, {:.2} contacts/sphere, {} steps in {:.2} s{}; ms: {}",
        r.backend,
        r.spheres,
        r.clumps,
        r.sphere_steps_per_s,
        r.contacts_per_sphere,
        r.steps,
        r.seconds,
        r.rebuilds
            .map(|k| format!(", {k} rebuilds"))
            .unwrap_or_default(),
        stages.join(" ")
    );
}

/// Arguments of `gpudem parity <config>`.
#[derive(Debug, Clone)]
pub struct PipelineParityArgs {
    /// Trajectory steps.
    pub steps: u32,
    /// Clumps poured.
    pub clumps: usize,
    /// CPU warm-up steps before the one-step check.
    pub warmup: u32,
    /// Run the statistical check instead.
    pub statistical: bool,
    /// Replicates per engine (statistical).
    pub replicates: usize,
    /// Equivalence margins (statistical).
    pub margins: crate::parity::Margins,
    /// Seed.
    pub seed: u64,
}

/// `gpudem parity [config]`: the WGSL step pipeline against the CPU reference.
pub fn parity_pipeline(
    config: Option<&Path>,
    a: &PipelineParityArgs,
    adapter: Option<&str>,
    json: bool,
) -> CmdResult {
    let cfg = Config::load_or_default(config)?;
    if a.clumps == 0 || a.steps == 0 {
        return Err(CmdError::BadInput(format!(
            "--clumps = {}, --steps = {}: both must be at least 1",
            a.clumps, a.steps
        )));
    }
    if a.statistical && a.replicates < 2 {
        return Err(CmdError::BadInput(format!(
            "--replicates = {}: a two-sample test needs at least 2 per engine",
            a.replicates
        )));
    }
    let m = a.margins;
    if a.statistical
        && !(m.angle_deg.is_finite()
            && m.angle_deg > 0.0
            && m.bulk_fraction.is_finite()
            && m.bulk_fraction > 0.0)
    {
        return Err(CmdError::BadInput(format!(
            "--margin-deg = {}, --margin-bulk-percent = {}: equivalence margins must be positive and finite",
            m.angle_deg,
            m.bulk_fraction * 100.0
        )));
    }
    let ctx = GpuContext::new(adapter)?;
    let pipes = crate::gpu::dem::DemPipelines::new(&ctx).map_err(|e| CmdError::Other(e.into()))?;
    let report = if a.statistical {
        let quick = crate::calibrate::quick_scene(&cfg)?;
        crate::parity::statistical(&ctx, &pipes, &quick, a.replicates, a.seed, a.margins)
            .map_err(CmdError::Other)?
    } else {
        crate::parity::dem(
            &ctx,
            &pipes,
            &cfg,
            &crate::parity::DemParityOptions {
                clumps: a.clumps,
                warmup: a.warmup,
                steps: a.steps,
                seed: a.seed,
            },
        )
        .map_err(|e| CmdError::Other(anyhow::anyhow!(e)))?
    };
    if json {
        print_json(&report)?;
    } else {
        println!(
            "parity of {} on {}: {} spheres, {} steps",
            report.stage, report.adapter, report.count, report.steps
        );
        for c in &report.checks {
            println!(
                "  {:<4} {:<62} max_abs {:.3e}  max_rel {:.3e}  tol {:.3e}  ({})",
                if c.pass { "ok" } else { "FAIL" },
                c.quantity,
                c.max_abs,
                c.max_rel,
                c.tolerance,
                c.reason
            );
        }
    }
    if report.pass {
        Ok(())
    } else {
        Err(CmdError::CheckFailed("parity failed".into()))
    }
}
