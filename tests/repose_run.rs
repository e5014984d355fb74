//! The lifting-cylinder rig end to end on the quick profile (CPU reference).

mod common;

use std::process::Command;

#[test]
fn quick_repose_run_writes_result_json_and_pile_pictures() {
    let out = std::env::temp_dir().join(format!("gpudem-run-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let cfg = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/configs/ginseng_repose_quick.toml"
    );
    let o = Command::new(env!("CARGO_BIN_EXE_gpudem"))
        .args(["run", cfg, "--backend", "cpu", "--json", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("result.json")).unwrap()).unwrap();
    eprintln!("{}", serde_json::to_string_pretty(&r).unwrap());
    for k in [
        "repose_angle_deg",
        "repose_angle_std_deg",
        "angle_from_positions_deg",
        "bulk_density_kg_m3",
        "fill_height_m",
        "time_step_s",
        "wall_time_s",
        "sphere_steps_per_s",
    ] {
        assert!(r[k].as_f64().is_some_and(f64::is_finite), "{k} = {}", r[k]);
    }
    // A granular pile of frictional seeds stands between 15 and 60 deg; a bulk density below
    // the particle density 878 kg/m^3 and above random loose packing of spheres (~0.55 x 878).
    let a = r["repose_angle_deg"].as_f64().unwrap();
    assert!((15.0..60.0).contains(&a), "angle {a}");
    let rho = r["bulk_density_kg_m3"].as_f64().unwrap();
    assert!(rho > 250.0 && rho < 878.0, "bulk density {rho}");
    assert_eq!(
        r["seeds_placed"].as_u64().unwrap() + r["seeds_not_placed"].as_u64().unwrap(),
        150
    );
    assert_eq!(r["views"].as_array().unwrap().len(), 4);
    for v in 0..4 {
        assert!(
            image::open(out.join(format!("pile_{v}.png"))).is_ok(),
            "pile_{v}.png"
        );
    }
}

#[test]
fn same_seed_gives_the_same_pile() {
    // The 30-seed test fixture keeps this cheap; the quick profile behaves the same way.
    let cfg = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/tiny_calibration.toml"
    );
    let out = std::env::temp_dir().join(format!("gpudem-run-repro-{}", std::process::id()));
    let run = |dir: &str, seed: &str| {
        let o = Command::new(env!("CARGO_BIN_EXE_gpudem"))
            .args([
                "run",
                cfg,
                "--backend",
                "cpu",
                "--json",
                "--seed",
                seed,
                "--out",
            ])
            .arg(out.join(dir))
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        (
            v["repose_angle_deg"].clone(),
            v["bulk_density_kg_m3"].clone(),
        )
    };
    let a = run("a", "5");
    assert_eq!(run("b", "5"), a, "same seed, same result");
    assert_ne!(run("c", "6"), a, "another seed, another pile");
}

#[test]
fn gpu_backend_runs_the_repose_rig_on_the_wgsl_pipeline() {
    if common::gpu_or_skip("gpu_backend_runs_the_repose_rig").is_none() {
        return;
    }
    let cfg = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/tiny_calibration.toml"
    );
    let out = std::env::temp_dir().join(format!("gpudem-run-gpu-{}", std::process::id()));
    let o = Command::new(env!("CARGO_BIN_EXE_gpudem"))
        .args(["run", cfg, "--backend", "gpu", "--json", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["backend"], "gpu");
    let angle = v["repose_angle_deg"].as_f64().unwrap();
    // The fixture's pile on the CPU reference: 19.3 deg (seed 1); replicates spread by
    // several degrees, so only a physical range is asserted here (statistical parity is
    // tests/dem_parity.rs).
    assert!((5.0..45.0).contains(&angle), "angle {angle}");
    assert!(out.join("pile_0.png").exists());
}
