//! The CPU reference on T threads within one world (`parallel`): a result must not
//! depend on T, bit for bit, or a run's record would depend on the machine that ran it.
//! T = 1, 2, 3 and 8 (8 on this 2-core machine: more threads than cores, so the chunks
//! are taken in a different interleaving at every step).

use gpudem::config::Config;
use gpudem::parity;
use gpudem::state::World;
use std::path::Path;

const THREADS: [usize; 4] = [1, 2, 3, 8];

/// Everything a step leaves in the world that a later step or a report reads: bodies,
/// per-body forces, torques and their scales, contact count and history (sorted: a map
/// has no order).
fn assert_same(a: &World, b: &World, label: &str) {
    assert_eq!(a.bodies.len(), b.bodies.len(), "{label}: bodies");
    for (k, (x, y)) in a.bodies.iter().zip(&b.bodies).enumerate() {
        assert_eq!(
            (x.pos, x.vel, x.q, x.w_body),
            (y.pos, y.vel, y.q, y.w_body),
            "{label}: body {k}"
        );
    }
    assert_eq!(a.forces, b.forces, "{label}: forces");
    assert_eq!(a.torques, b.torques, "{label}: torques");
    assert_eq!(a.force_scale, b.force_scale, "{label}: force scale");
    assert_eq!(a.torque_scale, b.torque_scale, "{label}: torque scale");
    assert_eq!(
        a.force_rounding, b.force_rounding,
        "{label}: force rounding"
    );
    assert_eq!(
        a.torque_rounding, b.torque_rounding,
        "{label}: torque rounding"
    );
    assert_eq!(a.contacts, b.contacts, "{label}: contacts");
    let mut ha: Vec<_> = a.history.iter().collect();
    let mut hb: Vec<_> = b.history.iter().collect();
    ha.sort_by_key(|e| *e.0);
    hb.sort_by_key(|e| *e.0);
    assert_eq!(ha, hb, "{label}: contact history");
}

/// A pour of 700 paper-config clumps (3500 spheres: 14 chunks of the force loop) stepped
/// 6000 times (0.13 s: the column lands) on 1, 2, 3 and 8 threads: every body, force, scale and spring bitwise
/// equal. Three seeds. The pour must touch (contacts summed over the steps), and each
/// world must really have had its threads.
#[test]
fn a_pour_is_the_same_bits_on_every_thread_count() {
    let cfg = Config::load(Path::new("configs/ginseng_repose.toml")).expect("paper config");
    for seed in 1..=3 {
        let start = parity::pour_state(&cfg, 700, seed).expect("pour");
        let runs: Vec<(World, usize)> = THREADS
            .iter()
            .map(|&t| {
                let mut w = start.clone();
                w.set_threads(t).expect("threads");
                assert_eq!(w.threads.count(), t);
                let mut touched = 0;
                for _ in 0..6000 {
                    w.step().expect("stable");
                    touched += w.contacts;
                }
                (w, touched)
            })
            .collect();
        assert!(
            runs[0].1 > 100_000,
            "seed {seed}: the pour must touch ({} contact-steps)",
            runs[0].1
        );
        for ((w, _), t) in runs.iter().zip(THREADS).skip(1) {
            assert_same(&runs[0].0, w, &format!("seed {seed}, {t} threads"));
        }
    }
}

/// The quick meter's wheel (a rotating mesh: the mesh contacts and their spring hand-over
/// run in the parallel pass too) filling for 6000 steps on 1, 2, 3 and 8 threads: the
/// same bits.
#[test]
fn a_meter_with_its_meshes_is_the_same_bits_on_every_thread_count() {
    let cfg = Config::load(Path::new("configs/seed_meter_quick.toml")).expect("quick meter");
    let runs: Vec<World> = THREADS
        .iter()
        .map(|&t| {
            let mut rig = gpudem::scene::meter::build(&cfg, 3).expect("meter");
            rig.world.set_threads(t).expect("threads");
            for _ in 0..6000 {
                rig.factory.update(&mut rig.world).expect("factory");
                rig.world.step().expect("stable");
            }
            rig.world
        })
        .collect();
    assert!(runs[0].bodies.len() > 20, "the hopper must have seeds");
    assert!(
        runs[0]
            .history
            .keys()
            .any(|k| k.1 >= gpudem::state::MESH_KEY),
        "the seeds must touch the meshes"
    );
    for (w, t) in runs.iter().zip(THREADS).skip(1) {
        assert_same(&runs[0], w, &format!("meter, {t} threads"));
    }
}

/// A whole quick lifting-cylinder run (fill, settle, lift, settle, the views measured) on
/// 1, 2, 3 and 8 threads: the same record, field for field, but its wall-time figures.
#[test]
fn a_whole_quick_run_is_the_same_record_on_every_thread_count() {
    let cfg = Config::load(Path::new("configs/ginseng_repose_quick.toml")).expect("quick config");
    let dir = std::env::temp_dir().join(format!("gpudem_threads_{}", std::process::id()));
    let records: Vec<serde_json::Value> = THREADS
        .iter()
        .map(|&t| {
            let out = dir.join(format!("t{t}"));
            let r = {
                let threads = gpudem::parallel::Threads::new(t).expect("threads");
                gpudem::run::run_repose_threads(&cfg, 4, &out, "cpu-reference", threads)
                    .expect("run")
            };
            assert!(r.valid, "{t} threads: the run must finish its phases");
            let mut v = serde_json::to_value(&r).expect("json");
            let o = v.as_object_mut().expect("object");
            for k in ["wall_time_s", "sphere_steps_per_s"] {
                assert!(o.remove(k).is_some(), "{k} is a field of the record");
            }
            v
        })
        .collect();
    let _ = std::fs::remove_dir_all(&dir);
    assert!(records[0]["repose_angle_deg"].is_number());
    for (r, t) in records.iter().zip(THREADS).skip(1) {
        assert_eq!(&records[0], r, "{t} threads");
    }
}
