//! Stage 3: the rotatable central composite design, replicated while a surface is not
//! supported, and the quadratic surfaces fitted to it.

use super::*;

impl<'a> Chain<'a> {
    pub(super) fn selected(&self, chosen: &[String]) -> Vec<&'a Factor> {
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
    pub(super) fn fit_surfaces(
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
    pub(super) fn ccd(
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
        let inscribed = self.inscribe(&sel, ranges, alpha);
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
        self.surface_charts(chosen, &analyses)?;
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

    /// Each chosen factor's CCD range: the steepest path's, narrowed where an axial point
    /// (at `alpha`) would leave the factor's screening range ([`inscribed_range`]), each
    /// narrowing said in the report.
    fn inscribe(&mut self, sel: &[&Factor], ranges: &[(f64, f64)], alpha: f64) -> Vec<(f64, f64)> {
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
        inscribed
    }

    /// The CCD's charts (predicted vs actual, contours and 3D surfaces with the target
    /// level, for every pair of chosen factors) and each surface's analysis in the report.
    fn surface_charts(&mut self, chosen: &[String], analyses: &[Analysis]) -> anyhow::Result<()> {
        for ((r, an), &target) in self
            .responses
            .clone()
            .iter()
            .zip(analyses)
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
        Ok(())
    }
}
