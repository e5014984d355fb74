//! The Gaussian-process emulator (src/doe/gp.rs) against scikit-learn's
//! GaussianProcessRegressor on the same data (tests/data/gp/reference.json, made by
//! tests/data/gp/make_reference.py): with the same hyperparameters, the same log marginal
//! likelihood, predictive means and variances; with its hyperparameters fitted, an optimum
//! at least as likely as scikit-learn's (its L-BFGS-B from 21 starts). And the optimiser on
//! a function whose minimum is known.

use gpudem::doe::gp::{Gp, GpBounds, GpHyper, nelder_mead};

fn reference() -> serde_json::Value {
    serde_json::from_str(include_str!("data/gp/reference.json")).unwrap()
}

fn vecs(v: &serde_json::Value) -> Vec<Vec<f64>> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|r| {
            r.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect()
        })
        .collect()
}

fn nums(v: &serde_json::Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

fn hyper(v: &serde_json::Value) -> GpHyper {
    GpHyper {
        signal_variance: v["signal_variance"].as_f64().unwrap(),
        length_scales: nums(&v["length_scales"]),
        noise_variance: v["noise_variance"].as_f64().unwrap(),
    }
}

/// The reference's hyperparameter bounds.
fn bounds(b: &serde_json::Value) -> GpBounds {
    let pair = |v: &serde_json::Value| (v[0].as_f64().unwrap(), v[1].as_f64().unwrap());
    GpBounds {
        signal_variance: pair(&b["signal_variance"]),
        length_scales: pair(&b["length_scales"]),
        noise_variance: pair(&b["noise_variance"]),
    }
}

#[test]
fn with_the_same_hyperparameters_the_emulator_is_scikit_learns() {
    let r = reference();
    let (x, y, xt) = (vecs(&r["x"]), nums(&r["y"]), vecs(&r["x_test"]));
    let gp = Gp::fit_fixed(&x, &y, hyper(&r["fixed"])).unwrap();
    // 1e-9 relative: both are one Cholesky factorisation of a well-conditioned 15 x 15
    // matrix in f64 (condition number about 1e3), rounding at 1e-13.
    let lml = r["fixed_log_marginal_likelihood"].as_f64().unwrap();
    assert!(
        (gp.log_marginal_likelihood() - lml).abs() <= 1e-9 * lml.abs(),
        "{} against {lml}",
        gp.log_marginal_likelihood()
    );
    for ((p, m), v) in xt
        .iter()
        .zip(nums(&r["fixed_mean"]))
        .zip(nums(&r["fixed_latent_variance"]))
    {
        let (gm, gv) = gp.predict(p);
        assert!((gm - m).abs() <= 1e-9 * m.abs(), "mean {gm} against {m}");
        // sklearn's variance is its std squared: its std is sqrt(max(var, 0)) of the same
        // expression, so 1e-9 of the prior variance.
        assert!((gv - v).abs() <= 1e-9 * 4.2, "variance {gv} against {v}");
    }
    // At a data point with little noise the mean nearly interpolates; far away it returns
    // to the prior (the data's mean, the prior variance).
    let (far_m, far_v) = gp.predict(&[50.0, 50.0]);
    assert!((far_m - gp.prior_mean()).abs() < 1e-12 && (far_v - 4.2).abs() < 1e-12);
}

#[test]
fn fitted_hyperparameters_are_at_least_as_likely_as_scikit_learns() {
    let r = reference();
    let (x, y) = (vecs(&r["x"]), nums(&r["y"]));
    let bounds = bounds(&r["bounds"]);
    let gp = Gp::fit(&x, &y, bounds, 8).unwrap();
    let sk = r["fitted_log_marginal_likelihood"].as_f64().unwrap();
    eprintln!(
        "fitted {:?}: lml {} (scikit-learn {sk}, {:?})",
        gp.hyper(),
        gp.log_marginal_likelihood(),
        r["fitted"]
    );
    // 1e-6: both stop at a tolerance of the optimiser, not at the exact optimum.
    assert!(gp.log_marginal_likelihood() >= sk - 1e-6);
    // The same optimum: each hyperparameter within 1 % of scikit-learn's.
    let want = hyper(&r["fitted"]);
    let close = |a: f64, b: f64| (a - b).abs() <= 0.01 * b.abs();
    assert!(close(gp.hyper().signal_variance, want.signal_variance));
    assert!(close(gp.hyper().noise_variance, want.noise_variance));
    for (a, b) in gp.hyper().length_scales.iter().zip(&want.length_scales) {
        assert!(close(*a, *b), "{a} against {b}");
    }
}

#[test]
fn the_noise_estimated_from_replicates_is_scikit_learns_fixed_noise_fit() {
    let r = reference();
    let (x, y) = (vecs(&r["x"]), nums(&r["y"]));
    // Pure error: the 5 replicated points, numpy's sums (1e-12: a sum of 10 squares).
    let (ss, dof) = gpudem::doe::fit::pure_error(&x, &y);
    let want = r["pure_error_variance"].as_f64().unwrap();
    assert_eq!(dof as u64, r["pure_error_dof"].as_u64().unwrap());
    assert!((ss / dof as f64 - want).abs() <= 1e-12 * want);
    let bounds = bounds(&r["bounds"]);
    let gp = Gp::fit_with_replicate_noise(&x, &y, bounds, 8).unwrap();
    assert_eq!(gp.hyper().noise_variance, ss / dof as f64);
    let sk = r["fitted_given_noise_log_marginal_likelihood"]
        .as_f64()
        .unwrap();
    assert!(
        gp.log_marginal_likelihood() >= sk - 1e-6,
        "{} against {sk}",
        gp.log_marginal_likelihood()
    );
    let want = hyper(&r["fitted_given_noise"]);
    let close = |a: f64, b: f64| (a - b).abs() <= 0.01 * b.abs();
    assert!(close(gp.hyper().signal_variance, want.signal_variance));
    for (a, b) in gp.hyper().length_scales.iter().zip(&want.length_scales) {
        assert!(close(*a, *b), "{a} against {b}");
    }
    // Without a replicate there is no estimate, and none is assumed.
    let e = Gp::fit_with_replicate_noise(&x[..15], &y[..15], bounds, 2).unwrap_err();
    assert!(e.to_string().contains("no replicated setting"), "{e}");
}

#[test]
fn nelder_mead_finds_the_rosenbrock_minimum() {
    let rosen = |p: &[f64]| (1.0 - p[0]).powi(2) + 100.0 * (p[1] - p[0] * p[0]).powi(2);
    let (f, x) = nelder_mead(&rosen, &[-1.2, 1.0], 0.5, 5000, 1e-14);
    assert!(
        f < 1e-8 && (x[0] - 1.0).abs() < 1e-3 && (x[1] - 1.0).abs() < 1e-3,
        "{f} at {x:?}"
    );
}

#[test]
fn bad_data_is_refused_with_the_rule() {
    let h = GpHyper {
        signal_variance: 1.0,
        length_scales: vec![1.0],
        noise_variance: 0.1,
    };
    let e = Gp::fit_fixed(&[vec![0.0], vec![1.0]], &[1.0], h.clone()).unwrap_err();
    assert!(e.to_string().contains("2 inputs and 1 responses"), "{e}");
    let e = Gp::fit_fixed(&[vec![0.0, 1.0]], &[1.0], h.clone()).unwrap_err();
    assert!(e.to_string().contains("one per length scale"), "{e}");
    let e = Gp::fit_fixed(&[vec![f64::NAN]], &[1.0], h.clone()).unwrap_err();
    assert!(e.to_string().contains("data finite"), "{e}");
    // Two identical inputs and no noise: K is singular.
    let h0 = GpHyper {
        noise_variance: 0.0,
        ..h
    };
    let e = Gp::fit_fixed(&[vec![0.5], vec![0.5]], &[1.0, 2.0], h0).unwrap_err();
    assert!(e.to_string().contains("not positive definite"), "{e}");
}
