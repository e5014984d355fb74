//! Each stage of the WGSL step run alone on the adapter against its CPU mirror
//! (`gpudem::cpu::{neighbors, forces, integrate}`): the stage's inputs are read back from
//! the GPU, the mirror runs on them, and the stage's outputs must equal the mirror's (the
//! list stages exactly; the force and integration stages within f32 rounding, with the
//! reason at each tolerance). The end-to-end checks are in tests/dem_parity.rs.

mod common;

use glam::Vec3;
use gpudem::config::Config;
use gpudem::gpu::dem::{Capacity, DemBatch, DemPipelines, max_radius};
use gpudem::parity;
use gpudem::physics::contact::ContactHistory;
use std::path::Path;

fn paper() -> Config {
    Config::load(Path::new("configs/ginseng_repose.toml")).expect("paper config")
}

/// 300 clumps of `cfg` poured with `seed` and stepped 600 times on the CPU reference: an
/// irregular bed in the making.
fn poured_bed(cfg: &Config, seed: u64) -> gpudem::state::World {
    stepped_pour(cfg, seed, 600)
}

/// 300 clumps of `cfg` poured with `seed` and stepped `steps` times on the CPU reference.
fn stepped_pour(cfg: &Config, seed: u64, steps: u32) -> gpudem::state::World {
    let mut w = parity::pour_state(cfg, 300, seed).expect("pour");
    for _ in 0..steps {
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
        let mut batch = batch_of(&ctx, &pipes, vec![a, b], skin);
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
        let mut batch = batch_of(&ctx, &pipes, vec![a, b], 0.2 * r);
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
        batch.run_stage("dem_sort_cells").expect("sort");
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
        let mut batch = batch_of(&ctx, &pipes, vec![w], 0.2 * r);
        batch.run_stage("dem_bin").expect("bin");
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
            batch.run_stage("dem_sort_cells").expect("sort");
            batch.run_stage("dem_neighbors").expect("neighbors");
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

/// A batch of `worlds` sized as the runner sizes one (grid from the largest radius, skin
/// `skin`).
fn batch_of<'a>(
    ctx: &'a gpudem::gpu::GpuContext,
    pipes: &'a DemPipelines,
    worlds: Vec<gpudem::state::World>,
    skin: f32,
) -> DemBatch<'a> {
    let r = worlds.iter().map(max_radius).fold(0.0, f32::max);
    let caps: Vec<Capacity> = worlds
        .iter()
        .map(|w| Capacity {
            clumps: w.bodies.len(),
            spheres: w.sphere_count(),
        })
        .collect();
    DemBatch::new(ctx, pipes, worlds, &caps, r, skin).expect("batch")
}

/// `dem_forces` alone against its CPU mirror `cpu::forces::dem_forces`, over three seeds:
/// two worlds in one batch, each with the CPU state's springs loaded (pairs and walls) and
/// its lists rebuilt: a pour landing in the cylinder (plate and bore), and a lattice bed
/// in a box (six faces) after 300 steps of the EPSD rolling law (so rolling springs are
/// loaded too), with cohesion against seeds and walls, the effective-radius rolling form
/// without torsion and the attractive clamp (every law option the first does not take). The mirror runs on the inputs read back
/// from the GPU (spheres as placed, clumps, lists, springs), so only the stage differs.
///
/// Contact counts must be equal (the same f32 overlap test decides each). Forces, torques
/// and springs agree within 1e-5 of their sphere's scale (the sum of its contact force
/// magnitudes, of |lever| |F| + |rolling torque|, the largest spring) plus the law's
/// change under one f32 ulp of each overlap (`SphereLoad::force_rounding` and its
/// kin): the WGSL and the Rust law round differently (`length`, `sqrt`, fused
/// multiply-adds are the compiler's choice), about 1e-7 relative per operation over a few
/// dozen operations per contact, and an overlap is the difference of two nearly equal
/// lengths, so a contact that has just begun carries its ulp relative to a tiny overlap.
/// Measured over seeds 1-12: the largest error 0.41 of its tolerance (a spring), forces
/// and torques at most 0.10.
#[test]
fn forces_stage_matches_its_cpu_mirror() {
    use gpudem::config::{RollingModel, RollingRadius};
    use gpudem::cpu::forces::{ForceClump, ForcesIn, dem_forces};
    let Some(ctx) = common::gpu_or_skip("forces_stage_matches_its_cpu_mirror") else {
        return;
    };
    let pipes = DemPipelines::new(&ctx).expect("pipelines");
    let cfg = paper();
    const REL: f32 = 1e-5;
    // Steps of the pour before the check: its lower layer has landed on the plate and
    // against the bore (loaded wall contacts, a few pairs), the rest still falls.
    const BED_STEPS: u32 = 4000;
    for seed in 1u64..=4 {
        let a = stepped_pour(&cfg, seed, BED_STEPS);
        let mut b = gpudem::bench::dense_bed(1000 + 500 * seed as usize);
        b.options.rolling_model = RollingModel::ElasticPlasticSpringDashpot;
        for _ in 0..300 {
            b.step().expect("stable");
        }
        b.seed_seed.cohesion = 5000.0;
        b.seed_wall.cohesion = 5000.0;
        b.options.rolling_radius = RollingRadius::EffectiveRadius;
        b.options.rolling_torsion = false;
        b.options.clamp_attractive = true;
        let skin = gpudem::run::SKIN_FRACTION * max_radius(&a).max(max_radius(&b));
        let mut batch = batch_of(&ctx, &pipes, vec![a, b], skin);
        for wi in 0..2 {
            let h = batch.worlds[wi].history.clone();
            assert_eq!(batch.load_history(wi, &h).expect("springs load"), 0);
        }
        batch.rebuild_lists().expect("lists");
        let inputs: Vec<_> = (0..2)
            .map(|wi| {
                (
                    batch.read_spheres(wi),
                    batch.read_clumps(wi),
                    batch.read_lists(wi).0,
                    batch.read_springs(wi, false),
                    batch.read_wall_springs(wi),
                )
            })
            .collect();
        batch.run_stage("dem_forces").expect("forces");
        for (wi, (spheres, clumps, lists, springs, wall_springs)) in inputs.iter().enumerate() {
            let clumps: Vec<ForceClump> = clumps
                .iter()
                .map(|c| ForceClump {
                    pos: Vec3::from_slice(&c.pos[..3]),
                    mass: c.pos[3],
                    vel: Vec3::from_slice(&c.vel[..3]),
                    w_world: Vec3::from_slice(&c.w_world[..3]),
                })
                .collect();
            let w = &batch.worlds[wi];
            let want = dem_forces(&ForcesIn {
                world: w,
                t: w.time as f32,
                spheres,
                clumps: &clumps,
                lists,
                springs,
                wall_springs,
            });
            let got = batch.read_sphere_loads(wi);
            let got_springs = batch.read_springs(wi, true);
            let got_walls = batch.read_wall_springs(wi);
            let at = |i: usize| format!("seed {seed} world {wi} sphere {i}");
            let mut seen = (0u32, 0u32, 0usize, 0usize);
            let mut worst = (0.0f32, 0.0f32, 0.0f32, 0.0f32);
            let mut rolling = 0usize;
            for (i, m) in want.iter().enumerate() {
                let (f, t, pairs, walls) = got[i];
                assert_eq!((pairs, walls), (m.pairs, m.walls), "{}: contacts", at(i));
                let df = (f - m.force).length();
                assert!(
                    df <= REL * m.force_scale + m.force_rounding,
                    "{}: force {f} vs {} (|d| {df:e}, scale {:e})",
                    at(i),
                    m.force,
                    m.force_scale
                );
                let dt = (t - m.torque).length();
                let tol_f = REL * m.force_scale + m.force_rounding;
                let tol_t = REL * m.torque_scale + m.torque_rounding;
                worst.0 = worst.0.max(df / tol_f.max(f32::MIN_POSITIVE));
                worst.1 = worst.1.max(dt / tol_t.max(f32::MIN_POSITIVE));
                assert!(
                    dt <= REL * m.torque_scale + m.torque_rounding,
                    "{}: torque {t} vs {} (|d| {dt:e}, scale {:e})",
                    at(i),
                    m.torque,
                    m.torque_scale
                );
                let h_scale = m
                    .springs
                    .iter()
                    .map(|s| s.1.tangential.length())
                    .chain(m.wall_springs.iter().map(|h| h.tangential.length()))
                    .fold(0.0f32, f32::max);
                let r_scale = m
                    .springs
                    .iter()
                    .map(|s| s.1.rolling.length())
                    .chain(m.wall_springs.iter().map(|h| h.rolling.length()))
                    .fold(0.0f32, f32::max);
                let partners: Vec<u32> = got_springs[i].iter().map(|s| s.0).collect();
                let want_partners: Vec<u32> = m.springs.iter().map(|s| s.0).collect();
                assert_eq!(partners, want_partners, "{}: spring partners", at(i));
                // Rolling springs at full mobilisation scale with F_n, as sliding
                // tangential ones do, so they carry the same overlap rounding.
                let tol_h = (REL + m.overlap_rounding) * h_scale;
                let tol_r = (REL + m.overlap_rounding) * r_scale;
                let mut check = |g: &ContactHistory, c: &ContactHistory, what: &str| {
                    let (dh, dr) = (
                        (g.tangential - c.tangential).length(),
                        (g.rolling - c.rolling).length(),
                    );
                    worst.2 = worst.2.max(dh / tol_h.max(f32::MIN_POSITIVE));
                    worst.3 = worst.3.max(dr / tol_r.max(f32::MIN_POSITIVE));
                    assert!(
                        dh <= tol_h && dr <= tol_r,
                        "{}: {what}: gpu {g:?} vs cpu {c:?}",
                        at(i)
                    );
                };
                for (g, c) in got_springs[i].iter().zip(&m.springs) {
                    check(&g.1, &c.1, &format!("spring with {}", c.0));
                }
                for (s, (g, c)) in got_walls[i].iter().zip(&m.wall_springs).enumerate() {
                    check(g, c, &format!("wall slot {s} spring"));
                }
                rolling += m
                    .springs
                    .iter()
                    .filter(|s| s.1.rolling != Vec3::ZERO)
                    .count();
                seen.0 += m.pairs;
                seen.1 += m.walls;
                seen.2 += m.springs.len();
                seen.3 += usize::from(m.wall_springs.iter().any(|h| !h.is_zero()));
            }
            eprintln!(
                "seed {seed} world {wi}: (pairs, walls, springs, spheres with wall springs) \
                 {seen:?}, {rolling} rolling springs; largest force, torque, spring and \
                 rolling-spring errors {:.3}, {:.3}, {:.3}, {:.3} of their tolerance",
                worst.0, worst.1, worst.2, worst.3
            );
            // The EPSD world must load and write rolling springs, the CDT world none.
            assert!(
                if wi == 1 {
                    rolling > 1000
                } else {
                    rolling == 0
                },
                "seed {seed} world {wi}: {rolling} rolling springs"
            );
            // Nothing compared is no test: pairs, walls and loaded springs of both kinds
            // (the pour: a landing layer; the lattice bed: thousands of pairs in a box).
            let least = [(15, 15, 15, 15), (1500, 100, 1500, 50)][wi];
            assert!(
                seen.0 > least.0 && seen.1 > least.1 && seen.2 > least.2 && seen.3 > least.3,
                "seed {seed} world {wi}: too little to compare (pairs, walls, springs, \
                 spheres with wall springs) = {seen:?}"
            );
        }
    }
}

/// `dem_integrate` alone against its CPU mirror `cpu::integrate::dem_integrate`, over
/// three seeds: a poured bed with its lists just rebuilt (so each sphere's reference
/// position is where it is), random per-sphere loads written from the host (forces up to
/// 3 seed weights, torques up to 3 seed weights times the seed's half length, per
/// component), one step. The clump states, the placed spheres and their velocities must
/// agree with the mirror's; the rebuild request must be the mirror's, run twice with the
/// skin set from the mirror's largest displacement d: 0.9 d (a request) and 4 d (none).
///
/// Tolerances (f32 rounding; the translation is the same few operations on both sides):
/// position and velocity within 1e-6 of their magnitude + 1e-9 m, m/s; orientation within
/// 1e-6 (about 8 ulp of a unit quaternion's components); body angular velocity within 1e-6
/// of |w| + |dw| (RK4's four stages through the shader's and glam's quaternion products,
/// which round differently). Measured over seeds 1-10: at most 1.5e-7 and 9e-8; a k3 stage
/// taken with dt instead of dt/2 gives 3.4e-6.
#[test]
fn integrate_stage_matches_its_cpu_mirror() {
    use gpudem::cpu::integrate::dem_integrate;
    use rand::{RngExt, SeedableRng};
    let Some(ctx) = common::gpu_or_skip("integrate_stage_matches_its_cpu_mirror") else {
        return;
    };
    let pipes = DemPipelines::new(&ctx).expect("pipelines");
    let cfg = paper();
    for seed in 1u64..=4 {
        let bed = poured_bed(&cfg, seed);
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let mut loads = Vec::with_capacity(bed.sphere_count());
        for b in &bed.bodies {
            let n = bed.templates[b.template as usize].elements.len();
            let weight = b.mass * 9.81;
            let half_length = bed.templates[b.template as usize]
                .elements
                .iter()
                .map(|e| Vec3::from_array(e.offset).length() + e.radius)
                .fold(0.0f32, f32::max);
            for _ in 0..n {
                let mut r = || Vec3::new(rng.random(), rng.random(), rng.random()) * 2.0 - 1.0;
                loads.push((r() * 3.0 * weight, r() * 3.0 * weight * half_length));
            }
        }
        // The mirror's step from the bed as it is (reference positions = positions).
        let ref_pos: Vec<Vec3> = bed.spheres().iter().map(|s| s.0).collect();
        let mut dry = bed.clone();
        let moved = dem_integrate(&mut dry, &loads, &ref_pos, f32::INFINITY)
            .spheres
            .iter()
            .zip(&ref_pos)
            .map(|(s, r)| (s.0 - *r).length())
            .fold(0.0f32, f32::max);
        assert!(moved > 0.0, "seed {seed}: nothing moved");
        for (skin, rebuild) in [(0.9 * moved, true), (4.0 * moved, false)] {
            let mut batch = batch_of(&ctx, &pipes, vec![bed.clone()], skin);
            batch.rebuild_lists().expect("lists");
            let (_, gpu_ref) = batch.read_lists(0);
            let gpu_ref: Vec<Vec3> = gpu_ref.iter().map(|p| Vec3::from_array(*p)).collect();
            batch.write_sphere_loads(0, &loads);
            batch.run_stage("dem_integrate").expect("integrate");
            let mut want = batch.worlds[0].clone();
            let out = dem_integrate(&mut want, &loads, &gpu_ref, skin);
            assert_eq!(out.rebuild, rebuild, "seed {seed}: the mirror's skin test");
            assert_eq!(
                batch.rebuild_requested(0),
                out.rebuild,
                "seed {seed} skin {skin:e}: rebuild request"
            );
            let close = |g: Vec3, c: Vec3, rel: f32, abs: f32| {
                (g - c).length() <= rel * c.length().max(g.length()) + abs
            };
            let mut worst = (0.0f32, 0.0f32);
            for (k, (g, c)) in batch.read_clumps(0).iter().zip(&want.bodies).enumerate() {
                let at = format!("seed {seed} clump {k}");
                let pos = Vec3::from_slice(&g.pos[..3]);
                let vel = Vec3::from_slice(&g.vel[..3]);
                let w = Vec3::from_slice(&g.w_body[..3]);
                let q = glam::Quat::from_array(g.q);
                assert!(
                    close(pos, c.pos, 1e-6, 1e-9),
                    "{at}: position {pos} vs {}",
                    c.pos
                );
                assert!(
                    close(vel, c.vel, 1e-6, 1e-9),
                    "{at}: velocity {vel} vs {}",
                    c.vel
                );
                let dq = (q - c.q).length().min((q + c.q).length());
                worst.0 = worst.0.max(dq);
                assert!(dq <= 1e-6, "{at}: orientation {q} vs {} ({dq:e})", c.q);
                let w0 = bed.bodies[k].w_body;
                let scale = c.w_body.length() + (c.w_body - w0).length();
                worst.1 = worst
                    .1
                    .max((w - c.w_body).length() / scale.max(f32::MIN_POSITIVE));
                assert!(
                    close(w, c.w_body, 0.0, 1e-5 * scale),
                    "{at}: w {w} vs {}",
                    c.w_body
                );
            }
            eprintln!(
                "seed {seed} skin {skin:.2e}: largest orientation error {:.2e}, angular \
                 velocity error {:.2e} of |w| + |dw|",
                worst.0, worst.1
            );
            let spheres = batch.read_spheres(0);
            let vels = batch.read_sphere_velocities(0);
            for (i, (p, v)) in out.spheres.iter().enumerate() {
                let at = format!("seed {seed} sphere {i}");
                assert!(
                    close(spheres[i].0, *p, 1e-6, 1e-9),
                    "{at}: {} vs {p}",
                    spheres[i].0
                );
                assert!(close(vels[i], *v, 1e-5, 1e-9), "{at}: {} vs {v}", vels[i]);
            }
        }
    }
}

/// Rolling springs (EPSD) loaded into a batch whose worlds all use the CDT have no table
/// half to go to: refused with the world and the reason, not dropped.
#[test]
fn rolling_springs_into_a_batch_without_epsd_are_refused() {
    let Some(ctx) = common::gpu_or_skip("rolling_springs_into_a_batch_without_epsd") else {
        return;
    };
    let pipes = DemPipelines::new(&ctx).expect("pipelines");
    let w = poured_bed(&paper(), 1);
    let mut h = w.history.clone();
    let key = *h
        .iter()
        .find(|(k, v)| k.1 < gpudem::state::WALL_KEY && !v.is_zero())
        .expect("a loaded pair spring")
        .0;
    h.get_mut(&key).unwrap().rolling = Vec3::new(1e-9, 0.0, 0.0);
    let skin = gpudem::run::SKIN_FRACTION * max_radius(&w);
    let mut batch = batch_of(&ctx, &pipes, vec![w], skin);
    let err = batch.load_history(0, &h).expect_err("refused").to_string();
    assert!(
        err.contains("world 0") && err.contains("rolling springs"),
        "{err}"
    );
}
