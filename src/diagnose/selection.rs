//! Steps 2 and 3: the re-calibration (M0) and each candidate (M1 = M0 + one effect) fitted
//! on the local linear surrogate, their F tests and AIC, the naming rule with its guards,
//! the measurement that would separate tied candidates, and the verdict sentence.

use super::effects::Effect;
use super::gap::{Gap, Point, chi2_p, responses_made_worse};
use super::measurements::{Measurements, Response};
use super::surrogate::{Ladder, Surrogate, rung_weights};
use super::uncertainty::VariantRuns;
use super::{CandidateResult, round_sig};
use crate::config::Config;
use statrs::distribution::{ContinuousCDF, FisherSnedecor};
use std::collections::BTreeMap;

/// What every fit shares: the points and their simulation variances, the baseline and
/// reference runs, the refitted parameters' steps and bounds, and M0.
pub(super) struct Fitting<'a> {
    pub(super) points: &'a [Point],
    pub(super) base: &'a VariantRuns,
    pub(super) reference: &'a VariantRuns,
    /// Runs of each refitted parameter's step, and its (current, probe) values.
    pub(super) dir_runs: &'a [VariantRuns],
    pub(super) dir_values: &'a [(f64, f64)],
    /// Config paths of the refitted parameters.
    pub(super) refit: &'a [(String, f64)],
    /// Variance of a simulated mean at each point.
    pub(super) var_sim: Vec<f64>,
    /// Coded bounds of each refitted parameter.
    pub(super) refit_bounds: Vec<Option<(f64, f64)>>,
    /// chi^2 and points per response of the model as given.
    pub(super) chi2_before: BTreeMap<Response, (f64, usize)>,
    /// Conditions.
    pub(super) nc: usize,
}

/// A fitted M0 (the recalibration): its chi^2 and degrees of freedom.
pub(super) struct M0 {
    pub(super) chi2: f64,
    pub(super) dof: i64,
}

impl<'a> Fitting<'a> {
    /// Signature of a variant at every point: its means minus the reference's.
    fn signature(&self, v: &VariantRuns) -> Vec<f64> {
        self.points
            .iter()
            .map(|p| v.mean(p.c, p.r) - self.reference.mean(p.c, p.r))
            .collect()
    }

    /// The surrogate over the refit directions, plus a candidate's ladder (its rungs'
    /// coded positions and runs) when there is one.
    fn surrogate(&self, effect: Option<(Vec<f64>, &[VariantRuns])>) -> Surrogate<'a> {
        let dirs: Vec<Vec<f64>> = self.dir_runs.iter().map(|v| self.signature(v)).collect();
        let ladder = effect.map(|(rungs, runs)| Ladder {
            rungs,
            sigs: runs.iter().map(|v| self.signature(v)).collect(),
        });
        Surrogate {
            points: self.points,
            base: self
                .points
                .iter()
                .map(|p| self.base.mean(p.c, p.r))
                .collect(),
            var_sim: self.var_sim.clone(),
            dirs,
            ladder,
        }
    }

    /// chi^2 and points per response of the surrogate `s` at `x`.
    fn chi2_of(&self, s: &Surrogate, x: &[f64]) -> BTreeMap<Response, (f64, usize)> {
        Response::ALL
            .into_iter()
            .map(|r| {
                let n = self.points.iter().filter(|p| p.r == r).count();
                (r, (s.chi2(x, &|i: usize| self.points[i].r == r), n))
            })
            .collect()
    }

    /// Leave-one-condition-out chi^2 per point: fit on the other conditions, predict the
    /// held-out one (None with a single condition).
    fn held_out(&self, s: &Surrogate, start: &[f64], bounds: &[Option<(f64, f64)>]) -> Option<f64> {
        if self.nc < 2 {
            return None;
        }
        let mut total = 0.0;
        for c in 0..self.nc {
            let train = |i: usize| self.points[i].c != c;
            let test = |i: usize| self.points[i].c == c;
            let x = s.fit(start, bounds, &train);
            total += s.chi2(&x, &test);
        }
        Some(total / self.points.len() as f64)
    }

    /// The refitted parameters' values at coded `x`.
    pub(super) fn refit_params(&self, x: &[f64]) -> BTreeMap<String, serde_json::Value> {
        self.refit
            .iter()
            .zip(self.dir_values)
            .zip(x)
            .map(|(((path, _), (cur, probe)), xj)| {
                (
                    path.clone(),
                    serde_json::json!(round_sig(cur + xj * (probe - cur))),
                )
            })
            .collect()
    }

    /// M0, the re-calibration alone, and its record against the model as given.
    pub(super) fn recalibration(&self, gap_before: &Gap) -> (M0, CandidateResult) {
        let nref = self.refit.len();
        let all_points = |_: usize| true;
        let s0 = self.surrogate(None);
        let x0 = s0.fit(&vec![0.0; nref], &self.refit_bounds, &all_points);
        let chi2 = s0.chi2(&x0, &all_points);
        let dof = self.points.len() as i64 - nref as i64;
        let rec = CandidateResult {
            effect: "recalibration".into(),
            parameters: self.refit_params(&x0),
            chi2_per_dof: (dof > 0).then(|| chi2 / dof as f64),
            chi2,
            delta_ic: self.points.len() as f64
                * (chi2.max(1e-300) / gap_before.chi2.max(1e-300)).ln()
                + 2.0 * nref as f64,
            p_value: chi2_p(chi2, dof),
            significant: false,
            signature: Vec::new(),
            held_out_chi2_per_point: self.held_out(&s0, &vec![0.0; nref], &self.refit_bounds),
            chi2_by_response: by_name(&self.chi2_of(&s0, &x0)),
            worsens: Vec::new(),
            at_bound: x0
                .iter()
                .zip(&self.refit_bounds)
                .any(|(x, b)| b.is_some_and(|b| at_bound(*x, b))),
        };
        (M0 { chi2, dof }, rec)
    }

    /// Candidate `e` (its probes' runs `runs`, nearest the baseline first) fitted as
    /// M1 = M0 + e, tested against `m0` at significance `alpha`; with its coded values
    /// (the refitted ones, then e's, in units of its first probe).
    pub(super) fn candidate(
        &self,
        model: &Config,
        e: &Effect,
        runs: &[VariantRuns],
        m0: &M0,
        alpha: f64,
    ) -> (CandidateResult, Vec<f64>) {
        let nref = self.refit.len();
        let all_points = |_: usize| true;
        let s1 = self.surrogate(Some((e.rungs(model), runs)));
        let mut bounds = self.refit_bounds.clone();
        let mut start1 = vec![0.0; nref];
        let span = e.span(model);
        match (&e.parameter, span) {
            (Some(p), Some((cur, probe))) => {
                let a = (p.range[0] - cur) / (probe - cur);
                let b = (p.range[1] - cur) / (probe - cur);
                bounds.push(Some((a.min(b), a.max(b))));
                start1.push(0.0);
            }
            _ => {
                bounds.push(None); // a discrete variant is on (x = 1) or not at all
                start1.push(1.0);
            }
        }
        let x1 = s1.fit(&start1, &bounds, &all_points);
        let chi2_1 = s1.chi2(&x1, &all_points);
        let dof1 = m0.dof - 1;
        let drop = (m0.chi2 - chi2_1).max(0.0);
        // Extra-sum-of-squares F test (nested weighted least squares): F = drop / (chi2_1 /
        // dof1) ~ F(1, dof1). It estimates the residual scale instead of trusting the
        // replicate variances, which two replicates per condition estimate poorly.
        let p = (dof1 > 0).then(|| {
            let f = drop / (chi2_1 / dof1 as f64).max(1e-300);
            FisherSnedecor::new(1.0, dof1 as f64).map_or(f64::NAN, |d| 1.0 - d.cdf(f))
        });
        // AIC with the residual scale estimated: N ln(chi2 / N) + 2 k.
        let npts = self.points.len() as f64;
        let delta_ic = npts * (chi2_1.max(1e-300) / m0.chi2.max(1e-300)).ln() + 2.0;
        let mut params = self.refit_params(&x1[..nref]);
        let xe = x1[nref];
        match span {
            Some((cur, probe)) => {
                params.insert(
                    e.parameter.as_ref().expect("continuous").name.into(),
                    serde_json::json!(round_sig(cur + xe * (probe - cur))),
                );
            }
            _ => {
                params.insert("variant".into(), serde_json::json!(e.variant_label(model)));
            }
        }
        let signature = self
            .points
            .iter()
            .zip(&s1.ladder.as_ref().expect("a candidate has a ladder").sigs[0])
            .map(|(pt, d)| (pt.c, pt.r, *d))
            .collect();
        // Naming guards: no response made worse, no parameter fitted at its bound.
        let after = self.chi2_of(&s1, &x1);
        let worsens: Vec<String> = responses_made_worse(&self.chi2_before, &after)
            .iter()
            .map(|r| r.column().to_string())
            .collect();
        let at_bound = bounds[nref].is_some_and(|b| at_bound(xe, b));
        let result = CandidateResult {
            effect: e.name.into(),
            parameters: params,
            chi2_per_dof: (dof1 > 0).then(|| chi2_1 / dof1 as f64),
            chi2: chi2_1,
            delta_ic,
            p_value: p,
            significant: dof1 > 0
                && p.is_some_and(|p| p < alpha)
                && delta_ic < 0.0
                && worsens.is_empty()
                && !at_bound,
            signature,
            held_out_chi2_per_point: self.held_out(&s1, &start1, &bounds),
            chi2_by_response: by_name(&after),
            worsens,
            at_bound,
        };
        (result, x1)
    }

    /// The discriminating measurement between candidates `a` and `b` (fitted at `fits`,
    /// probe runs `cand_runs`): where their predictions differ most in units of the
    /// simulation uncertainty of a difference of two means (`var_mean(c, r)`: the variance
    /// of one simulated mean).
    pub(super) fn suggest(
        &self,
        meas: &Measurements,
        results: &[CandidateResult],
        fits: &[Vec<f64>],
        cand_runs: &[Vec<VariantRuns>],
        rungs: &[Vec<f64>],
        var_mean: &dyn Fn(usize, Response) -> f64,
        (a, b): (usize, usize),
    ) -> serde_json::Value {
        let nref = self.refit.len();
        let pred = |k: usize, c: usize, r: Response| -> f64 {
            let sig = |v: &VariantRuns| v.mean(c, r) - self.reference.mean(c, r);
            let mut y = self.base.mean(c, r);
            for (xj, v) in fits[k][..nref].iter().zip(self.dir_runs) {
                y += xj * sig(v);
            }
            for (w, v) in rung_weights(fits[k][nref], &rungs[k])
                .iter()
                .zip(&cand_runs[k])
            {
                y += w * sig(v);
            }
            y
        };
        let mut bestp = (0usize, Response::ReposeAngleDeg, -1.0, 0.0, 0.0);
        for c in 0..self.nc {
            for r in Response::ALL {
                let (ya, yb) = (pred(a, c, r), pred(b, c, r));
                let s = (2.0 * var_mean(c, r)).sqrt().max(1e-12);
                let score = (ya - yb).abs() / s;
                if score > bestp.2 {
                    bestp = (c, r, score, ya, yb);
                }
            }
        }
        let (c, r, score, ya, yb) = bestp;
        let cond = &meas.conditions[c].condition;
        serde_json::json!({
            "test": "repose_lift",
            "lift_speed_mm_s": cond.lift_speed_mm_s,
            "cylinder_diameter_mm": cond.cylinder_diameter_mm,
            "fill_count": cond.fill_count,
            "response": r.column(),
            "predictions": { results[a].effect.clone(): ya, results[b].effect.clone(): yb },
            "difference_in_sigma": score,
            "why": format!("the fitted {} and {} models differ most here: measure {} at {} with more replicates", results[a].effect, results[b].effect, r.column(), cond.label()),
        })
    }
}

/// chi^2 per response column, responses with points only.
pub(super) fn by_name(m: &BTreeMap<Response, (f64, usize)>) -> BTreeMap<String, f64> {
    m.iter()
        .filter(|(_, (_, n))| *n > 0)
        .map(|(r, (c, _))| (r.column().to_string(), *c))
        .collect()
}

/// Step 3: the named candidate (the significant one with the smallest chi^2) and the
/// significant ones within 2 of its chi^2 (ambiguous), by index.
pub(super) fn name(results: &[CandidateResult]) -> (Option<usize>, Vec<usize>) {
    let best = results
        .iter()
        .enumerate()
        .filter(|(_, r)| r.significant)
        .min_by(|a, b| a.1.chi2.total_cmp(&b.1.chi2))
        .map(|(i, _)| i);
    let ambiguous = match best {
        Some(b) => (0..results.len())
            .filter(|&i| {
                i != b && results[i].significant && results[i].chi2 - results[b].chi2 < 2.0
            })
            .collect(),
        None => Vec::new(),
    };
    (best, ambiguous)
}

/// Which pair of candidates the suggested measurement should separate: the named one and
/// its first tie, or with nothing significant the two with the smallest chi^2.
pub(super) fn pair_to_separate(
    results: &[CandidateResult],
    best: Option<usize>,
    ambiguous: &[usize],
) -> Option<(usize, usize)> {
    match (best, ambiguous.first()) {
        (Some(b), Some(&o)) => Some((b, o)),
        (None, _) if results.len() >= 2 => {
            let mut order: Vec<usize> = (0..results.len()).collect();
            order.sort_by(|a, b| results[*a].chi2.total_cmp(&results[*b].chi2));
            Some((order[0], order[1]))
        }
        _ => None,
    }
}

/// What the verdict sentence is made of.
pub(super) struct VerdictInputs<'a> {
    pub(super) named: Option<&'a str>,
    pub(super) best: Option<usize>,
    pub(super) ambiguous: &'a [usize],
    pub(super) results: &'a [CandidateResult],
    pub(super) recalibration: &'a CandidateResult,
    pub(super) refit: &'a [(String, f64)],
    pub(super) gap_before: &'a Gap,
    pub(super) gap_after: &'a Gap,
    /// Points and M0's degrees of freedom.
    pub(super) points: usize,
    pub(super) dof0: i64,
    pub(super) suggested: bool,
}

/// Coded `x` sits on a bound of `(lo, hi)` (to 1e-6 of the range: the fit clamps there).
fn at_bound(x: f64, (lo, hi): (f64, f64)) -> bool {
    let tol = 1e-6 * (hi - lo).abs().max(1e-12);
    (x - lo).abs() <= tol || (x - hi).abs() <= tol
}

/// What a re-calibration at the edge of its range leaves open (empty when none is there).
fn recalibration_caveat(rec: &CandidateResult) -> String {
    if !rec.at_bound {
        return String::new();
    }
    let at: Vec<String> = rec
        .parameters
        .iter()
        .map(|(k, v)| format!("{k} = {v}"))
        .collect();
    format!(
        "; but the re-calibration ends at a bound of its calibration range ({}): the data may ask for more than the range allows, or for an effect the candidates do not contain",
        at.join(", ")
    )
}

/// The verdict in one sentence: named, ambiguous, re-calibration enough, not
/// identifiable, or a gap no candidate explains; with the response that carries the gap
/// and the candidates the naming guards set aside.
pub(super) fn verdict(v: &VerdictInputs) -> String {
    let (results, gap_before) = (v.results, v.gap_before);
    let carrier = gap_before
        .by_response
        .iter()
        .max_by(|a, b| a.1.chi2.total_cmp(&b.1.chi2))
        .map(|(r, g)| {
            format!(
                "the gap is carried by {r}: chi^2 {:.1} of {:.1}",
                g.chi2, gap_before.chi2
            )
        })
        .unwrap_or_default();
    let guarded: Vec<String> = results
        .iter()
        .filter_map(|r| {
            if r.at_bound {
                Some(format!(
                    "{} fitted at a bound of its range (it stands in for something the candidates do not contain)",
                    r.effect
                ))
            } else if !r.worsens.is_empty() {
                Some(format!(
                    "{} would make {} worse",
                    r.effect,
                    r.worsens.join(" and ")
                ))
            } else {
                None
            }
        })
        .collect();
    let guarded = if guarded.is_empty() {
        String::new()
    } else {
        format!("; not named: {}", guarded.join("; "))
    };
    let rec = v.recalibration;
    let verdict = match (v.named, v.ambiguous.is_empty()) {
        (Some(n), true) => format!(
            "missing effect: {n} (F-test p = {:.2e}, dAIC = {:.1}); chi^2/dof {:.2} -> {:.2} with it added",
            results[v.best.expect("named")].p_value.unwrap_or(f64::NAN),
            results[v.best.expect("named")].delta_ic,
            gap_before.chi2_per_dof.unwrap_or(f64::NAN),
            v.gap_after.chi2_per_dof.unwrap_or(f64::NAN)
        ),
        (Some(n), false) => format!(
            "ambiguous: {n} explains the gap best, but {} explain(s) it about as well; the suggested measurement tells them apart",
            v.ambiguous.iter().map(|i| results[*i].effect.clone()).collect::<Vec<_>>().join(", ")
        ),
        (None, _) if rec.p_value.is_some_and(|p| p > 0.05) => format!(
            "no missing effect detected: re-calibrating {} alone makes the model consistent (chi^2/dof {:.2}, p = {:.3}); no candidate improves it significantly{}",
            v.refit.iter().map(|r| r.0.clone()).collect::<Vec<_>>().join(", "),
            rec.chi2_per_dof.unwrap_or(f64::NAN),
            rec.p_value.unwrap_or(f64::NAN),
            recalibration_caveat(rec)
        ),
        (None, _) if v.dof0 <= 1 => format!(
            "not identifiable: {} measured point(s) leave no degrees of freedom to test a candidate beside {} refitted parameter(s); measure more conditions{}",
            v.points,
            v.refit.len(),
            if v.suggested { " (see the suggested measurement)" } else { "" }
        ),
        (None, _) => "a gap remains that no candidate explains significantly: the missing physics is not among the candidates, or the data cannot separate them".into(),
    };
    if carrier.is_empty() {
        format!("{verdict}{guarded}")
    } else {
        format!("{verdict} ({carrier}){guarded}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A re-calibration that makes the model consistent is the verdict; when it ends at a
    /// bound of its calibration range the verdict says so and names the value (the paper's
    /// data at full size refitted seed-seed rolling friction to its range's top, 0.56).
    #[test]
    fn a_recalibration_at_its_range_bound_is_qualified_in_the_verdict() {
        let gap = |chi2: f64| Gap {
            rmse: 1.0,
            chi2_per_dof: Some(chi2),
            chi2,
            dof: 1,
            p_value: Some(0.01),
            by_response: BTreeMap::new(),
        };
        let (before, after) = (gap(4.3), gap(0.3));
        let path = "interactions.seed_seed.rolling_friction".to_string();
        let refit = [(path.clone(), 0.49)];
        let say = |at_bound: bool| {
            let mut rec = super::super::unfitted("recalibration", &after);
            rec.p_value = Some(0.59);
            rec.chi2_per_dof = Some(0.29);
            rec.parameters.insert(path.clone(), serde_json::json!(0.56));
            rec.at_bound = at_bound;
            verdict(&VerdictInputs {
                named: None,
                best: None,
                ambiguous: &[],
                results: &[],
                recalibration: &rec,
                refit: &refit,
                gap_before: &before,
                gap_after: &after,
                points: 2,
                dof0: 1,
                suggested: false,
            })
        };
        let (inside, edge) = (say(false), say(true));
        assert!(inside.starts_with("no missing effect detected"), "{inside}");
        assert!(!inside.contains("bound"), "{inside}");
        assert!(edge.starts_with("no missing effect detected"), "{edge}");
        assert!(
            edge.contains("bound of its calibration range")
                && edge.contains("interactions.seed_seed.rolling_friction = 0.56"),
            "{edge}"
        );
    }

    /// The bound test: on either end to 1e-6 of the range, not inside.
    #[test]
    fn at_bound_is_either_end_of_the_range() {
        assert!(at_bound(-1.0, (-1.0, 2.0)));
        assert!(at_bound(2.0 - 1e-7, (-1.0, 2.0)));
        assert!(!at_bound(1.99, (-1.0, 2.0)));
        assert!(!at_bound(0.0, (-1.0, 2.0)));
    }
}
