//! Where to run next when calibrating against measurements on emulators (issue 35): the
//! point whose run would most change what is known of the parameters that meet the
//! targets, and a batch of such points, one per worker.
//!
//! Each response r has an emulator (a [`Gp`], f_r(x) ~ N(mu_r(x), s_r^2(x))) and a measured
//! value m_r of variance v_r. The likelihood of the parameters x is
//! L(x) = prod_r N(m_r; f_r(x), v_r); under the emulators' uncertainty it is a random
//! function of x, and the next run goes where its variance is largest (the "MAXV" rule of
//! Jarvenpaa et al. 2019, Bayesian Analysis 14(2), for GP-based inference): that is where
//! the posterior may or may not have mass and the emulators cannot yet say. In closed form,
//! for independent responses,
//!
//!   E[L_r]   = N(m_r; mu_r, s_r^2 + v_r)
//!   E[L_r^2] = N(m_r; mu_r, s_r^2 + v_r / 2) / (2 sqrt(pi v_r))
//!   Var[L]   = prod_r E[L_r^2] - prod_r E[L_r]^2.
//!
//! A batch is chosen greedily ("kriging believer"): after each pick the emulators are given
//! a pseudo-run at it whose response is their own mean, which nearly leaves the means (the
//! prior mean is the data's mean, which moves by the pseudo-run's share) and shrinks
//! the variances around it, so the next pick goes elsewhere.

use super::gp::{Gp, GpError};

/// A response to calibrate against: its emulator and its measured value.
#[derive(Debug, Clone)]
pub struct Target {
    /// Emulator of the response over the parameters.
    pub gp: Gp,
    /// The data it was fitted on (inputs, responses), for the pseudo-runs of a batch.
    pub data: (Vec<Vec<f64>>, Vec<f64>),
    /// Measured value, the response's unit.
    pub measured: f64,
    /// Variance of the measured value (its uncertainty), unit^2; > 0.
    pub measured_variance: f64,
}

fn normal_pdf(x: f64, mean: f64, var: f64) -> f64 {
    (-(x - mean).powi(2) / (2.0 * var)).exp() / (2.0 * std::f64::consts::PI * var).sqrt()
}

/// The likelihood's mean and variance at `x` under the emulators' uncertainty.
pub fn likelihood_moments(targets: &[Target], x: &[f64]) -> (f64, f64) {
    let (mut e1, mut e2) = (1.0, 1.0);
    for t in targets {
        let (mu, s2) = t.gp.predict(x);
        let v = t.measured_variance;
        e1 *= normal_pdf(t.measured, mu, s2 + v);
        e2 *= normal_pdf(t.measured, mu, s2 + v / 2.0) / (2.0 * (std::f64::consts::PI * v).sqrt());
    }
    (e1, (e2 - e1 * e1).max(0.0))
}

/// The `size` points of `candidates` to run next, greedily by the likelihood's variance,
/// each pick followed by pseudo-runs at it (the emulators' means; their hyperparameters
/// kept). Returns the candidates' indices in the order picked. Refused: no targets, no
/// candidates, a batch larger than the candidates, a measured variance not above 0.
pub fn next_batch(
    targets: &[Target],
    candidates: &[Vec<f64>],
    size: usize,
) -> Result<Vec<usize>, GpError> {
    if targets.is_empty() || candidates.is_empty() || size > candidates.len() {
        return Err(GpError::Data(format!(
            "{} targets, {} candidates, batch of {size}: need a target and at least as many candidates as the batch",
            targets.len(),
            candidates.len()
        )));
    }
    if let Some(t) = targets
        .iter()
        .find(|t| t.measured_variance.is_nan() || t.measured_variance <= 0.0)
    {
        return Err(GpError::Data(format!(
            "measured variance {}: a measured value's uncertainty must be > 0 (say what is assumed)",
            t.measured_variance
        )));
    }
    let mut targets = targets.to_vec();
    let mut picked: Vec<usize> = Vec::new();
    for _ in 0..size {
        let best = (0..candidates.len())
            .filter(|i| !picked.contains(i))
            .map(|i| (i, likelihood_moments(&targets, &candidates[i]).1))
            .max_by(|a, b| a.1.total_cmp(&b.1).then(b.0.cmp(&a.0)))
            .expect("a candidate left");
        picked.push(best.0);
        let x = &candidates[best.0];
        for t in &mut targets {
            let (mu, _) = t.gp.predict(x);
            t.data.0.push(x.clone());
            t.data.1.push(mu);
            t.gp = Gp::fit_fixed(&t.data.0, &t.data.1, t.gp.hyper().clone())?;
        }
    }
    Ok(picked)
}
