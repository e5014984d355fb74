//! PNG charts of an analysis, drawn with plotters (SVG backend) and rasterised with resvg
//! using the embedded DejaVu Sans font, so charts look the same on every machine:
//! Pareto chart of standardised effects, predicted vs actual, and contour charts of the
//! fitted surface over two factors with the others held at a coded value (a fine colour
//! fill, labelled iso-lines, an optional target level, axes in actual units).

use super::DoeError;
use super::analysis::{Analysis, SavedModel};
use plotters::prelude::*;
use std::path::Path;

const FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

/// Rasterise an SVG document to a PNG file.
pub fn svg_to_png(svg: &str, path: &Path) -> Result<(), DoeError> {
    let mut opt = resvg::usvg::Options::default();
    opt.fontdb_mut().load_font_data(FONT.to_vec());
    opt.font_family = "DejaVu Sans".into();
    opt.fontdb_mut().set_sans_serif_family("DejaVu Sans");
    let tree = resvg::usvg::Tree::from_str(svg, &opt)
        .map_err(|e| DoeError::Io(format!("chart SVG: {e}")))?;
    let size = tree.size().to_int_size();
    let mut pixmap = resvg::tiny_skia::Pixmap::new(size.width(), size.height())
        .ok_or_else(|| DoeError::Io("chart has zero size".into()))?;
    pixmap.fill(resvg::tiny_skia::Color::WHITE);
    resvg::render(
        &tree,
        resvg::tiny_skia::Transform::default(),
        &mut pixmap.as_mut(),
    );
    // tiny-skia stores premultiplied RGBA; the background is opaque, so it is plain RGBA.
    let img = image::RgbaImage::from_raw(size.width(), size.height(), pixmap.data().to_vec())
        .ok_or_else(|| DoeError::Io("chart buffer size mismatch".into()))?;
    write_png_atomically(&img, path)
}

/// Write a PNG through a temporary file and a rename, so a reader never sees half a file.
pub fn write_png_atomically(img: &image::RgbaImage, path: &Path) -> Result<(), DoeError> {
    write_image_atomically(img, path, image::ImageFormat::Png)
}

/// Write a picture in `format` through a temporary file and a rename; a failed write
/// leaves nothing behind.
pub fn write_image_atomically(
    img: &image::RgbaImage,
    path: &Path,
    format: image::ImageFormat,
) -> Result<(), DoeError> {
    let tmp = crate::util::temp_path(path);
    let written = match format {
        // JPEG has no alpha channel.
        image::ImageFormat::Jpeg => image::DynamicImage::ImageRgba8(img.clone())
            .to_rgb8()
            .save_with_format(&tmp, format),
        _ => img.save_with_format(&tmp, format),
    }
    .map_err(|e| e.to_string())
    .and_then(|()| std::fs::rename(&tmp, path).map_err(|e| e.to_string()));
    written.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        DoeError::Io(format!("cannot write {}: {e}", path.display()))
    })
}

fn plot_err<E: std::fmt::Display>(e: E) -> DoeError {
    DoeError::Io(format!("chart: {e}"))
}

/// Pareto chart: |t| of each model term (standardised effect), largest first, with the
/// two-sided 5 % critical t as a line. Falls back to |effect| when t is undefined.
pub fn pareto(a: &Analysis, path: &Path) -> Result<(), DoeError> {
    let mut bars: Vec<(String, f64, bool)> = a
        .coefficients
        .iter()
        .skip(1)
        .map(|c| {
            (
                c.term.clone(),
                c.t.map(f64::abs).unwrap_or(c.estimate.abs() * 2.0),
                c.estimate >= 0.0,
            )
        })
        .collect();
    bars.sort_by(|x, y| y.1.total_cmp(&x.1));
    let t_crit = (a.fit.df_residual > 0).then(|| {
        use statrs::distribution::{ContinuousCDF, StudentsT};
        StudentsT::new(0.0, 1.0, a.fit.df_residual as f64)
            .map(|d| d.inverse_cdf(0.975))
            .unwrap_or(f64::NAN)
    });
    let using_t = a.coefficients.iter().skip(1).all(|c| c.t.is_some());
    let xmax = bars
        .iter()
        .map(|b| b.1)
        .fold(t_crit.unwrap_or(0.0), f64::max)
        * 1.15;
    let n = bars.len();
    let mut svg = String::new();
    {
        let root =
            SVGBackend::with_string(&mut svg, (800, 120 + 36 * n as u32)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!(
                    "Pareto chart of {} effects: {}",
                    if using_t {
                        "standardised (|t|)"
                    } else {
                        "absolute"
                    },
                    a.response
                ),
                ("sans-serif", 20),
            )
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(110)
            .build_cartesian_2d(0.0..xmax.max(1e-9), 0.0..n as f64)
            .map_err(plot_err)?;
        // Bar k (largest first, at the top) spans rows [n-1-k+gap, n-k-gap]: a gap of a
        // fifth of a row between bars; the term's label sits at the row's middle.
        let labels: Vec<String> = bars.iter().map(|b| b.0.clone()).collect();
        let row_of = |y: f64| -> Option<usize> {
            let k = n as f64 - 0.5 - y;
            (k.fract().abs() < 1e-6 && k >= 0.0).then_some(k.round() as usize)
        };
        chart
            .configure_mesh()
            .disable_y_mesh()
            .y_labels(2 * n + 1)
            .x_desc(if using_t { "|t value|" } else { "|effect|" })
            .y_desc("term")
            .y_label_formatter(&|y| {
                row_of(*y)
                    .and_then(|k| labels.get(k).cloned())
                    .unwrap_or_default()
            })
            .draw()
            .map_err(plot_err)?;
        let (positive, negative) = (RGBColor(230, 120, 30), RGBColor(40, 100, 200));
        let gap = 0.2;
        for (sign, color, label) in [
            (true, positive, "positive effect (raises the response)"),
            (false, negative, "negative effect (lowers it)"),
        ] {
            chart
                .draw_series(bars.iter().enumerate().filter(|(_, b)| b.2 == sign).map(
                    |(k, (_, v, _))| {
                        let top = (n - k) as f64;
                        Rectangle::new([(0.0, top - 1.0 + gap), (*v, top - gap)], color.filled())
                    },
                ))
                .map_err(plot_err)?
                .label(label)
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 16, y + 5)], color.filled())
                });
        }
        // The value at each bar's end.
        chart
            .draw_series(bars.iter().enumerate().map(|(k, (_, v, _))| {
                Text::new(
                    format!("{v:.2}"),
                    (*v + xmax * 0.01, (n - k) as f64 - 0.5 + 0.15),
                    ("sans-serif", 13),
                )
            }))
            .map_err(plot_err)?;
        if let Some(t) = t_crit.filter(|t| t.is_finite() && using_t) {
            chart
                .draw_series(LineSeries::new(
                    vec![(t, 0.0), (t, n as f64)],
                    BLACK.stroke_width(2),
                ))
                .map_err(plot_err)?
                .label(format!(
                    "t critical (p = 0.05, {} df) = {t:.3}: bars beyond it are significant",
                    a.fit.df_residual
                ))
                .legend(|(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .border_style(BLACK)
            .background_style(WHITE)
            .draw()
            .map_err(plot_err)?;
        root.present().map_err(plot_err)?;
    }
    svg_to_png(&svg, path)
}

/// Predicted vs actual, with the 1:1 line.
pub fn predicted_vs_actual(a: &Analysis, path: &Path) -> Result<(), DoeError> {
    let lo = a
        .diagnostics
        .iter()
        .flat_map(|d| [d.actual, d.predicted])
        .fold(f64::INFINITY, f64::min);
    let hi = a
        .diagnostics
        .iter()
        .flat_map(|d| [d.actual, d.predicted])
        .fold(f64::NEG_INFINITY, f64::max);
    let pad = (hi - lo).max(1e-9) * 0.05;
    let (lo, hi) = (lo - pad, hi + pad);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (700, 700)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!("Predicted vs actual: {} (R^2 = {:.4})", a.response, a.r2),
                ("sans-serif", 20),
            )
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(lo..hi, lo..hi)
            .map_err(plot_err)?;
        chart
            .configure_mesh()
            .x_desc("actual")
            .y_desc("predicted")
            .draw()
            .map_err(plot_err)?;
        chart
            .draw_series(LineSeries::new(
                vec![(lo, lo), (hi, hi)],
                BLACK.stroke_width(1),
            ))
            .map_err(plot_err)?;
        chart
            .draw_series(
                a.diagnostics.iter().map(|d| {
                    Circle::new((d.actual, d.predicted), 5, RGBColor(200, 40, 40).filled())
                }),
            )
            .map_err(plot_err)?;
        root.present().map_err(plot_err)?;
    }
    svg_to_png(&svg, path)
}

fn band_color(t: f64) -> RGBColor {
    // Blue (low) -> green -> red (high), t in [0, 1].
    let t = t.clamp(0.0, 1.0);
    let (r, g, b) = if t < 0.5 {
        let u = t / 0.5;
        (0.0, u, 1.0 - u)
    } else {
        let u = (t - 0.5) / 0.5;
        (u, 1.0 - u, 0.0)
    };
    RGBColor(
        (40.0 + 200.0 * r) as u8,
        (40.0 + 180.0 * g) as u8,
        (40.0 + 200.0 * b) as u8,
    )
}

/// Contour chart of the model over factors `i` (x) and `j` (y), the other factors held at
/// `hold` (coded), with the design points projected on top; axes in actual units when the
/// model knows its ranges.
pub fn contour(
    m: &SavedModel,
    i: usize,
    j: usize,
    hold: f64,
    points: &[Vec<f64>],
    path: &Path,
) -> Result<(), DoeError> {
    contour_target(m, i, j, hold, points, None, path)
}

/// [`contour`] with a target level drawn (a thick red iso-line, labelled).
pub fn contour_target(
    m: &SavedModel,
    i: usize,
    j: usize,
    hold: f64,
    points: &[Vec<f64>],
    target: Option<f64>,
    path: &Path,
) -> Result<(), DoeError> {
    contour_of(
        &ContourSpec {
            title: &m.response,
            factors: &m.factors,
            extents: &m.design_extent,
            ranges: m.ranges.as_deref(),
            target,
            mark: None,
        },
        &|x: &[f64]| m.predict(x),
        i,
        j,
        hold,
        points,
        path,
    )
}

/// What a contour chart of any function of the coded factors shows.
pub struct ContourSpec<'a> {
    /// What is plotted (the caption's first word).
    pub title: &'a str,
    /// Factor names.
    pub factors: &'a [String],
    /// Largest |coded| value of each factor (the plotted box, at least +-1).
    pub extents: &'a [f64],
    /// Each factor's (low, high) in actual units (coded -1, +1): the axes are then in
    /// actual units.
    pub ranges: Option<&'a [(f64, f64)]>,
    /// A level to draw as a thick red iso-line (e.g. the measured target).
    pub target: Option<f64>,
    /// A coded point to mark with a red cross (e.g. the optimum).
    pub mark: Option<&'a [f64]>,
}

/// "Nice" levels (1, 2 or 5 x 10^k apart) inside (lo, hi), about `n` of them.
fn nice_levels(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    if !lo.is_finite() || !hi.is_finite() || hi <= lo {
        return Vec::new();
    }
    let raw = (hi - lo) / n as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|k| k * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let mut v = Vec::new();
    let mut x = (lo / step).ceil() * step;
    while x < hi {
        if x > lo {
            v.push(x);
        }
        x += step;
    }
    v
}

/// Iso-line segments of `level` on a grid of values `z[a][b]` at x = xs[a], y = ys[b]
/// (marching squares; a saddle cell is split by the order of its crossings).
fn iso_segments(
    z: &[Vec<f64>],
    xs: &[f64],
    ys: &[f64],
    level: f64,
) -> Vec<((f64, f64), (f64, f64))> {
    let mut out = Vec::new();
    for a in 0..xs.len() - 1 {
        for b in 0..ys.len() - 1 {
            // Corners counter-clockwise: (a, b), (a+1, b), (a+1, b+1), (a, b+1).
            let c = [
                (xs[a], ys[b], z[a][b]),
                (xs[a + 1], ys[b], z[a + 1][b]),
                (xs[a + 1], ys[b + 1], z[a + 1][b + 1]),
                (xs[a], ys[b + 1], z[a][b + 1]),
            ];
            let mut cross = Vec::new();
            for e in 0..4 {
                let (p, q) = (c[e], c[(e + 1) % 4]);
                // A corner at or above the level is "in": an edge crosses when its ends
                // differ (so a level through grid points is drawn too).
                if (p.2 >= level) != (q.2 >= level) {
                    let t = (level - p.2) / (q.2 - p.2);
                    cross.push((p.0 + t * (q.0 - p.0), p.1 + t * (q.1 - p.1)));
                }
            }
            for pair in cross.chunks(2) {
                if let [u, v] = pair {
                    out.push((*u, *v));
                }
            }
        }
    }
    out
}

/// Contour chart of `f` over factors `i` and `j`, the others held at `hold` (captioned at
/// the mark's values when there is a mark: `f` must then hold them there itself): a fine
/// colour fill, labelled iso-lines at nice levels, the spec's target level in red, the
/// design `points` and the mark; axes in actual units when the spec has ranges.
pub fn contour_of(
    spec: &ContourSpec,
    f: &dyn Fn(&[f64]) -> f64,
    i: usize,
    j: usize,
    hold: f64,
    points: &[Vec<f64>],
    path: &Path,
) -> Result<(), DoeError> {
    let k = spec.factors.len();
    if i >= k || j >= k || i == j || spec.extents.len() != k {
        return Err(DoeError::Data(format!(
            "contour: factors {i} and {j} must be two different factors of {k}"
        )));
    }
    let ranges = spec.ranges.filter(|r| r.len() == k);
    // Coded -> plotted (actual units when known).
    let to_axis = |q: usize, c: f64| match ranges {
        Some(r) => super::design::coded_to_actual(c, r[q].0, r[q].1),
        None => c,
    };
    let ex = spec.extents[i].max(1.0);
    let ey = spec.extents[j].max(1.0);
    let grid = 120;
    let at = |u: f64, v: f64| {
        let mut x = vec![hold; k];
        x[i] = u;
        x[j] = v;
        f(&x)
    };
    let cu: Vec<f64> = (0..=grid)
        .map(|a| -ex + 2.0 * ex * a as f64 / grid as f64)
        .collect();
    let cv: Vec<f64> = (0..=grid)
        .map(|b| -ey + 2.0 * ey * b as f64 / grid as f64)
        .collect();
    let z: Vec<Vec<f64>> = cu
        .iter()
        .map(|u| cv.iter().map(|v| at(*u, *v)).collect())
        .collect();
    let xs: Vec<f64> = cu.iter().map(|u| to_axis(i, *u)).collect();
    let ys: Vec<f64> = cv.iter().map(|v| to_axis(j, *v)).collect();
    let zmin = z.iter().flatten().cloned().fold(f64::INFINITY, f64::min);
    let zmax = z
        .iter()
        .flatten()
        .cloned()
        .fold(f64::NEG_INFINITY, f64::max);
    let shade = |v: f64| band_color((v - zmin) / (zmax - zmin).max(1e-12));
    let light = |c: RGBColor| {
        RGBColor(
            (f64::from(c.0) * 0.55 + 255.0 * 0.45) as u8,
            (f64::from(c.1) * 0.55 + 255.0 * 0.45) as u8,
            (f64::from(c.2) * 0.55 + 255.0 * 0.45) as u8,
        )
    };
    let (x0, x1) = (xs[0].min(xs[grid]), xs[0].max(xs[grid]));
    let (y0, y1) = (ys[0].min(ys[grid]), ys[0].max(ys[grid]));
    let axis_name = |q: usize| {
        if ranges.is_some() {
            spec.factors[q].clone()
        } else {
            format!("{} (coded)", spec.factors[q])
        }
    };
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (860, 700)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let (left, right) = root.split_horizontally(720);
        let held: Vec<String> = (0..k)
            .filter(|&q| q != i && q != j)
            .map(|q| match spec.mark {
                Some(x) => format!("{} = {:.4} (the mark)", spec.factors[q], to_axis(q, x[q])),
                None => format!("{} = {:.4}", spec.factors[q], to_axis(q, hold)),
            })
            .collect();
        let mut chart = ChartBuilder::on(&left)
            .caption(
                format!(
                    "{}: {} vs {}{}",
                    spec.title,
                    spec.factors[i],
                    spec.factors[j],
                    if held.is_empty() {
                        String::new()
                    } else {
                        format!(", {}", held.join(", "))
                    }
                ),
                ("sans-serif", 17),
            )
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(plot_err)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc(axis_name(i))
            .y_desc(axis_name(j))
            .draw()
            .map_err(plot_err)?;
        // Fine fill: one light cell per grid cell, coloured by its centre's value.
        chart
            .draw_series(
                (0..grid)
                    .flat_map(|a| (0..grid).map(move |b| (a, b)))
                    .map(|(a, b)| {
                        let v = 0.25 * (z[a][b] + z[a + 1][b] + z[a][b + 1] + z[a + 1][b + 1]);
                        Rectangle::new(
                            [(xs[a], ys[b]), (xs[a + 1], ys[b + 1])],
                            light(shade(v)).filled(),
                        )
                    }),
            )
            .map_err(plot_err)?;
        // Iso-lines at nice levels, each labelled once near the chart's centre.
        let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
        for level in nice_levels(zmin, zmax, 8) {
            let segs = iso_segments(&z, &xs, &ys, level);
            chart
                .draw_series(segs.iter().map(|(p, q)| {
                    PathElement::new(vec![*p, *q], RGBColor(60, 60, 60).stroke_width(1))
                }))
                .map_err(plot_err)?;
            if let Some((p, _)) = segs.iter().min_by(|a, b| {
                let d = |s: &((f64, f64), (f64, f64))| {
                    ((s.0.0 - cx) / (x1 - x0)).powi(2) + ((s.0.1 - cy) / (y1 - y0)).powi(2)
                };
                d(a).total_cmp(&d(b))
            }) {
                chart
                    .draw_series(std::iter::once(Text::new(
                        format!("{level}"),
                        *p,
                        ("sans-serif", 12).into_font().color(&BLACK),
                    )))
                    .map_err(plot_err)?;
            }
        }
        if let Some(t) = spec.target {
            let segs = iso_segments(&z, &xs, &ys, t);
            chart
                .draw_series(
                    segs.iter()
                        .map(|(p, q)| PathElement::new(vec![*p, *q], RED.stroke_width(3))),
                )
                .map_err(plot_err)?;
            if let Some((p, _)) = segs.get(segs.len() / 2) {
                chart
                    .draw_series(std::iter::once(Text::new(
                        format!("target {t}"),
                        *p,
                        ("sans-serif", 14).into_font().color(&RED),
                    )))
                    .map_err(plot_err)?;
            }
        }
        chart
            .draw_series(
                points
                    .iter()
                    .map(|p| Circle::new((to_axis(i, p[i]), to_axis(j, p[j])), 4, BLACK.filled())),
            )
            .map_err(plot_err)?;
        if let Some(x) = spec.mark {
            chart
                .draw_series(std::iter::once(Cross::new(
                    (to_axis(i, x[i]), to_axis(j, x[j])),
                    9,
                    RED.stroke_width(3),
                )))
                .map_err(plot_err)?;
        }
        // Colour bar with its value at each end and at the iso-line levels.
        let (top, bottom) = (60i32, 600i32);
        let steps = 100;
        for s in 0..steps {
            let t0 = s as f64 / steps as f64;
            let y = bottom - ((bottom - top) as f64 * (t0 + 1.0 / steps as f64)) as i32;
            let h = ((bottom - top) as f64 / steps as f64).ceil() as i32 + 1;
            right
                .draw(&Rectangle::new(
                    [(10, y), (35, y + h)],
                    light(band_color(t0)).filled(),
                ))
                .map_err(plot_err)?;
        }
        let label_at = |v: f64| {
            bottom - ((v - zmin) / (zmax - zmin).max(1e-12) * (bottom - top) as f64) as i32
        };
        for v in [zmin, zmax].into_iter().chain(nice_levels(zmin, zmax, 8)) {
            right
                .draw(&Text::new(
                    format!("{v:.4}"),
                    (40, label_at(v) - 6),
                    ("sans-serif", 12),
                ))
                .map_err(plot_err)?;
        }
        root.present().map_err(plot_err)?;
    }
    svg_to_png(&svg, path)
}

/// 3D response surface of the model over factors `i` and `j` (the others held at `hold`,
/// coded), in actual units when the model knows its ranges, coloured by height, with the
/// `target` level drawn as a horizontal red outline when it lies within the surface's range.
pub fn surface_3d(
    m: &SavedModel,
    i: usize,
    j: usize,
    hold: f64,
    target: Option<f64>,
    path: &Path,
) -> Result<(), DoeError> {
    let k = m.factors.len();
    if i >= k || j >= k || i == j {
        return Err(DoeError::Data(format!(
            "surface: factors {i} and {j} must be two different factors of {k}"
        )));
    }
    let ranges = m.ranges.as_ref().filter(|r| r.len() == k);
    let to_axis = |q: usize, c: f64| match ranges {
        Some(r) => super::design::coded_to_actual(c, r[q].0, r[q].1),
        None => c,
    };
    let to_coded = |q: usize, a: f64| match ranges {
        Some(r) => (2.0 * a - (r[q].0 + r[q].1)) / (r[q].1 - r[q].0),
        None => a,
    };
    let (ex, ey) = (m.design_extent[i].max(1.0), m.design_extent[j].max(1.0));
    let n = 40;
    let xs: Vec<f64> = (0..=n)
        .map(|a| to_axis(i, -ex + 2.0 * ex * a as f64 / n as f64))
        .collect();
    let ys: Vec<f64> = (0..=n)
        .map(|b| to_axis(j, -ey + 2.0 * ey * b as f64 / n as f64))
        .collect();
    let at = |x: f64, y: f64| {
        let mut c = vec![hold; k];
        c[i] = to_coded(i, x);
        c[j] = to_coded(j, y);
        m.predict(&c)
    };
    let mut zmin = f64::INFINITY;
    let mut zmax = f64::NEG_INFINITY;
    for x in &xs {
        for y in &ys {
            let z = at(*x, *y);
            zmin = zmin.min(z);
            zmax = zmax.max(z);
        }
    }
    let (zlo, zhi) = match target {
        Some(t) => (zmin.min(t), zmax.max(t)),
        None => (zmin, zmax),
    };
    let pad = 0.02 * (zhi - zlo).max(1e-12);
    let (x0, x1) = (xs[0].min(xs[n]), xs[0].max(xs[n]));
    let (y0, y1) = (ys[0].min(ys[n]), ys[0].max(ys[n]));
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (820, 680)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let held: Vec<String> = (0..k)
            .filter(|&q| q != i && q != j)
            .map(|q| format!("{} = {:.4}", m.factors[q], to_axis(q, hold)))
            .collect();
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!(
                    "{} over {} and {}{}{}",
                    m.response,
                    m.factors[i],
                    m.factors[j],
                    if held.is_empty() { "" } else { ", " },
                    held.join(", ")
                ),
                ("sans-serif", 17),
            )
            .margin(20)
            .build_cartesian_3d(x0..x1, (zlo - pad)..(zhi + pad), y0..y1)
            .map_err(plot_err)?;
        chart.with_projection(|mut pb| {
            pb.yaw = 0.6;
            pb.pitch = 0.45;
            pb.scale = 0.85;
            pb.into_matrix()
        });
        chart
            .configure_axes()
            .light_grid_style(BLACK.mix(0.1))
            .max_light_lines(4)
            .x_labels(5)
            .z_labels(5)
            .draw()
            .map_err(plot_err)?;
        let style = |z: &f64| {
            band_color((z - zmin) / (zmax - zmin).max(1e-12))
                .mix(0.85)
                .filled()
        };
        chart
            .draw_series(
                SurfaceSeries::xoz(xs.iter().cloned(), ys.iter().cloned(), at).style_func(&style),
            )
            .map_err(plot_err)?;
        if let Some(t) = target {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![
                        (x0, t, y0),
                        (x1, t, y0),
                        (x1, t, y1),
                        (x0, t, y1),
                        (x0, t, y0),
                    ],
                    RED.stroke_width(2),
                )))
                .map_err(plot_err)?;
            chart
                .draw_series(std::iter::once(Text::new(
                    format!("target {t}"),
                    (x1, t, y0),
                    ("sans-serif", 14).into_font().color(&RED),
                )))
                .map_err(plot_err)?;
        }
        // Axis names at the ends of the axes.
        chart
            .draw_series(
                [
                    (m.factors[i].as_str(), (0.5 * (x0 + x1), zlo - pad, y1)),
                    (m.factors[j].as_str(), (x1, zlo - pad, 0.5 * (y0 + y1))),
                    (m.response.as_str(), (x0, zhi + pad, y0)),
                ]
                .map(|(l, p)| Text::new(l.to_string(), p, ("sans-serif", 15))),
            )
            .map_err(plot_err)?;
        root.present().map_err(plot_err)?;
    }
    svg_to_png(&svg, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nice_levels_are_round_and_inside() {
        // (33.29 - 23.25) / 8 = 1.255: step 2.
        assert_eq!(
            nice_levels(23.25, 33.29, 8),
            vec![24.0, 26.0, 28.0, 30.0, 32.0]
        );
        // 23.6 / 8 = 2.95: step 5.
        assert_eq!(
            nice_levels(497.6, 521.2, 8),
            vec![500.0, 505.0, 510.0, 515.0, 520.0]
        );
        assert!(nice_levels(1.0, 1.0, 8).is_empty());
        assert!(nice_levels(f64::NAN, 1.0, 8).is_empty());
    }

    #[test]
    fn iso_lines_of_a_plane_are_straight_at_their_level() {
        // z = x + 2 y on [0, 1]^2: the level 1.5 is the line x = 1.5 - 2 y, through grid
        // points; every segment end lies on it (linear interpolation is exact for a plane).
        let xs: Vec<f64> = (0..=10).map(|a| a as f64 / 10.0).collect();
        let z: Vec<Vec<f64>> = xs
            .iter()
            .map(|x| xs.iter().map(|y| x + 2.0 * y).collect())
            .collect();
        let segs = iso_segments(&z, &xs, &xs, 1.5);
        assert!(!segs.is_empty());
        for (p, q) in segs {
            for (x, y) in [p, q] {
                assert!((x + 2.0 * y - 1.5).abs() < 1e-12, "({x}, {y})");
            }
        }
    }
}
