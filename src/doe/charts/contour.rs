//! Contour charts of a function of the coded factors over two of them: a fine colour
//! fill, labelled iso-lines at nice levels, an optional target level and mark, the design
//! points, a colour bar, axes in actual units when the ranges are known.

use super::{DoeError, plot_err, svg_to_png};
use crate::doe::analysis::SavedModel;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use std::path::Path;

/// The fill colour of a normalised level t in [0, 1]: blue (low), green, red (high).
pub(super) fn band_color(t: f64) -> RGBColor {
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

/// A colour washed towards white (the fill under the iso-lines stays readable).
fn light(c: RGBColor) -> RGBColor {
    RGBColor(
        (f64::from(c.0) * 0.55 + 255.0 * 0.45) as u8,
        (f64::from(c.1) * 0.55 + 255.0 * 0.45) as u8,
        (f64::from(c.2) * 0.55 + 255.0 * 0.45) as u8,
    )
}

/// A function of the coded factors sampled on a (grid + 1)^2 lattice over factors (i, j)
/// spanning +-extent (coded), the others held at `hold`: values z[a][b], the lattice in
/// plotted units, the value range.
struct Grid {
    z: Vec<Vec<f64>>,
    xs: Vec<f64>,
    ys: Vec<f64>,
    zmin: f64,
    zmax: f64,
}

impl Grid {
    fn sample(
        f: &dyn Fn(&[f64]) -> f64,
        k: usize,
        (i, j): (usize, usize),
        (ex, ey): (f64, f64),
        hold: f64,
        grid: usize,
        to_axis: &dyn Fn(usize, f64) -> f64,
    ) -> Grid {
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
        let zmin = z.iter().flatten().cloned().fold(f64::INFINITY, f64::min);
        let zmax = z
            .iter()
            .flatten()
            .cloned()
            .fold(f64::NEG_INFINITY, f64::max);
        Grid {
            xs: cu.iter().map(|u| to_axis(i, *u)).collect(),
            ys: cv.iter().map(|v| to_axis(j, *v)).collect(),
            z,
            zmin,
            zmax,
        }
    }
}

/// The colour bar beside a contour chart, with its value at each end and at the
/// iso-line levels.
fn colour_bar(
    right: &DrawingArea<SVGBackend<'_>, plotters::coord::Shift>,
    zmin: f64,
    zmax: f64,
) -> Result<(), DoeError> {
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
    let label_at =
        |v: f64| bottom - ((v - zmin) / (zmax - zmin).max(1e-12) * (bottom - top) as f64) as i32;
    for v in [zmin, zmax].into_iter().chain(nice_levels(zmin, zmax, 8)) {
        right
            .draw(&Text::new(
                format!("{v:.4}"),
                (40, label_at(v) - 6),
                ("sans-serif", 12),
            ))
            .map_err(plot_err)?;
    }
    Ok(())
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

/// The segments whose ends fall on different pixels: shorter ones draw nothing, and the
/// rasteriser refuses to stroke a path of no length (it warns once per segment).
fn on_screen<DB: DrawingBackend>(
    chart: &ChartContext<'_, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    segs: Vec<((f64, f64), (f64, f64))>,
) -> Vec<((f64, f64), (f64, f64))> {
    segs.into_iter()
        .filter(|(p, q)| chart.backend_coord(p) != chart.backend_coord(q))
        .collect()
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
        Some(r) => crate::doe::design::coded_to_actual(c, r[q].0, r[q].1),
        None => c,
    };
    let ex = spec.extents[i].max(1.0);
    let ey = spec.extents[j].max(1.0);
    let grid = 120;
    let Grid {
        z,
        xs,
        ys,
        zmin,
        zmax,
    } = Grid::sample(f, k, (i, j), (ex, ey), hold, grid, &to_axis);
    let shade = |v: f64| band_color((v - zmin) / (zmax - zmin).max(1e-12));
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
            let segs = on_screen(&chart, iso_segments(&z, &xs, &ys, level));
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
            let segs = on_screen(&chart, iso_segments(&z, &xs, &ys, t));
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
        colour_bar(&right, zmin, zmax)?;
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

    /// On a 100 px wide chart of [0, 1]^2, a segment 1e-3 long (0.1 px) is dropped and one
    /// 0.5 long is kept: the SVG would otherwise hold a path of no length.
    #[test]
    fn sub_pixel_segments_are_not_drawn() {
        let mut svg = String::new();
        {
            let root = SVGBackend::with_string(&mut svg, (100, 100)).into_drawing_area();
            let chart = ChartBuilder::on(&root)
                .build_cartesian_2d(0.0..1.0, 0.0..1.0)
                .expect("chart");
            let kept = on_screen(
                &chart,
                vec![((0.2, 0.2), (0.201, 0.2)), ((0.1, 0.1), (0.6, 0.1))],
            );
            assert_eq!(kept, vec![((0.1, 0.1), (0.6, 0.1))]);
        }
    }
}
