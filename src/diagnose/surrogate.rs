//! The local linear surrogate of `diagnose`'s step 2 and its bounded weighted least
//! squares fit.

use super::gap::Point;
use faer::linalg::solvers::Solve;

/// The linear surrogate: baseline means plus coded steps times each direction's
/// signature; the fit minimises chi^2 over the free coded values within bounds.
pub(super) struct Surrogate<'a> {
    pub(super) points: &'a [Point],
    pub(super) base: Vec<f64>,
    pub(super) var_sim: Vec<f64>,
    /// Per direction: the signature at each point.
    pub(super) dirs: Vec<Vec<f64>>,
}

impl Surrogate<'_> {
    /// Standard uncertainty of m - y(x) at point i. The prediction
    /// y(x) = y_base + sum x_j (y_j - y_ref) mixes simulated means, each with variance
    /// var_sim (y_ref the independent reference baseline; the probes share its seeds, which
    /// is ignored, an overestimate of the variance), so its variance is
    /// var_sim (1 + (sum x_j)^2 + sum x_j^2) (Orear's effective-variance method).
    pub(super) fn sigma(&self, i: usize, x: &[f64]) -> f64 {
        let s: f64 = x.iter().sum();
        let f = 1.0 + s * s + x.iter().map(|v| v * v).sum::<f64>();
        (self.points[i].var_m + self.var_sim[i] * f).sqrt()
    }

    pub(super) fn predict(&self, i: usize, x: &[f64]) -> f64 {
        self.base[i]
            + x.iter()
                .zip(&self.dirs)
                .map(|(xj, d)| xj * d[i])
                .sum::<f64>()
    }

    pub(super) fn chi2(&self, x: &[f64], use_point: &dyn Fn(usize) -> bool) -> f64 {
        (0..self.points.len())
            .filter(|i| use_point(*i))
            .map(|i| ((self.points[i].m - self.predict(i, x)) / self.sigma(i, x)).powi(2))
            .sum()
    }

    /// Bounded weighted least squares, iteratively reweighted with the effective
    /// variances at the current x (20 rounds); `bounds[j]` = None fixes x_j at its start
    /// value. Of the iterates, the one with the smallest chi^2 is returned.
    pub(super) fn fit(
        &self,
        start: &[f64],
        bounds: &[Option<(f64, f64)>],
        use_point: &dyn Fn(usize) -> bool,
    ) -> Vec<f64> {
        let mut x = start.to_vec();
        let mut best = (self.chi2(&x, use_point), x.clone());
        for _ in 0..20 {
            let weights: Vec<f64> = (0..self.points.len())
                .map(|i| 1.0 / self.sigma(i, &x).powi(2))
                .collect();
            x = self.wls(start, bounds, use_point, &weights);
            let c = self.chi2(&x, use_point);
            if c < best.0 {
                best = (c, x.clone());
            }
        }
        best.1
    }

    fn wls(
        &self,
        start: &[f64],
        bounds: &[Option<(f64, f64)>],
        use_point: &dyn Fn(usize) -> bool,
        weights: &[f64],
    ) -> Vec<f64> {
        let mut x = start.to_vec();
        let mut free: Vec<usize> = (0..x.len()).filter(|j| bounds[*j].is_some()).collect();
        for _ in 0..=x.len() {
            if free.is_empty() {
                break;
            }
            let k = free.len();
            let mut a = faer::Mat::<f64>::zeros(k, k);
            let mut b = faer::Mat::<f64>::zeros(k, 1);
            for i in (0..self.points.len()).filter(|i| use_point(*i)) {
                let w = weights[i];
                let mut fixed = self.base[i];
                for (j, xj) in x.iter().enumerate() {
                    if !free.contains(&j) {
                        fixed += xj * self.dirs[j][i];
                    }
                }
                let r = self.points[i].m - fixed;
                for (p, &jp) in free.iter().enumerate() {
                    b[(p, 0)] += w * self.dirs[jp][i] * r;
                    for (q, &jq) in free.iter().enumerate() {
                        a[(p, q)] += w * self.dirs[jp][i] * self.dirs[jq][i];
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
}
