//! `gpudem calibrate` is resumable: a job killed mid-stage and started again into the same
//! folder skips the finished runs and ends with the same answer as an uninterrupted job.
//! Uses tests/data/tiny_calibration.toml (30 seeds, a fixture for the orchestration).

mod common;

use std::process::{Command, Stdio};

fn calibrate(out: &std::path::Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_gpudem"));
    c.args([
        "calibrate",
        concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/data/tiny_calibration.toml"
        ),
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
    common::assert_calibration_exit(o.status.code(), &String::from_utf8_lossy(&o.stderr), &a);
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
    // The records that were complete when it was killed (a kill mid-write may leave a
    // torn last line, which the resume moves aside).
    let stored = std::fs::read(&runs).unwrap();
    let complete = &stored[..stored
        .iter()
        .rposition(|b| *b == b'\n')
        .map_or(0, |k| k + 1)];
    assert!(
        !b.join("calibration.json").exists(),
        "killed before the end"
    );

    let o = calibrate(&b).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    common::assert_calibration_exit(o.status.code(), &err, &b);
    assert!(err.contains("resuming"), "{err}");
    // Skipped, not rerun: the store keeps the complete records as they were and ends with
    // exactly one record per run, as many as the uninterrupted job's (a rerun of the
    // finished runs would append them again).
    let after = std::fs::read(&runs).unwrap();
    assert!(
        after.starts_with(complete) && !complete.is_empty(),
        "the records written before the kill must be kept as they were"
    );
    assert_eq!(
        lines(&runs),
        lines(&a.join("runs.jsonl")),
        "one record per run after the resume ({before} lines before it)"
    );
    let keys = |p: &std::path::Path| {
        let mut k: Vec<(String, u64, u64)> = std::fs::read_to_string(p)
            .unwrap()
            .lines()
            .map(|l| {
                let v: serde_json::Value = serde_json::from_str(l).unwrap();
                (
                    v["stage"].as_str().unwrap().to_string(),
                    v["index"].as_u64().unwrap(),
                    v["seed"].as_u64().unwrap(),
                )
            })
            .collect();
        k.sort();
        k
    };
    assert_eq!(keys(&runs), keys(&a.join("runs.jsonl")));
    let resumed: serde_json::Value =
        serde_json::from_slice(&std::fs::read(b.join("calibration.json")).unwrap()).unwrap();
    assert_eq!(resumed["final_parameters"], full["final_parameters"]);
    assert_eq!(
        resumed["verification"]["mean_angle_deg"],
        full["verification"]["mean_angle_deg"]
    );
}
