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

/// The rolling form of LIGGGHTS's CDT (the peer comparison's): the effective radius
/// R1 R2 / (R1 + R2) and no torsion part. Both options reach the shader through the world
/// parameters; a flag lost on the way fails the one-step torque check.
#[test]
fn pipeline_matches_cpu_reference_with_the_liggghts_rolling_form() {
    let Some(ctx) =
        common::gpu_or_skip("pipeline_matches_cpu_reference_with_the_liggghts_rolling_form")
    else {
        return;
    };
    let pipes = DemPipelines::new(&ctx).expect("pipelines");
    let cfg = paper()
        .modified(|s| {
            s.effects.rolling_friction.radius = gpudem::config::RollingRadius::EffectiveRadius;
            s.effects.rolling_friction.torsion = false;
        })
        .expect("config");
    let r = parity::dem(&ctx, &pipes, &cfg, &options(200, 300, 4)).expect("parity runs");
    print_checks(&r);
    assert!(r.pass, "parity with the LIGGGHTS rolling form failed");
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

/// 300 clumps of `cfg` poured with `seed` and stepped 600 times on the CPU reference: an
/// irregular bed in the making.
fn poured_bed(cfg: &Config, seed: u64) -> gpudem::state::World {
    let mut w = parity::pour_state(cfg, 300, seed).expect("pour");
    for _ in 0..600 {
        w.step().expect("stable");
    }
    w
}

/// `dem_bin` + `dem_sort_cells` + `dem_neighbors` against their CPU mirror (a brute-force
/// pair search from the same positions): two worlds of a poured bed in one batch, over
/// three seeds. Each list, sorted, must equal the mirror's entry for entry (the same f32
/// test decides every pair, so no tolerance; a partner listed twice or missed fails), and
/// no list may name a sphere of the other world. The GPU's order (cells, then ids) is
/// checked by `lists_do_not_depend_on_the_order_binning_filled_the_buckets`.
#[test]
fn list_stages_match_a_brute_force_pair_search() {
    let Some(ctx) = common::gpu_or_skip("list_stages_match_a_brute_force_pair_search") else {
        return;
    };
    let pipes = DemPipelines::new(&ctx).expect("pipelines");
    let cfg = paper();
    for seed in [1u64, 2, 3] {
        // A dense lattice bed (every sphere listed many times; regular positions put many
        // cells in the same buckets' reach) and a pour after some steps (irregular).
        let a = gpudem::bench::dense_bed(1500 + 500 * seed as usize);
        let b = poured_bed(&cfg, seed);
        let r = max_radius(&a).max(max_radius(&b));
        let skin = gpudem::run::SKIN_FRACTION * r;
        let caps: Vec<Capacity> = [&a, &b]
            .iter()
            .map(|w| Capacity {
                clumps: w.bodies.len(),
                spheres: w.sphere_count(),
            })
            .collect();
        let mut batch = DemBatch::new(&ctx, &pipes, vec![a, b], &caps, r, skin).expect("batch");
        batch.rebuild_lists().expect("rebuild");
        for wi in 0..2 {
            let (lists, pos) = batch.read_lists(wi);
            let w = &batch.worlds[wi];
            let spheres: Vec<gpudem::cpu::neighbors::ListSphere> = w
                .spheres()
                .iter()
                .zip(&pos)
                .map(|((_, r, c), p)| gpudem::cpu::neighbors::ListSphere {
                    pos: *p,
                    radius: *r,
                    clump: *c,
                })
                .collect();
            let want = gpudem::cpu::neighbors::dem_neighbors(&spheres, skin);
            let listed: usize = want.iter().map(Vec::len).sum();
            assert!(
                listed > 100,
                "seed {seed} world {wi}: too few pairs to test anything ({listed})"
            );
            for (i, (g, c)) in lists.iter().zip(&want).enumerate() {
                let mut g = g.clone();
                g.sort_unstable();
                assert_eq!(
                    &g, c,
                    "seed {seed} world {wi} sphere {i}: GPU list vs brute force"
                );
            }
        }
    }
}

/// `dem_sort_cells` alone against its CPU mirror: buckets written from the host in a
/// shuffled order (every occupancy from 0 to CELL_CAP, ids from both worlds' ranges),
/// sorted on the GPU, read back: equal to the mirror's sort, bucket for bucket, in both
/// worlds of a batch, over three shuffles.
#[test]
fn sort_cells_stage_matches_its_cpu_mirror() {
    use rand::seq::SliceRandom;
    use rand::{RngExt, SeedableRng};
    let Some(ctx) = common::gpu_or_skip("sort_cells_stage_matches_its_cpu_mirror") else {
        return;
    };
    let pipes = DemPipelines::new(&ctx).expect("pipelines");
    let cap = gpudem::gpu::dem::CELL_CAP as usize;
    for seed in [1u64, 2, 3] {
        let a = gpudem::bench::dense_bed(1000);
        let b = gpudem::bench::dense_bed(2000);
        let r = max_radius(&a).max(max_radius(&b));
        let caps: Vec<Capacity> = [&a, &b]
            .iter()
            .map(|w| Capacity {
                clumps: w.bodies.len(),
                spheres: w.sphere_count(),
            })
            .collect();
        let mut batch = DemBatch::new(&ctx, &pipes, vec![a, b], &caps, r, 0.2 * r).expect("batch");
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let mut written = Vec::new();
        for wi in 0..2 {
            let ns = batch.worlds[wi].sphere_count() as u32;
            let nb = batch.read_buckets(wi).len();
            let buckets: Vec<Vec<u32>> = (0..nb)
                .map(|k| {
                    let n = if k < cap + 1 {
                        k
                    } else {
                        rng.random_range(0..=cap)
                    };
                    let mut ids: Vec<u32> = (0..ns).collect();
                    ids.shuffle(&mut rng);
                    ids.truncate(n);
                    ids
                })
                .collect();
            assert!(
                buckets.iter().any(|b| !b.is_sorted()),
                "seed {seed}: the shuffle left every bucket sorted"
            );
            batch.write_buckets(wi, &buckets);
            written.push(buckets);
        }
        batch.run_list_stage("dem_sort_cells").expect("sort");
        for (wi, mut want) in written.into_iter().enumerate() {
            gpudem::cpu::neighbors::dem_sort_cells(&mut want);
            let got = batch.read_buckets(wi);
            assert_eq!(got.len(), want.len());
            for (k, (g, w)) in got.iter().zip(&want).enumerate() {
                assert_eq!(
                    g, w,
                    "seed {seed} world {wi} bucket {k}: GPU sort vs mirror"
                );
            }
        }
    }
}

/// The lists do not depend on the order in which `dem_bin`'s atomics filled the buckets
/// (it varies from run to run on a parallel GPU; lavapipe happens to hand slots out in a
/// fixed order, so the determinism tests alone cannot see this): after one binning, the
/// buckets are written back shuffled and reversed, and `dem_sort_cells` + `dem_neighbors`
/// must give the same lists, entry for entry in the same order, as from the bins as filled.
#[test]
fn lists_do_not_depend_on_the_order_binning_filled_the_buckets() {
    use rand::SeedableRng;
    use rand::seq::SliceRandom;
    let Some(ctx) =
        common::gpu_or_skip("lists_do_not_depend_on_the_order_binning_filled_the_buckets")
    else {
        return;
    };
    let pipes = DemPipelines::new(&ctx).expect("pipelines");
    let cfg = paper();
    for seed in [1u64, 2, 3] {
        let w = poured_bed(&cfg, seed);
        let r = max_radius(&w);
        let cap = Capacity {
            clumps: w.bodies.len(),
            spheres: w.sphere_count(),
        };
        let mut batch = DemBatch::new(&ctx, &pipes, vec![w], &[cap], r, 0.2 * r).expect("batch");
        batch.run_list_stage("dem_bin").expect("bin");
        let filled = batch.read_buckets(0);
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let mut lists = Vec::new();
        for variant in 0..3 {
            let buckets: Vec<Vec<u32>> = filled
                .iter()
                .map(|b| {
                    let mut b = b.clone();
                    match variant {
                        1 => b.shuffle(&mut rng),
                        2 => b.reverse(),
                        _ => {}
                    }
                    b
                })
                .collect();
            batch.write_buckets(0, &buckets);
            batch.run_list_stage("dem_sort_cells").expect("sort");
            batch.run_list_stage("dem_neighbors").expect("neighbors");
            lists.push(batch.read_lists(0).0);
        }
        let listed: usize = lists[0].iter().map(Vec::len).sum();
        assert!(
            listed > 100,
            "seed {seed}: too few pairs to test anything ({listed})"
        );
        assert!(
            filled.iter().any(|b| b.len() > 2),
            "seed {seed}: no bucket holds three spheres, so no order to vary"
        );
        for v in 1..3 {
            assert_eq!(
                lists[v], lists[0],
                "seed {seed}: bucket order variant {v} changed the lists"
            );
        }
    }
}
