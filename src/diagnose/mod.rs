//! `gpudem diagnose`: where a calibrated model and measurements disagree, which named
//! physical effect the model is missing, the model with it added, and the gap before and
//! after.
//!
//! The workflow (every simulation goes through the calibration's resumable runner, so a
//! killed diagnosis resumes without redoing finished runs):
//!
//! 1. **Gap.** Every measured condition is simulated with `replicates` factory seeds.
//!    Per point (condition x response) the residual m - y has the combined variance
//!    s_m^2 / n_m + s_sim^2 / n_sim: s_m the measurement replicate spread (pooled over the
//!    conditions with two or more replicates; with one replicate everywhere, the stated
//!    default of [`Response::default_sd`]); s_sim^2 / n_sim the variance of a simulated
//!    mean, the larger of the replicate estimate (pooled) and the between-sets estimate
//!    (the model is simulated twice, with independent seeds). chi^2 = sum z^2 over N points
//!    against chi^2(N): p > 0.05 means "no missing effect detected", and the diagnosis
//!    stops there.
//! 2. **Candidates.** Each candidate's signature is simulated (its probe setting, or its
//!    other discrete variant, at every condition) against a second, independent set of
//!    baseline runs, and so is a step of each refitted calibrated parameter. The response
//!    is taken as linear between the simulated settings (a local design in coded units x: 0 baseline, 1 probe) and the
//!    coded values are fitted by weighted least squares with effective variances (the
//!    prediction mixes independently simulated means; see `Surrogate::sigma`), bounded to
//!    the physical ranges:
//!    M0 refits only the calibrated parameters (a re-calibration), M1 = M0 + one effect.
//!    Nested models are compared by the extra-sum-of-squares F test,
//!    F = (chi^2_M0 - chi^2_M1) / (chi^2_M1 / dof_M1) ~ F(1, dof_M1), which estimates the
//!    residual scale rather than trusting variances from two replicates, and by Akaike's
//!    criterion with that scale estimated, dAIC = N ln(chi^2_M1 / chi^2_M0) + 2 dk, which
//!    charges each extra parameter 2. The simulation spread in step 2 is pooled per
//!    condition and response over every simulated variant (small piles scatter more).
//! 3. **Name.** A candidate is significant when its p < 0.01 / (number of candidates)
//!    (family-wise 1 %, Bonferroni; see [`FAMILY_ALPHA`]) and its dAIC < 0; the named
//!    effect is the significant one with the smallest chi^2. Significant candidates whose
//!    chi^2 is within 2 of its chi^2 are reported as ambiguous, with the point (condition and response) where the two fitted models'
//!    predictions differ most in units of their simulation uncertainty: the measurement
//!    to make next.
//! 4. **Add.** `model_augmented.toml`: the model with the effect at its fitted value and
//!    the refitted calibrated parameters (the re-calibration with the effect in).
//! 5. **Gap after.** The augmented model is simulated at every condition (new runs, not
//!    the linear prediction); a leave-one-condition-out check (on the linear surrogate)
//!    fits on the other conditions and predicts the held-out one, for M0 and each
//!    candidate.

pub mod effects;
pub mod gap;
pub mod measurements;
mod report;
pub mod selftest;
mod surrogate;

pub use gap::{Gap, PointResidual, ResponseGap, responses_made_worse};
use gap::{Point, chi2_p, gap, pooled_sd};
use report::write_report;
use surrogate::Surrogate;

use crate::calibrate::{CalibrateOptions, PlannedRun, RunRecord};
use crate::config::Config;
use measurements::{Condition, Measurements, Response};
use serde::Serialize;
use statrs::distribution::{ContinuousCDF, FisherSnedecor};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// A fitted parameter to 4 significant digits: far below what the fit resolves, and the
/// augmented config (whose hash names its runs) does not depend on the last bits of a
/// least-squares solution.
fn round_sig(v: f64) -> f64 {
    if v == 0.0 || !v.is_finite() {
        return v;
    }
    let p = 10f64.powi(3 - v.abs().log10().floor() as i32);
    (v * p).round() / p
}

/// Family-wise significance level of the candidate tests (Bonferroni-split).
pub const FAMILY_ALPHA: f64 = 0.01;

/// Seed offset of the reference baseline and the probes (the residuals' baseline and the
/// augmented model use offset 0).
const SIGNATURE_SEEDS: u64 = 500_000;

/// How the scene of a condition is built.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SceneProfile {
    /// The model's rig scaled so that its own condition is the quick rig of
    /// [`crate::scene::quick`] (100 seeds in a 16.3 mm x 48.5 mm cylinder, about 20 s per
    /// run on one core); other diameters scale the same way, with the seed count growing
    /// as the diameter squared (same fill height).
    Quick,
    /// The model's rig as written; conditions set the diameter and lift speed directly.
    AsWritten,
}

/// Options of a diagnosis.
#[derive(Debug, Clone)]
pub struct DiagnoseOptions<'a> {
    /// Runner (runs.jsonl folder, threads, GPU engine).
    pub runner: CalibrateOptions<'a>,
    /// Where the report goes (may equal `runner.out`).
    pub report_dir: PathBuf,
    /// Scene profile.
    pub profile: SceneProfile,
    /// Simulation replicates per condition.
    pub replicates: usize,
    /// Candidate effects, by name.
    pub candidates: Vec<String>,
    /// Calibrated parameters refitted with every candidate (config paths), with the
    /// step of their probe.
    pub refit: Vec<(String, f64)>,
    /// Seeds of the runs start here (replicate r of condition c: base + 1000 c + r + 1).
    pub seed_base: u64,
    /// The engine's name, part of each run's identity (CPU and GPU runs are the same
    /// physics, not the same bits; one diagnosis never mixes them).
    pub engine: String,
}

/// A fitted candidate.
#[derive(Debug, Clone, Serialize)]
pub struct CandidateResult {
    /// Effect name.
    pub effect: String,
    /// Fitted values: the effect's parameter (or variant) and the refitted calibrated ones.
    pub parameters: BTreeMap<String, serde_json::Value>,
    /// chi^2 / dof of M1.
    pub chi2_per_dof: Option<f64>,
    /// chi^2 of M1.
    pub chi2: f64,
    /// AIC(M1) - AIC(M0), residual scale estimated (N ln(chi2_1/chi2_0) + 2).
    pub delta_ic: f64,
    /// F-test p-value of M1 against M0 (None: no degrees of freedom left).
    pub p_value: Option<f64>,
    /// Significant by the rule of step 3.
    pub significant: bool,
    /// Signature: probe - baseline simulated means, per condition and response.
    pub signature: Vec<(usize, Response, f64)>,
    /// Leave-one-condition-out chi^2 per held-out point.
    pub held_out_chi2_per_point: Option<f64>,
    /// chi^2 of the fit per response.
    pub chi2_by_response: BTreeMap<String, f64>,
    /// Responses the fit makes worse than the model as given, beyond their uncertainty
    /// ([`responses_made_worse`]): such an effect is never named.
    pub worsens: Vec<String>,
    /// The effect's parameter was fitted at a bound of its physical range: it stands in
    /// for something the candidates do not contain, and is never named.
    pub at_bound: bool,
}

/// Everything `diagnosis.json` holds.
#[derive(Debug, Clone, Serialize)]
pub struct Diagnosis {
    /// The named effect, or None.
    pub named_effect: Option<String>,
    /// Candidates that explain the data about as well as the named one.
    pub ambiguous_with: Vec<String>,
    /// Gap of the model as given.
    pub gap_before: Gap,
    /// Gap of the augmented model (simulated), or of the model as given when nothing was
    /// added.
    pub gap_after: Gap,
    /// Verdict in one sentence.
    pub verdict: String,
    /// The re-calibration alone (M0).
    pub recalibration: CandidateResult,
    /// Every candidate.
    pub candidates: Vec<CandidateResult>,
    /// The measurement to make next (condition and response) when candidates tie.
    pub suggested_measurement: Option<serde_json::Value>,
    /// Residuals of the model as given.
    pub residuals_before: Vec<PointResidual>,
    /// Residuals of the augmented model.
    pub residuals_after: Vec<PointResidual>,
    /// Measurement uncertainty used, per response, and whether it is the stated default.
    pub measurement_sd: BTreeMap<String, (f64, bool)>,
    /// Pooled simulation replicate standard deviation per response.
    pub simulation_sd: BTreeMap<String, f64>,
    /// Standard deviation of a simulated mean from the two independent baseline sets, per
    /// response (the floor under every point's simulation uncertainty).
    pub simulation_mean_sd_between_sets: BTreeMap<String, f64>,
    /// The same per condition (pooled over the simulated variants): (condition, response,
    /// sd); the yardstick of step 2 on.
    pub simulation_sd_by_condition: Vec<(usize, Response, f64)>,
    /// Simulations run or reused.
    pub simulations: usize,
    /// Wall time of this invocation, s.
    pub wall_time_s: f64,
}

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

/// Simulated means and replicate lists of one model variant, per condition and response.
#[derive(Debug, Clone)]
struct VariantRuns {
    values: Vec<BTreeMap<Response, Vec<f64>>>,
}

impl VariantRuns {
    fn mean(&self, c: usize, r: Response) -> f64 {
        let v = &self.values[c][&r];
        v.iter().sum::<f64>() / v.len() as f64
    }
}

fn record_values(recs: &[RunRecord], conds: usize, reps: usize) -> VariantRuns {
    let mut values = vec![BTreeMap::new(); conds];
    for (k, r) in recs.iter().enumerate() {
        let c = k / reps;
        let m: &mut BTreeMap<Response, Vec<f64>> = &mut values[c];
        m.entry(Response::ReposeAngleDeg)
            .or_default()
            .push(r.angle_deg.expect("finished run"));
        m.entry(Response::BulkDensityKgM3)
            .or_default()
            .push(r.bulk_density_kg_m3.expect("finished run"));
    }
    VariantRuns { values }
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

fn simulate_variant(
    label: &str,
    model: &Config,
    meas: &Measurements,
    opt: &DiagnoseOptions,
    seed_offset: u64,
) -> anyhow::Result<VariantRuns> {
    let mut runs = Vec::new();
    for (ci, mc) in meas.conditions.iter().enumerate() {
        let cfg = condition_config(model, opt.profile, &mc.condition)?;
        for r in 0..opt.replicates {
            let mut labels = BTreeMap::new();
            labels.insert("condition".into(), ci as f64);
            labels.insert("replicate".into(), r as f64);
            runs.push(PlannedRun {
                key: format!("{}:{label}/c{ci}/r{r}", opt.engine),
                cfg: cfg.clone(),
                seed: opt.seed_base + seed_offset + 1000 * ci as u64 + r as u64 + 1,
                labels,
            });
        }
    }
    eprintln!(
        "gpudem: diagnose: {label}: {} runs ({} conditions x {} replicates)",
        runs.len(),
        meas.conditions.len(),
        opt.replicates
    );
    let recs = crate::calibrate::run_planned("diagnose", &runs, &opt.runner)?;
    Ok(record_values(&recs, meas.conditions.len(), opt.replicates))
}

/// Run a diagnosis of `model` against `meas`.
pub fn diagnose(
    model: &Config,
    meas: &Measurements,
    opt: &DiagnoseOptions,
) -> anyhow::Result<Diagnosis> {
    let start = std::time::Instant::now();
    std::fs::create_dir_all(&opt.report_dir)?;
    let cands: Vec<effects::Effect> = opt
        .candidates
        .iter()
        .map(|n| effects::resolve(n).map_err(|e| anyhow::anyhow!("--candidates: {e}")))
        .collect::<anyhow::Result<_>>()?;
    if opt.replicates < 2 {
        anyhow::bail!(
            "replicates = {}: at least 2 are needed to estimate the simulation spread",
            opt.replicates
        );
    }
    let nc = meas.conditions.len();
    let per_variant = nc * opt.replicates;
    eprintln!(
        "gpudem: diagnose plan: {nc} conditions x {} replicates = {per_variant} runs per model variant; \
         variants: the model, then (if a gap is found) a second set of the model, {} refitted-parameter step(s), {} candidate(s), \
         and the augmented model: at most {} runs",
        opt.replicates,
        opt.refit.len(),
        cands.len(),
        per_variant * (3 + opt.refit.len() + cands.len())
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
        per_variant_s * (3 + opt.refit.len() + cands.len()) as f64 / 60.0
    );

    // The measured points and their uncertainties.
    let mut measurement_sd = BTreeMap::new();
    let mut points = Vec::new();
    for r in Response::ALL {
        let groups: Vec<&Vec<f64>> = meas
            .conditions
            .iter()
            .filter_map(|c| c.values.get(&r))
            .collect();
        if groups.is_empty() {
            continue;
        }
        let pooled = pooled_sd(&groups);
        for (ci, mc) in meas.conditions.iter().enumerate() {
            let Some(v) = mc.values.get(&r) else { continue };
            let m = v.iter().sum::<f64>() / v.len() as f64;
            let (sd, default) = match (v.len(), pooled) {
                (1, _) | (_, None) => (r.default_sd(m), true),
                (_, Some((sd, _))) => (sd, false),
            };
            measurement_sd
                .entry(r.column().to_string())
                .or_insert((sd, default));
            points.push(Point {
                c: ci,
                r,
                m,
                var_m: sd * sd / v.len() as f64,
            });
        }
    }

    let base = simulate_variant("model", model, meas, opt, 0)?;
    // A second, independent set of baseline runs (other seeds). (1) The signatures of
    // step 2 are differences from it, never from the runs the residuals use: a signature
    // taken against the residuals' own baseline carries that baseline's noise, and a fit
    // would then "explain" pure noise (found by the null case of the self-test); the probes
    // share its seeds (common random numbers). (2) The difference between the two sets
    // measures how well a variant's mean reproduces, which the spread within one set
    // understated in the self-test (two seeds of one config agreed to 1 kg/m^3 while a
    // second pair of the same config differed from them by 27).
    let reference = simulate_variant("model:reference", model, meas, opt, SIGNATURE_SEEDS)?;
    let mut variants: Vec<&VariantRuns> = vec![&base, &reference];
    let between: BTreeMap<Response, f64> = Response::ALL
        .iter()
        .map(|r| {
            let ss: f64 = (0..nc)
                .map(|c| (base.mean(c, *r) - reference.mean(c, *r)).powi(2))
                .sum();
            (*r, ss / (2.0 * nc as f64)) // Var(mean_a - mean_b) = 2 Var(mean)
        })
        .collect();
    let sim_sd = |vs: &[&VariantRuns], r: Response| -> f64 {
        let groups: Vec<&Vec<f64>> = vs
            .iter()
            .flat_map(|v| v.values.iter().map(move |m| &m[&r]))
            .collect();
        pooled_sd(&groups).map_or(0.0, |p| p.0)
    };
    let residuals =
        |vr: &VariantRuns, var_sim: &dyn Fn(usize, Response) -> f64| -> Vec<PointResidual> {
            points
                .iter()
                .map(|p| {
                    let y = vr.mean(p.c, p.r);
                    let sigma = (p.var_m + var_sim(p.c, p.r)).sqrt();
                    PointResidual {
                        condition: p.c,
                        label: meas.conditions[p.c].condition.label(),
                        response: p.r,
                        measured: p.m,
                        simulated: y,
                        sigma,
                        z: (p.m - y) / sigma,
                    }
                })
                .collect()
        };
    let n_sim = opt.replicates as f64;
    let sd0: BTreeMap<Response, f64> = Response::ALL
        .iter()
        .map(|r| (*r, sim_sd(&variants, *r)))
        .collect();
    // The variance of a simulated mean: the larger of the replicate estimate and the
    // between-sets estimate (conservative: a spread understated makes gaps out of noise).
    let res_before = residuals(&base, &|_, r| (sd0[&r].powi(2) / n_sim).max(between[&r]));
    let gap_before = gap(&res_before, 0);
    let mut simulations = 2 * per_variant;

    let finish = |d: Diagnosis| -> anyhow::Result<Diagnosis> {
        write_report(&d, meas, opt, &cands)?;
        Ok(d)
    };
    let (before_cpd, before_chi2) = (gap_before.chi2_per_dof, gap_before.chi2);
    let empty_candidate = |name: &str| CandidateResult {
        effect: name.into(),
        parameters: BTreeMap::new(),
        chi2_per_dof: before_cpd,
        chi2: before_chi2,
        delta_ic: 0.0,
        p_value: None,
        significant: false,
        signature: Vec::new(),
        held_out_chi2_per_point: None,
        chi2_by_response: BTreeMap::new(),
        worsens: Vec::new(),
        at_bound: false,
    };
    if gap_before.p_value.is_some_and(|p| p > 0.05) {
        let d = Diagnosis {
            named_effect: None,
            ambiguous_with: Vec::new(),
            gap_after: gap_before.clone(),
            verdict: format!(
                "no missing effect detected: the model is consistent with the measurements (chi^2/dof = {:.2}, p = {:.3} > 0.05)",
                gap_before.chi2_per_dof.unwrap_or(f64::NAN),
                gap_before.p_value.unwrap_or(f64::NAN)
            ),
            gap_before,
            recalibration: empty_candidate("recalibration"),
            candidates: Vec::new(),
            suggested_measurement: None,
            residuals_after: res_before.clone(),
            residuals_before: res_before,
            measurement_sd,
            simulation_sd: sd0.iter().map(|(r, s)| (r.column().into(), *s)).collect(),
            simulation_sd_by_condition: Vec::new(),
            simulation_mean_sd_between_sets: between
                .iter()
                .map(|(r, v)| (r.column().into(), v.sqrt()))
                .collect(),
            simulations,
            wall_time_s: start.elapsed().as_secs_f64(),
        };
        return finish(d);
    }

    // Signatures: refitted calibrated parameters, then the candidates.
    let mut dir_runs: Vec<VariantRuns> = Vec::new();
    let mut dir_values: Vec<(f64, f64)> = Vec::new(); // (current, probe) per refit direction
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
        simulations += per_variant;
    }
    let mut cand_runs = Vec::new();
    for e in &cands {
        let (cfg, label) = e.probe_config(model)?;
        cand_runs.push(simulate_variant(&label, &cfg, meas, opt, SIGNATURE_SEEDS)?);
        simulations += per_variant;
    }
    variants.extend(dir_runs.iter());
    variants.extend(cand_runs.iter());
    let sd: BTreeMap<Response, f64> = Response::ALL
        .iter()
        .map(|r| (*r, sim_sd(&variants, *r)))
        .collect();
    // The simulation spread per condition and response, pooled over every simulated
    // variant (one degree of freedom each with two replicates): small piles scatter more
    // than large ones, and one pooled number would understate their spread.
    let sd_c: BTreeMap<(usize, Response), f64> = (0..nc)
        .flat_map(|c| Response::ALL.into_iter().map(move |r| (c, r)))
        .map(|(c, r)| {
            let groups: Vec<&Vec<f64>> = variants.iter().map(|v| &v.values[c][&r]).collect();
            ((c, r), pooled_sd(&groups).map_or(sd[&r], |p| p.0))
        })
        .collect();
    let var_mean = |c: usize, r: Response| (sd_c[&(c, r)].powi(2) / n_sim).max(between[&r]);
    let var_sim: Vec<f64> = points.iter().map(|p| var_mean(p.c, p.r)).collect();
    // The gap of the model as given, again with these better estimates (so that before
    // and after are measured with the same yardstick).
    let res_before = residuals(&base, &var_mean);
    let gap_before = gap(&res_before, 0);
    let chi2_before: BTreeMap<Response, (f64, usize)> = Response::ALL
        .into_iter()
        .map(|r| {
            let z: Vec<f64> = res_before
                .iter()
                .filter(|p| p.response == r)
                .map(|p| p.z)
                .collect();
            (r, (z.iter().map(|z| z * z).sum(), z.len()))
        })
        .collect();
    let chi2_of = |s: &Surrogate, x: &[f64]| -> BTreeMap<Response, (f64, usize)> {
        Response::ALL
            .into_iter()
            .map(|r| {
                let n = points.iter().filter(|p| p.r == r).count();
                (r, (s.chi2(x, &|i: usize| points[i].r == r), n))
            })
            .collect()
    };
    let by_name = |m: &BTreeMap<Response, (f64, usize)>| -> BTreeMap<String, f64> {
        m.iter()
            .filter(|(_, (_, n))| *n > 0)
            .map(|(r, (c, _))| (r.column().to_string(), *c))
            .collect()
    };
    let sig = |v: &VariantRuns| -> Vec<f64> {
        points
            .iter()
            .map(|p| v.mean(p.c, p.r) - reference.mean(p.c, p.r))
            .collect()
    };
    let nref = opt.refit.len();
    let refit_bounds: Vec<Option<(f64, f64)>> = opt
        .refit
        .iter()
        .zip(&dir_values)
        .map(|((path, _), (cur, probe))| {
            // Keep the refitted parameter inside its calibration range (the config's factor
            // range when it has one, else +-50 % of the value).
            let (lo, hi) = model
                .scene()
                .calibration
                .factors
                .iter()
                .find(|f| &f.parameter == path)
                .map_or((cur * 0.5, cur * 1.5), |f| (f.low, f.high));
            let a = (lo - cur) / (probe - cur);
            let b = (hi - cur) / (probe - cur);
            Some((a.min(b), a.max(b)))
        })
        .collect();
    let all_points = |_: usize| true;
    let dirs0: Vec<Vec<f64>> = dir_runs.iter().map(sig).collect();
    let s0 = Surrogate {
        points: &points,
        base: points.iter().map(|p| base.mean(p.c, p.r)).collect(),
        var_sim: var_sim.clone(),
        dirs: dirs0.clone(),
    };
    let x0 = s0.fit(&vec![0.0; nref], &refit_bounds, &all_points);
    let chi2_m0 = s0.chi2(&x0, &all_points);
    let dof0 = points.len() as i64 - nref as i64;
    let held_out = |s: &Surrogate, start: &[f64], bounds: &[Option<(f64, f64)>]| -> Option<f64> {
        if nc < 2 {
            return None;
        }
        let mut total = 0.0;
        for c in 0..nc {
            let train = |i: usize| points[i].c != c;
            let test = |i: usize| points[i].c == c;
            let x = s.fit(start, bounds, &train);
            total += s.chi2(&x, &test);
        }
        Some(total / points.len() as f64)
    };
    let refit_params = |x: &[f64]| -> BTreeMap<String, serde_json::Value> {
        opt.refit
            .iter()
            .zip(&dir_values)
            .zip(x)
            .map(|(((path, _), (cur, probe)), xj)| {
                (
                    path.clone(),
                    serde_json::json!(round_sig(cur + xj * (probe - cur))),
                )
            })
            .collect()
    };
    let recalibration = CandidateResult {
        effect: "recalibration".into(),
        parameters: refit_params(&x0),
        chi2_per_dof: (dof0 > 0).then(|| chi2_m0 / dof0 as f64),
        chi2: chi2_m0,
        delta_ic: points.len() as f64 * (chi2_m0.max(1e-300) / gap_before.chi2.max(1e-300)).ln()
            + 2.0 * nref as f64,
        p_value: chi2_p(chi2_m0, dof0),
        significant: false,
        signature: Vec::new(),
        held_out_chi2_per_point: held_out(&s0, &vec![0.0; nref], &refit_bounds),
        chi2_by_response: by_name(&chi2_of(&s0, &x0)),
        worsens: Vec::new(),
        at_bound: false,
    };
    // Family-wise 1 % (Bonferroni): the replicate scatter of piles of 30-60 seeds is
    // heavy-tailed (pairs of one config agreeing to 1 kg/m^3 while another pair differs
    // by 27), which makes a Gaussian F test anti-conservative; at 5 % the CI-reduced null
    // case named an effect.
    let alpha = FAMILY_ALPHA / cands.len().max(1) as f64;
    let mut results = Vec::new();
    let mut fits = Vec::new();
    for (e, runs) in cands.iter().zip(&cand_runs) {
        let mut dirs = dirs0.clone();
        dirs.push(sig(runs));
        let s1 = Surrogate {
            points: &points,
            base: s0.base.clone(),
            var_sim: var_sim.clone(),
            dirs,
        };
        let mut bounds = refit_bounds.clone();
        let mut start1 = vec![0.0; nref];
        let span = e.span(model);
        match (&e.parameter, span) {
            (Some(p), Some((cur, probe))) => {
                let a = (p.range[0] - cur) / (probe - cur);
                let b = (p.range[1] - cur) / (probe - cur);
                bounds.push(Some((a.min(b), a.max(b))));
                start1.push(0.0);
            }
            _ => {
                bounds.push(None); // a discrete variant is on (x = 1) or not at all
                start1.push(1.0);
            }
        }
        let x1 = s1.fit(&start1, &bounds, &all_points);
        let chi2_1 = s1.chi2(&x1, &all_points);
        let dof1 = dof0 - 1;
        let drop = (chi2_m0 - chi2_1).max(0.0);
        // Extra-sum-of-squares F test (nested weighted least squares): F = drop / (chi2_1 /
        // dof1) ~ F(1, dof1). It estimates the residual scale instead of trusting the
        // replicate variances, which two replicates per condition estimate poorly.
        let p = (dof1 > 0).then(|| {
            let f = drop / (chi2_1 / dof1 as f64).max(1e-300);
            FisherSnedecor::new(1.0, dof1 as f64).map_or(f64::NAN, |d| 1.0 - d.cdf(f))
        });
        // AIC with the residual scale estimated: N ln(chi2 / N) + 2 k.
        let npts = points.len() as f64;
        let delta_ic = npts * (chi2_1.max(1e-300) / chi2_m0.max(1e-300)).ln() + 2.0;
        let mut params = refit_params(&x1[..nref]);
        let xe = x1[nref];
        match span {
            Some((cur, probe)) => {
                params.insert(
                    e.parameter.as_ref().expect("continuous").name.into(),
                    serde_json::json!(round_sig(cur + xe * (probe - cur))),
                );
            }
            _ => {
                params.insert("variant".into(), serde_json::json!(e.variant_label(model)));
            }
        }
        let signature = points
            .iter()
            .zip(s1.dirs.last().expect("effect direction"))
            .map(|(pt, d)| (pt.c, pt.r, *d))
            .collect();
        // Naming guards: no response made worse, no parameter fitted at its bound.
        let after = chi2_of(&s1, &x1);
        let worsens: Vec<String> = responses_made_worse(&chi2_before, &after)
            .iter()
            .map(|r| r.column().to_string())
            .collect();
        let at_bound = match bounds[nref] {
            Some((lo, hi)) => {
                let tol = 1e-6 * (hi - lo).abs().max(1e-12);
                (xe - lo).abs() <= tol || (xe - hi).abs() <= tol
            }
            None => false,
        };
        results.push(CandidateResult {
            effect: e.name.into(),
            parameters: params,
            chi2_per_dof: (dof1 > 0).then(|| chi2_1 / dof1 as f64),
            chi2: chi2_1,
            delta_ic,
            p_value: p,
            significant: dof1 > 0
                && p.is_some_and(|p| p < alpha)
                && delta_ic < 0.0
                && worsens.is_empty()
                && !at_bound,
            signature,
            held_out_chi2_per_point: held_out(&s1, &start1, &bounds),
            chi2_by_response: by_name(&after),
            worsens,
            at_bound,
        });
        fits.push(x1);
    }

    // Name.
    let best = results
        .iter()
        .enumerate()
        .filter(|(_, r)| r.significant)
        .min_by(|a, b| a.1.chi2.total_cmp(&b.1.chi2))
        .map(|(i, _)| i);
    let ambiguous: Vec<usize> = match best {
        Some(b) => (0..results.len())
            .filter(|&i| {
                i != b && results[i].significant && results[i].chi2 - results[b].chi2 < 2.0
            })
            .collect(),
        None => Vec::new(),
    };
    // The discriminating measurement: where two tied models' fitted predictions differ most
    // in units of the simulation uncertainty of a difference of two means.
    let suggest = |a: usize, b: usize| -> serde_json::Value {
        let pred = |k: usize, c: usize, r: Response| -> f64 {
            let x = &fits[k];
            let mut y = base.mean(c, r);
            for (j, xj) in x.iter().enumerate() {
                let v: &VariantRuns = if j < nref {
                    &dir_runs[j]
                } else {
                    &cand_runs[k]
                };
                y += xj * (v.mean(c, r) - reference.mean(c, r));
            }
            y
        };
        let mut bestp = (0usize, Response::ReposeAngleDeg, -1.0, 0.0, 0.0);
        for c in 0..nc {
            for r in Response::ALL {
                let (ya, yb) = (pred(a, c, r), pred(b, c, r));
                let s = (2.0 * var_mean(c, r)).sqrt().max(1e-12);
                let score = (ya - yb).abs() / s;
                if score > bestp.2 {
                    bestp = (c, r, score, ya, yb);
                }
            }
        }
        let (c, r, score, ya, yb) = bestp;
        let cond = &meas.conditions[c].condition;
        serde_json::json!({
            "test": "repose_lift",
            "lift_speed_mm_s": cond.lift_speed_mm_s,
            "cylinder_diameter_mm": cond.cylinder_diameter_mm,
            "fill_count": cond.fill_count,
            "response": r.column(),
            "predictions": { results[a].effect.clone(): ya, results[b].effect.clone(): yb },
            "difference_in_sigma": score,
            "why": format!("the fitted {} and {} models differ most here: measure {} at {} with more replicates", results[a].effect, results[b].effect, r.column(), cond.label()),
        })
    };
    let suggested = match (best, ambiguous.first()) {
        (Some(b), Some(&o)) => Some(suggest(b, o)),
        (None, _) if results.len() >= 2 => {
            // Nothing significant: the two best candidates, to tell what would separate them.
            let mut order: Vec<usize> = (0..results.len()).collect();
            order.sort_by(|a, b| results[*a].chi2.total_cmp(&results[*b].chi2));
            Some(suggest(order[0], order[1]))
        }
        _ => None,
    };

    // Add and show the gap shrink.
    let (augmented, named) = match best {
        Some(b) => {
            let e = &cands[b];
            let x1 = &fits[b];
            let mut cfg = model.clone();
            for (((path, _), (cur, probe)), xj) in opt.refit.iter().zip(&dir_values).zip(x1) {
                cfg = cfg.with_model_parameter(path, round_sig(cur + xj * (probe - cur)))?;
            }
            cfg = match e.span(model) {
                Some((cur, probe)) => e.apply(&cfg, round_sig(cur + x1[nref] * (probe - cur)))?,
                None => e.apply(&cfg, 0.0)?,
            };
            (Some(cfg), Some(e.name.to_string()))
        }
        None => (None, None),
    };
    let (gap_after, res_after) = match &augmented {
        Some(cfg) => {
            crate::util::write_atomically(
                &opt.report_dir.join("model_augmented.toml"),
                format!(
                    "# gpudem diagnose: the model of {} with the effect `{}` added (fitted) and the calibrated parameters refitted with it.\n{}",
                    model.source,
                    named.as_deref().unwrap_or(""),
                    toml::to_string(cfg.scene())?
                )
                .as_bytes(),
            )?;
            let after = simulate_variant("augmented", cfg, meas, opt, 0)?;
            simulations += per_variant;
            let ra = residuals(&after, &var_mean);
            (gap(&ra, nref + 1), ra)
        }
        None => (gap_before.clone(), res_before.clone()),
    };
    // Which response carries the gap, and the candidates the naming guards set aside.
    let carrier = gap_before
        .by_response
        .iter()
        .max_by(|a, b| a.1.chi2.total_cmp(&b.1.chi2))
        .map(|(r, g)| {
            format!(
                "the gap is carried by {r}: chi^2 {:.1} of {:.1}",
                g.chi2, gap_before.chi2
            )
        })
        .unwrap_or_default();
    let guarded: Vec<String> = results
        .iter()
        .filter_map(|r| {
            if r.at_bound {
                Some(format!(
                    "{} fitted at a bound of its range (it stands in for something the candidates do not contain)",
                    r.effect
                ))
            } else if !r.worsens.is_empty() {
                Some(format!(
                    "{} would make {} worse",
                    r.effect,
                    r.worsens.join(" and ")
                ))
            } else {
                None
            }
        })
        .collect();
    let guarded = if guarded.is_empty() {
        String::new()
    } else {
        format!("; not named: {}", guarded.join("; "))
    };
    let verdict = match (&named, ambiguous.is_empty()) {
        (Some(n), true) => format!(
            "missing effect: {n} (F-test p = {:.2e}, dAIC = {:.1}); chi^2/dof {:.2} -> {:.2} with it added",
            results[best.expect("named")].p_value.unwrap_or(f64::NAN),
            results[best.expect("named")].delta_ic,
            gap_before.chi2_per_dof.unwrap_or(f64::NAN),
            gap_after.chi2_per_dof.unwrap_or(f64::NAN)
        ),
        (Some(n), false) => format!(
            "ambiguous: {n} explains the gap best, but {} explain(s) it about as well; the suggested measurement tells them apart",
            ambiguous.iter().map(|i| results[*i].effect.clone()).collect::<Vec<_>>().join(", ")
        ),
        (None, _) if recalibration.p_value.is_some_and(|p| p > 0.05) => format!(
            "no missing effect detected: re-calibrating {} alone makes the model consistent (chi^2/dof {:.2}, p = {:.3}); no candidate improves it significantly",
            opt.refit.iter().map(|r| r.0.clone()).collect::<Vec<_>>().join(", "),
            recalibration.chi2_per_dof.unwrap_or(f64::NAN),
            recalibration.p_value.unwrap_or(f64::NAN)
        ),
        (None, _) if dof0 <= 1 => format!(
            "not identifiable: {} measured point(s) leave no degrees of freedom to test a candidate beside {} refitted parameter(s); measure more conditions{}",
            points.len(),
            nref,
            if suggested.is_some() { " (see the suggested measurement)" } else { "" }
        ),
        (None, _) => "a gap remains that no candidate explains significantly: the missing physics is not among the candidates, or the data cannot separate them".into(),
    };
    let verdict = if carrier.is_empty() {
        format!("{verdict}{guarded}")
    } else {
        format!("{verdict} ({carrier}){guarded}")
    };
    let d = Diagnosis {
        named_effect: named,
        ambiguous_with: ambiguous
            .iter()
            .map(|i| results[*i].effect.clone())
            .collect(),
        gap_before,
        gap_after,
        verdict,
        recalibration,
        candidates: results,
        suggested_measurement: suggested,
        residuals_before: res_before,
        residuals_after: res_after,
        measurement_sd,
        simulation_sd: sd.iter().map(|(r, s)| (r.column().into(), *s)).collect(),
        simulation_sd_by_condition: sd_c.iter().map(|((c, r), s)| (*c, *r, *s)).collect(),
        simulation_mean_sd_between_sets: between
            .iter()
            .map(|(r, v)| (r.column().into(), v.sqrt()))
            .collect(),
        simulations,
        wall_time_s: start.elapsed().as_secs_f64(),
    };
    finish(d)
}

pub(crate) fn fmt_opt(v: Option<f64>, prec: usize) -> String {
    v.map_or("n/a".into(), |x| format!("{x:.prec$}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pt(c: usize, m: f64, var_m: f64) -> Point {
        Point {
            c,
            r: Response::ReposeAngleDeg,
            m,
            var_m,
        }
    }

    /// Noise-free data made from known coded values are fitted back exactly; a bound
    /// clamps and the other direction is refitted.
    #[test]
    fn the_surrogate_recovers_known_coded_values_and_respects_bounds() {
        let points: Vec<Point> = (0..4).map(|c| pt(c, 0.0, 1e-4)).collect();
        let base = vec![30.0, 31.0, 29.0, 35.0];
        let d1 = vec![2.0, 2.0, 2.0, 2.0]; // a shift
        let d2 = vec![0.0, 4.0, -3.0, 1.0]; // a pattern
        let truth = [0.7, -0.4];
        let mut pts = points.clone();
        for (i, p) in pts.iter_mut().enumerate() {
            p.m = base[i] + truth[0] * d1[i] + truth[1] * d2[i];
        }
        let s = Surrogate {
            points: &pts,
            base: base.clone(),
            var_sim: vec![1e-4; 4],
            dirs: vec![d1.clone(), d2.clone()],
        };
        let all = |_: usize| true;
        let x = s.fit(&[0.0, 0.0], &[Some((-2.0, 2.0)), Some((-2.0, 2.0))], &all);
        assert!(
            (x[0] - 0.7).abs() < 1e-6 && (x[1] + 0.4).abs() < 1e-6,
            "{x:?}"
        );
        // The 1e-9 ridge moves x by ~1e-9: chi^2 = (1e-9)^2 / 1e-4 per point.
        assert!(s.chi2(&x, &all) < 1e-10);
        // With x2 bounded to [0, 1], it sits at 0 and x1 is the weighted mean shift.
        let x = s.fit(&[0.0, 0.0], &[Some((-2.0, 2.0)), Some((0.0, 1.0))], &all);
        assert_eq!(x[1], 0.0);
        let mean_shift: f64 = (0..4).map(|i| (pts[i].m - base[i]) / 2.0).sum::<f64>() / 4.0;
        assert!((x[0] - mean_shift).abs() < 1e-6, "{} vs {mean_shift}", x[0]);
    }

    /// The effective variance of y_base + x (y_probe - y_ref): var_m + var_sim (1 + 2 x^2)
    /// for one direction (worked by hand: Var(y_base) + x^2 Var(y_probe) + x^2 Var(y_ref)).
    #[test]
    fn the_effective_variance_counts_every_simulated_mean_once() {
        let pts = vec![pt(0, 0.0, 0.25)];
        let s = Surrogate {
            points: &pts,
            base: vec![0.0],
            var_sim: vec![4.0],
            dirs: vec![vec![1.0]],
        };
        let want = (0.25f64 + 4.0 * (1.0 + 2.0 * 0.5 * 0.5)).sqrt();
        assert!((s.sigma(0, &[0.5]) - want).abs() < 1e-12);
    }

    #[test]
    fn a_response_is_made_worse_only_beyond_the_noise_of_its_chi2() {
        use Response::*;
        let m = |a: f64, na: usize, d: f64, nd: usize| {
            BTreeMap::from([(ReposeAngleDeg, (a, na)), (BulkDensityKgM3, (d, nd))])
        };
        // Issue 19's case: bulk density explained, the angles pushed from chi^2 2 to 30 on
        // 3 points (2 sqrt(6) = 4.9 allowed, and above 3): the angle is made worse.
        assert_eq!(
            responses_made_worse(&m(2.0, 3, 300.0, 3), &m(30.0, 3, 5.0, 3)),
            vec![ReposeAngleDeg]
        );
        // A rise within the noise, or one that stays below the expectation, is not.
        assert!(responses_made_worse(&m(2.0, 3, 300.0, 3), &m(6.5, 3, 5.0, 3)).is_empty());
        assert!(responses_made_worse(&m(0.1, 8, 9.0, 8), &m(7.9, 8, 9.0, 8)).is_empty());
        // A response without points is never made worse.
        assert!(responses_made_worse(&m(0.0, 0, 1.0, 2), &m(50.0, 0, 1.0, 2)).is_empty());
    }

    #[test]
    fn pooled_sd_and_rounding_are_the_textbook_ones() {
        // Groups {1, 3} and {2, 4, 6}: SS = 2 + 8 = 10 on 1 + 2 = 3 dof.
        let (a, b) = (vec![1.0, 3.0], vec![2.0, 4.0, 6.0]);
        let (sd, dof) = pooled_sd(&[&a, &b]).expect("pooled");
        assert_eq!(dof, 3);
        assert!((sd - (10.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert_eq!(round_sig(123_456.7), 123_500.0);
        assert_eq!(round_sig(0.534_87), 0.5349);
        // chi^2 = 3.84 on 1 dof is the 5 % point.
        assert!((chi2_p(3.841_458_82, 1).unwrap() - 0.05).abs() < 1e-6);
    }
}
