//! `gpudem doe` end to end through the binary.

use std::process::Command;

fn gpudem(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_gpudem"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn data(name: &str) -> String {
    format!("{}/tests/data/{name}", env!("CARGO_MANIFEST_DIR"))
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("gpudem-doe-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn design_commands_print_the_papers_designs() {
    let (rc, out, err) = gpudem(&[
        "doe",
        "design",
        "pb",
        "--runs",
        "12",
        "--factors",
        "11",
        "--csv",
    ]);
    assert_eq!(rc, 0, "{err}");
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(
        lines[0],
        "std_order,run_order,point_type,A,B,C,D,E,F,G,H,J,K,L"
    );
    assert_eq!(lines.len(), 13);
    let (rc, out, err) = gpudem(&[
        "doe",
        "design",
        "ccd",
        "--factors",
        "3",
        "--alpha",
        "rotatable",
        "--center",
        "9",
        "--csv",
    ]);
    assert_eq!(rc, 0, "{err}");
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines.len(), 24);
    assert_eq!(lines[9], "9,9,axial,-1.6818,0,0");
    assert_eq!(lines[23], "23,23,center,0,0,0");
}

#[test]
fn analyze_prints_json_with_the_keys_checks_read_and_writes_charts() {
    let dir = tmp("analyze");
    let model = dir.join("model.json");
    let (rc, out, err) = gpudem(&[
        "doe",
        "analyze",
        &data("paper_table12_ccd.csv"),
        "--model",
        "quadratic",
        "--response",
        "angle",
        "--json",
        "--charts",
        dir.to_str().unwrap(),
        "--save-model",
        model.to_str().unwrap(),
    ]);
    assert_eq!(rc, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    for key in [
        "coefficients",
        "anova",
        "r2",
        "adj_r2",
        "pred_r2",
        "adeq_precision",
        "cv_percent",
        "std_dev",
        "mean",
    ] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    let c0 = &v["coefficients"][0];
    for key in ["term", "estimate", "std_error", "t", "p"] {
        assert!(c0.get(key).is_some(), "coefficient missing {key}");
    }
    let sources: Vec<&str> = v["anova"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["source"].as_str().unwrap())
        .collect();
    for s in [
        "Model",
        "C",
        "E*G",
        "G^2",
        "Residual",
        "Lack of Fit",
        "Pure Error",
        "Total",
    ] {
        assert!(sources.contains(&s), "anova lacks {s}: {sources:?}");
    }
    for png in [
        "pareto.png",
        "predicted_vs_actual.png",
        "contour_C_E.png",
        "contour_E_G.png",
    ] {
        let img = image::open(dir.join(png)).unwrap_or_else(|e| panic!("{png}: {e}"));
        assert!(
            img.width() >= 600 && img.height() >= 300,
            "{png} is {}x{}",
            img.width(),
            img.height()
        );
        // Not blank: a chart has dark pixels (text, axes) on white.
        let dark = img.to_luma8().pixels().filter(|p| p.0[0] < 80).count();
        assert!(dark > 500, "{png} looks blank ({dark} dark pixels)");
    }
    let (rc, out, err) = gpudem(&[
        "doe",
        "optimize",
        model.to_str().unwrap(),
        "--target",
        "38.52",
        "--within",
        "1",
        "--json",
    ]);
    assert_eq!(rc, 0, "{err}");
    let r: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!((r["chosen"]["predicted"].as_f64().unwrap() - 38.52).abs() < 1e-6);
    assert!(r["rule"].as_str().unwrap().contains("closest"));
}

#[test]
fn analyze_refuses_a_bad_csv_with_exit_2() {
    let dir = tmp("bad");
    let f = dir.join("bad.csv");
    std::fs::write(&f, "A,B,y\n-1,-1,1\n1,oops,2\n-1,1,3\n1,1,4\n").unwrap();
    let (rc, _, err) = gpudem(&["doe", "analyze", f.to_str().unwrap()]);
    assert_eq!(rc, 2, "{err}");
    assert!(err.contains("row 3") && err.contains("\"B\""), "{err}");
}
