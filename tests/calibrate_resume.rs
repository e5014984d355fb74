//! `gpudem calibrate` is resumable: a job killed mid-stage and started again into the same
//! folder skips the finished runs and ends with the same answer as an uninterrupted job.
//! Uses tests/data/tiny_calibration.toml (30 seeds, a fixture for the orchestration).

use std::process::{Command, Stdio};

fn calibrate(out: &std::path::Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_gpudem"));
    c.args([
        "calibrate",
        concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/data/tiny_calibration.toml"
        ),
        "--profile",
        "paper",
        "--backend",
        "cpu",
        "--threads",
        "2",
        "--out",
    ])
    .arg(out);
    c
}

fn lines(p: &std::path::Path) -> usize {
    std::fs::read_to_string(p)
        .map(|t| t.lines().count())
        .unwrap_or(0)
}

#[test]
fn killed_calibration_resumes_to_the_uninterrupted_answer() {
    let root = std::env::temp_dir().join(format!("gpudem-cal-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let (a, b) = (root.join("a"), root.join("b"));

    let o = calibrate(&a).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let full: serde_json::Value =
        serde_json::from_slice(&std::fs::read(a.join("calibration.json")).unwrap()).unwrap();
    assert!(a.join("report.md").exists() && a.join("charts/screening_pareto.png").exists());

    // Start again elsewhere and kill it once a few screening runs are recorded.
    let mut child = calibrate(&b)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let runs = b.join("runs.jsonl");
    let t0 = std::time::Instant::now();
    while lines(&runs) < 4 {
        assert!(t0.elapsed().as_secs() < 300, "no runs recorded");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let before = lines(&runs);
    assert!(
        !b.join("calibration.json").exists(),
        "killed before the end"
    );

    let o = calibrate(&b).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("resuming"), "{err}");
    let skipped = err
        .lines()
        .find(|l| l.contains("stage screening"))
        .unwrap_or_default()
        .to_string();
    assert!(
        !skipped.contains(" 0 already done"),
        "the finished runs must be skipped: {skipped} ({before} lines before)"
    );
    let resumed: serde_json::Value =
        serde_json::from_slice(&std::fs::read(b.join("calibration.json")).unwrap()).unwrap();
    assert_eq!(resumed["final_parameters"], full["final_parameters"]);
    assert_eq!(
        resumed["verification"]["mean_angle_deg"],
        full["verification"]["mean_angle_deg"]
    );
}
