//! Cohesion's sign on the angle (issue 19): on the 30-seed rig of
//! tests/data/tiny_calibration.toml under the EPSD rolling law, cohesive piles stand at
//! least as steep as dry ones over replicates.
//!
//! Measured over 4 sets of 24 seeds (seeds 1, 101, 201 and 301 on):
//!
//! | k (J/m^3) | mean angle (deg) | steeper than dry by (deg) | one-sided 99 % lower bound |
//! |---|---|---|---|
//! | 0 | 23.3-25.9 (sd 4.7-8.2) | | |
//! | 1e5 | 26.2-32.4 (sd 8.3-17.8) | 0.3-8.2 | -6.0 to -0.6 |
//! | 2e5 | 39.1-41.6 (sd 8.3-12.2) | 13.8-17.6 | 7.1-11.4 |
//!
//! So the test asserts the claim at 2e5, where every set resolves it. At 1e5 the
//! difference is not resolved with 24 piles, and a test that only fails to reject
//! "lower" would pass more easily the noisier the piles, so none is made there.
//!
//! Scale matters, and this test states only what this rig shows (the measurements at three
//! scales, with pictures: benches/cohesion/README.md). In the paper's tall
//! 180 mm rig (1400 seeds, EPSD, 3 seeds per point; session 11) the angle did not change
//! at 1e5 J/m^3 (37.5 +/- 1.2 dry, 37.3 +/- 4.8 cohesive), and at 3e5 the fill failed
//! (seeds clogging the factory, 195 kg/m^3 beds): that is no longer a repose test.

use gpudem::config::{Config, RollingModel};
use std::path::Path;

/// The repose angles of `seeds` runs of `cfg` (CPU reference, two threads).
fn angles(cfg: &Config, seeds: &[u64], tag: &str) -> Vec<f64> {
    let dir = std::env::temp_dir().join(format!("gpudem-cohesion-sign-{}", std::process::id()));
    let out: Vec<f64> = std::thread::scope(|sc| {
        let halves: Vec<_> = seeds
            .chunks(seeds.len().div_ceil(2))
            .map(|chunk| {
                let dir = &dir;
                sc.spawn(move || {
                    chunk
                        .iter()
                        .map(|s| {
                            let r = gpudem::run::run_repose(
                                cfg,
                                *s,
                                &dir.join(format!("{tag}_{s}")),
                                "test",
                            )
                            .expect("the run finishes");
                            r.repose_angle_deg.expect("an angle")
                        })
                        .collect::<Vec<f64>>()
                })
            })
            .collect();
        halves
            .into_iter()
            .flat_map(|h| h.join().expect("thread"))
            .collect()
    });
    std::fs::remove_dir_all(&dir).ok();
    out
}

fn mean_var(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    (
        m,
        x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1.0),
    )
}

/// One-sided lower 99 % confidence bound of mean(b) - mean(a): the lower end of the
/// 98 % interval of `parity::tost` (Welch's standard error and degrees of freedom, each
/// side at 1 %; its margin plays no part in the interval).
fn lower_bound_99(a: &[f64], b: &[f64]) -> f64 {
    gpudem::parity::tost(b, a, 0.0, 0.01).interval.0
}

#[test]
fn a_cohesive_pile_stands_at_least_as_steep_as_the_dry_one() {
    let n: u64 = std::env::var("GPUDEM_COHESION_SEEDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(24);
    let first: u64 = std::env::var("GPUDEM_COHESION_SEED0")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1);
    let seeds: Vec<u64> = (first..first + n).collect();
    let dry = Config::load(Path::new("tests/data/tiny_calibration.toml"))
        .expect("fixture")
        .modified(|s| {
            s.effects.rolling_friction.model = RollingModel::ElasticPlasticSpringDashpot;
            s.effects.cohesion.enabled = false;
        })
        .expect("dry");
    let a0 = angles(&dry, &seeds, "dry");
    let (m0, v0) = mean_var(&a0);
    eprintln!("k = 0: {a0:.1?}: {m0:.1} +/- {:.1} deg", v0.sqrt());
    for k in [1.0e5, 2.0e5] {
        let wet = dry
            .modified(|s| {
                s.effects.cohesion.enabled = true;
                s.effects.cohesion.energy_density = k;
            })
            .expect("cohesive");
        let a = angles(&wet, &seeds, &format!("k{k}"));
        let (m, v) = mean_var(&a);
        let lo = lower_bound_99(&a0, &a);
        eprintln!(
            "k = {k:.0e}: {a:.1?}: {m:.1} +/- {:.1} deg; steeper by {:.1}, 99 % lower bound {lo:.1} deg",
            v.sqrt(),
            m - m0
        );
        if k == 2.0e5 {
            // Welch's one-sided test at 1 %: the cohesive piles are steeper.
            assert!(
                lo > 0.0,
                "k = {k:.0e}: cohesive piles not steeper than dry ones: {m:.1} against {m0:.1} deg (99 % lower bound of the difference {lo:.1} deg)"
            );
        }
    }
}
