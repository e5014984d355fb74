//! Stage 1: the Plackett-Burman screening (12 runs + a centre run, dummies), its linear
//! model per response, and the significant factors.

use super::*;

impl Chain<'_> {
    pub(super) fn screening(&mut self) -> anyhow::Result<Screening> {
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
        let (ranked, chosen, rule) = choose(&symbols, &effects);
        self.screening_report(&used_names, &points, &pb.runs, &effects, &chosen, rule);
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
            points,
        })
    }

    /// The screening's section of the report: the runs, each response's effects and the
    /// decision.
    fn screening_report(
        &mut self,
        used_names: &[String],
        points: &[Point],
        runs: &[Vec<f64>],
        effects: &[Vec<crate::doe::analysis::Effect>],
        chosen: &[String],
        rule: &str,
    ) {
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
        for (i, (p, c)) in points.iter().zip(runs).enumerate() {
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
        for (r, eff) in self.responses.iter().zip(effects) {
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
    }
}

/// A factor of the screening: its symbol, its largest contribution over the responses
/// (% of the total sum of squares) and whether it is significant for any.
type Ranked = (String, f64, bool);

/// The factors the screening keeps: each real factor's largest contribution over the
/// responses and whether it is significant (p < 0.05) for any, ranked by contribution;
/// the significant ones (at most three), or the three largest when fewer than two are
/// significant, with the rule that chose them.
fn choose(
    symbols: &[String],
    effects: &[Vec<crate::doe::analysis::Effect>],
) -> (Vec<Ranked>, Vec<String>, &'static str) {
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
    (ranked, chosen, rule)
}
