//! Stage 2: the steepest path along the significant factors toward the targets, and its
//! chart.

use super::*;

impl Chain<'_> {
    /// The steepest path; returns the next stage's (low, high) per chosen factor.
    pub(super) fn steepest(&mut self, sc: &Screening) -> anyhow::Result<Vec<(f64, f64)>> {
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
