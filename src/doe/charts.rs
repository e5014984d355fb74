//! PNG charts of an analysis, drawn with plotters (SVG backend) and rasterised with resvg
//! using the embedded DejaVu Sans font, so charts look the same on every machine:
//! Pareto chart of standardised effects, predicted vs actual, and filled contours of the
//! fitted surface over two factors with the others held at a coded value.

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
            .build_cartesian_2d(0.0..xmax.max(1e-9), (0..n).into_segmented())
            .map_err(plot_err)?;
        let labels: Vec<String> = bars.iter().map(|b| b.0.clone()).collect();
        chart
            .configure_mesh()
            .disable_y_mesh()
            .x_desc(if using_t { "|t value|" } else { "|effect|" })
            .y_label_formatter(&|v| match v {
                SegmentValue::CenterOf(i) => labels.get(*i).cloned().unwrap_or_default(),
                _ => String::new(),
            })
            .draw()
            .map_err(plot_err)?;
        chart
            .draw_series(bars.iter().enumerate().map(|(i, (_, v, pos))| {
                let color = if *pos {
                    RGBColor(230, 120, 30)
                } else {
                    RGBColor(40, 100, 200)
                };
                Rectangle::new(
                    [
                        (0.0, SegmentValue::Exact(i)),
                        (*v, SegmentValue::Exact(i + 1)),
                    ],
                    color.filled(),
                )
            }))
            .map_err(plot_err)?;
        if let Some(t) = t_crit.filter(|t| t.is_finite() && using_t) {
            chart
                .draw_series(LineSeries::new(
                    vec![(t, SegmentValue::Exact(0)), (t, SegmentValue::Exact(n))],
                    BLACK.stroke_width(2),
                ))
                .map_err(plot_err)?
                .label(format!(
                    "t critical (p = 0.05, {} df) = {t:.3}",
                    a.fit.df_residual
                ))
                .legend(|(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2))
                });
            chart
                .configure_series_labels()
                .border_style(BLACK)
                .background_style(WHITE)
                .draw()
                .map_err(plot_err)?;
        }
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

/// Filled contours (10 bands) of the model over factors `i` (x) and `j` (y) in coded units,
/// the other factors held at `hold` (coded), with the design points projected on top.
pub fn contour(
    m: &SavedModel,
    i: usize,
    j: usize,
    hold: f64,
    points: &[Vec<f64>],
    path: &Path,
) -> Result<(), DoeError> {
    contour_of(
        &ContourSpec {
            title: &m.response,
            factors: &m.factors,
            extents: &m.design_extent,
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
    /// A coded point to mark with a red cross (e.g. the optimum).
    pub mark: Option<&'a [f64]>,
}

/// Filled-band contour chart of `f` over factors `i` and `j` (coded), the others held
/// at `hold` (captioned at the mark's values when there is a mark: `f` must then hold them
/// there itself), with the design `points` drawn (and the spec's mark).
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
    let ex = spec.extents[i].max(1.0);
    let ey = spec.extents[j].max(1.0);
    let grid = 80;
    let at = |u: f64, v: f64| {
        let mut x = vec![hold; k];
        x[i] = u;
        x[j] = v;
        f(&x)
    };
    let mut vals = Vec::new();
    for a in 0..=grid {
        for b in 0..=grid {
            vals.push(at(
                -ex + 2.0 * ex * a as f64 / grid as f64,
                -ey + 2.0 * ey * b as f64 / grid as f64,
            ));
        }
    }
    let zmin = vals.iter().cloned().fold(f64::INFINITY, f64::min);
    let zmax = vals.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let bands = 10.0;
    let band = |z: f64| {
        (((z - zmin) / (zmax - zmin).max(1e-12)) * bands)
            .floor()
            .min(bands - 1.0)
            / (bands - 1.0)
    };
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (820, 700)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let (left, right) = root.split_horizontally(680);
        let held: Vec<String> = (0..k)
            .filter(|&q| q != i && q != j)
            .map(|q| match spec.mark {
                Some(x) => format!("{} = {:.3} (the mark)", spec.factors[q], x[q]),
                None => format!("{} = {hold}", spec.factors[q]),
            })
            .collect();
        let mut chart = ChartBuilder::on(&left)
            .caption(
                format!(
                    "{}: {} vs {} (coded){}",
                    spec.title,
                    spec.factors[i],
                    spec.factors[j],
                    if held.is_empty() {
                        String::new()
                    } else {
                        format!(", {}", held.join(", "))
                    }
                ),
                ("sans-serif", 18),
            )
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(55)
            .build_cartesian_2d(-ex..ex, -ey..ey)
            .map_err(plot_err)?;
        chart
            .configure_mesh()
            .x_desc(format!("{} (coded)", spec.factors[i]))
            .y_desc(format!("{} (coded)", spec.factors[j]))
            .draw()
            .map_err(plot_err)?;
        let dx = 2.0 * ex / grid as f64;
        let dy = 2.0 * ey / grid as f64;
        chart
            .draw_series(
                (0..grid)
                    .flat_map(|a| (0..grid).map(move |b| (a, b)))
                    .map(|(a, b)| {
                        let u = -ex + dx * (a as f64 + 0.5);
                        let v = -ey + dy * (b as f64 + 0.5);
                        let c = band_color(band(at(u, v)));
                        Rectangle::new(
                            [
                                (u - dx / 2.0, v - dy / 2.0),
                                (u + dx / 2.0 + dx * 0.02, v + dy / 2.0 + dy * 0.02),
                            ],
                            c.filled(),
                        )
                    }),
            )
            .map_err(plot_err)?;
        chart
            .draw_series(
                points
                    .iter()
                    .map(|p| Circle::new((p[i], p[j]), 4, BLACK.filled())),
            )
            .map_err(plot_err)?;
        if let Some(x) = spec.mark {
            chart
                .draw_series(std::iter::once(Cross::new(
                    (x[i], x[j]),
                    9,
                    RED.stroke_width(3),
                )))
                .map_err(plot_err)?;
        }
        // Legend: band edges.
        let step = (zmax - zmin) / bands;
        for b in 0..bands as usize {
            let y = 60 + (bands as i32 - 1 - b as i32) * 50;
            right
                .draw(&Rectangle::new(
                    [(10, y), (40, y + 45)],
                    band_color(b as f64 / (bands - 1.0)).filled(),
                ))
                .map_err(plot_err)?;
            right
                .draw(&Text::new(
                    format!(
                        "{:.2}-{:.2}",
                        zmin + step * b as f64,
                        zmin + step * (b + 1) as f64
                    ),
                    (45, y + 16),
                    ("sans-serif", 13),
                ))
                .map_err(plot_err)?;
        }
        root.present().map_err(plot_err)?;
    }
    svg_to_png(&svg, path)
}
