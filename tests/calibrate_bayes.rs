//! `gpudem calibrate --method bayes` on the two-response fixture (tests/common:
//! `two_response_config`, 30 seeds): the screening, the emulators' first design with its
//! replicated centre, batches within `--budget-runs`, the posterior in calibration.json
//! and its charts, the verification at the mode, the exit rule, and a resume that gives
//! the same answer from the store without a new run. A test of the method's wiring: the
//! fixture's angles are noise (SD ~6 deg per run), not calibrated values.

mod common;

use std::process::{Command, Output};

fn calibrate(cfg: &std::path::Path, out: &std::path::Path, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gpudem"))
        .arg("calibrate")
        .arg(cfg)
        .args(["--profile", "paper", "--backend", "cpu", "--threads", "2"])
        .args(extra)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

fn json(p: &std::path::Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap()
}

#[test]
fn a_bayes_calibration_samples_a_posterior_within_its_budget_and_resumes() {
    let root = std::env::temp_dir().join(format!("gpudem-bayes-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    let cfg = common::two_response_config(&root);
    let out = root.join("out");
    let budget = 70usize;
    let args = ["--method", "bayes", "--budget-runs", "70"];
    let o = calibrate(&cfg, &out, &args);
    let stderr = String::from_utf8_lossy(&o.stderr).to_string();
    common::assert_calibration_exit(o.status.code(), &stderr, &out);
    let rep = json(&out.join("calibration.json"));
    assert_eq!(rep["method"], "bayes");

    // The design points in the store: one lifting-cylinder run and one bulk-density run
    // each, within the budget (screening and verification included).
    let recs: Vec<serde_json::Value> = std::fs::read_to_string(out.join("runs.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let done = |pred: &dyn Fn(&str) -> bool| {
        recs.iter()
            .filter(|r| r["error"].is_null() && pred(r["stage"].as_str().unwrap()))
            .count()
    };
    let points = done(&|s| !s.ends_with("_bulk"));
    assert_eq!(
        points,
        done(&|s| s.ends_with("_bulk")),
        "a bulk run per point"
    );
    assert!(
        points <= budget,
        "{points} design points > --budget-runs {budget}"
    );
    assert_eq!(done(&|s| s == "screening"), 13);

    let bayes = rep["stages"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["stage"] == "bayes")
        .expect("the bayes stage in calibration.json");
    let kept: Vec<String> = bayes["factors"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f.as_str().unwrap().to_string())
        .collect();
    assert!((2..=3).contains(&kept.len()), "{kept:?}");
    // The first design: the centre 6 times (the replicates of the run noise), different
    // seeds, then 3 points per factor.
    let first: Vec<&serde_json::Value> = recs
        .iter()
        .filter(|r| r["stage"] == "bayes_init" && r["error"].is_null())
        .collect();
    assert_eq!(first.len(), 6 + 3 * kept.len());
    let mut centre: Vec<&serde_json::Value> = first
        .iter()
        .filter(|r| r["index"].as_u64().unwrap() < 6)
        .copied()
        .collect();
    centre.sort_by_key(|r| r["index"].as_u64());
    assert!(
        centre
            .windows(2)
            .all(|w| w[0]["factors"] == w[1]["factors"] && w[0]["seed"] != w[1]["seed"])
    );

    // The posterior: every kept factor's marginal inside its screening range, the mode too.
    let post = &rep["posterior"];
    assert_eq!(post["verified_point"], "MAP");
    let text = std::fs::read_to_string(&cfg).unwrap();
    let factors: toml::Value = toml::from_str(&text).unwrap();
    let factors = factors["calibration"]["factors"].as_array().unwrap();
    for sym in &kept {
        let f = factors
            .iter()
            .find(|f| f["symbol"].as_str() == Some(sym))
            .unwrap();
        let path = f["parameter"].as_str().unwrap();
        let (lo, hi) = (f["low"].as_float().unwrap(), f["high"].as_float().unwrap());
        let m = &post["parameters"][path];
        let g = |k: &str| m[k].as_f64().unwrap_or_else(|| panic!("{path}.{k}: {m}"));
        assert!(lo <= g("q025") && g("q025") <= g("mean") && g("mean") <= g("q975"));
        assert!(g("q975") <= hi && g("sd") > 0.0, "{path}: {m}");
        let map = post["map"][path].as_f64().unwrap();
        assert!((lo..=hi).contains(&map));
        assert_eq!(
            rep["final_parameters"][path].as_f64(),
            Some(map),
            "the mode is verified"
        );
    }
    let history = post["history"].as_array().unwrap();
    assert_eq!(history[0]["stage"], "bayes_init");
    assert_eq!(
        history.len(),
        1 + done(&|s| s.starts_with("bayes_b") && !s.ends_with("_bulk")) / 2
    );
    let why = post["stop_reason"].as_str().unwrap();
    assert!(
        why.starts_with("converged") || why.starts_with("budget"),
        "{why}"
    );
    let id = &post["identifiability"];
    assert_eq!(id["directions"].as_array().unwrap().len(), kept.len());
    assert!(id["statement"].as_str().unwrap().contains("factors"));
    for chart in ["posterior_corner.png", "posterior_ridge.png"] {
        assert!(out.join("charts").join(chart).exists(), "{chart}");
    }
    // The verification: fresh runs at the mode, as many as the emulators' run noise needs
    // for a 95 % half-width within the goal margin (1 deg, 10 kg/m^3; at least 8, at most
    // 32), the batches having kept room for them within the budget.
    let t975 = |dof: f64| {
        use statrs::distribution::{ContinuousCDF, StudentsT};
        StudentsT::new(0.0, 1.0, dof).unwrap().inverse_cdf(0.975)
    };
    for r in rep["verification"]["responses"].as_array().unwrap() {
        let n = r["runs"].as_u64().unwrap() as usize;
        assert_eq!(r["values"].as_array().unwrap().len(), n, "{r}");
        let margin = if r["response"] == "repose_angle" {
            1.0
        } else {
            10.0
        };
        let sd = post["run_noise"][r["response"].as_str().unwrap()][0]
            .as_f64()
            .unwrap();
        let needed = (8..=32)
            .find(|&k| t975(k as f64 - 1.0) * sd / (k as f64).sqrt() <= margin)
            .unwrap_or(32);
        assert!(
            n >= needed,
            "{n} verification runs, the run noise {sd} needs {needed}"
        );
    }
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(report.contains("## 3. Posterior") && report.contains("**Identifiability.**"));

    // A resume: the same answer from the store, no run made.
    let lines = recs.len();
    let o2 = calibrate(&cfg, &out, &args);
    assert_eq!(o2.status.code(), o.status.code());
    let rep2 = json(&out.join("calibration.json"));
    assert_eq!(rep2["final_parameters"], rep["final_parameters"]);
    assert_eq!(
        rep2["posterior"]["parameters"],
        rep["posterior"]["parameters"]
    );
    assert_eq!(
        std::fs::read_to_string(out.join("runs.jsonl"))
            .unwrap()
            .lines()
            .count(),
        lines,
        "a resume runs nothing"
    );

    // Budgets bound the bayes method only, and must be positive.
    let o3 = calibrate(
        &cfg,
        &root.join("paper"),
        &["--method", "paper", "--budget-runs", "40"],
    );
    assert_eq!(o3.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o3.stderr).contains("--method bayes"));
    let o4 = calibrate(
        &cfg,
        &root.join("m"),
        &["--method", "bayes", "--budget-minutes=-1"],
    );
    assert_eq!(o4.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o4.stderr).contains("--budget-minutes -1"));
    let _ = std::fs::remove_dir_all(&root);
}
