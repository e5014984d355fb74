//! `gpudem parity`: the free-fall shader and the DEM step pipeline against their CPU
//! mirrors.

use super::*;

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
    /// `--executor` and its `--slurm-*` options (statistical only).
    pub exec: super::ExecutorOptions,
    /// Folder of the Slurm executor's plans, results and runs (statistical on Slurm).
    pub out: Option<std::path::PathBuf>,
}

/// `gpudem parity [config]`: the WGSL step pipeline against the CPU reference.
pub fn parity_pipeline(
    config: Option<&Path>,
    a: &PipelineParityArgs,
    adapter: Option<&str>,
    json: bool,
) -> CmdResult {
    let cfg = Config::load_or_default(config)?;
    if cfg.scene().meter.is_some() {
        return Err(CmdError::BadInput(format!(
            "{}: a seed-meter scene: the pipeline parity pours seeds into a rig's cylinder, not a meter (the mesh walls' parity, fixed, lifting and turning, is tests/mesh_cylinder.rs; give a rig config, with rig.cylinder_mesh for a mesh)",
            cfg.source
        )));
    }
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
    let slurm = a.exec.slurm(&SimOptions {
        backend: crate::backend::BackendChoice::Gpu,
        adapter: adapter.map(str::to_string),
    })?;
    if slurm.is_some() && !a.statistical {
        return Err(CmdError::BadInput(
            "--executor slurm applies to --statistical only (the other checks compare one state on one machine)".into(),
        ));
    }
    if slurm.is_none() && a.out.is_some() {
        return Err(CmdError::BadInput(
            "--out applies to --statistical --executor slurm only".into(),
        ));
    }
    if let Some(ex) = &slurm {
        let out = a.out.clone().ok_or_else(|| {
            CmdError::BadInput(
                "--executor slurm needs --out DIR: a folder the nodes share (plans, results, runs)"
                    .into(),
            )
        })?;
        crate::util::ensure_writable_dir(&out, "--out").map_err(CmdError::BadInput)?;
        let quick = crate::calibrate::quick_scene(&cfg)?;
        let report =
            crate::parity::statistical_on_slurm(ex, &quick, a.replicates, a.seed, a.margins, &out)
                .map_err(CmdError::Other)?;
        return print_parity(&report, json);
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
    print_parity(&report, json)
}

/// Print a pipeline parity report; a failed check is exit 1.
fn print_parity(report: &crate::parity::ParityReport, json: bool) -> CmdResult {
    if json {
        print_json(report)?;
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
