//! The simulations of a diagnosis: each measured condition as a config, a model variant
//! simulated at every condition with its replicates (through the resumable runner), the
//! refitted parameters' steps, the augmented model, and the plan announced up front.

use super::*;

/// The config of one measured condition.
pub fn condition_config(
    model: &Config,
    profile: SceneProfile,
    c: &Condition,
) -> anyhow::Result<Config> {
    let s = model.scene();
    let d_model_mm = s.rig.cylinder_inner_diameter * 1000.0;
    let d_mm = c.cylinder_diameter_mm.unwrap_or(d_model_mm);
    let ratio = d_mm / d_model_mm;
    let (g, count_ref, height) = match profile {
        SceneProfile::Quick => {
            let q = crate::scene::quick::QUICK_RIG;
            (
                q.diameter / s.rig.cylinder_inner_diameter,
                f64::from(q.seeds),
                q.height,
            )
        }
        SceneProfile::AsWritten => (1.0, f64::from(s.rig.factory.count), s.rig.cylinder_height),
    };
    let count = match c.fill_count {
        Some(n) => n * count_ref / f64::from(s.rig.factory.count),
        None => count_ref * ratio * ratio,
    };
    let speed = c.lift_speed_mm_s.map_or(s.rig.lift_speed, |v| v / 1000.0);
    // The quick plate at the model's diameter, wider with the cylinder.
    let plate = crate::scene::quick::QUICK_RIG.plate * ratio.max(1.0);
    Ok(model.modified(|s| {
        s.rig.cylinder_inner_diameter = g * d_mm / 1000.0;
        s.rig.factory.count = count.round().max(10.0) as u32;
        s.rig.cylinder_height = height;
        s.rig.lift_speed = speed;
        if profile == SceneProfile::Quick {
            s.rig.plate_size = plate;
            s.simulation.max_time = s
                .simulation
                .max_time
                .min(crate::scene::quick::QUICK_RIG.max_time);
        }
    })?)
}

/// Simulate `model` at every condition with the options' replicates (through the
/// resumable runner). `label` names the variant in runs.jsonl.
pub(crate) fn simulate_variant_means(
    label: &str,
    model: &Config,
    meas: &Measurements,
    opt: &DiagnoseOptions,
    seed_offset: u64,
) -> anyhow::Result<Vec<BTreeMap<Response, f64>>> {
    let v = simulate_variant(label, model, meas, opt, seed_offset)?;
    Ok((0..meas.conditions.len())
        .map(|c| Response::ALL.iter().map(|r| (*r, v.mean(c, *r))).collect())
        .collect())
}

pub(super) fn simulate_variant(
    label: &str,
    model: &Config,
    meas: &Measurements,
    opt: &DiagnoseOptions,
    seed_offset: u64,
) -> anyhow::Result<VariantRuns> {
    let bulk = bulk_rig_config(model, opt.profile, meas)?;
    let mut runs = Vec::new();
    for (ci, mc) in meas.conditions.iter().enumerate() {
        let cfg = condition_config(model, opt.profile, &mc.condition)?;
        for r in 0..opt.replicates {
            let mut labels = BTreeMap::new();
            labels.insert("condition".into(), ci as f64);
            labels.insert("replicate".into(), r as f64);
            let seed = opt.seed_base + seed_offset + 1000 * ci as u64 + r as u64 + 1;
            runs.push(PlannedRun {
                key: format!("{}:{label}/c{ci}/r{r}", opt.engine),
                cfg: cfg.clone(),
                seed,
                labels: labels.clone(),
            });
            if let Some(b) = &bulk {
                runs.push(PlannedRun {
                    key: format!("{}:{label}/c{ci}/r{r}/bulk", opt.engine),
                    cfg: b.clone(),
                    seed,
                    labels,
                });
            }
        }
    }
    eprintln!(
        "gpudem: diagnose: {label}: {} runs ({} conditions x {} replicates{})",
        runs.len(),
        meas.conditions.len(),
        opt.replicates,
        if bulk.is_some() {
            ", each with its bulk-density test"
        } else {
            ""
        }
    );
    let recs = crate::calibrate::run_planned("diagnose", &runs, &opt.runner)?;
    Ok(if bulk.is_some() {
        // Alternate: the lifting-cylinder run (the angle), then its bulk-density test.
        let (repose, bulk): (Vec<_>, Vec<_>) =
            recs.chunks(2).map(|p| (p[0].clone(), p[1].clone())).unzip();
        VariantRuns::from_records_with_bulk(&repose, &bulk, meas.conditions.len(), opt.replicates)
    } else {
        VariantRuns::from_records(&recs, meas.conditions.len(), opt.replicates)
    })
}

/// The bulk-density test a variant runs beside each lifting-cylinder run: with the
/// full-size profile ([`SceneProfile::AsWritten`]), measurements that hold a bulk density,
/// and a `calibration.bulk_density_rig` in the model, the model in that rig (the
/// standard's container filled to overflowing and struck off, as the measurement was
/// made); None otherwise, and the bulk density is then the lifting cylinder's fill (the
/// quick profile's self-test data are made in the same rig, so they compare like with
/// like).
pub(super) fn bulk_rig_config(
    model: &Config,
    profile: SceneProfile,
    meas: &Measurements,
) -> anyhow::Result<Option<Config>> {
    let has_bulk = meas
        .conditions
        .iter()
        .any(|c| c.values.contains_key(&Response::BulkDensityKgM3));
    bulk_rig_config_for(model, profile, has_bulk)
}

/// [`bulk_rig_config`] for data that do (`has_bulk`) or do not hold a bulk density.
pub(super) fn bulk_rig_config_for(
    model: &Config,
    profile: SceneProfile,
    has_bulk: bool,
) -> anyhow::Result<Option<Config>> {
    let wanted = profile == SceneProfile::AsWritten && has_bulk;
    match (&model.scene().calibration.bulk_density_rig, wanted) {
        (Some(rig), true) => Ok(Some(model.modified(|s| s.rig = rig.clone())?)),
        _ => Ok(None),
    }
}

/// How the simulated responses are obtained, in one sentence (for the report).
pub(super) fn describe_scene(
    model: &Config,
    profile: SceneProfile,
    meas: &Measurements,
) -> anyhow::Result<String> {
    let s = model.scene();
    let rig = match profile {
        SceneProfile::Quick => {
            let q = crate::scene::quick::QUICK_RIG;
            format!(
                "quick profile: a scaled rig, {} seeds in a {:.1} x {:.1} mm cylinder at the model's condition (other diameters scaled alike)",
                q.seeds,
                q.diameter * 1e3,
                q.height * 1e3
            )
        }
        SceneProfile::AsWritten => format!(
            "full size: the model's rig as written, {} seeds in a {:.1} x {:.1} mm cylinder, each measured condition at its own diameter and lift speed",
            s.rig.factory.count,
            s.rig.cylinder_inner_diameter * 1e3,
            s.rig.cylinder_height * 1e3
        ),
    };
    let bulk = bulk_rig_config(model, profile, meas)?;
    let bulk = format!(
        "bulk density from {} ({})",
        if bulk.is_some() {
            "the bulk-density test beside each run"
        } else {
            "the lifting cylinder's fill"
        },
        crate::calibrate::bulk_density_method(bulk.as_ref())
    );
    Ok(format!("{rig}; {bulk}"))
}

/// Say on stderr what a diagnosis will run (runs per model variant, the variants, the
/// most runs) and how long the CPU-reference probe estimates it takes.
pub(super) fn announce_plan(
    model: &Config,
    meas: &Measurements,
    opt: &DiagnoseOptions,
    candidates: usize,
    probes: usize,
) -> anyhow::Result<()> {
    let nc = meas.conditions.len();
    let bulk = bulk_rig_config(model, opt.profile, meas)?;
    let per_variant = nc * opt.replicates;
    eprintln!(
        "gpudem: diagnose plan: {nc} conditions x {} replicates = {per_variant} runs per model variant{}; \
         variants: the model, then (if a gap is found) a second set of the model, {} refitted-parameter step(s), {candidates} candidate(s) in {probes} probe variant(s), \
         and the augmented model: at most {} runs",
        opt.replicates,
        if bulk.is_some() {
            ", each with its bulk-density test"
        } else {
            ""
        },
        opt.refit.len(),
        per_variant * (3 + opt.refit.len() + probes) * (1 + usize::from(bulk.is_some()))
    );
    let mut est = 0.0;
    for mc in &meas.conditions {
        est += crate::run::estimate_run_seconds(&condition_config(
            model,
            opt.profile,
            &mc.condition,
        )?)?
        .0;
    }
    let per_variant_s = est * opt.replicates as f64 / opt.runner.threads.max(1) as f64;
    eprintln!(
        "gpudem: diagnose estimate (CPU-reference probe, {} threads): ~{:.0} s per variant, ~{:.0} min at most (cohesive variants run ~2-3x longer)",
        opt.runner.threads,
        per_variant_s,
        per_variant_s * (3 + opt.refit.len() + probes) as f64 / 60.0
    );
    Ok(())
}

/// Write the augmented model (`model_augmented.toml`, the effect `named` added and the
/// calibrated parameters refitted), simulate it at every condition and return its
/// residuals against the measured `points`.
pub(super) fn simulate_augmented(
    model: &Config,
    cfg: &Config,
    named: Option<&str>,
    meas: &Measurements,
    opt: &DiagnoseOptions,
    points: &[gap::Point],
    var_mean: &dyn Fn(usize, Response) -> f64,
) -> anyhow::Result<Vec<gap::PointResidual>> {
    crate::util::write_atomically(
        &opt.report_dir.join("model_augmented.toml"),
        format!(
            "# gpudem diagnose: the model of {} with the effect `{}` added (fitted) and the calibrated parameters refitted with it.\n{}",
            model.source,
            named.unwrap_or(""),
            toml::to_string(cfg.scene())?
        )
        .as_bytes(),
    )?;
    let after = simulate_variant("augmented", cfg, meas, opt, 0)?;
    Ok(uncertainty::residuals(points, meas, &after, var_mean))
}

/// The runs of each refitted parameter's step, and its (current, probe) values.
pub(super) type RefitSteps = (Vec<VariantRuns>, Vec<(f64, f64)>);

/// Simulate a step of each refitted parameter (`opt.refit`: path and step) at every
/// condition.
pub(super) fn simulate_refit_steps(
    model: &Config,
    meas: &Measurements,
    opt: &DiagnoseOptions,
) -> anyhow::Result<RefitSteps> {
    let mut dir_runs = Vec::new();
    let mut dir_values = Vec::new();
    for (path, step) in &opt.refit {
        let cur = model
            .parameter(path)
            .ok_or_else(|| anyhow::anyhow!("--refit: `{path}` is not a model parameter"))?;
        let probe = cur + step;
        let cfg = model
            .with_model_parameter(path, probe)
            .map_err(|e| anyhow::anyhow!("--refit {path}: a step to {probe}: {e}"))?;
        dir_runs.push(simulate_variant(
            &format!("refit:{path}={probe}"),
            &cfg,
            meas,
            opt,
            SIGNATURE_SEEDS,
        )?);
        dir_values.push((cur, probe));
    }
    Ok((dir_runs, dir_values))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bulk-density test runs beside a lifting-cylinder run only at full size, for data
    /// that hold a bulk density, and with a rig to run it in.
    #[test]
    fn the_bulk_test_runs_at_full_size_for_bulk_data_with_a_rig() {
        let with_rig = Config::embedded_default();
        assert!(with_rig.scene().calibration.bulk_density_rig.is_some());
        let without = with_rig
            .modified(|s| {
                s.calibration.bulk_density_rig = None;
                s.calibration.responses = vec![crate::config::ResponseKind::ReposeAngle];
            })
            .expect("config");
        let b = bulk_rig_config_for(&with_rig, SceneProfile::AsWritten, true)
            .expect("config")
            .expect("a bulk test");
        assert_eq!(b.scene().rig.test, crate::config::RigTest::BulkDensity);
        for (cfg, profile, has_bulk) in [
            (&with_rig, SceneProfile::Quick, true),
            (&with_rig, SceneProfile::AsWritten, false),
            (&without, SceneProfile::AsWritten, true),
        ] {
            assert!(
                bulk_rig_config_for(cfg, profile, has_bulk)
                    .expect("config")
                    .is_none(),
                "{profile:?} {has_bulk}"
            );
        }
    }
}
