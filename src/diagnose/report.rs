//! `diagnosis.json`, `diagnosis.md` and the charts of a diagnosis.

use super::measurements::{Measurements, Response};
use super::{DiagnoseOptions, Diagnosis, effects, fmt_opt};
use std::path::Path;

/// diagnosis.json, diagnosis.md and the charts.
pub(super) fn write_report(
    d: &Diagnosis,
    meas: &Measurements,
    opt: &DiagnoseOptions,
    cands: &[effects::Effect],
) -> anyhow::Result<()> {
    let dir = &opt.report_dir;
    crate::util::write_atomically(
        &dir.join("diagnosis.json"),
        serde_json::to_string_pretty(d)?.as_bytes(),
    )?;
    let mut md = String::new();
    md.push_str("# gpudem diagnose\n\n");
    md.push_str(&format!("**Verdict:** {}\n\n", d.verdict));
    md.push_str(&format!(
        "Measurements: `{}`, {} condition(s); {} replicate simulation(s) per condition, profile {:?}; {} simulations.\n\nScene: {}.\n\n",
        meas.source,
        meas.conditions.len(),
        opt.replicates,
        opt.profile,
        d.simulations,
        d.scene
    ));
    if let Some(q) = &d.qualification {
        md.push_str(&format!("**Warning:** {q}.\n\n"));
    }
    md.push_str(&gap_section(d));
    md.push_str(&candidates_section(d, cands));
    md.push_str("## 3. Name it\n\n");
    md.push_str(&format!(
        "Named: **{}**{}.\n\n",
        d.named_effect.as_deref().unwrap_or("none"),
        if d.ambiguous_with.is_empty() {
            String::new()
        } else {
            format!(" (ambiguous with {})", d.ambiguous_with.join(", "))
        }
    ));
    if let Some(s) = &d.suggested_measurement {
        md.push_str(&format!(
            "Suggested measurement: {}\n\n",
            s["why"].as_str().unwrap_or("")
        ));
    }
    md.push_str("## 4-5. The augmented model and the gap after\n\n");
    if d.named_effect.is_some() {
        md.push_str("`model_augmented.toml` holds the model with the effect added and the calibrated parameters refitted; it was simulated again at every condition:\n\n| condition | response | measured | simulated after | z before | z after |\n|---|---|---|---|---|---|\n");
        for (a, b) in d.residuals_before.iter().zip(&d.residuals_after) {
            md.push_str(&format!(
                "| {} | {} | {:.2} | {:.2} | {:+.2} | {:+.2} |\n",
                a.label,
                a.response.column(),
                a.measured,
                b.simulated,
                a.z,
                b.z
            ));
        }
        md.push_str(&format!(
            "\nchi^2/dof {} -> {}, weighted RMSE {:.2} % -> {:.2} %.\n\n",
            fmt_opt(d.gap_before.chi2_per_dof, 2),
            fmt_opt(d.gap_after.chi2_per_dof, 2),
            d.gap_before.rmse,
            d.gap_after.rmse
        ));
    } else {
        md.push_str("Nothing was added.\n\n");
    }
    md.push_str(&format!(
        "Charts: `residuals.png` (z per condition before and after){}.\n\nWall time of this invocation: {:.0} s.\n",
        if d.candidates.is_empty() {
            ""
        } else {
            ", `signatures.png` (each candidate's simulated signature per condition)"
        },
        d.wall_time_s
    ));
    crate::util::write_atomically(&dir.join("diagnosis.md"), md.as_bytes())?;
    charts(d, dir)?;
    Ok(())
}

/// Section 1 of diagnosis.md: the uncertainties, the residual per point, the gap in all
/// and by response.
fn gap_section(d: &Diagnosis) -> String {
    let mut md = String::new();
    md.push_str("## 1. Where the model and the measurements disagree\n\n");
    for (k, (sd, default)) in &d.measurement_sd {
        md.push_str(&format!(
            "- measurement uncertainty of `{k}`: {sd:.3} per replicate{}\n",
            if *default {
                " (**stated default**: a condition with one replicate carries no spread of its own)"
            } else {
                " (pooled replicate spread)"
            }
        ));
    }
    for (k, sd) in &d.simulation_sd {
        md.push_str(&format!(
            "- simulation replicate spread of `{k}`: {sd:.3} (pooled); standard deviation of a simulated mean between two independent sets of the model: {:.3} (the floor of its uncertainty)\n",
            d.simulation_mean_sd_between_sets.get(k).copied().unwrap_or(f64::NAN)
        ));
    }
    md.push_str("\n| condition | response | measured | simulated | sigma | z |\n|---|---|---|---|---|---|\n");
    for p in &d.residuals_before {
        md.push_str(&format!(
            "| {} | {} | {:.2} | {:.2} | {:.2} | {:+.2} |\n",
            p.label,
            p.response.column(),
            p.measured,
            p.simulated,
            p.sigma,
            p.z
        ));
    }
    md.push_str(&format!(
        "\nchi^2 = {:.2} on {} points, chi^2/dof = {}, p = {}; weighted RMSE of relative residuals {:.2} %.\n\n",
        d.gap_before.chi2,
        d.gap_before.dof,
        fmt_opt(d.gap_before.chi2_per_dof, 2),
        fmt_opt(d.gap_before.p_value, 4),
        d.gap_before.rmse
    ));
    md.push_str("By response:\n\n| response | points | chi^2 before | RMSE before % | chi^2 after | RMSE after % |\n|---|---|---|---|---|---|\n");
    for (r, g) in &d.gap_before.by_response {
        let after = d.gap_after.by_response.get(r);
        md.push_str(&format!(
            "| {r} | {} | {:.2} | {:.2} | {} | {} |\n",
            g.points,
            g.chi2,
            g.rmse,
            fmt_opt(after.map(|a| a.chi2), 2),
            fmt_opt(after.map(|a| a.rmse), 2)
        ));
    }
    md.push('\n');
    md
}

/// Section 2 of diagnosis.md: each candidate's fit, test and guards (empty when no
/// candidate was fitted).
fn candidates_section(d: &Diagnosis, cands: &[effects::Effect]) -> String {
    let mut md = String::new();
    if !d.candidates.is_empty() {
        md.push_str("## 2. Which effect\n\nEach candidate is fitted jointly with the refitted calibrated parameters (linear local design between the simulated settings). Test: extra-sum-of-squares F test against the re-calibration alone (F(1, dof)), family-wise 1 % split over the candidates (Bonferroni); dAIC = N ln(chi^2_1/chi^2_0) + 2 charges the extra parameter 2. Never named, whatever the test says: a fit that makes a response worse than the model as given (its chi^2 up by more than 2 sqrt(2 n) and above n, n its points), or one whose parameter sits at a bound of its physical range.\n\n");
        md.push_str("| model | fitted parameters | chi^2 | chi^2 by response | chi^2/dof | dAIC | p | held-out chi^2/point | guards | significant |\n|---|---|---|---|---|---|---|---|---|---|\n");
        for c in std::iter::once(&d.recalibration).chain(&d.candidates) {
            let by = c
                .chi2_by_response
                .iter()
                .map(|(r, x)| format!("{r} {x:.2}"))
                .collect::<Vec<_>>()
                .join("; ");
            let guards = match (c.at_bound, c.worsens.is_empty()) {
                (true, _) => "at its bound".to_string(),
                (false, false) => format!("worsens {}", c.worsens.join(", ")),
                _ => "-".to_string(),
            };
            md.push_str(&format!(
                "| {} | {} | {:.2} | {by} | {} | {:.2} | {} | {} | {guards} | {} |\n",
                c.effect,
                c.parameters
                    .iter()
                    .map(|(k, v)| format!(
                        "{k} = {}",
                        match v.as_f64() {
                            Some(x) => format!("{x:.4}"),
                            None => v.to_string(),
                        }
                    ))
                    .collect::<Vec<_>>()
                    .join("; "),
                c.chi2,
                fmt_opt(c.chi2_per_dof, 2),
                c.delta_ic,
                c.p_value.map_or("n/a".into(), |p| format!("{p:.2e}")),
                fmt_opt(c.held_out_chi2_per_point, 2),
                if c.significant { "yes" } else { "no" }
            ));
        }
        md.push_str("\nCandidates: ");
        md.push_str(
            &cands
                .iter()
                .map(|e| format!("`{}` ({})", e.name, e.description))
                .collect::<Vec<_>>()
                .join("; "),
        );
        md.push_str("\n\n");
    }
    md
}

fn charts(d: &Diagnosis, dir: &Path) -> anyhow::Result<()> {
    use plotters::prelude::*;
    let e = |e: &dyn std::fmt::Display| anyhow::anyhow!("chart: {e}");
    let nc = d
        .residuals_before
        .iter()
        .map(|p| p.condition + 1)
        .max()
        .unwrap_or(1);
    // Residuals before/after.
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (760, 460)).into_drawing_area();
        root.fill(&WHITE).map_err(|x| e(&x))?;
        let zmax = d
            .residuals_before
            .iter()
            .chain(&d.residuals_after)
            .map(|p| p.z.abs())
            .fold(3.0, f64::max)
            * 1.1;
        let mut ch = ChartBuilder::on(&root)
            .caption(
                "Standardised residuals per condition (o angle, x density; blue before, red after)",
                ("sans-serif", 16),
            )
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(-0.5..nc as f64 - 0.5, -zmax..zmax)
            .map_err(|x| e(&x))?;
        ch.configure_mesh()
            .x_desc("condition index")
            .y_desc("z = (measured - simulated) / sigma")
            .draw()
            .map_err(|x| e(&x))?;
        for (set, color, dx) in [
            (&d.residuals_before, BLUE, -0.1),
            (&d.residuals_after, RED, 0.1),
        ] {
            for p in set {
                let x = p.condition as f64 + dx;
                match p.response {
                    Response::ReposeAngleDeg => {
                        ch.draw_series(std::iter::once(Circle::new((x, p.z), 5, color.filled())))
                            .map_err(|x| e(&x))?;
                    }
                    Response::BulkDensityKgM3 => {
                        ch.draw_series(std::iter::once(Cross::new(
                            (x, p.z),
                            6,
                            color.stroke_width(2),
                        )))
                        .map_err(|x| e(&x))?;
                    }
                }
            }
        }
        for z in [-2.0, 0.0, 2.0] {
            ch.draw_series(LineSeries::new(
                [(-0.5, z), (nc as f64 - 0.5, z)],
                BLACK.mix(if z == 0.0 { 0.6 } else { 0.25 }),
            ))
            .map_err(|x| e(&x))?;
        }
        root.present().map_err(|x| e(&x))?;
    }
    crate::doe::charts::svg_to_png(&svg, &dir.join("residuals.png")).map_err(|x| e(&x))?;
    if d.candidates.is_empty() {
        return Ok(());
    }
    // Signatures, relative to the baseline value (%), per candidate.
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (760, 460)).into_drawing_area();
        root.fill(&WHITE).map_err(|x| e(&x))?;
        let rel = |c: usize, r: Response, v: f64| -> f64 {
            let base = d
                .residuals_before
                .iter()
                .find(|p| p.condition == c && p.response == r)
                .map_or(1.0, |p| p.simulated);
            100.0 * v / base
        };
        let vmax = d
            .candidates
            .iter()
            .flat_map(|c| c.signature.iter().map(|(ci, r, v)| rel(*ci, *r, *v).abs()))
            .fold(5.0, f64::max)
            * 1.1;
        let mut ch = ChartBuilder::on(&root)
            .caption(
                "Candidate signatures: probe - model, % of the model (o angle, x density)",
                ("sans-serif", 16),
            )
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(-0.5..nc as f64 - 0.5, -vmax..vmax)
            .map_err(|x| e(&x))?;
        ch.configure_mesh()
            .x_desc("condition index")
            .y_desc("change, %")
            .draw()
            .map_err(|x| e(&x))?;
        let colors = [BLUE, RED, GREEN, MAGENTA, CYAN, BLACK];
        for (k, c) in d.candidates.iter().enumerate() {
            let color = colors[k % colors.len()];
            let dx = -0.3 + 0.6 * k as f64 / d.candidates.len().max(1) as f64;
            let pts = |want: Response| -> Vec<(f64, f64)> {
                c.signature
                    .iter()
                    .filter(|(_, r, _)| *r == want)
                    .map(|(ci, r, v)| (*ci as f64 + dx, rel(*ci, *r, *v)))
                    .collect()
            };
            ch.draw_series(
                pts(Response::ReposeAngleDeg)
                    .into_iter()
                    .map(|p| Circle::new(p, 5, color.filled())),
            )
            .map_err(|x| e(&x))?
            .label(c.effect.clone())
            .legend(move |(x, y)| Circle::new((x, y), 5, color.filled()));
            ch.draw_series(
                pts(Response::BulkDensityKgM3)
                    .into_iter()
                    .map(|p| Cross::new(p, 6, color.stroke_width(2))),
            )
            .map_err(|x| e(&x))?;
        }
        ch.configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|x| e(&x))?;
        root.present().map_err(|x| e(&x))?;
    }
    crate::doe::charts::svg_to_png(&svg, &dir.join("signatures.png")).map_err(|x| e(&x))?;
    Ok(())
}
