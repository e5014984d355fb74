//! `gpudem diagnose`: the command around [`crate::diagnose`].

use super::{CmdError, CmdResult, Profile, SimOptions, gpu_engine, pipelines_for, print_json};
use crate::config::Config;
use crate::diagnose::{DiagnoseOptions, SceneProfile, effects, measurements::Measurements};
use std::path::PathBuf;

/// The command's arguments.
#[derive(Debug, Clone)]
pub struct DiagnoseArgs {
    /// Model: a config TOML or a calibration.json.
    pub model: Option<PathBuf>,
    /// The config a calibration.json applies to.
    pub config: Option<PathBuf>,
    /// Measurements CSV.
    pub measured: Option<PathBuf>,
    /// Run the blind self-test.
    pub selftest: bool,
    /// Engine choice.
    pub sim: SimOptions,
    /// Scene profile (None: `paper` for measured data, `quick` for the self-test).
    pub profile: Option<Profile>,
    /// Candidate effects.
    pub candidates: Option<Vec<String>>,
    /// Refitted calibrated parameters.
    pub refit: Option<Vec<String>>,
    /// Replicates per condition.
    pub replicates: usize,
    /// Output directory.
    pub out: Option<PathBuf>,
    /// Worker threads.
    pub threads: Option<usize>,
    /// `--executor` and its `--slurm-*` options.
    pub exec: super::ExecutorOptions,
    /// Print JSON.
    pub json: bool,
}

/// What a user must know when measured data are diagnosed on the quick profile.
pub const QUICK_AGAINST_MEASURED: &str = "--profile quick simulates a scaled rig (100 seeds in a 16.3 mm cylinder) whose walls loosen the bed: its bulk density reads about 15 % low against a full-size measurement (437 kg/m^3 where the bulk-density test of configs/ginseng_bulk_density.toml reads 513 with the same parameters), so part of any bulk-density gap it reports is the rig's, not missing physics; diagnose measured data with --profile paper (the default)";

/// Load the model: a TOML config, or a calibration.json whose final parameters are applied
/// to `config`. Returns the model and the calibration's significant factors' parameters
/// (most significant first) when it was a calibration.
pub fn load_model(
    model: Option<&std::path::Path>,
    config: Option<&std::path::Path>,
) -> Result<(Config, Vec<String>), CmdError> {
    let Some(path) = model else {
        return Ok((Config::load_or_default(config)?, Vec::new()));
    };
    if path.extension().is_some_and(|e| e == "json") {
        let text =
            crate::util::read_text_bounded(path, crate::util::limits::JSON_BYTES, "calibration")
                .map_err(|e| CmdError::BadInput(format!("--model: {e}")))?;
        let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| {
            CmdError::BadInput(format!("--model {}: not JSON: {e}", path.display()))
        })?;
        let finals = v["final_parameters"].as_object().ok_or_else(|| {
            CmdError::BadInput(format!(
                "--model {}: no `final_parameters` object (is it a calibration.json?)",
                path.display()
            ))
        })?;
        let mut cfg = Config::load_or_default(config)?;
        for (k, val) in finals {
            let x = val.as_f64().ok_or_else(|| {
                CmdError::BadInput(format!(
                    "--model {}: final_parameters.{k} = {val} is not a number",
                    path.display()
                ))
            })?;
            cfg = cfg.with_parameter(k, x)?;
        }
        let mut significant = Vec::new();
        if let Some(stages) = v["stages"].as_array() {
            for s in stages {
                if s["stage"] == "screening"
                    && let Some(sig) = s["significant"].as_array()
                {
                    for sym in sig.iter().filter_map(|x| x.as_str()) {
                        if let Some(f) = cfg
                            .scene()
                            .calibration
                            .factors
                            .iter()
                            .find(|f| f.symbol == sym)
                        {
                            significant.push(f.parameter.clone());
                        }
                    }
                }
            }
        }
        cfg.source = path.display().to_string();
        Ok((cfg, significant))
    } else {
        Ok((Config::load(path)?, Vec::new()))
    }
}

/// The probe step of a refitted parameter: half its calibration range, toward the
/// range's interior (10 % of the value when the config has no factor for it).
pub fn refit_step(cfg: &Config, path: &str) -> Result<f64, CmdError> {
    let cur = cfg.parameter(path).ok_or_else(|| {
        CmdError::BadInput(format!(
            "--refit: `{path}` is not a model parameter (one of {})",
            crate::config::CALIBRATABLE_PARAMETERS.join(", ")
        ))
    })?;
    Ok(
        match cfg
            .scene()
            .calibration
            .factors
            .iter()
            .find(|f| f.parameter == path)
        {
            Some(f) => {
                let h = 0.5 * (f.high - f.low);
                if cur + h <= f.high { h } else { -h }
            }
            None => 0.1 * cur.abs().max(1e-6),
        },
    )
}

/// `gpudem diagnose`.
pub fn diagnose(a: &DiagnoseArgs) -> CmdResult {
    let (model, significant) = load_model(a.model.as_deref(), a.config.as_deref())?;
    super::refuse_non_repose(&model, "diagnose")?;
    if a.selftest && a.measured.is_some() {
        return Err(CmdError::BadInput(
            "--selftest makes its own measurements: drop --measured (or drop --selftest)".into(),
        ));
    }
    if !a.selftest && a.measured.is_none() {
        return Err(CmdError::BadInput(
            "diagnose needs --measured FILE (a measurements CSV), or --selftest".into(),
        ));
    }
    if a.replicates < 2 {
        return Err(CmdError::BadInput(format!(
            "--replicates {}: at least 2 (the simulation spread is estimated from them)",
            a.replicates
        )));
    }
    // Default: every effect that can be added to this model.
    let candidates = a.candidates.clone().unwrap_or_else(|| {
        effects::all()
            .iter()
            .filter(|e| e.inapplicable(&model).is_none())
            .map(|e| e.name.to_string())
            .collect()
    });
    for c in &candidates {
        let e =
            effects::resolve(c).map_err(|e| CmdError::BadInput(format!("--candidates: {e}")))?;
        if let Some(why) = e.inapplicable(&model) {
            return Err(CmdError::BadInput(format!("--candidates: {why}")));
        }
    }
    let refit_paths = a.refit.clone().unwrap_or_else(|| {
        vec![
            significant
                .first()
                .cloned()
                .unwrap_or_else(|| "interactions.seed_seed.rolling_friction".into()),
        ]
    });
    let mut refit = Vec::new();
    for p in &refit_paths {
        refit.push((p.clone(), refit_step(&model, p)?));
    }
    let meas = match &a.measured {
        Some(p) => Some(Measurements::load(p).map_err(|e| CmdError::BadInput(e.to_string()))?),
        None => None,
    };
    let out = a.out.clone().unwrap_or_else(|| {
        PathBuf::from(if a.selftest {
            "out/diagnose_selftest"
        } else {
            "out/diagnosis"
        })
    });
    crate::util::ensure_writable_dir(&out, "--out").map_err(CmdError::BadInput)?;
    // Measured data at their own scale; the scaled quick rig for the self-test, whose
    // synthetic "measurements" are made in that same rig.
    let profile = a.profile.unwrap_or(if a.selftest {
        Profile::Quick
    } else {
        Profile::Paper
    });
    let (slurm, backend, engine) = a.exec.engines(&a.sim)?;
    let pipes = pipelines_for(&backend)?;
    let gpu = gpu_engine(&backend, &pipes);
    let threads = a.threads.unwrap_or_else(crate::parallel::available_threads);
    let opt = DiagnoseOptions {
        runner: crate::calibrate::CalibrateOptions {
            out: out.clone(),
            threads,
            gpu,
            executor: match &slurm {
                Some(s) => crate::calibrate::Executor::from(s.clone()),
                None => crate::calibrate::Executor::Local,
            },
        },
        report_dir: out.clone(),
        profile: match profile {
            Profile::Quick => SceneProfile::Quick,
            Profile::Paper => SceneProfile::AsWritten,
        },
        replicates: a.replicates,
        candidates,
        refit,
        seed_base: 0,
        engine: engine.to_string(),
        qualification: (!a.selftest && profile == Profile::Quick)
            .then(|| QUICK_AGAINST_MEASURED.to_string()),
    };
    eprintln!(
        "gpudem: diagnose on {}; {}",
        match &slurm {
            Some(s) => format!("Slurm job arrays ({})", s.describe()),
            None => format!("{} ({threads} threads)", backend.name()),
        },
        match profile {
            Profile::Quick =>
                "a quick-profile run takes ~20-60 s of one core (100 seeds at the model's condition; cohesive runs are the slow ones)",
            Profile::Paper =>
                "full size: a run of the config's rig takes ~1.5-2 min of one core on the CPU reference for the embedded config's 822 seeds (3-5 min for 1400), its bulk-density test ~7 s",
        }
    );
    if a.selftest {
        let plan = crate::diagnose::selftest::SelftestPlan::standard();
        let res = crate::diagnose::selftest::run(&model, &plan, &opt)?;
        if a.json {
            print_json(&res)?;
        } else {
            for c in &res {
                println!(
                    "truth {:<18} named {:<18} chi2/dof {:>6} -> {:>6}  {}",
                    c.truth.effect.as_deref().unwrap_or("none"),
                    c.named.as_deref().unwrap_or("none"),
                    crate::diagnose::fmt_opt(c.chi2_per_dof_before, 2),
                    crate::diagnose::fmt_opt(c.chi2_per_dof_after, 2),
                    c.outcome
                );
            }
            println!("table: {}", out.join("selftest.md").display());
        }
        let failed = res.iter().filter(|c| !c.pass).count();
        if failed > 0 {
            return Err(CmdError::CheckFailed(format!(
                "selftest: {failed} of {} cases failed (see {})",
                res.len(),
                out.join("selftest.md").display()
            )));
        }
        return Ok(());
    }
    let meas = meas.expect("checked");
    // Measured data on the scaled rig: said before and after, loudly.
    let scaled = (profile == Profile::Quick).then_some(QUICK_AGAINST_MEASURED);
    if let Some(w) = scaled {
        eprintln!("gpudem: warning: {w}");
    }
    let d = crate::diagnose::diagnose(&model, &meas, &opt)?;
    if a.json {
        print_json(&d)?;
    } else {
        println!(
            "{}\nreport: {}",
            d.verdict,
            out.join("diagnosis.md").display()
        );
    }
    if let Some(w) = scaled {
        eprintln!("gpudem: warning: {w}");
    }
    Ok(())
}
