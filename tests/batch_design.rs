//! The batch design of the noise-aware calibration (src/doe/batch.rs) where the best next
//! point is known: by symmetry, and by where the emulator is uncertain.

use gpudem::doe::batch::{Target, likelihood_moments, next_batch};
use gpudem::doe::gp::{Gp, GpHyper};

fn target(x: Vec<Vec<f64>>, y: Vec<f64>, measured: f64, measured_variance: f64) -> Target {
    let hyper = GpHyper {
        signal_variance: 1.0,
        length_scales: vec![0.5],
        noise_variance: 1e-4,
    };
    Target {
        gp: Gp::fit_fixed(&x, &y, hyper).unwrap(),
        data: (x, y),
        measured,
        measured_variance,
    }
}

fn grid() -> Vec<Vec<f64>> {
    (0..=40).map(|i| vec![-1.0 + 0.05 * i as f64]).collect()
}

/// Where E[L^2] - E[L]^2 peaks over the emulator's variance u when its mean is on the
/// target: a (u + v/2)^(-1/2) - b (u + v)^(-1), a = 1 / (2 sqrt(pi v) sqrt(2 pi)),
/// b = 1 / (2 pi); its derivative's root by bisection.
fn best_variance(v: f64) -> f64 {
    let pi = std::f64::consts::PI;
    let a = 1.0 / (2.0 * (pi * v).sqrt() * (2.0 * pi).sqrt());
    let b = 1.0 / (2.0 * pi);
    let d = |u: f64| -0.5 * a * (u + v / 2.0).powf(-1.5) + b * (u + v).powi(-2);
    let (mut lo, mut hi) = (1e-12, 100.0);
    assert!(d(lo) > 0.0 && d(hi) < 0.0);
    for _ in 0..200 {
        let m = 0.5 * (lo + hi);
        if d(m) > 0.0 { lo = m } else { hi = m }
    }
    0.5 * (lo + hi)
}

#[test]
fn on_a_flat_emulator_at_the_target_the_next_run_goes_where_its_variance_is_the_best_one() {
    // Every run read the measured value: the emulator's mean is the target everywhere, so
    // the likelihood's variance depends on the emulator's variance alone, and peaks at the
    // closed form's u* (not at the largest variance: there the likelihood is spread thin).
    let v = 0.05;
    let t = target(vec![vec![-1.0], vec![1.0]], vec![0.3, 0.3], 0.3, v);
    let u_star = best_variance(v);
    let c = grid();
    let var = |i: usize| t.gp.predict(&c[i]).1;
    let got = next_batch(std::slice::from_ref(&t), &c, 1).unwrap()[0];
    eprintln!(
        "u* = {u_star:.4}: got {:?} (variance {:.4})",
        c[got],
        var(got)
    );
    // The criterion is unimodal in the variance: the pick is one of the two grid points
    // between which the emulator's variance crosses u*.
    let brackets = [got.wrapping_sub(1), got + 1]
        .into_iter()
        .filter(|n| *n < c.len())
        .any(|n| (var(got) - u_star) * (var(n) - u_star) <= 0.0);
    assert!(
        brackets,
        "variance {:.4} at {:?} does not border u* = {u_star:.4}",
        var(got),
        c[got]
    );
    // A batch of three: distinct points, the pseudo-runs moving each next pick away.
    let b = next_batch(std::slice::from_ref(&t), &c, 3).unwrap();
    assert!(b[0] != b[1] && b[1] != b[2] && b[0] != b[2], "{b:?}");
    assert_eq!(b[0], got, "the batch starts with the single best point");
}

#[test]
fn the_likelihoods_moments_are_those_of_sampling_the_emulator() {
    // Two responses at a point: E[L] and Var[L] in closed form against 400,000 draws of
    // (f1, f2) from the emulators' predictive normals. Tolerance: 4 Monte Carlo standard
    // errors of each estimate (from the draws' own spread).
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    let t1 = target(
        vec![vec![-1.0], vec![0.0], vec![1.0]],
        vec![1.0, 0.2, -0.5],
        0.1,
        0.04,
    );
    let t2 = target(vec![vec![-1.0], vec![1.0]], vec![2.0, 3.0], 2.4, 0.09);
    let targets = [t1, t2];
    for x in [-0.6, 0.35, 0.8] {
        let (e1, var) = likelihood_moments(&targets, &[x]);
        let mut rng = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(7);
        let n = 400_000;
        let mut ls = Vec::with_capacity(n);
        let dists: Vec<(Normal<f64>, f64, f64)> = targets
            .iter()
            .map(|t| {
                let (mu, s2) = t.gp.predict(&[x]);
                (
                    Normal::new(mu, s2.sqrt()).unwrap(),
                    t.measured,
                    t.measured_variance,
                )
            })
            .collect();
        for _ in 0..n {
            let l: f64 = dists
                .iter()
                .map(|(d, m, v)| {
                    let f = d.sample(&mut rng);
                    (-(m - f).powi(2) / (2.0 * v)).exp() / (2.0 * std::f64::consts::PI * v).sqrt()
                })
                .product();
            ls.push(l);
        }
        let mean = ls.iter().sum::<f64>() / n as f64;
        let var_mc = ls.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        let se_mean = (var_mc / n as f64).sqrt();
        let m4 = ls.iter().map(|l| (l - mean).powi(4)).sum::<f64>() / n as f64;
        let se_var = ((m4 - var_mc * var_mc) / n as f64).sqrt();
        eprintln!("x {x}: E[L] {e1:.5} vs {mean:.5}, Var[L] {var:.5} vs {var_mc:.5}");
        assert!((e1 - mean).abs() < 4.0 * se_mean, "x {x}: E[L]");
        assert!((var - var_mc).abs() < 4.0 * se_var, "x {x}: Var[L]");
    }
}

#[test]
fn bad_requests_are_refused_with_the_rule() {
    let t = target(vec![vec![0.0], vec![1.0]], vec![0.0, 1.0], 0.5, 0.01);
    let c = grid();
    let e = next_batch(&[], &c, 1).unwrap_err().to_string();
    assert!(e.contains("need a target"), "{e}");
    let e = next_batch(std::slice::from_ref(&t), &c[..2], 3)
        .unwrap_err()
        .to_string();
    assert!(e.contains("at least as many candidates"), "{e}");
    let t0 = Target {
        measured_variance: 0.0,
        ..t
    };
    let e = next_batch(&[t0], &c, 1).unwrap_err().to_string();
    assert!(e.contains("uncertainty must be > 0"), "{e}");
}
