//! `gpudem doe run` (issue 16, item 3): any design's rows as runs of a scene through the
//! calibration's resumable runner, the responses written into the design's CSV for
//! `doe analyze`; a second start into the same folder reruns nothing and writes the same
//! file; bad designs are refused with the line, the column and the rule.

use std::path::{Path, PathBuf};
use std::process::Command;

const TINY: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/data/tiny_calibration.toml"
);

fn gpudem(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_gpudem"))
        .args(args)
        .output()
        .unwrap()
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("gpudem-doerun-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn p(x: &Path) -> &str {
    x.to_str().unwrap()
}

#[test]
fn a_design_runs_resumes_and_feeds_doe_analyze() {
    let dir = tmp("runs");
    let o = gpudem(&[
        "doe",
        "design",
        "factorial",
        "--factors",
        "2",
        "--center",
        "1",
        "--names",
        "interactions.seed_seed.static_friction,interactions.seed_seed.rolling_friction",
        "--ranges",
        "interactions.seed_seed.static_friction=0.4:0.7,interactions.seed_seed.rolling_friction=0.1:0.4",
        "--csv",
    ]);
    assert!(o.status.success());
    let design = dir.join("design.csv");
    std::fs::write(&design, &o.stdout).unwrap();
    let out = dir.join("out");
    let run = || {
        gpudem(&[
            "doe",
            "run",
            p(&design),
            "--scene",
            TINY,
            "--backend",
            "cpu",
            "--threads",
            "2",
            "--out",
            p(&out),
        ])
    };
    let o = run();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let first = std::fs::read_to_string(out.join("design_results.csv")).unwrap();
    let lines: Vec<&str> = first.lines().collect();
    assert_eq!(lines.len(), 6, "{first}");
    assert!(
        lines[0].ends_with(",repose_angle_deg,bulk_density_kg_m3"),
        "{}",
        lines[0]
    );
    // Each row ran with its own factor values: the runs.jsonl labels are the _actual cells.
    let store = std::fs::read_to_string(out.join("runs.jsonl")).unwrap();
    assert_eq!(store.lines().count(), 5);
    assert!(
        store.contains("\"interactions.seed_seed.static_friction\":0.7"),
        "{store}"
    );
    for l in &lines[1..] {
        let cells: Vec<&str> = l.split(',').collect();
        let angle: f64 = cells[7].parse().unwrap();
        let bulk: f64 = cells[8].parse().unwrap();
        assert!(
            angle > 0.0 && angle < 90.0 && bulk > 100.0 && bulk < 1200.0,
            "{l}"
        );
    }
    // Resumed: nothing rerun, the same file.
    let o = run();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        o.status.success() && err.contains("5 runs, 5 already done"),
        "{err}"
    );
    assert_eq!(
        std::fs::read_to_string(out.join("design_results.csv")).unwrap(),
        first
    );
    assert_eq!(
        std::fs::read_to_string(out.join("runs.jsonl")).unwrap(),
        store
    );
    // doe analyze takes it from there.
    let o = gpudem(&[
        "doe",
        "analyze",
        p(&out.join("design_results.csv")),
        "--response",
        "repose_angle_deg",
        "--factors",
        "interactions.seed_seed.static_friction,interactions.seed_seed.rolling_friction",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_designs_are_refused_with_line_column_and_rule() {
    let dir = tmp("bad");
    let cases = [
        ("run,colour\n1,red\n", "no factor columns"),
        (
            "interactions.seed_seed.static_friction_actual\nhigh\n",
            "line 2, column `interactions.seed_seed.static_friction_actual` = \"high\": not a number",
        ),
        ("interactions.seed_seed.static_friction\n-0.5\n", "line 2: "),
        (
            "materials.seed.colour_actual\n1\n",
            "`materials.seed.colour` is not a numeric parameter",
        ),
        ("interactions.seed_seed.static_friction\n", "no rows"),
        // A dotted column that names no number of the scene is refused, not ignored.
        (
            "rig.cylinder_hieght\n0.1\n",
            "`rig.cylinder_hieght` is not a numeric parameter",
        ),
        (
            "meter.cell_depth\n0.004\n",
            "`meter.cell_depth` is not a numeric parameter",
        ),
        // A field of the scene by its dotted path, its value checked by the scene's rules.
        ("rig.factory.count\n0\n", "line 2: "),
    ];
    for (k, (csv, want)) in cases.iter().enumerate() {
        let design = dir.join(format!("d{k}.csv"));
        std::fs::write(&design, csv).unwrap();
        let out = dir.join(format!("out{k}"));
        let o = gpudem(&[
            "doe",
            "run",
            p(&design),
            "--scene",
            TINY,
            "--backend",
            "cpu",
            "--out",
            p(&out),
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{csv}: {err}");
        assert!(err.contains(want), "{csv}: want {want:?}: {err}");
        assert!(!out.join("runs.jsonl").exists(), "{csv}: nothing runs");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
