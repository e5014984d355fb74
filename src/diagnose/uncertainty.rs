//! Step 1's yardsticks: the measured points with their uncertainties, the simulated
//! variants' means and spreads (pooled per response, per condition, and between two
//! independent baseline sets), and the residuals they give.

use super::gap::{Point, PointResidual, pooled_sd};
use super::measurements::{Measurements, Response};
use crate::calibrate::RunRecord;
use std::collections::BTreeMap;

/// Simulated means and replicate lists of one model variant, per condition and response.
#[derive(Debug, Clone)]
pub(super) struct VariantRuns {
    pub(super) values: Vec<BTreeMap<Response, Vec<f64>>>,
}

impl VariantRuns {
    /// The replicates' mean at condition `c` for response `r`.
    pub(super) fn mean(&self, c: usize, r: Response) -> f64 {
        let v = &self.values[c][&r];
        v.iter().sum::<f64>() / v.len() as f64
    }

    /// The runs of a variant: `recs` in condition-major order, `reps` per condition.
    pub(super) fn from_records(recs: &[RunRecord], conds: usize, reps: usize) -> VariantRuns {
        let mut values = vec![BTreeMap::new(); conds];
        for (k, r) in recs.iter().enumerate() {
            let c = k / reps;
            let m: &mut BTreeMap<Response, Vec<f64>> = &mut values[c];
            m.entry(Response::ReposeAngleDeg)
                .or_default()
                .push(r.angle_deg.expect("finished run"));
            m.entry(Response::BulkDensityKgM3)
                .or_default()
                .push(r.bulk_density_kg_m3.expect("finished run"));
        }
        VariantRuns { values }
    }

    /// The runs of a variant whose bulk density comes from a test of its own: the angle
    /// from `repose[k]`, the bulk density from `bulk[k]` (both condition-major).
    pub(super) fn from_records_with_bulk(
        repose: &[RunRecord],
        bulk: &[RunRecord],
        conds: usize,
        reps: usize,
    ) -> VariantRuns {
        let mut v = VariantRuns::from_records(repose, conds, reps);
        for c in 0..conds {
            v.values[c].insert(
                Response::BulkDensityKgM3,
                bulk[c * reps..(c + 1) * reps]
                    .iter()
                    .map(|r| r.bulk_density_kg_m3.expect("finished run"))
                    .collect(),
            );
        }
        v
    }
}

/// The measured points (condition x response) and the measurement uncertainty used per
/// response column: the replicate spread pooled over the conditions with two or more
/// replicates, or with one replicate everywhere the stated default of
/// [`Response::default_sd`] (the flag says which).
pub(super) fn measured_points(meas: &Measurements) -> (BTreeMap<String, (f64, bool)>, Vec<Point>) {
    let mut measurement_sd = BTreeMap::new();
    let mut points = Vec::new();
    for r in Response::ALL {
        let groups: Vec<&Vec<f64>> = meas
            .conditions
            .iter()
            .filter_map(|c| c.values.get(&r))
            .collect();
        if groups.is_empty() {
            continue;
        }
        let pooled = pooled_sd(&groups);
        for (ci, mc) in meas.conditions.iter().enumerate() {
            let Some(v) = mc.values.get(&r) else { continue };
            let m = v.iter().sum::<f64>() / v.len() as f64;
            let (sd, default) = match (v.len(), pooled) {
                (1, _) | (_, None) => (r.default_sd(m), true),
                (_, Some((sd, _))) => (sd, false),
            };
            measurement_sd
                .entry(r.column().to_string())
                .or_insert((sd, default));
            points.push(Point {
                c: ci,
                r,
                m,
                var_m: sd * sd / v.len() as f64,
            });
        }
    }
    (measurement_sd, points)
}

/// Variance of a simulated mean per response from two independent sets of the same
/// model over `nc` conditions: Var(mean_a - mean_b) = 2 Var(mean).
pub(super) fn between_sets(a: &VariantRuns, b: &VariantRuns, nc: usize) -> BTreeMap<Response, f64> {
    Response::ALL
        .iter()
        .map(|r| {
            let ss: f64 = (0..nc)
                .map(|c| (a.mean(c, *r) - b.mean(c, *r)).powi(2))
                .sum();
            (*r, ss / (2.0 * nc as f64))
        })
        .collect()
}

/// The replicate standard deviation per response, pooled over every condition of every
/// variant (0 when nothing has two replicates).
pub(super) fn pooled_by_response(variants: &[&VariantRuns]) -> BTreeMap<Response, f64> {
    Response::ALL
        .iter()
        .map(|r| {
            let groups: Vec<&Vec<f64>> = variants
                .iter()
                .flat_map(|v| v.values.iter().map(move |m| &m[r]))
                .collect();
            (*r, pooled_sd(&groups).map_or(0.0, |p| p.0))
        })
        .collect()
}

/// The replicate standard deviation per condition and response, pooled over every
/// variant (small piles scatter more than large ones, so one pooled number would
/// understate their spread); `fallback` where a condition has no two replicates.
pub(super) fn pooled_by_condition(
    variants: &[&VariantRuns],
    nc: usize,
    fallback: &BTreeMap<Response, f64>,
) -> BTreeMap<(usize, Response), f64> {
    (0..nc)
        .flat_map(|c| Response::ALL.into_iter().map(move |r| (c, r)))
        .map(|(c, r)| {
            let groups: Vec<&Vec<f64>> = variants.iter().map(|v| &v.values[c][&r]).collect();
            ((c, r), pooled_sd(&groups).map_or(fallback[&r], |p| p.0))
        })
        .collect()
}

/// The residuals m - y of variant `vr` at every point, with the uncertainty
/// sqrt(var_m + var_sim(c, r)).
pub(super) fn residuals(
    points: &[Point],
    meas: &Measurements,
    vr: &VariantRuns,
    var_sim: &dyn Fn(usize, Response) -> f64,
) -> Vec<PointResidual> {
    points
        .iter()
        .map(|p| {
            let y = vr.mean(p.c, p.r);
            let sigma = (p.var_m + var_sim(p.c, p.r)).sqrt();
            PointResidual {
                condition: p.c,
                label: meas.conditions[p.c].condition.label(),
                response: p.r,
                measured: p.m,
                simulated: y,
                sigma,
                z: (p.m - y) / sigma,
            }
        })
        .collect()
}

/// chi^2 and point count of `res` per response.
pub(super) fn chi2_by_response(res: &[PointResidual]) -> BTreeMap<Response, (f64, usize)> {
    Response::ALL
        .into_iter()
        .map(|r| {
            let z: Vec<f64> = res
                .iter()
                .filter(|p| p.response == r)
                .map(|p| p.z)
                .collect();
            (r, (z.iter().map(|z| z * z).sum(), z.len()))
        })
        .collect()
}
