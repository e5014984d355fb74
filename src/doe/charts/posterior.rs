//! Charts of a calibration's posterior: the corner plot (each parameter's marginal as a
//! histogram on the diagonal, each pair's samples below it, the verified mode marked) and
//! the ridge (each parameter along the posterior's least fixed direction: the curve the
//! data leave free).

use super::{DoeError, plot_err, svg_to_png};
use plotters::prelude::*;
use std::path::Path;

const CELL: u32 = 300;
const SAMPLE: RGBColor = RGBColor(40, 80, 200);
const MODE: RGBColor = RGBColor(200, 30, 30);

/// The corner plot of `samples` (each a parameter vector, actual units) over `limits`
/// (each parameter's (low, high)), named `names`, with `mode` marked.
pub fn posterior_corner(
    names: &[String],
    samples: &[Vec<f64>],
    mode: &[f64],
    limits: &[(f64, f64)],
    path: &Path,
) -> Result<(), DoeError> {
    let d = names.len();
    if d == 0 || samples.is_empty() || limits.len() != d || mode.len() != d {
        return Err(DoeError::Io(
            "posterior chart: no samples or mismatched parameters".into(),
        ));
    }
    let side = CELL * d as u32;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (side + 20, side + 60)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let (title, body) = root.split_vertically(50);
        title
            .draw_text(
                &format!(
                    "Posterior: marginals and pairs ({} samples; red: the verified mode)",
                    samples.len()
                ),
                &("sans-serif", 18).into_text_style(&title),
                (15, 15),
            )
            .map_err(plot_err)?;
        let cells = body.split_evenly((d, d));
        for i in 0..d {
            for j in 0..d {
                let area = &cells[i * d + j];
                let short = |k: usize| names[k].split(' ').next().unwrap_or("").to_string();
                if j > i {
                    continue;
                }
                let (x0, x1) = limits[j];
                if i == j {
                    let bins = 30usize;
                    let mut counts = vec![0usize; bins];
                    for s in samples {
                        let t = ((s[j] - x0) / (x1 - x0) * bins as f64).floor();
                        if t >= 0.0 && (t as usize) < bins {
                            counts[t as usize] += 1;
                        }
                    }
                    let top = *counts.iter().max().unwrap_or(&1) as f64 * 1.1;
                    let mut ch = ChartBuilder::on(area)
                        .margin(8)
                        .x_label_area_size(35)
                        .y_label_area_size(45)
                        .build_cartesian_2d(x0..x1, 0.0..top.max(1.0))
                        .map_err(plot_err)?;
                    ch.configure_mesh()
                        .x_desc(names[j].as_str())
                        .y_desc("samples")
                        .x_labels(4)
                        .y_labels(3)
                        .draw()
                        .map_err(plot_err)?;
                    let w = (x1 - x0) / bins as f64;
                    ch.draw_series(counts.iter().enumerate().map(|(b, c)| {
                        let a = x0 + b as f64 * w;
                        Rectangle::new([(a, 0.0), (a + w, *c as f64)], SAMPLE.mix(0.6).filled())
                    }))
                    .map_err(plot_err)?;
                    ch.draw_series(std::iter::once(PathElement::new(
                        vec![(mode[j], 0.0), (mode[j], top)],
                        MODE.stroke_width(2),
                    )))
                    .map_err(plot_err)?;
                } else {
                    let (y0, y1) = limits[i];
                    let mut ch = ChartBuilder::on(area)
                        .margin(8)
                        .x_label_area_size(35)
                        .y_label_area_size(45)
                        .build_cartesian_2d(x0..x1, y0..y1)
                        .map_err(plot_err)?;
                    ch.configure_mesh()
                        .x_desc(short(j))
                        .y_desc(short(i))
                        .x_labels(4)
                        .y_labels(4)
                        .draw()
                        .map_err(plot_err)?;
                    let step = (samples.len() / 1500).max(1);
                    ch.draw_series(
                        samples
                            .iter()
                            .step_by(step)
                            .map(|s| Circle::new((s[j], s[i]), 1, SAMPLE.mix(0.4).filled())),
                    )
                    .map_err(plot_err)?;
                    ch.draw_series(std::iter::once(Cross::new(
                        (mode[j], mode[i]),
                        6,
                        MODE.stroke_width(3),
                    )))
                    .map_err(plot_err)?;
                }
            }
        }
        root.present().map_err(plot_err)?;
    }
    svg_to_png(&svg, path)
}

/// The ridge: each parameter (actual units) against `t`, each sample's coordinate along
/// the posterior's least fixed direction (coded units from the posterior mean): the
/// samples' median and 95 % band in 20 bins of t, one panel per parameter.
pub fn posterior_ridge(
    names: &[String],
    t: &[f64],
    samples: &[Vec<f64>],
    limits: &[(f64, f64)],
    path: &Path,
) -> Result<(), DoeError> {
    let d = names.len();
    if d == 0 || t.len() != samples.len() || samples.len() < 40 {
        return Err(DoeError::Io(
            "ridge chart: too few samples or mismatched lengths".into(),
        ));
    }
    let mut order: Vec<usize> = (0..t.len()).collect();
    order.sort_by(|a, b| t[*a].total_cmp(&t[*b]));
    let bins = 20usize;
    let per = order.len() / bins;
    let q = |v: &mut Vec<f64>, p: f64| {
        v.sort_by(f64::total_cmp);
        let x = p * (v.len() - 1) as f64;
        let (lo, hi) = (x.floor() as usize, x.ceil() as usize);
        v[lo] + (x - lo as f64) * (v[hi] - v[lo])
    };
    // Per bin: its mean t, then (median, q025, q975) per parameter.
    type Band = (f64, f64, f64);
    let rows: Vec<(f64, Vec<Band>)> = (0..bins)
        .map(|b| {
            let idx = &order[b * per..if b + 1 == bins {
                order.len()
            } else {
                (b + 1) * per
            }];
            let tm = idx.iter().map(|i| t[*i]).sum::<f64>() / idx.len() as f64;
            let per_param = (0..d)
                .map(|k| {
                    let mut v: Vec<f64> = idx.iter().map(|i| samples[*i][k]).collect();
                    (q(&mut v, 0.5), q(&mut v, 0.025), q(&mut v, 0.975))
                })
                .collect();
            (tm, per_param)
        })
        .collect();
    let (t0, t1) = (rows[0].0, rows[bins - 1].0);
    let pad = ((t1 - t0) * 0.05).max(1e-9);
    let mut svg = String::new();
    {
        let root =
            SVGBackend::with_string(&mut svg, (820, 70 + 260 * d as u32)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let (title, body) = root.split_vertically(60);
        title
            .draw_text(
                "Along the posterior's least fixed direction: how the parameters trade off",
                &("sans-serif", 18).into_text_style(&title),
                (15, 10),
            )
            .map_err(plot_err)?;
        title
            .draw_text(
                "(median and 95 % band of the samples in 20 bins of their coordinate along it)",
                &("sans-serif", 14).into_text_style(&title),
                (15, 35),
            )
            .map_err(plot_err)?;
        for (k, area) in body.split_evenly((d, 1)).iter().enumerate() {
            let (y0, y1) = limits[k];
            let mut ch = ChartBuilder::on(area)
                .margin(10)
                .x_label_area_size(35)
                .y_label_area_size(70)
                .build_cartesian_2d((t0 - pad)..(t1 + pad), y0..y1)
                .map_err(plot_err)?;
            ch.configure_mesh()
                .x_desc("coordinate along the direction (coded)")
                .y_desc(names[k].split(' ').next().unwrap_or(""))
                .draw()
                .map_err(plot_err)?;
            ch.draw_series(std::iter::once(Polygon::new(
                rows.iter()
                    .map(|r| (r.0, r.1[k].1))
                    .chain(rows.iter().rev().map(|r| (r.0, r.1[k].2)))
                    .collect::<Vec<_>>(),
                SAMPLE.mix(0.2).filled(),
            )))
            .map_err(plot_err)?;
            ch.draw_series(LineSeries::new(
                rows.iter().map(|r| (r.0, r.1[k].0)),
                SAMPLE.stroke_width(2),
            ))
            .map_err(plot_err)?
            .label(names[k].as_str())
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], SAMPLE.stroke_width(2)));
            ch.configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .position(SeriesLabelPosition::UpperRight)
                .draw()
                .map_err(plot_err)?;
        }
        root.present().map_err(plot_err)?;
    }
    svg_to_png(&svg, path)
}
