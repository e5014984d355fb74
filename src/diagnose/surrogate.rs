//! The local surrogate of `diagnose`'s step 2 and its bounded weighted least squares fit.
//!
//! The refitted calibrated parameters enter linearly (a coded step times its signature).
//! A candidate effect enters through its **ladder**: the signatures simulated at its probe
//! settings (rungs at coded 1, 2, ...; a discrete variant or a one-probe effect has one
//! rung), joined piecewise linearly through the baseline at coded 0 and extrapolated along
//! the first and last segments. One rung is the linear surrogate. Two rungs let an effect
//! whose response is not linear in its strength be fitted where it is: cohesion's grows
//! faster than linearly (the cohesive force against the seed's weight), so a single probe
//! at 1e5 J/m^3 read a truth at 2e5 as a much weaker effect and the fit went elsewhere.

use super::gap::Point;
use faer::linalg::solvers::Solve;

/// A candidate effect's coordinate: its rungs (coded positions of its probes, increasing,
/// the first at 1) and the signature simulated at each.
pub(super) struct Ladder {
    pub(super) rungs: Vec<f64>,
    pub(super) sigs: Vec<Vec<f64>>,
}

/// Weights of each rung's signature at coded `x` (piecewise linear through 0 at x = 0 and
/// 1 at each rung; beyond the last rung, or below 0, the nearest segment extrapolated).
pub(super) fn rung_weights(x: f64, rungs: &[f64]) -> Vec<f64> {
    let mut w = vec![0.0; rungs.len()];
    if rungs.len() == 1 || x <= rungs[0] {
        w[0] = x / rungs[0];
        return w;
    }
    let k = (1..rungs.len())
        .find(|k| x <= rungs[*k])
        .unwrap_or(rungs.len() - 1);
    let u = (x - rungs[k - 1]) / (rungs[k] - rungs[k - 1]);
    w[k - 1] = 1.0 - u;
    w[k] = u;
    w
}

/// The surrogate: baseline means plus coded steps times each refitted parameter's
/// signature, plus the candidate's ladder at the last coded value when there is one; the
/// fit minimises chi^2 over the free coded values within bounds.
pub(super) struct Surrogate<'a> {
    pub(super) points: &'a [Point],
    pub(super) base: Vec<f64>,
    pub(super) var_sim: Vec<f64>,
    /// Per linear direction (the refitted parameters): the signature at each point.
    pub(super) dirs: Vec<Vec<f64>>,
    /// The candidate effect, the last coded value (None: the re-calibration alone).
    pub(super) ladder: Option<Ladder>,
}

/// One linear piece of a surrogate: per point, the prediction at x = 0 and its slope in
/// each coded value.
struct Piece {
    base: Vec<f64>,
    dirs: Vec<Vec<f64>>,
}

impl Surrogate<'_> {
    /// The coefficients of the independently simulated means in the prediction at `x`,
    /// besides the baseline's 1: each refitted direction's x_j, then each rung's weight.
    fn coefficients(&self, x: &[f64]) -> Vec<f64> {
        let nd = self.dirs.len();
        let mut c = x[..nd].to_vec();
        if let Some(l) = &self.ladder {
            c.extend(rung_weights(x[nd], &l.rungs));
        }
        c
    }

    /// Standard uncertainty of m - y(x) at point i. The prediction
    /// y(x) = y_base + sum c_j (y_j - y_ref) mixes simulated means, each with variance
    /// var_sim (y_ref the independent reference baseline; the probes share its seeds, which
    /// is ignored, an overestimate of the variance), so its variance is
    /// var_sim (1 + (sum c_j)^2 + sum c_j^2) (Orear's effective-variance method), with c
    /// the coefficients of [`Surrogate::coefficients`].
    pub(super) fn sigma(&self, i: usize, x: &[f64]) -> f64 {
        let c = self.coefficients(x);
        let s: f64 = c.iter().sum();
        let f = 1.0 + s * s + c.iter().map(|v| v * v).sum::<f64>();
        (self.points[i].var_m + self.var_sim[i] * f).sqrt()
    }

    pub(super) fn predict(&self, i: usize, x: &[f64]) -> f64 {
        let nd = self.dirs.len();
        let mut y = self.base[i]
            + x[..nd]
                .iter()
                .zip(&self.dirs)
                .map(|(xj, d)| xj * d[i])
                .sum::<f64>();
        if let Some(l) = &self.ladder {
            y += rung_weights(x[nd], &l.rungs)
                .iter()
                .zip(&l.sigs)
                .map(|(w, s)| w * s[i])
                .sum::<f64>();
        }
        y
    }

    pub(super) fn chi2(&self, x: &[f64], use_point: &dyn Fn(usize) -> bool) -> f64 {
        (0..self.points.len())
            .filter(|i| use_point(*i))
            .map(|i| ((self.points[i].m - self.predict(i, x)) / self.sigma(i, x)).powi(2))
            .sum()
    }

    /// The ladder's segments as coded intervals [a, b] (the first open below, the last
    /// open above); one unbounded interval without a ladder or with one rung.
    fn segments(&self) -> Vec<(f64, f64)> {
        let Some(l) = self.ladder.as_ref().filter(|l| l.rungs.len() > 1) else {
            return vec![(f64::NEG_INFINITY, f64::INFINITY)];
        };
        let n = l.rungs.len();
        (0..n)
            .map(|k| {
                let a = if k == 0 {
                    f64::NEG_INFINITY
                } else {
                    l.rungs[k - 1]
                };
                let b = if k == n - 1 {
                    f64::INFINITY
                } else {
                    l.rungs[k]
                };
                (a, b)
            })
            .collect()
    }

    /// The surrogate as a linear function of x on the segment [a, b] (the ladder's
    /// weights are affine there, and continuous at the rungs, so two points of the closed
    /// segment give them exactly).
    fn piece(&self, (a, b): (f64, f64)) -> Piece {
        let mut dirs = self.dirs.clone();
        let mut base = self.base.clone();
        if let Some(l) = &self.ladder {
            let (p, q) = match (a.is_finite(), b.is_finite()) {
                (true, true) => (a, b),
                (false, true) => (b - 1.0, b),
                (true, false) => (a, a + 1.0),
                (false, false) => (0.0, 1.0),
            };
            let (wp, wq) = (rung_weights(p, &l.rungs), rung_weights(q, &l.rungs));
            let slope: Vec<f64> = wp.iter().zip(&wq).map(|(u, v)| (v - u) / (q - p)).collect();
            let w0: Vec<f64> = wp.iter().zip(&slope).map(|(u, s)| u - p * s).collect();
            let mix =
                |w: &[f64], i: usize| -> f64 { w.iter().zip(&l.sigs).map(|(w, s)| w * s[i]).sum() };
            for (i, y) in base.iter_mut().enumerate() {
                *y += mix(&w0, i);
            }
            dirs.push((0..self.points.len()).map(|i| mix(&slope, i)).collect());
        }
        Piece { base, dirs }
    }

    /// Bounded weighted least squares, iteratively reweighted with the effective
    /// variances at the current x (20 rounds), on each segment of the ladder in turn
    /// (there the surrogate is linear; the effect's bounds clipped to the segment);
    /// `bounds[j]` = None fixes x_j at its start value. Of all iterates, the one with the
    /// smallest chi^2 is returned. Without a ladder, or with one rung, this is one linear
    /// fit.
    pub(super) fn fit(
        &self,
        start: &[f64],
        bounds: &[Option<(f64, f64)>],
        use_point: &dyn Fn(usize) -> bool,
    ) -> Vec<f64> {
        let mut best = (self.chi2(start, use_point), start.to_vec());
        let last = start.len().saturating_sub(1);
        for seg in self.segments() {
            let mut seg_bounds = bounds.to_vec();
            let mut seg_start = start.to_vec();
            if self.ladder.is_some() {
                match bounds[last] {
                    Some((lo, hi)) => {
                        let (lo, hi) = (lo.max(seg.0), hi.min(seg.1));
                        if lo > hi {
                            continue; // the segment lies outside the physical range
                        }
                        seg_bounds[last] = Some((lo, hi));
                        seg_start[last] = start[last].clamp(lo, hi);
                    }
                    // A fixed effect value: only its own segment.
                    None if !(seg.0..=seg.1).contains(&start[last]) => continue,
                    None => {}
                }
            }
            let piece = self.piece(seg);
            let mut x = seg_start.clone();
            for _ in 0..20 {
                let weights: Vec<f64> = (0..self.points.len())
                    .map(|i| 1.0 / self.sigma(i, &x).powi(2))
                    .collect();
                x = wls(
                    self.points,
                    &piece,
                    &seg_start,
                    &seg_bounds,
                    use_point,
                    &weights,
                );
                let c = self.chi2(&x, use_point);
                if c < best.0 {
                    best = (c, x.clone());
                }
            }
        }
        best.1
    }
}

/// Weighted least squares of `piece` within `bounds` (an active set: a value found out
/// of its bounds is clamped there and the others refitted).
fn wls(
    points: &[Point],
    piece: &Piece,
    start: &[f64],
    bounds: &[Option<(f64, f64)>],
    use_point: &dyn Fn(usize) -> bool,
    weights: &[f64],
) -> Vec<f64> {
    let mut x = start.to_vec();
    let mut free: Vec<usize> = (0..x.len()).filter(|j| bounds[*j].is_some()).collect();
    let n = piece.base.len();
    for _ in 0..=x.len() {
        if free.is_empty() {
            break;
        }
        let k = free.len();
        let mut a = faer::Mat::<f64>::zeros(k, k);
        let mut b = faer::Mat::<f64>::zeros(k, 1);
        for i in (0..n).filter(|i| use_point(*i)) {
            let w = weights[i];
            let mut fixed = piece.base[i];
            for (j, xj) in x.iter().enumerate() {
                if !free.contains(&j) {
                    fixed += xj * piece.dirs[j][i];
                }
            }
            let r = points[i].m - fixed;
            for (p, &jp) in free.iter().enumerate() {
                b[(p, 0)] += w * piece.dirs[jp][i] * r;
                for (q, &jq) in free.iter().enumerate() {
                    a[(p, q)] += w * piece.dirs[jp][i] * piece.dirs[jq][i];
                }
            }
        }
        // Ridge of 1e-9 of the diagonal keeps a direction with no signature at 0.
        let tr = (0..k).map(|p| a[(p, p)]).fold(0.0, f64::max).max(1e-300);
        for p in 0..k {
            a[(p, p)] += 1e-9 * tr;
        }
        // Solved by LU with partial pivoting (no explicit inverse).
        let sol = a.partial_piv_lu().solve(&b);
        let mut clamped = None;
        for (p, &j) in free.iter().enumerate() {
            x[j] = sol[(p, 0)];
            let (lo, hi) = bounds[j].expect("free");
            if x[j] < lo || x[j] > hi {
                x[j] = x[j].clamp(lo, hi);
                clamped = Some(j);
            }
        }
        match clamped {
            Some(j) => free.retain(|f| *f != j),
            None => break,
        }
    }
    x
}
