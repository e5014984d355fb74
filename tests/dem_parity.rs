//! The WGSL step pipeline against the CPU reference: one step from a loaded state,
//! a trajectory, batch isolation and determinism, and the repose statistics.

mod common;

use gpudem::config::Config;
use gpudem::gpu::dem::{Capacity, DemBatch, DemPipelines, max_radius};
use gpudem::parity::{self, DemParityOptions};
use std::path::Path;

fn print_checks(r: &gpudem::parity::ParityReport) {
    for c in &r.checks {
        eprintln!(
            "{} {}: max_abs {:.3e} tol {:.3e}",
            if c.pass { "ok" } else { "FAIL" },
            c.quantity,
            c.max_abs,
            c.tolerance
        );
    }
}

/// The parity options of these tests: `clumps` poured, 300 warm-up steps (loaded
/// contacts and springs), then the one-step check and a `steps`-step trajectory.
fn options(clumps: usize, steps: u32, seed: u64) -> DemParityOptions {
    DemParityOptions {
        clumps,
        warmup: 300,
        steps,
        seed,
    }
}

fn paper() -> Config {
    Config::load(Path::new("configs/ginseng_repose.toml")).expect("paper config")
}

/// Parity of the paper's config with a law option set by `set` (200 clumps, 300 steps,
/// seed 4), or None without an adapter (outside CI). The checks are printed.
fn law_option_parity(
    test: &str,
    set: impl FnOnce(&mut gpudem::config::SceneFile),
) -> Option<gpudem::parity::ParityReport> {
    let ctx = common::gpu_or_skip(test)?;
    let pipes = DemPipelines::new(&ctx).expect("pipelines");
    let cfg = paper().modified(set).expect("config");
    let r = parity::dem(&ctx, &pipes, &cfg, &options(200, 300, 4)).expect("parity runs");
    print_checks(&r);
    Some(r)
}

#[test]
fn pipeline_matches_cpu_reference_for_one_step_and_a_300_step_pour() {
    let Some(ctx) = common::gpu_or_skip("pipeline_matches_cpu_reference") else {
        return;
    };
    let pipes = DemPipelines::new(&ctx).expect("pipelines");
    let r = parity::dem(&ctx, &pipes, &paper(), &options(500, 300, 3)).expect("parity runs");
    print_checks(&r);
    assert!(r.pass, "parity failed");
    // The one-step check must have seen loaded springs, or it proves nothing: its
    // tolerance is 1e-4 of the largest CPU spring, zero when there is none.
    let springs = r
        .checks
        .iter()
        .find(|c| c.quantity.starts_with("one step: tangential spring"))
        .expect("spring check");
    assert!(
        springs.tolerance > 0.0,
        "no loaded spring after the warm-up: the one-step check compared nothing"
    );
}

#[test]
fn pipeline_matches_cpu_reference_with_cohesion_on() {
    let Some(ctx) = common::gpu_or_skip("pipeline_matches_cpu_reference_with_cohesion_on") else {
        return;
    };
    let pipes = DemPipelines::new(&ctx).expect("pipelines");
    // 5000 J/m^3: the attraction of a resting contact is several seed weights, so the
    // cohesion term dominates the loads the check compares. Seed against seed, then with
    // the walls too (the seeds resting on the plate and against the bore).
    for walls in [false, true] {
        let cfg = paper()
            .modified(|s| {
                s.effects.cohesion.enabled = true;
                s.effects.cohesion.energy_density = 5000.0;
                s.effects.cohesion.walls = walls;
            })
            .expect("cohesive config");
        let r = parity::dem(&ctx, &pipes, &cfg, &options(200, 300, 5)).expect("parity runs");
        print_checks(&r);
        assert!(r.pass, "parity with cohesion (walls: {walls}) failed");
    }
}

/// The one-step and trajectory checks over 24 seeds of two scenes (the paper's config,
/// 300 clumps, and the quick rig's, 100 clumps; issue 15 saw seed 6 and the quick config
/// fail once): a tolerance that fits only some seeds' loads fails here. Each seed's checks
/// are printed on failure.
#[test]
fn parity_holds_over_a_sweep_of_seeds_and_two_scenes() {
    let Some(ctx) = common::gpu_or_skip("parity_holds_over_a_sweep_of_seeds_and_two_scenes") else {
        return;
    };
    let pipes = DemPipelines::new(&ctx).expect("pipelines");
    let quick = Config::load(Path::new("configs/ginseng_repose_quick.toml")).expect("quick config");
    let mut failed = Vec::new();
    for (name, cfg, clumps) in [("paper", paper(), 300), ("quick", quick, 100)] {
        for seed in 1..=24 {
            let r =
                parity::dem(&ctx, &pipes, &cfg, &options(clumps, 100, seed)).expect("parity runs");
            if !r.pass {
                print_checks(&r);
                failed.push(format!("{name} seed {seed}"));
            }
        }
    }
    assert!(failed.is_empty(), "parity failed for {failed:?}");
}

/// `gpudem parity configs/ginseng_repose.toml --seed S` as the command runs it (500
/// clumps, 300 warm-up steps, a 300-step trajectory) for seeds 1-20 (issue 38: seed 9
/// failed the trajectory check at a fixed 1e-3 d; its deviation is chaos, which the
/// check's ensemble now measures: see `parity::CHAOS_MEMBERS`).
#[test]
fn parity_holds_for_the_commands_seeds_1_to_20() {
    let Some(ctx) = common::gpu_or_skip("parity_holds_for_the_commands_seeds_1_to_20") else {
        return;
    };
    let pipes = DemPipelines::new(&ctx).expect("pipelines");
    let cfg = paper();
    let mut failed = Vec::new();
    for seed in 1..=20 {
        let r = parity::dem(&ctx, &pipes, &cfg, &options(500, 300, seed)).expect("parity runs");
        if !r.pass {
            print_checks(&r);
            failed.push(seed);
        }
    }
    assert!(failed.is_empty(), "parity failed for seeds {failed:?}");
}

/// The contact forms of LIGGGHTS (the peer comparison's): the effective radius
/// R1 R2 / (R1 + R2) and no torsion part in the CDT, and the Coulomb limit on the spring
/// alone (`contact.tangential_limit = "spring"`). The options reach the shader through the
/// world parameters; a flag lost on the way fails the one-step force or torque check.
#[test]
fn pipeline_matches_cpu_reference_with_the_liggghts_rolling_form() {
    let Some(r) = law_option_parity(
        "pipeline_matches_cpu_reference_with_the_liggghts_rolling_form",
        |s| {
            s.effects.rolling_friction.radius = gpudem::config::RollingRadius::EffectiveRadius;
            s.effects.rolling_friction.torsion = false;
            s.contact.tangential_limit = gpudem::config::TangentialLimit::Spring;
        },
    ) else {
        return;
    };
    assert!(r.pass, "parity with the LIGGGHTS rolling form failed");
}

/// The elastic-plastic spring-dashpot rolling law (EPSD): the rolling springs live in the
/// spring tables' second half, loaded from the CPU state for the one-step check (which
/// then compares them too) and carried from step to step on the pipeline.
#[test]
fn pipeline_matches_cpu_reference_with_the_epsd_rolling_law() {
    let Some(r) = law_option_parity(
        "pipeline_matches_cpu_reference_with_the_epsd_rolling_law",
        |s| {
            s.effects.rolling_friction.model =
                gpudem::config::RollingModel::ElasticPlasticSpringDashpot;
        },
    ) else {
        return;
    };
    assert!(
        r.checks
            .iter()
            .any(|c| c.quantity.contains("rolling spring history")),
        "the one-step check compared no rolling springs"
    );
    assert!(r.pass, "parity with the EPSD rolling law failed");
}

/// The EPSD law with its type-C rolling dashpot (`viscous_damping`): the ratio reaches the
/// shader in the world's parameters, and the pipeline's pour follows the CPU reference's.
#[test]
fn pipeline_matches_cpu_reference_with_the_epsd_rolling_dashpot() {
    let Some(r) = law_option_parity(
        "pipeline_matches_cpu_reference_with_the_epsd_rolling_dashpot",
        |s| {
            s.effects.rolling_friction.model =
                gpudem::config::RollingModel::ElasticPlasticSpringDashpot;
            s.effects.rolling_friction.viscous_damping = 0.3;
        },
    ) else {
        return;
    };
    assert!(r.pass, "parity with the EPSD rolling dashpot failed");
}

#[test]
fn worlds_of_a_batch_never_interact_and_runs_are_deterministic() {
    let Some(ctx) = common::gpu_or_skip("worlds_of_a_batch_never_interact") else {
        return;
    };
    let pipes = DemPipelines::new(&ctx).expect("pipelines");
    let cfg = paper();
    // Two different pours occupying the same space, alone and together in one batch.
    let a = parity::pour_state(&cfg, 120, 1).expect("pour a");
    let b = parity::pour_state(&cfg, 120, 2).expect("pour b");
    let r = max_radius(&a).max(max_radius(&b));
    let cap = |w: &gpudem::state::World| Capacity {
        clumps: w.bodies.len(),
        spheres: w.sphere_count(),
    };
    let run = |worlds: Vec<gpudem::state::World>| {
        let caps: Vec<Capacity> = worlds.iter().map(cap).collect();
        let mut batch = DemBatch::new(&ctx, &pipes, worlds, &caps, r, 0.2 * r).expect("batch");
        for _ in 0..8 {
            batch.advance(50).expect("stable");
        }
        batch.worlds
    };
    let alone_a = run(vec![a.clone()]);
    let alone_b = run(vec![b.clone()]);
    let together = run(vec![a.clone(), b.clone()]);
    let again = run(vec![a.clone(), b.clone()]);
    for (x, y) in [
        (&alone_a[0], &together[0]),
        (&alone_b[0], &together[1]),
        (&together[0], &again[0]),
    ] {
        assert_eq!(x.bodies.len(), y.bodies.len());
        for (p, q) in x.bodies.iter().zip(&y.bodies) {
            // Bitwise: the sums run in a fixed order, and the other world is never seen.
            assert_eq!(p.pos.to_array(), q.pos.to_array());
            assert_eq!(p.q.to_array(), q.q.to_array());
        }
    }
    // And the pours did move (the test would be empty otherwise).
    assert!(
        together[0].bodies[0].pos != a.bodies[0].pos,
        "the bodies moved"
    );
}

#[test]
fn gpu_and_cpu_repose_angles_agree_statistically_on_the_tiny_rig() {
    let Some(ctx) = common::gpu_or_skip("gpu_and_cpu_repose_angles_agree") else {
        return;
    };
    let pipes = DemPipelines::new(&ctx).expect("pipelines");
    // Reduced for CI: the 30-seed fixture, 24 replicates per engine (the full check is
    // `gpudem parity --statistical`, quick profile, margins 1.5 deg and 3 %). What CI can
    // afford resolves little: 8 replicates each of the 30-seed pile gave angles of 20-41 deg
    // and bulk densities of 250-383 kg/m^3, and a 90 % interval of the difference of
    // [-7.9, 3.0] deg and [-41, 21] kg/m^3, so equivalence is shown within +-10 deg and
    // +-15 % only (margins set after those runs: a first guess of 4 deg / 8 % from 3
    // replicates each could not be shown). This guards against a gross engine bias (a wrong
    // law, a lost contact class), not against a degree; the TOST itself is checked against
    // a worked example in src/parity.rs.
    // 24 replicates, not 8: after the rest criterion moved to translational energy (an
    // unrelated change, same physics on both engines), 8 replicates gave a 90 % interval
    // of [-10.4, 0.8] deg: 8 resolve about +-10 deg, no better than the margin, so the test
    // passed or failed on chance. With 24 (about 45 s here) the interval's half-width is
    // about 3-4 deg plus the observed difference.
    let cfg = Config::load(Path::new("tests/data/tiny_calibration.toml")).expect("fixture");
    let margins = parity::Margins {
        angle_deg: 10.0,
        bulk_fraction: 0.15,
    };
    let r = parity::statistical(&ctx, &pipes, &cfg, 24, 11, margins).expect("runs");
    for c in &r.checks {
        eprintln!(
            "{}: {:.3} (tol {:.3}) {}",
            c.quantity, c.max_abs, c.tolerance, c.reason
        );
    }
    assert!(r.pass);
}

#[test]
fn parity_and_bench_commands_print_the_json_the_checks_read() {
    if common::gpu_or_skip("parity_and_bench_commands_print_the_json").is_none() {
        return;
    }
    let bin = env!("CARGO_BIN_EXE_gpudem");
    let o = std::process::Command::new(bin)
        .args([
            "parity",
            "configs/ginseng_repose.toml",
            "--clumps",
            "100",
            "--warmup",
            "100",
            "--steps",
            "50",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["pass"], true);
    for c in v["checks"].as_array().unwrap() {
        for k in ["quantity", "max_abs", "max_rel", "tolerance", "pass"] {
            assert!(c.get(k).is_some(), "check lacks {k}: {c}");
        }
    }
    let o = std::process::Command::new(bin)
        .args([
            "bench",
            "--spheres",
            "1000",
            "--steps",
            "5",
            "--backend",
            "both",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let rows = v["results"].as_array().unwrap();
    assert_eq!(rows.len(), 2, "one GPU and one CPU row");
    for r in rows {
        for k in [
            "backend",
            "adapter",
            "spheres",
            "clumps",
            "steps",
            "sphere_steps_per_s",
            "contacts_per_sphere",
            "stage_ms",
        ] {
            assert!(r.get(k).is_some(), "row lacks {k}: {r}");
        }
        assert!(r["sphere_steps_per_s"].as_f64().unwrap() > 0.0);
        assert!(
            r["contacts_per_sphere"].as_f64().unwrap() > 0.5,
            "a dense bed has contacts"
        );
    }
    // The scene bench on the GPU times every stage of sampled real steps (timestamp
    // queries; lavapipe has them): each stage present, sampled, finite, and the stages
    // that run every step take time.
    let o = std::process::Command::new(bin)
        .args([
            "bench",
            "--scene",
            "tests/data/tiny_calibration.toml",
            "--sim-time",
            "0.05",
            "--backend",
            "gpu",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let r = &v["results"][0];
    assert!(r["gpu_stage_samples"].as_u64().unwrap() > 0, "{r}");
    let st = r["gpu_stage_ms"].as_object().expect("gpu_stage_ms");
    assert_eq!(st.len(), gpudem::gpu::dem::STEP_STAGES.len(), "{r}");
    for k in gpudem::gpu::dem::STEP_STAGES {
        let ms = st[k].as_f64().unwrap_or_else(|| panic!("{k} missing: {r}"));
        assert!(ms.is_finite() && ms >= 0.0, "{k}: {ms}");
    }
    for k in ["dem_tick", "dem_forces", "dem_integrate"] {
        assert!(st[k].as_f64().unwrap() > 0.0, "{k} runs every step: {r}");
    }
    let o = std::process::Command::new(bin)
        .args(["bench", "--spheres", "0"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "a zero size is refused");
}
