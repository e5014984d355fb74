//! `gpudem calibrate`: the paper's calibration chain as one headless, resumable job, against
//! one response (the repose angle) or several (`calibration.responses`: the angle and the
//! bulk density, the latter from the bulk-density test of `calibration.bulk_density_rig`).
//!
//! 1. Screening: Plackett-Burman (12 runs + a centre run) over the config's factors, with
//!    dummy factors; a linear model per response; significant factors: p < 0.05 against the
//!    residual (dummies and curvature pooled) for any response; if fewer than two pass, the
//!    three with the largest contribution (% of the sum of squares, the largest over the
//!    responses); at most three (the CCD's size). The others stay at the config's values.
//! 2. Steepest ascent: five points along the significant factors from coded -1 to +1, each
//!    factor moving in the direction that brings the responses toward their targets: the
//!    sign of sum_r (T_r - y_r) / T_r^2 x effect_r (the descent direction of the summed
//!    squared relative errors; one response: the effect's sign times the sign of T - y at
//!    the centre). The point with the smallest root-mean-square relative error and its
//!    neighbours on the path become the -1 / +1 levels of the next stage.
//! 3. Rotatable central composite design (alpha = (2^k)^(1/4), 9 centre points with
//!    different factory seeds, so pure error is real); a quadratic model per response, ANOVA.
//! 4. Optimisation inside the cube (coded +-1): one response, the point of the level set
//!    prediction = target closest to the design centre; several, Derringer-Suich
//!    desirability (each response's target goal, equal importances, the overall D their
//!    geometric mean), and where the targets' level sets cross, the crossing closest to
//!    the centre.
//! 5. Verification: 4 runs at the optimum with other seeds, every response against its
//!    measured value and its prediction.
//!
//! Each stage judges its own evidence (`evidence` in `calibration.json`, a line per check in
//! `report.md`, failed checks printed as warnings): the screening, whether any factor has
//! p < 0.05 (else the dummies' share of the sum of squares is given: the ranking may be
//! noise); the steepest path, whether its best step improves on the screening's centre run
//! and lies inside the path; the CCD, whether each surface is supported (model p < 0.05
//! and predicted R^2 > 0). An unsupported surface is acted on: the CCD is replicated with
//! new seeds and refitted on every replicate's runs, while some unsupported response's
//! pure-error standard error per design point (s_pe / sqrt(replicates)) is above its target
//! (1 deg, 10 kg/m^3), up to `calibration.max_ccd_replicates` (default 2). The optimum,
//! whether it lies inside the cube; the verification, whether each response's mean lies in
//! the surface's 95 % prediction interval for the mean of 4 runs, and whether the measured
//! value lies in the runs' 95 % t interval.
//!
//! The runs go through [`runner`]: recorded as they finish, resumed, failed runs rerun once.

pub mod runner;

pub use runner::{
    CalibrateOptions, GpuEngine, MAX_BATCH_SPHERES, PlannedRun, RunRecord, run_planned,
};

use crate::config::{Config, Factor, ResponseKind};
use crate::doe::analysis::{Analysis, AnalysisRequest, Table, Units, analyze};
use crate::doe::design::{self, Alpha, coded_to_actual};
use crate::doe::model::ModelSpec;
use crate::doe::optimize::{Goal, JointGoal, OptimizeRequest, optimize, optimize_joint};
use runner::{Job, Store, run_stage};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The quick profile's scene: the config with the one quick rig of
/// [`crate::scene::quick`] (100 seeds, 16.3 mm x 48.5 mm), so that the chain fits on 2
/// cores. A bulk-density rig is kept as configured.
pub fn quick_scene(cfg: &Config) -> Result<Config, crate::config::ConfigError> {
    cfg.modified(crate::scene::quick::apply)
}

/// Runs of the Plackett-Burman screening (12 + a centre run), the steepest path and the
/// verification; the CCD adds [`ccd_runs`] of the factors the screening keeps.
pub const FIXED_RUNS: usize = 13 + 5 + 4;

/// Runs of the rotatable CCD over `k` factors: 2^k corners, 2k axial points, 9 centres.
pub fn ccd_runs(k: usize) -> usize {
    (1 << k) + 2 * k + 9
}

/// How many simulations the chain runs for `cfg`: (fewest, most). Fewest: the screening
/// keeps two factors and the CCD runs once; most: three factors and
/// `calibration.max_ccd_replicates` replicates of the CCD. Each design point runs the
/// bulk-density test too when `calibration.bulk_density_rig` is given.
pub fn planned_runs(cfg: &Config) -> (usize, usize) {
    let cal = &cfg.scene().calibration;
    let k_max = cal.factors.len().min(3);
    let per_point = 1 + usize::from(bulk_rig_runs(cfg));
    let reps = cal.max_ccd_replicates.max(1) as usize;
    (
        per_point * (FIXED_RUNS + ccd_runs(2.min(k_max))),
        per_point * (FIXED_RUNS + reps * ccd_runs(k_max)),
    )
}

fn bulk_rig_runs(cfg: &Config) -> bool {
    let cal = &cfg.scene().calibration;
    cal.bulk_density_rig.is_some() && cal.responses.contains(&ResponseKind::BulkDensity)
}

/// The goal margin of a response: how far beyond the observed range (and the target) the
/// desirability limits reach, in the response's unit. 1 deg for the angle (the replicate
/// spread of one view is ~2.6 deg); 10 kg/m^3 (2 % of the paper's 513) for bulk density.
fn goal_margin(r: ResponseKind) -> f64 {
    match r {
        ResponseKind::ReposeAngle => 1.0,
        ResponseKind::BulkDensity => 10.0,
    }
}

/// Everything `calibration.json` holds.
#[derive(Debug, Clone, Serialize)]
pub struct CalibrationReport {
    /// Final parameters (actual units), by config path.
    pub final_parameters: BTreeMap<String, f64>,
    /// Verification.
    pub verification: Verification,
    /// Stages, as JSON values (designs, responses, analyses, decisions).
    pub stages: Vec<serde_json::Value>,
    /// Target angle, degrees (`measured.repose_angle_deg`).
    pub target_angle_deg: f64,
    /// The responses calibrated against, with their targets (measured values), by name.
    pub targets: BTreeMap<String, f64>,
    /// How the bulk density was measured in the runs.
    pub bulk_density_method: String,
    /// Each stage's judgement of its own evidence (see the module docs).
    pub evidence: Vec<Evidence>,
    /// The evidence checks that failed, as sentences (also printed by the CLI).
    pub warnings: Vec<String>,
    /// Wall time, s.
    pub wall_time_s: f64,
}

/// Verification runs at the optimum.
#[derive(Debug, Clone, Serialize)]
pub struct Verification {
    /// Mean angle, degrees.
    pub mean_angle_deg: f64,
    /// Standard deviation, degrees.
    pub std_angle_deg: f64,
    /// |mean angle - measured| / measured, %.
    pub relative_error_percent: f64,
    /// Mean bulk density, kg/m^3 (see `bulk_density_method`).
    pub bulk_density_kg_m3: f64,
    /// The angles.
    pub angles_deg: Vec<f64>,
    /// Every calibrated response against its measured value and its prediction.
    pub responses: Vec<ResponseCheck>,
}

/// One response at the verified optimum.
#[derive(Debug, Clone, Serialize)]
pub struct ResponseCheck {
    /// The response (`repose_angle`, `bulk_density`).
    pub response: String,
    /// Unit.
    pub unit: String,
    /// Measured value (the target).
    pub measured: f64,
    /// The surface's prediction at the optimum.
    pub predicted: f64,
    /// Mean over the verification runs.
    pub mean: f64,
    /// Their standard deviation.
    pub std: f64,
    /// |mean - measured| / measured, %.
    pub relative_error_percent: f64,
    /// The runs' values.
    pub values: Vec<f64>,
}

/// One stage's judgement of its own evidence.
#[derive(Debug, Clone, Serialize)]
pub struct Evidence {
    /// Stage (`screening`, `steepest_ascent`, `ccd`, `optimisation`, `verification`).
    pub stage: String,
    /// What was checked.
    pub check: String,
    /// Whether the evidence passed.
    pub passed: bool,
    /// The figures behind it, and what the chain did about a failure.
    pub detail: String,
}

/// The responses of one design point: the lifting-cylinder run, the bulk-density run
/// (when the chain runs one) and the calibrated responses' values in order.
#[derive(Debug, Clone, Serialize)]
struct Point {
    run: RunRecord,
    #[serde(skip_serializing_if = "Option::is_none")]
    bulk_run: Option<RunRecord>,
    #[serde(skip)]
    values: Vec<f64>,
}

/// The optimisation's result.
struct Optimum {
    /// Factor values, actual units, by symbol.
    actual: BTreeMap<String, f64>,
    /// Coded values, in the chosen factors' order.
    coded: Vec<f64>,
    /// Predicted responses there.
    predicted: Vec<f64>,
}

/// What the screening decided.
struct Screening {
    chosen: Vec<String>,
    /// Effects per response (same order as the chain's responses).
    effects: Vec<Vec<crate::doe::analysis::Effect>>,
    /// The responses at the design centre.
    centre: Vec<f64>,
}

/// The chain's state: the config, the responses, the store and the report being written.
struct Chain<'a> {
    cfg: &'a Config,
    bulk_cfg: Option<Config>,
    responses: Vec<ResponseKind>,
    targets: Vec<f64>,
    store: Store,
    opt: &'a CalibrateOptions<'a>,
    charts: PathBuf,
    md: String,
    stages: Vec<serde_json::Value>,
    evidence: Vec<Evidence>,
}

fn fmt_list(v: &[f64], digits: usize) -> String {
    v.iter()
        .map(|a| format!("{a:.digits$}"))
        .collect::<Vec<_>>()
        .join(", ")
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let std = if v.len() > 1 {
        (v.iter().map(|a| (a - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
    } else {
        0.0
    };
    (mean, std)
}

/// Per factor: (low, high) in actual units.
type Ranges = Vec<(f64, f64)>;

/// The CCD range of one factor, in actual units: `range` (the steepest path's) where its
/// axial points (centre +- `alpha` half-widths) stay inside `limits` (the factor's
/// screening range, the region the paper's Tables 6-7 call plausible), else narrowed and
/// moved inward until they do (an inscribed CCD: the axial points at the limits at most).
/// A rotatable CCD's axial points leave its cube by alpha = 1.68 (3 factors); around a
/// centre near a limit they could reach values the material cannot take or the explicit
/// integration cannot bear (a seed-seed restitution of 0.015 blew up a bulk run at 77 m/s).
pub fn inscribed_range(range: (f64, f64), limits: (f64, f64), alpha: f64) -> (f64, f64) {
    let (lo, hi) = (limits.0.min(limits.1), limits.0.max(limits.1));
    let mut h = (range.1 - range.0).abs() / 2.0;
    let mut c = (range.0 + range.1) / 2.0;
    if c - alpha * h >= lo && c + alpha * h <= hi {
        return range;
    }
    h = h.min((hi - lo) / (2.0 * alpha));
    c = c.clamp(lo + alpha * h, hi - alpha * h);
    (c - h, c + h)
}

impl<'a> Chain<'a> {
    /// Record a stage's judgement of its evidence, in the report and the JSON.
    fn judge(&mut self, stage: &str, check: &str, passed: bool, detail: String) {
        self.md.push_str(&format!(
            "- Evidence ({check}): **{}**: {detail}\n",
            if passed { "passed" } else { "FAILED" }
        ));
        self.evidence.push(Evidence {
            stage: stage.into(),
            check: check.into(),
            passed,
            detail,
        });
    }

    fn jobs(
        &self,
        coded: &[Vec<f64>],
        factors: &[&Factor],
        ranges: &[(f64, f64)],
        seed0: u64,
    ) -> Vec<Job> {
        coded
            .iter()
            .enumerate()
            .map(|(i, c)| Job {
                cfg: None,
                index: i,
                factors: factors
                    .iter()
                    .zip(c)
                    .zip(ranges)
                    .map(|((f, v), r)| (f.symbol.clone(), coded_to_actual(*v, r.0, r.1)))
                    .collect(),
                seed: self.cfg.scene().simulation.seed + seed0 + i as u64,
            })
            .collect()
    }

    /// Run a stage's design points: the lifting-cylinder runs, then (when configured) the
    /// bulk-density runs of the same points as stage `<stage>_bulk`.
    fn run_points(&self, stage: &str, jobs: &[Job]) -> anyhow::Result<Vec<Point>> {
        let runs = run_stage(self.cfg, stage, jobs, &self.store, self.opt)?;
        let bulk_runs = match &self.bulk_cfg {
            Some(b) => Some(run_stage(
                b,
                &format!("{stage}_bulk"),
                jobs,
                &self.store,
                self.opt,
            )?),
            None => None,
        };
        Ok(runs
            .into_iter()
            .enumerate()
            .map(|(i, run)| {
                let bulk_run = bulk_runs.as_ref().map(|b| b[i].clone());
                let values = self
                    .responses
                    .iter()
                    .map(|r| match r {
                        ResponseKind::ReposeAngle => run.angle_deg.unwrap_or(f64::NAN),
                        ResponseKind::BulkDensity => bulk_run
                            .as_ref()
                            .unwrap_or(&run)
                            .bulk_density_kg_m3
                            .unwrap_or(f64::NAN),
                    })
                    .collect();
                Point {
                    run,
                    bulk_run,
                    values,
                }
            })
            .collect())
    }

    /// The design table of `points`: the coded factors, then one column per response.
    fn table(&self, points: &[Point], names: &[String], coded: &[Vec<f64>]) -> Table {
        let mut cols = names.to_vec();
        cols.extend(self.responses.iter().map(|r| r.column().to_string()));
        Table {
            names: cols,
            rows: points
                .iter()
                .zip(coded)
                .map(|(p, c)| c.iter().chain(&p.values).cloned().collect())
                .collect(),
            file: "calibration".into(),
        }
    }

    fn response_header(&self) -> String {
        self.responses
            .iter()
            .map(|r| format!("{} ({})", r.column(), r.unit()))
            .collect::<Vec<_>>()
            .join(" | ")
    }

    fn relative_errors(&self, values: &[f64]) -> Vec<f64> {
        values
            .iter()
            .zip(&self.targets)
            .map(|(y, t)| 100.0 * (y - t).abs() / t)
            .collect()
    }

    /// Root mean square of the responses' relative errors, %.
    fn combined_error(&self, values: &[f64]) -> f64 {
        let e = self.relative_errors(values);
        (e.iter().map(|x| x * x).sum::<f64>() / e.len() as f64).sqrt()
    }

    fn screening(&mut self) -> anyhow::Result<Screening> {
        let s = self.cfg.scene();
        let factors: Vec<&Factor> = s.calibration.factors.iter().collect();
        let symbols: Vec<String> = factors.iter().map(|f| f.symbol.clone()).collect();
        let k = factors.len();
        let pb = design::plackett_burman(12, (k + s.calibration.dummies.len()).min(11), false, 1)?;
        let names: Vec<String> = symbols
            .iter()
            .cloned()
            .chain(s.calibration.dummies.iter().cloned())
            .collect();
        // The design holds the real factors and as many dummies as fit its 11 columns.
        let used_names: Vec<String> = names[..pb.runs[0].len()].to_vec();
        let real_coded: Vec<Vec<f64>> = pb.runs.iter().map(|r| r[..k].to_vec()).collect();
        let ranges: Vec<(f64, f64)> = factors.iter().map(|f| (f.low, f.high)).collect();
        let jobs = self.jobs(&real_coded, &factors, &ranges, 0);
        let points = self.run_points("screening", &jobs)?;
        let t = self.table(&points, &used_names, &pb.runs);
        let mut analyses = Vec::new();
        for r in &self.responses {
            let an = analyze(
                &t,
                &AnalysisRequest {
                    model: ModelSpec::Linear,
                    response: Some(r.column().into()),
                    factors: Some(symbols.clone()),
                    dummies: used_names[k..].to_vec(),
                    units: Units::Coded,
                    ranges: BTreeMap::new(),
                    stepwise_alpha: None,
                },
            )?;
            let file = match r {
                ResponseKind::ReposeAngle => "screening_pareto.png".to_string(),
                other => format!("screening_pareto_{}.png", other.column()),
            };
            crate::doe::charts::pareto(&an, &self.charts.join(file))?;
            analyses.push(an);
        }
        let effects: Vec<Vec<_>> = analyses
            .iter()
            .map(|a| a.effects.clone().unwrap_or_default())
            .collect();
        // Each real factor's largest contribution over the responses, and whether it is
        // significant for any.
        let mut ranked: Vec<(String, f64, bool)> = symbols
            .iter()
            .map(|f| {
                let of = |e: &Vec<crate::doe::analysis::Effect>| {
                    e.iter().find(|x| &x.factor == f && !x.dummy).cloned()
                };
                let contrib = effects
                    .iter()
                    .filter_map(of)
                    .map(|e| e.contribution_percent)
                    .fold(0.0, f64::max);
                let sig = effects
                    .iter()
                    .filter_map(of)
                    .any(|e| e.p.is_some_and(|p| p < 0.05));
                (f.clone(), contrib, sig)
            })
            .collect();
        ranked.sort_by(|a, b| b.1.total_cmp(&a.1));
        let mut chosen: Vec<String> = ranked.iter().filter(|r| r.2).map(|r| r.0.clone()).collect();
        let rule = if chosen.len() < 2 {
            chosen = ranked.iter().take(3).map(|r| r.0.clone()).collect();
            "fewer than two factors had p < 0.05: the three with the largest contribution"
        } else {
            chosen.truncate(3);
            "factors with p < 0.05 against the residual (dummies and curvature pooled) for any response, at most the three with the largest contribution"
        };
        let md = &mut self.md;
        md.push_str("## 1. Plackett-Burman screening\n\n| run | ");
        md.push_str(&used_names.join(" | "));
        md.push_str(&format!(
            " | {} |\n|",
            self.responses
                .iter()
                .map(|r| format!("{} ({})", r.column(), r.unit()))
                .collect::<Vec<_>>()
                .join(" | ")
        ));
        md.push_str(&"---|".repeat(used_names.len() + 1 + self.responses.len()));
        md.push('\n');
        for (i, (p, c)) in points.iter().zip(&pb.runs).enumerate() {
            md.push_str(&format!(
                "| {} | {} | {} |\n",
                i + 1,
                c.iter()
                    .map(|v| format!("{v:+.0}"))
                    .collect::<Vec<_>>()
                    .join(" | "),
                p.values
                    .iter()
                    .map(|v| format!("{v:.2}"))
                    .collect::<Vec<_>>()
                    .join(" | ")
            ));
        }
        for (r, eff) in self.responses.iter().zip(&effects) {
            md.push_str(&format!(
                "\nEffects on {} ({}):\n\n| factor | effect | SS | contribution % | rank | p |\n|---|---|---|---|---|---|\n",
                r.column(),
                r.unit()
            ));
            for e in eff {
                md.push_str(&format!(
                    "| {}{} | {:.3} | {:.3} | {:.1} | {} | {} |\n",
                    e.factor,
                    if e.dummy { " (dummy)" } else { "" },
                    e.effect,
                    e.ss,
                    e.contribution_percent,
                    e.rank.map(|r| r.to_string()).unwrap_or("-".into()),
                    e.p.map(|p| format!("{p:.4}")).unwrap_or("-".into())
                ));
            }
        }
        md.push_str(&format!("\nDecision: significant factors **{}** ({rule}). The others stay at the config's values. Charts: `charts/screening_pareto*.png`.\n\n", chosen.join(", ")));
        let significant = ranked.iter().filter(|r| r.2).count();
        let dummy_share: Vec<String> = self
            .responses
            .iter()
            .zip(&effects)
            .map(|(r, e)| {
                let d: f64 = e
                    .iter()
                    .filter(|x| x.dummy)
                    .map(|x| x.contribution_percent)
                    .sum();
                format!("{}: {d:.1} %", r.column())
            })
            .collect();
        self.judge(
            "screening",
            "a factor stands out from the noise",
            significant > 0,
            if significant > 0 {
                format!("{significant} factor(s) with p < 0.05")
            } else {
                format!(
                    "no factor has p < 0.05 for any response; the dummy columns (pure noise) carry {} of the sum of squares, so the ranking of the factors kept may be noise",
                    dummy_share.join(", ")
                )
            },
        );
        self.md.push('\n');
        let centre = points
            .last()
            .map(|p| p.values.clone())
            .unwrap_or_else(|| analyses.iter().map(|a| a.mean).collect());
        let per_response: Vec<_> = self
            .responses
            .iter()
            .zip(&effects)
            .zip(&analyses)
            .map(|((r, e), a)| serde_json::json!({"response": r.name(), "effects": e, "anova": a.anova}))
            .collect();
        // (`effects` and `anova` of the first response at the top level, as before.)
        self.stages.push(serde_json::json!({"stage": "screening", "runs": points, "effects": effects[0], "anova": analyses[0].anova, "responses": per_response, "significant": chosen, "rule": rule}));
        Ok(Screening {
            chosen,
            effects,
            centre,
        })
    }

    /// The steepest path; returns the next stage's (low, high) per chosen factor.
    fn steepest(&mut self, sc: &Screening) -> anyhow::Result<Vec<(f64, f64)>> {
        let sel = self.selected(&sc.chosen);
        let dir: Vec<f64> = sel
            .iter()
            .map(|f| {
                let pull: f64 = sc
                    .effects
                    .iter()
                    .zip(&sc.centre)
                    .zip(&self.targets)
                    .map(|((eff, c), t)| {
                        let e = eff
                            .iter()
                            .find(|e| e.factor == f.symbol)
                            .map(|e| e.effect)
                            .unwrap_or(1.0);
                        (t - c) / (t * t) * e
                    })
                    .sum();
                pull.signum()
            })
            .collect();
        let path_coded: Vec<Vec<f64>> = (0..5)
            .map(|i| dir.iter().map(|d| d * (-1.0 + 0.5 * i as f64)).collect())
            .collect();
        let full: Vec<(f64, f64)> = sel.iter().map(|f| (f.low, f.high)).collect();
        let jobs = self.jobs(&path_coded, &sel, &full, 100);
        let points = self.run_points("steepest", &jobs)?;
        let errs: Vec<f64> = points
            .iter()
            .map(|p| self.combined_error(&p.values))
            .collect();
        let best = (0..errs.len())
            .min_by(|&a, &b| errs[a].total_cmp(&errs[b]))
            .expect("five points");
        let (lo_i, hi_i) = (best.saturating_sub(1), (best + 1).min(4));
        let (lo_i, hi_i) = if lo_i == hi_i { (0, 1) } else { (lo_i, hi_i) };
        let ranges: Vec<(f64, f64)> = sel
            .iter()
            .map(|f| {
                let (a, b) = (jobs[lo_i].factors[&f.symbol], jobs[hi_i].factors[&f.symbol]);
                (a.min(b), a.max(b))
            })
            .collect();
        let header = self.response_header();
        let error_name = if self.responses.len() > 1 {
            "rms relative error %"
        } else {
            "relative error %"
        };
        let md = &mut self.md;
        md.push_str("## 2. Steepest ascent\n\n| step | ");
        md.push_str(&sc.chosen.join(" | "));
        md.push_str(&format!(" | {header} | {error_name} |\n|"));
        md.push_str(&"---|".repeat(sc.chosen.len() + 2 + self.responses.len()));
        md.push('\n');
        for (i, p) in points.iter().enumerate() {
            md.push_str(&format!(
                "| {} | {} | {} | {:.2} |\n",
                i + 1,
                sel.iter()
                    .map(|f| format!("{:.4}", p.run.factors[&f.symbol]))
                    .collect::<Vec<_>>()
                    .join(" | "),
                p.values
                    .iter()
                    .map(|v| format!("{v:.2}"))
                    .collect::<Vec<_>>()
                    .join(" | "),
                errs[i]
            ));
        }
        md.push_str(&format!(
            "\nDecision: step {} is closest to the target{}; the next stage's range is steps {}-{}: {}.\n\n",
            best + 1,
            if self.responses.len() > 1 { "s (smallest rms relative error)" } else { "" },
            lo_i + 1,
            hi_i + 1,
            sel.iter().zip(&ranges).map(|(f, r)| format!("{} in [{:.4}, {:.4}]", f.symbol, r.0, r.1)).collect::<Vec<_>>().join(", ")
        ));
        let centre_err = self.combined_error(&sc.centre);
        self.judge(
            "steepest_ascent",
            "the path improves on the design centre",
            errs[best] < centre_err,
            format!(
                "best step {:.2} % against {centre_err:.2} % at the screening's centre run",
                errs[best]
            ),
        );
        self.judge(
            "steepest_ascent",
            "the best step lies inside the path",
            best != 0 && best != 4,
            if best == 0 || best == 4 {
                format!("the best step is step {} (an end of the path): the target may lie beyond the factors' ranges, and the next stage's range is the end's neighbours", best + 1)
            } else {
                format!("step {} of 5", best + 1)
            },
        );
        self.md.push('\n');
        steepest_chart(&errs, &self.charts.join("steepest_errors.png"))?;
        self.stages.push(serde_json::json!({"stage": "steepest_ascent", "runs": points, "relative_error_percent": errs, "best_step": best + 1, "ranges": ranges}));
        Ok(ranges)
    }

    fn selected(&self, chosen: &[String]) -> Vec<&'a Factor> {
        let cfg: &'a Config = self.cfg;
        chosen
            .iter()
            .map(|c| {
                cfg.scene()
                    .calibration
                    .factors
                    .iter()
                    .find(|f| &f.symbol == c)
                    .expect("a chosen factor is a factor")
            })
            .collect()
    }

    /// The CCD over the chosen factors in `ranges`: one quadratic model per response.
    /// Quadratic fits of every response to `points` (coded design `coded`).
    fn fit_surfaces(
        &self,
        points: &[Point],
        chosen: &[String],
        coded: &[Vec<f64>],
        ranges: &[(f64, f64)],
    ) -> anyhow::Result<Vec<Analysis>> {
        let t = self.table(points, chosen, coded);
        self.responses
            .iter()
            .map(|r| {
                Ok(analyze(
                    &t,
                    &AnalysisRequest {
                        model: ModelSpec::Quadratic,
                        response: Some(r.column().into()),
                        factors: Some(chosen.to_vec()),
                        dummies: vec![],
                        units: Units::Coded,
                        ranges: chosen.iter().cloned().zip(ranges.iter().cloned()).collect(),
                        stepwise_alpha: None,
                    },
                )?)
            })
            .collect()
    }

    /// The CCD over the chosen factors in `ranges`, replicated (new seeds) while a
    /// response's surface is not supported and its pure-error standard error per design
    /// point is above the response's target, up to `calibration.max_ccd_replicates`:
    /// one quadratic model per response, fitted to every replicate's runs.
    /// Returns the surfaces and the ranges they were fitted in: the steepest path's ranges,
    /// narrowed where an axial point would leave a factor's screening range
    /// ([`inscribed_range`]).
    fn ccd(
        &mut self,
        chosen: &[String],
        ranges: &[(f64, f64)],
    ) -> anyhow::Result<(Vec<Analysis>, Ranges)> {
        let sel = self.selected(chosen);
        let ccd = design::central_composite(sel.len(), Alpha::Rotatable, 9)?;
        let max_reps = self.cfg.scene().calibration.max_ccd_replicates.max(1);
        let alpha = ccd.alpha.unwrap_or(1.0);
        self.md.push_str(&format!(
            "## 3. Rotatable central composite design (alpha {alpha:.4}, 9 centre points with different seeds)\n\n"
        ));
        let mut inscribed = Vec::new();
        for (f, r) in sel.iter().zip(ranges) {
            let n = inscribed_range(*r, (f.low, f.high), alpha);
            if n != *r {
                self.md.push_str(&format!(
                    "- {}: the steepest path's range [{:.4}, {:.4}] would put an axial point at {:.4} or {:.4}, outside its screening range [{:.4}, {:.4}]; the design is inscribed there: range [{:.4}, {:.4}], axial points at its screening limits at most.\n",
                    f.symbol,
                    r.0,
                    r.1,
                    (r.0 + r.1) / 2.0 - alpha * (r.1 - r.0) / 2.0,
                    (r.0 + r.1) / 2.0 + alpha * (r.1 - r.0) / 2.0,
                    f.low,
                    f.high,
                    n.0,
                    n.1
                ));
            }
            inscribed.push(n);
        }
        let ranges = &inscribed[..];
        let (mut points, mut coded) = (Vec::new(), Vec::new());
        let mut reps = 0u32;
        let (analyses, verdicts) = loop {
            reps += 1;
            let (stage, seed0) = if reps == 1 {
                ("ccd".to_string(), 200)
            } else {
                (format!("ccd_r{reps}"), 1000 * u64::from(reps) + 200)
            };
            let jobs = self.jobs(&ccd.runs, &sel, ranges, seed0);
            points.extend(self.run_points(&stage, &jobs)?);
            coded.extend(ccd.runs.iter().cloned());
            let analyses = self.fit_surfaces(&points, chosen, &coded, ranges)?;
            // Per response: (supported, standard error of a design point's mean, target).
            let verdicts: Vec<(bool, Option<f64>, f64)> = self
                .responses
                .iter()
                .zip(&analyses)
                .map(|(r, a)| {
                    let supported =
                        a.model_p().is_some_and(|p| p < 0.05) && a.pred_r2.is_some_and(|q| q > 0.0);
                    let se = a.pure_error_sd().map(|sd| sd / f64::from(reps).sqrt());
                    (supported, se, goal_margin(*r))
                })
                .collect();
            let more_would_help = verdicts
                .iter()
                .any(|(ok, se, target)| !ok && se.is_none_or(|e| e > *target));
            if !more_would_help || reps >= max_reps {
                break (analyses, verdicts);
            }
            let why: Vec<String> = self
                .responses
                .iter()
                .zip(&analyses)
                .zip(&verdicts)
                .filter(|(_, v)| !v.0)
                .map(|((r, a), v)| {
                    format!(
                        "{}: model p {}, predicted R^2 {}, standard error per point {} {} {} {}",
                        r.column(),
                        a.model_p().map_or("-".into(), |p| format!("{p:.3}")),
                        a.pred_r2.map_or("-".into(), |q| format!("{q:.2}")),
                        v.1.map_or("-".into(), |e| format!("{e:.2}")),
                        if v.1.is_some_and(|e| e <= v.2) {
                            "<="
                        } else {
                            ">"
                        },
                        v.2,
                        r.unit()
                    )
                })
                .collect();
            self.md.push_str(&format!(
                "Replicate {} of the design follows (new seeds), the surfaces not being supported by {} run(s): {}.\n\n",
                reps + 1,
                points.len(),
                why.join("; ")
            ));
        };
        for ((r, an), &target) in self
            .responses
            .clone()
            .iter()
            .zip(&analyses)
            .zip(&self.targets.clone())
        {
            let tag = match r {
                ResponseKind::ReposeAngle => String::new(),
                other => format!("_{}", other.column()),
            };
            crate::doe::charts::predicted_vs_actual(
                an,
                &self
                    .charts
                    .join(format!("ccd_predicted_vs_actual{tag}.png")),
            )?;
            for i in 0..chosen.len() {
                for j in i + 1..chosen.len() {
                    crate::doe::charts::contour_target(
                        &an.model,
                        i,
                        j,
                        0.0,
                        &an.coded_runs,
                        Some(target),
                        &self
                            .charts
                            .join(format!("ccd_contour{tag}_{}_{}.png", chosen[i], chosen[j])),
                    )?;
                    crate::doe::charts::surface_3d(
                        &an.model,
                        i,
                        j,
                        0.0,
                        Some(target),
                        &self
                            .charts
                            .join(format!("ccd_surface{tag}_{}_{}.png", chosen[i], chosen[j])),
                    )?;
                }
            }
            self.md.push_str(&format!(
                "### {} ({})\n\n```\n{}```\n\n",
                r.column(),
                r.unit(),
                an.to_text()
            ));
        }
        for ((r, an), (supported, se, target)) in
            self.responses.clone().iter().zip(&analyses).zip(&verdicts)
        {
            self.judge(
                "ccd",
                &format!("the {} surface is supported by its runs", r.column()),
                *supported,
                format!(
                    "model p {}, predicted R^2 {}, lack of fit p {}, {} run(s) in {reps} replicate(s), pure-error standard error per design point {} {} (target {target}){}",
                    an.model_p().map_or("-".into(), |p| format!("{p:.4}")),
                    an.pred_r2.map_or("-".into(), |q| format!("{q:.3}")),
                    an.anova.iter().find(|a| a.source == "Lack of Fit").and_then(|a| a.p).map_or("-".into(), |p| format!("{p:.3}")),
                    points.len(),
                    se.map_or("-".into(), |e| format!("{e:.2}")),
                    r.unit(),
                    if *supported {
                        String::new()
                    } else if se.is_some_and(|e| e <= *target) {
                        "; the surface is flat within its noise: more replicates would not change it".into()
                    } else if reps >= max_reps {
                        format!("; still unsupported after calibration.max_ccd_replicates = {max_reps}: the optimum below fits noise as much as the response, and more replicates (or a larger rig) are needed")
                    } else {
                        "; the surface is flat within its noise".into()
                    }
                ),
            );
        }
        self.md.push('\n');
        let per_response: Vec<_> = self
            .responses
            .iter()
            .zip(&analyses)
            .zip(&verdicts)
            .map(|((r, a), v)| serde_json::json!({"response": r.name(), "analysis": a, "supported": v.0, "standard_error_per_point": v.1, "standard_error_target": v.2}))
            .collect();
        self.stages.push(serde_json::json!({"stage": "ccd", "runs": points, "replicates": reps, "analysis": analyses[0], "responses": per_response, "ranges": ranges}));
        Ok((analyses, inscribed))
    }

    /// The optimum (actual units, by symbol) and the predictions there, per response.
    fn optimise(
        &mut self,
        analyses: &[Analysis],
        chosen: &[String],
        ranges: &[(f64, f64)],
    ) -> anyhow::Result<Optimum> {
        let goals: Vec<Goal> = self
            .responses
            .iter()
            .zip(&self.targets)
            .zip(analyses)
            .map(|((r, &target), an)| {
                let (ylo, yhi) = an.model.response_range;
                let m = goal_margin(*r);
                Goal::Target {
                    target,
                    low: ylo.min(target - m),
                    high: yhi.max(target + m),
                    weight_low: 1.0,
                    weight_high: 1.0,
                }
            })
            .collect();
        let req = OptimizeRequest {
            goal: goals[0],
            within: Some(1.0),
            starts: 100,
            seed: self.cfg.scene().simulation.seed,
            prefer: None,
        };
        let joint: Vec<JointGoal> = analyses
            .iter()
            .zip(&goals)
            .map(|(a, g)| JointGoal {
                model: &a.model,
                goal: *g,
                importance: 1.0,
            })
            .collect();
        let (coded, predicted, desirability, rule, json) = if self.responses.len() == 1 {
            let rep = optimize(&analyses[0].model, &req)?;
            (
                rep.chosen.coded.clone(),
                vec![rep.chosen.predicted],
                rep.chosen.desirability,
                rep.rule.clone(),
                serde_json::to_value(&rep)?,
            )
        } else {
            let rep = optimize_joint(&joint, &req)?;
            (
                rep.chosen.coded.clone(),
                rep.chosen.predicted.clone(),
                rep.chosen.desirability,
                rep.rule.clone(),
                serde_json::to_value(&rep)?,
            )
        };
        let optimum: BTreeMap<String, f64> = chosen
            .iter()
            .zip(&coded)
            .zip(ranges)
            .map(|((f, c), r)| (f.clone(), coded_to_actual(*c, r.0, r.1)))
            .collect();
        if self.responses.len() > 1 {
            for i in 0..chosen.len() {
                for j in i + 1..chosen.len() {
                    desirability_chart(
                        &joint,
                        i,
                        j,
                        &coded,
                        &self
                            .charts
                            .join(format!("desirability_{}_{}.png", chosen[i], chosen[j])),
                    )?;
                }
            }
        }
        self.md.push_str(&format!(
            "## 4. Optimisation\n\nPredicted {} at {}; overall desirability {desirability:.4}{}. Rule: {rule}.\n\n",
            self.responses
                .iter()
                .zip(&predicted)
                .map(|(r, p)| format!("{} {p:.3} {}", r.column(), r.unit()))
                .collect::<Vec<_>>()
                .join(", "),
            optimum
                .iter()
                .map(|(k, v)| format!("{k} = {v:.4}"))
                .collect::<Vec<_>>()
                .join(", "),
            if self.responses.len() > 1 {
                " (Derringer-Suich: the geometric mean of the responses' target desirabilities, equal importances; charts `charts/desirability_*.png`)"
            } else {
                ""
            }
        ));
        let edge: Vec<&String> = chosen
            .iter()
            .zip(&coded)
            .filter(|(_, c)| c.abs() > 0.999)
            .map(|(f, _)| f)
            .collect();
        let named = chosen
            .iter()
            .zip(&coded)
            .map(|(f, c)| format!("{f} = {c:+.3}"))
            .collect::<Vec<_>>()
            .join(", ");
        self.judge(
            "optimisation",
            "the optimum lies inside the design region",
            edge.is_empty(),
            if edge.is_empty() {
                format!("coded {named}")
            } else {
                format!(
                    "{} at the edge of the cube (coded {named}): the targets may lie outside the ranges, or the surface's pull toward the edge is noise",
                    edge.iter().map(|f| f.as_str()).collect::<Vec<_>>().join(", ")
                )
            },
        );
        self.md.push('\n');
        self.stages.push(serde_json::json!({"stage": "optimisation", "report": json, "optimum": optimum, "predicted": self.responses.iter().map(|r| r.name()).zip(&predicted).collect::<BTreeMap<_, _>>()}));
        Ok(Optimum {
            actual: optimum,
            coded,
            predicted,
        })
    }

    fn verify(
        &mut self,
        optimum: &BTreeMap<String, f64>,
        coded: &[f64],
        analyses: &[Analysis],
        predicted: &[f64],
    ) -> anyhow::Result<Verification> {
        let jobs: Vec<Job> = (0..4)
            .map(|i| Job {
                cfg: None,
                index: i,
                factors: optimum.clone(),
                seed: self.cfg.scene().simulation.seed + 300 + i as u64,
            })
            .collect();
        let points = self.run_points("verification", &jobs)?;
        let angles: Vec<f64> = points
            .iter()
            .map(|p| {
                p.run
                    .angle_deg
                    .expect("a finished lifting-cylinder run has an angle")
            })
            .collect();
        let (mean, std) = mean_std(&angles);
        let target_angle = self.cfg.scene().measured.repose_angle_deg;
        let fill_bulk: Vec<f64> = points
            .iter()
            .map(|p| {
                p.bulk_run
                    .as_ref()
                    .unwrap_or(&p.run)
                    .bulk_density_kg_m3
                    .unwrap_or(f64::NAN)
            })
            .collect();
        let responses: Vec<ResponseCheck> = self
            .responses
            .iter()
            .enumerate()
            .map(|(k, r)| {
                let values: Vec<f64> = points.iter().map(|p| p.values[k]).collect();
                let (m, sd) = mean_std(&values);
                let measured = self.targets[k];
                ResponseCheck {
                    response: r.name().into(),
                    unit: r.unit().into(),
                    measured,
                    predicted: predicted[k],
                    mean: m,
                    std: sd,
                    relative_error_percent: 100.0 * (m - measured).abs() / measured,
                    values,
                }
            })
            .collect();
        let verification = Verification {
            mean_angle_deg: mean,
            std_angle_deg: std,
            relative_error_percent: 100.0 * (mean - target_angle).abs() / target_angle,
            bulk_density_kg_m3: mean_std(&fill_bulk).0,
            angles_deg: angles.clone(),
            responses,
        };
        for i in 0..4 {
            let src = self
                .opt
                .out
                .join("runs")
                .join(format!("verification_{i:02}"))
                .join("pile_0.png");
            let _ = std::fs::copy(&src, self.charts.join(format!("verification_pile_{i}.png")));
        }
        self.md.push_str(
            "## 5. Verification\n\n| response | runs | mean +/- sd | predicted | measured | relative error % |\n|---|---|---|---|---|---|\n",
        );
        for c in &verification.responses {
            self.md.push_str(&format!(
                "| {} ({}) | {} | {:.2} +/- {:.2} | {:.2} | {} | {:.2} |\n",
                c.response,
                c.unit,
                fmt_list(&c.values, 2),
                c.mean,
                c.std,
                c.predicted,
                c.measured,
                c.relative_error_percent
            ));
        }
        self.md.push('\n');
        for (k, c) in verification.responses.clone().iter().enumerate() {
            let n = c.values.len();
            let pi = analyses[k].prediction_interval(coded, n);
            self.judge(
                "verification",
                &format!("the {} surface predicts the verification runs", c.response),
                pi.is_some_and(|(lo, hi)| (lo..=hi).contains(&c.mean)),
                match pi {
                    Some((lo, hi)) => format!(
                        "mean of {n} runs {:.2} against the 95 % prediction interval [{lo:.2}, {hi:.2}] {}",
                        c.mean, c.unit
                    ),
                    None => "no prediction interval (no residual degrees of freedom)".into(),
                },
            );
            // Does the verified model reach the measured value? A 95 % t interval of the
            // runs' mean (n - 1 degrees of freedom).
            let half = if n > 1 {
                use statrs::distribution::{ContinuousCDF, StudentsT};
                StudentsT::new(0.0, 1.0, (n - 1) as f64)
                    .map(|t| t.inverse_cdf(0.975))
                    .unwrap_or(f64::NAN)
                    * c.std
                    / (n as f64).sqrt()
            } else {
                f64::NAN
            };
            self.judge(
                "verification",
                &format!(
                    "the measured {} lies within the runs' 95 % interval",
                    c.response
                ),
                (c.mean - c.measured).abs() <= half,
                format!(
                    "measured {} against {:.2} +/- {half:.2} {}",
                    c.measured, c.mean, c.unit
                ),
            );
        }
        if !self.responses.contains(&ResponseKind::ReposeAngle) {
            self.md.push_str(&format!(
                "\nThe angle (not calibrated): {} deg, mean {mean:.2} +/- {std:.2} against the measured {target_angle}.\n",
                fmt_list(&angles, 2)
            ));
        }
        if !self.responses.contains(&ResponseKind::BulkDensity) {
            self.md.push_str(&format!(
                "\nBulk density (not calibrated; {}): {:.0} kg/m^3 against the measured {}.\n",
                crate::run::FILL_HEIGHT_METHOD,
                verification.bulk_density_kg_m3,
                self.cfg.scene().measured.bulk_density
            ));
        }
        self.stages
            .push(serde_json::json!({"stage": "verification", "runs": points}));
        Ok(verification)
    }
}

/// Run the chain.
pub fn calibrate(cfg: &Config, opt: &CalibrateOptions) -> anyhow::Result<CalibrationReport> {
    let start = std::time::Instant::now();
    let s = cfg.scene();
    let responses = s.calibration.responses.clone();
    let targets: Vec<f64> = responses.iter().map(|r| r.measured(&s.measured)).collect();
    let bulk_cfg = if bulk_rig_runs(cfg) {
        let rig = s.calibration.bulk_density_rig.clone().expect("checked");
        Some(cfg.modified(|s| s.rig = rig)?)
    } else {
        None
    };
    let bulk_density_method = match &bulk_cfg {
        Some(b) => format!(
            "{} (calibration.bulk_density_rig: a {:.1} x {:.1} mm container, {} seeds poured)",
            crate::run::STRUCK_METHOD,
            b.scene().rig.cylinder_inner_diameter * 1e3,
            b.scene().rig.cylinder_height * 1e3,
            b.scene().rig.factory.count
        ),
        None => crate::run::FILL_HEIGHT_METHOD.to_string(),
    };
    let charts = opt.out.join("charts");
    std::fs::create_dir_all(&charts)?;
    let mut chain = Chain {
        cfg,
        bulk_cfg,
        responses: responses.clone(),
        targets: targets.clone(),
        store: Store::open(&opt.out)?,
        opt,
        charts,
        md: String::new(),
        stages: Vec::new(),
        evidence: Vec::new(),
    };
    chain.md.push_str(&format!(
        "# gpudem calibration\n\nConfig `{}` (hash {}), backend {}.\n\nTargets (measured): {}. Bulk density: {bulk_density_method}.\n\n",
        cfg.source,
        cfg.hash_hex(),
        match &opt.gpu {
            Some(g) => format!("GPU step pipeline on {}, each stage batched as worlds", g.ctx.describe()),
            None => format!("CPU reference, {} threads", opt.threads),
        },
        responses
            .iter()
            .zip(&targets)
            .map(|(r, t)| format!("{} {t} {} (`{}`)", r.column(), r.unit(), r.measured_key()))
            .collect::<Vec<_>>()
            .join(", ")
    ));

    let sc = chain.screening()?;
    let ranges = chain.steepest(&sc)?;
    let (analyses, ranges) = chain.ccd(&sc.chosen, &ranges)?;
    let Optimum {
        actual: optimum,
        coded,
        predicted,
    } = chain.optimise(&analyses, &sc.chosen, &ranges)?;
    let verification = chain.verify(&optimum, &coded, &analyses, &predicted)?;

    let mut final_parameters = BTreeMap::new();
    for f in &s.calibration.factors {
        let v = optimum
            .get(&f.symbol)
            .copied()
            .or_else(|| cfg.parameter(&f.parameter))
            .unwrap_or(f64::NAN);
        final_parameters.insert(f.parameter.clone(), v);
    }
    chain.md.push_str(
        "\n## Final parameters\n\n| parameter | calibrated | in the config |\n|---|---|---|\n",
    );
    for f in &s.calibration.factors {
        let was = cfg.parameter(&f.parameter).unwrap_or(f64::NAN);
        let now = final_parameters[&f.parameter];
        chain.md.push_str(&format!(
            "| {} ({}) | {} | {was} |\n",
            f.parameter,
            f.symbol,
            if optimum.contains_key(&f.symbol) {
                format!("{now:.4}")
            } else {
                format!("{now} (not screened in: kept)")
            }
        ));
    }
    let report = CalibrationReport {
        final_parameters,
        verification,
        stages: chain.stages,
        target_angle_deg: s.measured.repose_angle_deg,
        targets: responses
            .iter()
            .map(|r| r.name().to_string())
            .zip(targets)
            .collect(),
        bulk_density_method,
        warnings: chain
            .evidence
            .iter()
            .filter(|e| !e.passed)
            .map(|e| format!("{}: check failed ({}): {}", e.stage, e.check, e.detail))
            .collect(),
        evidence: chain.evidence,
        wall_time_s: start.elapsed().as_secs_f64(),
    };
    let mut md = chain.md;
    md.push_str(&format!(
        "\n## Evidence\n\n{} of {} checks passed.{}\n",
        report.evidence.len() - report.warnings.len(),
        report.evidence.len(),
        if report.warnings.is_empty() {
            String::new()
        } else {
            format!(
                " Read the result with these in mind:\n\n{}",
                report
                    .warnings
                    .iter()
                    .map(|w| format!("- {w}\n"))
                    .collect::<String>()
            )
        }
    ));
    md.push_str(&format!(
        "\nWall time of this invocation: {:.0} s.\n",
        report.wall_time_s
    ));
    crate::util::write_atomically(
        &opt.out.join("calibration.json"),
        serde_json::to_string_pretty(&report)?.as_bytes(),
    )?;
    crate::util::write_atomically(&opt.out.join("report.md"), md.as_bytes())?;
    Ok(report)
}

fn steepest_chart(errs: &[f64], path: &Path) -> anyhow::Result<()> {
    use plotters::prelude::*;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (700, 450)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
        let ymax = errs.iter().cloned().fold(1.0, f64::max) * 1.1;
        let mut ch = ChartBuilder::on(&root)
            .caption(
                "Steepest ascent: relative error to the measured angle",
                ("sans-serif", 20),
            )
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(0.5..errs.len() as f64 + 0.5, 0.0..ymax)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        ch.configure_mesh()
            .x_desc("step")
            .y_desc("relative error (%)")
            .draw()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        ch.draw_series(LineSeries::new(
            errs.iter().enumerate().map(|(i, e)| (i as f64 + 1.0, *e)),
            BLUE.stroke_width(2),
        ))
        .map_err(|e| anyhow::anyhow!("{e}"))?;
        ch.draw_series(
            errs.iter()
                .enumerate()
                .map(|(i, e)| Circle::new((i as f64 + 1.0, *e), 5, BLUE.filled())),
        )
        .map_err(|e| anyhow::anyhow!("{e}"))?;
        root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    crate::doe::charts::svg_to_png(&svg, path).map_err(|e| anyhow::anyhow!("{e}"))
}

/// Contour chart of the overall desirability over factors `i` and `j` (coded, the others
/// held at the optimum's values), with the optimum marked.
fn desirability_chart(
    goals: &[JointGoal],
    i: usize,
    j: usize,
    optimum: &[f64],
    path: &Path,
) -> anyhow::Result<()> {
    let m = goals[0].model;
    let f = |x: &[f64]| {
        let mut p = optimum.to_vec();
        p[i] = x[i];
        p[j] = x[j];
        let y: Vec<f64> = goals.iter().map(|g| g.model.predict(&p)).collect();
        crate::doe::optimize::overall_desirability(goals, &y).1
    };
    crate::doe::charts::contour_of(
        &crate::doe::charts::ContourSpec {
            title: "overall desirability",
            factors: &m.factors,
            extents: &m.design_extent,
            ranges: m.ranges.as_deref(),
            target: None,
            mark: Some(optimum),
        },
        &f,
        i,
        j,
        0.0,
        &[],
        path,
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::inscribed_range;

    /// A range whose axial points fit is kept; one whose axial points would cross a limit
    /// is moved inward (and narrowed only when the limits cannot hold 2 alpha half-widths),
    /// so that centre +- alpha half-widths lies inside the limits.
    #[test]
    fn a_ccd_range_is_inscribed_in_the_screening_limits() {
        let a = 1.6818;
        assert_eq!(inscribed_range((0.3, 0.4), (0.1, 0.6), a), (0.3, 0.4));
        // Restitution near its lower limit (the case that blew up): centre 0.12, half 0.06
        // puts an axial point at 0.019.
        let (l, h) = inscribed_range((0.06, 0.18), (0.1, 0.6), a);
        let (c, w) = ((l + h) / 2.0, (h - l) / 2.0);
        assert!(
            (w - 0.06).abs() < 1e-12,
            "width kept when the limits hold it"
        );
        assert!(
            (c - a * w - 0.1).abs() < 1e-12,
            "lower axial point at the limit"
        );
        // A range wider than the limits allow: narrowed to (hi - lo) / (2 alpha).
        let (l, h) = inscribed_range((0.0, 1.0), (0.2, 0.4), a);
        assert!(((h - l) / 2.0 - 0.2 / (2.0 * a)).abs() < 1e-12);
        assert!(((l + h) / 2.0 - 0.3).abs() < 1e-12);
    }
}
