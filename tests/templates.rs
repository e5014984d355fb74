//! `gpudem templates`: the clump table a user trades fidelity for cost with.

use std::process::Command;

fn templates(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_gpudem"))
        .arg("templates")
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn the_table_has_one_row_per_layout_and_count_and_the_configs_own_costs_one() {
    let o = templates(&["--spheres", "5,25", "--layouts", "ring,inscribed", "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let rows = v["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 4);
    let find = |layout: &str, n: u64| {
        rows.iter()
            .find(|r| r["layout"] == layout && r["spheres"] == n)
            .unwrap()
    };
    // The embedded config's own template (5 spheres, ring) costs 1 by definition.
    assert!((find("ring", 5)["relative_cost"].as_f64().unwrap() - 1.0).abs() < 1e-12);
    // The ring layout keeps radius T/2: its smallest sphere does not depend on the count;
    // the inscribed fill at 25 spheres is closer to the seed and needs a smaller step.
    assert_eq!(
        find("ring", 5)["smallest_radius_m"],
        find("ring", 25)["smallest_radius_m"]
    );
    // The embedded config matches the measured mass by density: the 5-sphere clump's
    // effective density is the one result.json reports (1107 kg/m^3, session 5's figure).
    let rho5 = find("ring", 5)["density_kg_m3"].as_f64().unwrap();
    assert!((rho5 - 1107.0).abs() < 5.0, "{rho5}");
    let (ins, ring) = (find("inscribed", 25), find("ring", 25));
    assert!(ins["volume_error"].as_f64().unwrap() > ring["volume_error"].as_f64().unwrap());
    assert!(ins["time_step_s"].as_f64().unwrap() < ring["time_step_s"].as_f64().unwrap());
    // The spheres' overlap: ring 25's spheres of radius T/2 heap up (8.3 clump volumes),
    // ring 5's far less (1.9); the inscribed fill's smaller spheres overlap less than ring 25.
    let overlap = |r: &serde_json::Value| r["sphere_overlap"].as_f64().unwrap();
    assert!(
        (overlap(find("ring", 5)) - 1.9).abs() < 0.05,
        "{}",
        overlap(find("ring", 5))
    );
    assert!((overlap(ring) - 8.3).abs() < 0.1, "{}", overlap(ring));
    assert!(overlap(ins) < overlap(ring));
}

#[test]
fn bad_counts_and_layouts_are_refused_with_exit_2() {
    for (args, needle) in [
        (vec!["--spheres", "0"], "not a whole number in 1..=64"),
        (vec!["--spheres", "5,x"], "\"x\""),
        (vec!["--spheres", "65"], "1..=64"),
        (vec!["--layouts", "hex"], "\"hex\" is not a layout"),
    ] {
        let o = templates(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
    }
}

#[test]
fn a_run_with_the_inscribed_layout_reports_its_template() {
    let base = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/tiny_calibration.toml"
    ))
    .unwrap();
    let text = base.replacen(
        "spheres_per_seed = 5\n",
        "spheres_per_seed = 9\nlayout = \"inscribed\"\n",
        1,
    );
    assert_ne!(text, base);
    let dir = std::env::temp_dir().join(format!("gpudem-tpl-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("inscribed.toml");
    std::fs::write(&cfg, text).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_gpudem"))
        .arg("run")
        .arg(&cfg)
        .args(["--backend", "cpu", "--json", "--out"])
        .arg(dir.join("run"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let t = &v["template"];
    assert_eq!(t["layout"], "inscribed");
    assert_eq!(t["spheres"], 9);
    // The same figures as the table's row for this config.
    let o = templates(&[
        cfg.to_str().unwrap(),
        "--spheres",
        "9",
        "--layouts",
        "inscribed",
        "--json",
    ]);
    let table: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let row = &table["rows"][0];
    assert!(
        (t["surface_deviation_m"].as_f64().unwrap()
            - row["surface_deviation_max_m"].as_f64().unwrap())
        .abs()
            < 1e-12
    );
    // 2 % : the run integrates the mean clump on a 48-cell grid, as the table does.
    let ve = |x: &serde_json::Value| x.as_f64().unwrap();
    assert!((ve(&t["volume_error"]) - ve(&row["volume_error"])).abs() < 0.02);
    assert!(v["repose_angle_deg"].is_f64());
    let _ = std::fs::remove_dir_all(&dir);
}
