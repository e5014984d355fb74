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
        100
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

/// A run whose phase runs out of time before its goal is not a result: exit 1, a
/// `result.json` with `valid: false`, the phase, what ended it and no angle, on both
/// engines. Cut in each phase of the tiny fixture in turn: the lift (0.02 s of a lift that
/// takes ~0.13-0.15 s), the fill's settling (0.01 s of ~0.12-0.16 s), the pile's (0.01 s).
#[test]
fn a_run_cut_short_in_any_phase_reports_no_angle_and_fails() {
    let base = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/tiny_calibration.toml"
    ))
    .unwrap();
    assert!(base.contains("\nmax_time = 4.0"), "fixture layout changed");
    let dir = std::env::temp_dir().join(format!("gpudem-run-cut-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let gpu = common::gpu_or_skip("a_run_cut_short").is_some();
    for (field, phase) in [
        ("lift_time = 0.02", "lifting"),
        ("fill_settle_time = 0.01", "settling the fill"),
        ("pile_settle_time = 0.01", "settling the pile"),
    ] {
        let cfg = dir.join(format!("{}.toml", phase.replace(' ', "_")));
        std::fs::write(
            &cfg,
            base.replace("\nmax_time = 4.0", &format!("\nmax_time = 4.0\n{field}")),
        )
        .unwrap();
        for backend in ["cpu", "gpu"] {
            if backend == "gpu" && !gpu {
                continue;
            }
            let out = dir.join(format!("{}_{backend}", phase.replace(' ', "_")));
            let o = Command::new(env!("CARGO_BIN_EXE_gpudem"))
                .args([
                    "run",
                    cfg.to_str().unwrap(),
                    "--backend",
                    backend,
                    "--json",
                    "--out",
                ])
                .arg(&out)
                .output()
                .unwrap();
            let err = String::from_utf8_lossy(&o.stderr);
            assert_eq!(o.status.code(), Some(1), "{field} on {backend}: {err}");
            assert!(err.contains("not valid"), "{field} on {backend}: {err}");
            let r: serde_json::Value =
                serde_json::from_slice(&std::fs::read(out.join("result.json")).unwrap()).unwrap();
            assert_eq!(r["valid"], false, "{field} on {backend}");
            assert_eq!(r["phase"], phase, "{field} on {backend}");
            let by = r["ended_by"].as_str().unwrap();
            assert!(by.contains(field.split(' ').next().unwrap()), "{by}");
            assert!(
                r.get("repose_angle_deg").is_none(),
                "an unfinished run has no angle"
            );
            let stdout: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
            assert_eq!(stdout, r, "--json prints the record written");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// `simulation.pile_hold_time`: the settled pile is simulated that much longer before it
/// is measured (the phase is in `phase_times_s`, the run's simulated time grows by it); a
/// hold that `max_time` cuts short is not a result, in the hold's own phase.
#[test]
fn a_pile_hold_runs_for_its_time_and_max_time_still_cuts_it() {
    let base = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/tiny_calibration.toml"
    ))
    .unwrap();
    assert!(base.contains("\nmax_time = 4.0"), "fixture layout changed");
    let dir = std::env::temp_dir().join(format!("gpudem-run-hold-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let run = |name: &str, max_time: f64, hold: Option<f64>| {
        let extra = hold.map_or(String::new(), |h| format!("\npile_hold_time = {h}"));
        let cfg = dir.join(format!("{name}.toml"));
        std::fs::write(
            &cfg,
            base.replace(
                "\nmax_time = 4.0",
                &format!("\nmax_time = {max_time}{extra}"),
            ),
        )
        .unwrap();
        let o = Command::new(env!("CARGO_BIN_EXE_gpudem"))
            .args(["run", cfg.to_str().unwrap(), "--backend", "cpu", "--json"])
            .arg("--out")
            .arg(dir.join(name))
            .output()
            .unwrap();
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        (o.status.code(), v)
    };
    let (code, plain) = run("plain", 4.0, None);
    assert_eq!(code, Some(0), "{plain}");
    let (code, held) = run("held", 4.0, Some(0.3));
    assert_eq!(code, Some(0), "{held}");
    let t = |v: &serde_json::Value| v["simulated_time_s"].as_f64().unwrap();
    let phase = held["phase_times_s"]["holding the pile"].as_f64().unwrap();
    // One engine chunk of steps past the hold at most (well under 0.01 s here).
    assert!((0.3..0.31).contains(&phase), "hold {phase} s");
    assert!(
        (t(&held) - t(&plain) - phase).abs() < 1e-6,
        "{} vs {}",
        t(&held),
        t(&plain)
    );
    assert!(plain["phase_times_s"].get("holding the pile").is_none());
    // A max_time that ends inside the hold: not valid, in the hold's phase.
    let (code, cut) = run("cut", t(&plain) + 0.1, Some(0.3));
    assert_eq!(code, Some(1), "{cut}");
    assert_eq!(cut["valid"], false);
    assert_eq!(cut["phase"], "holding the pile");
    let _ = std::fs::remove_dir_all(&dir);
}
