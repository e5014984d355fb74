//! The posterior sampler (src/doe/mcmc.rs) on densities whose moments are known in closed
//! form: a tilted, strongly correlated Gaussian (the shape of a poorly identified
//! calibration's ridge) and a uniform box (a bounded prior). Seeds 1-5 swept.

use gpudem::doe::mcmc::{EnsembleOptions, sample};

fn starts(walkers: usize, d: usize, centre: &[f64], spread: f64) -> Vec<Vec<f64>> {
    // Deterministic, not on a hyperplane: a small lattice-free cloud.
    (0..walkers)
        .map(|k| {
            (0..d)
                .map(|i| centre[i] + spread * (((k * 7 + i * 13) % 17) as f64 / 17.0 - 0.5))
                .collect()
        })
        .collect()
}

#[test]
fn a_correlated_gaussian_is_sampled_with_its_mean_spread_correlation_and_quantiles() {
    // N([1, -2], [[1, 1.8], [1.8, 4]]): sd 1 and 2, correlation 0.9.
    let (mu, sd, rho) = ([1.0, -2.0], [1.0, 2.0], 0.9);
    let log_p = |x: &[f64]| {
        let (u, v) = ((x[0] - mu[0]) / sd[0], (x[1] - mu[1]) / sd[1]);
        -(u * u - 2.0 * rho * u * v + v * v) / (2.0 * (1.0 - rho * rho))
    };
    for seed in 1..=5 {
        let s = sample(
            &log_p,
            &starts(32, 2, &[0.0, 0.0], 0.5),
            EnsembleOptions {
                steps: 3000,
                burn_in: 500,
                stretch: 2.0,
                seed,
            },
        )
        .unwrap();
        let m = s.marginals();
        let r = s.correlation(0, 1);
        eprintln!(
            "seed {seed}: acceptance {:.2}, means {:.3} {:.3}, sds {:.3} {:.3}, r {r:.3}, q {:.3}..{:.3}",
            s.acceptance, m[0].mean, m[1].mean, m[0].sd, m[1].sd, m[0].q025, m[0].q975
        );
        // Tolerances from the Monte Carlo error: 80,000 samples with an integrated
        // autocorrelation time of a few tens of iterations (x 32 walkers) leave about
        // 2,000-4,000 independent ones, so the mean's standard error is about 0.02 sd;
        // 0.1 sd is 5 standard errors. The sd and the 2.5/97.5 % quantiles: 5 % and
        // 0.15 sd (the quantiles' standard error is about 2.5x the mean's).
        for k in 0..2 {
            assert!(
                (m[k].mean - mu[k]).abs() < 0.1 * sd[k],
                "seed {seed} mean {k}"
            );
            assert!((m[k].sd / sd[k] - 1.0).abs() < 0.05, "seed {seed} sd {k}");
            assert!((m[k].q025 - (mu[k] - 1.959964 * sd[k])).abs() < 0.15 * sd[k]);
            assert!((m[k].q975 - (mu[k] + 1.959964 * sd[k])).abs() < 0.15 * sd[k]);
        }
        assert!((r - rho).abs() < 0.02, "seed {seed} correlation {r}");
        // The stretch move accepts about 70 % of its proposals on this 2D Gaussian.
        assert!(s.acceptance > 0.3 && s.acceptance < 0.9);
    }
}

#[test]
fn a_uniform_box_is_sampled_to_its_edges() {
    // Uniform on [0, 1] x [-2, 2]: means 0.5 and 0, sds 1/sqrt(12) and 4/sqrt(12).
    let log_p = |x: &[f64]| {
        if (0.0..=1.0).contains(&x[0]) && (-2.0..=2.0).contains(&x[1]) {
            0.0
        } else {
            f64::NEG_INFINITY
        }
    };
    for seed in 1..=5 {
        let s = sample(
            &log_p,
            &starts(16, 2, &[0.5, 0.0], 0.4),
            EnsembleOptions {
                steps: 4000,
                burn_in: 500,
                stretch: 2.0,
                seed,
            },
        )
        .unwrap();
        let m = s.marginals();
        let w = [1.0, 4.0];
        for k in 0..2 {
            let sd = w[k] / 12f64.sqrt();
            assert!(
                (m[k].mean - [0.5, 0.0][k]).abs() < 0.1 * sd,
                "seed {seed} {k}"
            );
            assert!(
                (m[k].sd / sd - 1.0).abs() < 0.05,
                "seed {seed} {k}: {}",
                m[k].sd
            );
            // The 2.5 % quantile of a uniform lies 2.5 % of the width above its low end.
            let lo = [0.0, -2.0][k];
            assert!((m[k].q025 - (lo + 0.025 * w[k])).abs() < 0.01 * w[k]);
        }
        assert!(s.points.iter().all(|p| (0.0..=1.0).contains(&p[0])));
    }
}

#[test]
fn bad_starts_are_refused_with_the_rule() {
    let opt = EnsembleOptions {
        steps: 10,
        burn_in: 1,
        stretch: 2.0,
        seed: 1,
    };
    let flat = |_: &[f64]| 0.0;
    let e = sample(&flat, &starts(2, 2, &[0.0, 0.0], 1.0), opt).unwrap_err();
    assert!(e.contains("at least d + 1"), "{e}");
    let half = |x: &[f64]| if x[0] > 0.0 { 0.0 } else { f64::NEG_INFINITY };
    let e = sample(&half, &starts(8, 2, &[0.0, 0.0], 1.0), opt).unwrap_err();
    assert!(e.contains("starts where the density is zero"), "{e}");
    let e = sample(
        &flat,
        &starts(8, 2, &[0.0, 0.0], 1.0),
        EnsembleOptions {
            stretch: 1.0,
            ..opt
        },
    )
    .unwrap_err();
    assert!(e.contains("stretch 1 must exceed 1"), "{e}");
}
