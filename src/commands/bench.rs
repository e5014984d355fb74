//! `gpudem bench`: the dense-bed and scene throughput benchmarks and their rows.

use super::*;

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
    threads: Option<usize>,
    adapter: Option<&str>,
    json: bool,
) -> CmdResult {
    let threads = threads.unwrap_or(1);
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
            let r = crate::bench::bench_cpu(n, (steps / 10).max(10), steps, threads);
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
    let threads = threads.unwrap_or_else(crate::parallel::available_threads);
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
