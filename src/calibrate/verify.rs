//! Stage 5: the verification runs at the optimum, each response against its measured
//! value and its prediction.

use super::*;

/// How a method verifies its optimum: the stage, the runs, and its model's prediction.
pub(super) struct VerifyPlan<'p> {
    /// Stage name in the store (`verification` for the paper's chain).
    pub(super) stage: &'p str,
    /// The report's section heading.
    pub(super) heading: &'p str,
    /// Factory seeds: the config's seed + `seed0` + the run's index.
    pub(super) seed0: u64,
    /// Runs first made.
    pub(super) runs: usize,
    /// Most runs: more are added, `step` at a time, while some response's 95 % half-width
    /// is above its goal margin (1 deg, 10 kg/m^3). `runs` here: a fixed count.
    pub(super) max_runs: usize,
    /// Runs added at a time.
    pub(super) step: usize,
    /// The model's prediction of each response at the optimum.
    pub(super) predicted: Vec<f64>,
    /// What predicts it, in words (`surface`, `emulator`).
    pub(super) model: &'p str,
    /// The model's 95 % prediction interval of the mean of `n` runs of response `k`:
    /// `interval(k, n)`.
    pub(super) interval: &'p dyn Fn(usize, usize) -> Option<(f64, f64)>,
}

impl Chain<'_> {
    pub(super) fn verify(
        &mut self,
        optimum: &BTreeMap<String, f64>,
        plan: &VerifyPlan,
    ) -> anyhow::Result<Verification> {
        let mut n = plan.runs;
        let points = loop {
            let jobs: Vec<Job> = (0..n)
                .map(|i| Job {
                    cfg: None,
                    index: i,
                    factors: optimum.clone(),
                    seed: self.cfg.scene().simulation.seed + plan.seed0 + i as u64,
                })
                .collect();
            let points = self.run_points(plan.stage, &jobs)?;
            let wide = self.responses.iter().enumerate().any(|(k, r)| {
                let v: Vec<f64> = points.iter().map(|p| p.values[k]).collect();
                let half = t_half_width(mean_std(&v).1, v.len());
                half.is_nan() || half > goal_margin(*r)
            });
            if !wide || n >= plan.max_runs {
                break points;
            }
            n = (n + plan.step.max(1)).min(plan.max_runs);
        };
        let predicted = &plan.predicted;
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
                let half = t_half_width(sd, values.len());
                ResponseCheck {
                    response: r.name().into(),
                    unit: r.unit().into(),
                    measured,
                    predicted: predicted[k],
                    runs: values.len(),
                    mean: m,
                    std: sd,
                    ci95: [m - half, m + half],
                    ci95_contains_measured: (m - measured).abs() <= half,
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
        for i in 0..points.len().min(4) {
            let src = self
                .opt
                .out
                .join("runs")
                .join(format!("{}_{i:02}", plan.stage))
                .join("pile_0.png");
            let _ = std::fs::copy(&src, self.charts.join(format!("verification_pile_{i}.png")));
        }
        self.md.push_str(&format!(
            "## {}\n\n| response | runs | mean +/- sd | 95 % CI of the mean | predicted | measured | in the CI | relative error % |\n|---|---|---|---|---|---|---|---|\n",
            plan.heading
        ));
        for c in &verification.responses {
            self.md.push_str(&format!(
                "| {} ({}) | {} | {:.2} +/- {:.2} | [{:.2}, {:.2}] | {:.2} | {} | {} | {:.2} |\n",
                c.response,
                c.unit,
                fmt_list(&c.values, 2),
                c.mean,
                c.std,
                c.ci95[0],
                c.ci95[1],
                c.predicted,
                c.measured,
                if c.ci95_contains_measured {
                    "yes"
                } else {
                    "**no**"
                },
                c.relative_error_percent
            ));
        }
        self.md.push('\n');
        for (k, c) in verification.responses.clone().iter().enumerate() {
            let n = c.values.len();
            let pi = (plan.interval)(k, n);
            self.judge(
                "verification",
                &format!(
                    "the {} {} predicts the verification runs",
                    c.response, plan.model
                ),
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
            let half = (c.ci95[1] - c.ci95[0]) / 2.0;
            self.judge(
                "verification",
                &format!(
                    "the measured {} lies within the runs' 95 % interval",
                    c.response
                ),
                c.ci95_contains_measured,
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
            .push(serde_json::json!({"stage": plan.stage, "runs": points}));
        Ok(verification)
    }
}

/// Half-width of the 95 % confidence interval of a mean of `n` values of sample SD `sd`:
/// Student's t quantile 0.975 with n - 1 degrees of freedom x sd / sqrt(n); NaN below two
/// values.
pub(crate) fn t_half_width(sd: f64, n: usize) -> f64 {
    match crate::doe::fit::t_crit(n.saturating_sub(1)) {
        Some(t) => t * sd / (n as f64).sqrt(),
        None => f64::NAN,
    }
}
