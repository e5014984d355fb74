//! `gpudem calibrate` against two responses: the repose angle of the lifting cylinder and
//! the bulk density of the bulk-density test (`calibration.bulk_density_rig`), a surface
//! for each and the optimum by Derringer-Suich desirability. Uses the 30-seed fixture
//! (tests/data/tiny_calibration.toml) with a 45-seed, 11 mm bulk-density rig added: a test
//! of the chain's wiring, not of calibrated values. (With 30 seeds the container filled
//! to within a seed of its rim: a design point with a dense packing did not overflow, and
//! its bulk test was refused as not struck off.)

mod common;

use std::process::Command;

fn records(p: &std::path::Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(p)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn a_two_response_calibration_fits_both_and_verifies_both() {
    let root = std::env::temp_dir().join(format!("gpudem-cal2-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    let cfg = common::two_response_config(&root);
    let out = root.join("out");
    let o = Command::new(env!("CARGO_BIN_EXE_gpudem"))
        .args(["calibrate"])
        .arg(&cfg)
        .args([
            "--method",
            "paper",
            "--profile",
            "paper",
            "--backend",
            "cpu",
            "--threads",
            "2",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    common::assert_calibration_exit(o.status.code(), &String::from_utf8_lossy(&o.stderr), &out);
    assert!(stdout.contains("verification: repose_angle"), "{stdout}");
    assert!(stdout.contains("verification: bulk_density"), "{stdout}");

    // Every design point ran both tests: the lifting cylinder (with an angle) and the
    // bulk-density rig (a bulk density, no angle), under their own stage names.
    let recs = records(&out.join("runs.jsonl"));
    // (A failed run is recorded with its error and rerun once with another seed: the
    // finished records are those without an error, one per design point.)
    let stage = |name: &str| -> Vec<&serde_json::Value> {
        recs.iter()
            .filter(|r| r["stage"] == name && r["error"].is_null())
            .collect()
    };
    for (name, n) in [("screening", 13), ("steepest", 5), ("verification", 4)] {
        let lift = stage(name);
        let bulk = stage(&format!("{name}_bulk"));
        assert_eq!(lift.len(), n, "{name}");
        assert_eq!(bulk.len(), n, "{name}_bulk");
        assert!(lift.iter().all(|r| r["angle_deg"].is_f64()));
        assert!(bulk.iter().all(|r| r["angle_deg"].is_null()));
        assert!(bulk.iter().all(|r| r["bulk_density_kg_m3"].is_f64()));
    }
    // A failed run is recorded with its error and rerun once with seed + 1,000,000; the
    // rerun's record keeps the planned seed as its key and names the seed it ran with. (At
    // the fixture's time-step fraction 0.4 some runs explode, e.g. screening run 7.)
    let failed: Vec<&serde_json::Value> = recs.iter().filter(|r| !r["error"].is_null()).collect();
    assert!(
        !failed.is_empty(),
        "the fixture is expected to have a failed run"
    );
    for f in failed {
        let rerun = recs
            .iter()
            .find(|r| r["stage"] == f["stage"] && r["index"] == f["index"] && r["error"].is_null())
            .unwrap_or_else(|| panic!("no rerun of {f}"));
        assert_eq!(rerun["seed"], f["seed"]);
        assert_eq!(
            rerun["run_seed"].as_u64(),
            Some(f["seed"].as_u64().unwrap() + 1_000_000),
            "{rerun}"
        );
    }
    let ccd = stage("ccd").len();
    assert!(ccd == 17 || ccd == 23, "{ccd} CCD runs");
    assert_eq!(stage("ccd_bulk").len(), ccd);
    // A second replicate of the CCD (calibration.max_ccd_replicates = 2 by default) runs
    // exactly when a surface of the first was not supported by its runs.
    let replicated = !stage("ccd_r2").is_empty();
    if replicated {
        assert_eq!(stage("ccd_r2").len(), ccd);
        assert_eq!(stage("ccd_r2_bulk").len(), ccd);
    }
    assert!(stage("ccd_r3").is_empty(), "at most max_ccd_replicates = 2");

    let rep: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("calibration.json")).unwrap()).unwrap();
    assert_eq!(rep["targets"]["repose_angle"], 38.52);
    assert_eq!(rep["targets"]["bulk_density"], 513.0);
    let checks = rep["verification"]["responses"].as_array().unwrap();
    assert_eq!(checks.len(), 2);
    // Each response's 95 % CI is mean +/- t(0.975, n - 1) sd / sqrt(n); four runs: the
    // table's t(0.975, 3) = 3.182446 (to the 1e-6 the table gives).
    for c in checks {
        let (m, sd, n) = (
            c["mean"].as_f64().unwrap(),
            c["sd"].as_f64().unwrap(),
            c["runs"].as_u64().unwrap(),
        );
        assert_eq!(n, 4);
        assert_eq!(c["values"].as_array().unwrap().len(), 4);
        let half = 3.182446 * sd / 2.0;
        let ci = [
            c["ci95"][0].as_f64().unwrap(),
            c["ci95"][1].as_f64().unwrap(),
        ];
        assert!(
            (ci[0] - (m - half)).abs() <= 1e-6 * sd && (ci[1] - (m + half)).abs() <= 1e-6 * sd,
            "{c}"
        );
        let measured = c["measured"].as_f64().unwrap();
        assert_eq!(
            c["ci95_contains_measured"].as_bool().unwrap(),
            (ci[0]..=ci[1]).contains(&measured)
        );
    }
    // The bulk-density response is the bulk-density test's reading, not the lifting
    // cylinder's fill: its verification values are exactly the verification_bulk records'.
    let mut bulk_values: Vec<f64> = stage("verification_bulk")
        .iter()
        .map(|r| r["bulk_density_kg_m3"].as_f64().unwrap())
        .collect();
    let mut reported: Vec<f64> = checks[1]["values"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    bulk_values.sort_by(f64::total_cmp);
    reported.sort_by(f64::total_cmp);
    assert_eq!(checks[1]["response"], "bulk_density");
    assert_eq!(reported, bulk_values);
    let fill: Vec<f64> = stage("verification")
        .iter()
        .map(|r| r["bulk_density_kg_m3"].as_f64().unwrap())
        .collect();
    assert_ne!(
        fill, bulk_values,
        "the two rigs read different bulk densities"
    );
    // One surface per response, and the optimum's overall desirability is the geometric
    // mean of the two (Derringer-Suich, equal importances).
    let ccd_stage = rep["stages"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["stage"] == "ccd")
        .unwrap();
    assert_eq!(ccd_stage["responses"].as_array().unwrap().len(), 2);
    let opt = rep["stages"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["stage"] == "optimisation")
        .unwrap();
    let chosen = &opt["report"]["chosen"];
    let d: Vec<f64> = chosen["desirabilities"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let big_d = chosen["desirability"].as_f64().unwrap();
    assert_eq!(d.len(), 2);
    // (1e-12: the two are the same f64 arithmetic in another order.)
    assert!(
        (big_d - (d[0] * d[1]).sqrt()).abs() < 1e-12,
        "{big_d} vs {d:?}"
    );
    for (k, check) in checks.iter().enumerate() {
        let p = chosen["predicted"][k].as_f64().unwrap();
        assert_eq!(check["predicted"].as_f64().unwrap(), p);
    }
    // Every stage judged its evidence; the failed checks are the warnings, printed too.
    let evidence = rep["evidence"].as_array().unwrap();
    for st in [
        "screening",
        "steepest_ascent",
        "ccd",
        "optimisation",
        "verification",
    ] {
        assert!(
            evidence.iter().any(|e| e["stage"] == st),
            "no evidence from {st}"
        );
    }
    let failed = evidence.iter().filter(|e| e["passed"] == false).count();
    assert_eq!(rep["warnings"].as_array().unwrap().len(), failed);
    assert_eq!(stdout.matches("warning: ").count(), failed, "{stdout}");
    // The rule: no replicate was added only if every surface was supported or its
    // standard error per design point was already within its target.
    for r in ccd_stage["responses"].as_array().unwrap() {
        let within = r["standard_error_per_point"]
            .as_f64()
            .is_some_and(|e| e <= r["standard_error_target"].as_f64().unwrap());
        assert!(
            replicated || r["supported"] == true || within,
            "{} unsupported and noisy, yet not replicated",
            r["response"]
        );
    }
    let ccd_stage_reps = ccd_stage["replicates"].as_u64().unwrap();
    assert_eq!(ccd_stage_reps, if replicated { 2 } else { 1 });
    assert_eq!(
        ccd_stage["runs"].as_array().unwrap().len() as u64,
        ccd as u64 * ccd_stage_reps
    );
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert_eq!(
        report.contains("Replicate 2 of the design follows"),
        replicated,
        "the report says why the design was replicated"
    );
    assert!(report.contains("### bulk_density (kg/m^3)"), "{report}");
    assert!(report.contains("Derringer-Suich"));
    for chart in [
        "screening_pareto.png",
        "screening_pareto_bulk_density.png",
        "ccd_predicted_vs_actual_bulk_density.png",
    ] {
        assert!(out.join("charts").join(chart).exists(), "{chart}");
    }
    let desirability_charts = std::fs::read_dir(out.join("charts"))
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .file_name()
                .to_string_lossy()
                .starts_with("desirability_")
        })
        .count();
    assert!(desirability_charts >= 1);
    let named = |prefix: &str| {
        std::fs::read_dir(out.join("charts"))
            .unwrap()
            .filter(|e| {
                let n = e
                    .as_ref()
                    .unwrap()
                    .file_name()
                    .to_string_lossy()
                    .to_string();
                n.starts_with(prefix)
                    && image::open(out.join("charts").join(&n)).is_ok_and(|i| i.width() > 100)
            })
            .count()
    };
    // One contour and one 3D surface per response and factor pair (C(k, 2) = 1 or 3).
    for prefix in [
        "ccd_contour_",
        "ccd_contour_bulk_density_",
        "ccd_surface_",
        "ccd_surface_bulk_density_",
    ] {
        assert!(named(prefix) >= 1, "{prefix}");
    }

    // The calibration carries its model: the scene and its bulk-density run as TOML with
    // the final parameters applied. Saved elsewhere and loaded, each is the config with
    // the calibration applied (`run --calibration`), its rig the lifting cylinder's or the
    // bulk-density rig's.
    use gpudem::config::Config;
    let cal_json = out.join("calibration.json");
    let applied = Config::load(&cfg)
        .unwrap()
        .with_calibration(&cal_json)
        .unwrap();
    for (key, rig) in [
        ("scene_toml", applied.scene().rig.clone()),
        (
            "bulk_scene_toml",
            applied
                .scene()
                .calibration
                .bulk_density_rig
                .clone()
                .unwrap(),
        ),
    ] {
        let text = rep["model"][key]
            .as_str()
            .unwrap_or_else(|| panic!("model.{key}"));
        let elsewhere = root.join("elsewhere");
        std::fs::create_dir_all(&elsewhere).unwrap();
        let file = elsewhere.join(format!("{key}.toml"));
        std::fs::write(&file, text).unwrap();
        let model = Config::load(&file).unwrap();
        let want = applied.modified(|s| s.rig = rig).unwrap();
        assert_eq!(model.scene(), want.scene(), "{key}");
        assert_eq!(model.hash_hex(), want.hash_hex(), "{key}");
        for (path, v) in rep["final_parameters"].as_object().unwrap() {
            assert_eq!(model.parameter(path), v.as_f64(), "{key}: {path}");
        }
    }
    // `run --calibration` with a file that is not one, or whose parameter the scene lacks.
    let not_cal = root.join("not_cal.json");
    std::fs::write(&not_cal, "{\"final\": 1}").unwrap();
    let bad_path = root.join("bad_cal.json");
    std::fs::write(&bad_path, "{\"final_parameters\": {\"rig.nothing\": 1.0}}").unwrap();
    for (file, expect) in [
        (&not_cal, "no `final_parameters` object"),
        (
            &bad_path,
            "final_parameters.rig.nothing = 1: not a numeric model parameter",
        ),
    ] {
        let o = Command::new(env!("CARGO_BIN_EXE_gpudem"))
            .arg("run")
            .arg(&cfg)
            .arg("--calibration")
            .arg(file)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(err.contains(expect), "{err}");
    }
    let _ = std::fs::remove_dir_all(&root);
}
