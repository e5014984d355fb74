//! `--executor slurm` on a real one-node Slurm (issue 17): tests/slurm/cluster.sh starts a
//! private munged, slurmctld and slurmd on this machine; the 30-seed fixture is calibrated
//! locally and through Slurm job arrays, and the answers must be the same. Then the
//! orchestrator is killed with its first job array held in the queue and started again: it
//! must find the job again (no run submitted twice) and end with the same answer; and once
//! more with the held array cancelled (`scancel`) while the orchestrator is down: it must
//! name the lost tasks, their Slurm state and their logs, and rerun them once (and stop
//! when they are lost twice). `parity --statistical` through Slurm gives the local checks.
//!
//! Needs Debian's slurm-wlm and munge and root (`.ci/run` installs them). Without them the
//! test says why and passes, except under CI=true, where it fails.

mod common;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const SCRIPT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/slurm/cluster.sh");

/// The private cluster; stopped when dropped (also when the test panics).
struct Cluster {
    dir: PathBuf,
    conf: PathBuf,
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let _ = Command::new(SCRIPT).arg("stop").arg(&self.dir).output();
    }
}

/// Start the cluster, or None (with the reason) where this machine cannot run it.
fn start_cluster(dir: &Path) -> Option<Cluster> {
    let missing: Vec<&str> = [
        "sbatch",
        "squeue",
        "scontrol",
        "slurmctld",
        "slurmd",
        "munged",
    ]
    .into_iter()
    .filter(|t| {
        Command::new("sh")
            .args(["-c", &format!("command -v {t}")])
            .output()
            .map_or(true, |o| !o.status.success())
    })
    .collect();
    let root = Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0");
    let why = if !missing.is_empty() {
        Some(format!(
            "{} not installed (apt-get install slurm-wlm munge)",
            missing.join(", ")
        ))
    } else if !root {
        Some("not root (the one-node cluster's daemons run as root)".to_string())
    } else {
        None
    };
    if let Some(why) = why {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "CI=true: the Slurm test must run, but {why}"
        );
        eprintln!("skipping the Slurm executor test: {why}");
        return None;
    }
    let o = Command::new(SCRIPT)
        .arg("start")
        .arg(dir)
        .output()
        .expect("run cluster.sh");
    assert!(
        o.status.success(),
        "cluster.sh start failed: {}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    Some(Cluster {
        dir: dir.to_path_buf(),
        conf: dir.join("slurm.conf"),
    })
}

fn calibrate(out: &Path, slurm: Option<&Cluster>) -> Command {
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
        "--out",
    ])
    .arg(out);
    match slurm {
        Some(cl) => {
            c.args([
                "--executor",
                "slurm",
                "--slurm-batch",
                "3",
                "--slurm-poll-max",
                "1",
            ])
            .env("SLURM_CONF", &cl.conf);
        }
        None => {
            c.args(["--threads", "2"]);
        }
    }
    c
}

fn slurm_cmd(cl: &Cluster, tool: &str, args: &[&str]) -> String {
    let o = Command::new(tool)
        .args(args)
        .env("SLURM_CONF", &cl.conf)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{tool} {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// calibration.json without its timings (the wall times are not the answer).
fn answer(dir: &Path) -> serde_json::Value {
    fn strip(v: &mut serde_json::Value) {
        match v {
            serde_json::Value::Object(m) => {
                m.retain(|k, _| k != "wall_s" && k != "wall_time_s");
                m.values_mut().for_each(strip);
            }
            serde_json::Value::Array(a) => a.iter_mut().for_each(strip),
            _ => {}
        }
    }
    let mut v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("calibration.json")).unwrap()).unwrap();
    strip(&mut v);
    v
}

/// Every (stage, index, seed run with) submitted, over all submissions of all stages.
fn submitted(out: &Path) -> Vec<(String, u64, u64)> {
    let mut all = Vec::new();
    for stage in std::fs::read_dir(out.join("slurm")).unwrap() {
        let stage = stage.unwrap().path();
        for sub in std::fs::read_dir(&stage).unwrap() {
            let plan = sub.unwrap().path().join("plan.json");
            if !plan.exists() {
                continue;
            }
            let p: serde_json::Value =
                serde_json::from_slice(&std::fs::read(&plan).unwrap()).unwrap();
            for r in p["runs"].as_array().unwrap() {
                all.push((
                    p["stage"].as_str().unwrap().to_string(),
                    r["index"].as_u64().unwrap(),
                    r["run_seed"].as_u64().unwrap(),
                ));
            }
        }
    }
    all.sort();
    all
}

/// Start a Slurm calibration into `out`, wait until its first job array is submitted,
/// hold that job in the queue and kill the orchestrator. Returns the job id.
fn start_hold_and_kill(out: &Path, cl: &Cluster) -> String {
    let mut child = calibrate(out, Some(cl))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let id_file = out.join("slurm/screening/sub_000/job_id");
    let t0 = Instant::now();
    while !id_file.exists() {
        assert!(t0.elapsed().as_secs() < 120, "no job array submitted");
        std::thread::sleep(Duration::from_millis(20));
    }
    let id = std::fs::read_to_string(&id_file)
        .unwrap()
        .trim()
        .to_string();
    slurm_cmd(cl, "scontrol", &["hold", &id]);
    child.kill().unwrap();
    child.wait().unwrap();
    id
}

/// Run the command to its end, calling `on_line` on each stderr line as it comes.
fn run_watching(mut cmd: Command, mut on_line: impl FnMut(&str)) -> (Option<i32>, String) {
    let mut child = cmd
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut all = String::new();
    for line in BufReader::new(child.stderr.take().unwrap()).lines() {
        let line = line.unwrap();
        on_line(&line);
        all.push_str(&line);
        all.push('\n');
    }
    (child.wait().unwrap().code(), all)
}

#[test]
fn slurm_calibration_matches_local_and_survives_a_killed_orchestrator_and_lost_tasks() {
    let root = std::env::temp_dir().join(format!("gpudem-slurm-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    let Some(cl) = start_cluster(&root.join("cluster")) else {
        return;
    };

    // A partition the cluster lacks: refused by `sbatch --test-only` before anything is
    // submitted.
    let refused = root.join("refused");
    let o = calibrate(&refused, Some(&cl))
        .args(["--slurm-partition", "no_such_partition"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("sbatch refuses these job options") && err.contains("invalid partition"),
        "{err}"
    );
    assert!(!refused.join("slurm").exists());
    assert!(
        slurm_cmd(&cl, "squeue", &["-h", "--states=all"])
            .trim()
            .is_empty(),
        "nothing submitted"
    );

    // Local and through Slurm: the same answer, the same runs.
    let local = root.join("local");
    let t = Instant::now();
    let o = calibrate(&local, None).output().unwrap();
    common::assert_calibration_exit(o.status.code(), &String::from_utf8_lossy(&o.stderr), &local);
    let local_s = t.elapsed().as_secs_f64();
    let plain = root.join("slurm");
    let t = Instant::now();
    let o = calibrate(&plain, Some(&cl)).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    common::assert_calibration_exit(o.status.code(), &err, &plain);
    eprintln!(
        "wall: local {local_s:.1} s, Slurm {:.1} s",
        t.elapsed().as_secs_f64()
    );
    assert!(err.contains("submitted as Slurm job"), "{err}");
    assert_eq!(answer(&plain), answer(&local));
    let runs = |d: &Path| {
        let mut v: Vec<String> = std::fs::read_to_string(d.join("runs.jsonl"))
            .unwrap()
            .lines()
            .map(|l| {
                let mut r: serde_json::Value = serde_json::from_str(l).unwrap();
                r.as_object_mut().unwrap().remove("wall_s");
                r.to_string()
            })
            .collect();
        v.sort();
        v
    };
    assert_eq!(
        runs(&plain),
        runs(&local),
        "the same records, wall times aside"
    );
    let once = submitted(&plain);
    let mut dedup = once.clone();
    dedup.dedup();
    assert_eq!(once, dedup, "a run submitted twice");

    // parity --statistical through Slurm (GPU tasks on whatever adapter the node has,
    // here lavapipe; CPU tasks): the same checks as on this machine, pass or fail alike.
    let parity = |slurm: bool| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_gpudem"));
        c.args(["parity", "--statistical", "--replicates", "2", "--json"])
            .arg(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/tests/data/tiny_calibration.toml"
            ));
        if slurm {
            c.args([
                "--executor",
                "slurm",
                "--slurm-batch",
                "2",
                "--slurm-poll-max",
                "1",
                "--out",
            ])
            .arg(root.join("parity"))
            .env("SLURM_CONF", &cl.conf);
        }
        let o = c.output().unwrap();
        let report: serde_json::Value = serde_json::from_slice(&o.stdout)
            .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&o.stderr)));
        (o.status.code(), report)
    };
    let (local_code, local_report) = parity(false);
    let (slurm_code, slurm_report) = parity(true);
    assert_eq!(slurm_report["checks"], local_report["checks"]);
    assert_eq!(slurm_code, local_code);

    // Killed with its first array held in the queue: the restart waits on that job and
    // submits nothing twice.
    let resumed = root.join("resumed");
    let id = start_hold_and_kill(&resumed, &cl);
    let mut released = false;
    let (code, err) = run_watching(calibrate(&resumed, Some(&cl)), |line| {
        if line.contains("still queued or running") && !released {
            slurm_cmd(&cl, "scontrol", &["release", &id]);
            released = true;
        }
    });
    common::assert_calibration_exit(code, &err, &resumed);
    assert!(released, "the restart did not find the held job: {err}");
    assert_eq!(answer(&resumed), answer(&local));
    let subs = submitted(&resumed);
    let mut dedup = subs.clone();
    dedup.dedup();
    assert_eq!(subs, dedup, "a run submitted twice after the restart");
    assert_eq!(
        subs, once,
        "the same runs submitted as by the uninterrupted job"
    );

    // Killed, and the held array cancelled while the orchestrator was down: the restart
    // names each lost task with its state and log and reruns its runs once.
    let lost = root.join("lost");
    let id = start_hold_and_kill(&lost, &cl);
    slurm_cmd(&cl, "scancel", &[&id]);
    let t0 = Instant::now();
    while !slurm_cmd(&cl, "squeue", &["-h", "-j", &id])
        .trim()
        .is_empty()
    {
        assert!(t0.elapsed().as_secs() < 60, "job {id} not cancelled");
        std::thread::sleep(Duration::from_millis(100));
    }
    // The restart resubmits the lost runs; cancel that array too: lost twice, the stage
    // stops, naming both losses.
    let mut again = None;
    let (code, err) = run_watching(calibrate(&lost, Some(&cl)), |line| {
        if again.is_none()
            && line.contains("stage screening: ")
            && line.contains("runs submitted as Slurm job")
        {
            let id = line
                .split("Slurm job ")
                .nth(1)
                .and_then(|t| t.split_whitespace().next())
                .unwrap()
                .to_string();
            slurm_cmd(&cl, "scancel", &[&id]);
            again = Some(id);
        }
    });
    let again = again.expect("the lost runs were resubmitted");
    assert_eq!(code, Some(1), "a run lost twice must stop the stage: {err}");
    assert!(
        !lost.join("calibration.json").exists(),
        "a stopped stage writes no calibration"
    );
    assert!(
        err.contains("was lost twice")
            && err.contains(&format!("Slurm job {id} ended CANCELLED"))
            && err.contains(&format!("Slurm job {again} ended CANCELLED")),
        "{err}"
    );
    // Started again, it tries once more (losses before a start count once) and ends with
    // the local answer.
    let (code, err) = run_watching(calibrate(&lost, Some(&cl)), |_| {});
    common::assert_calibration_exit(code, &err, &lost);
    let named: Vec<&str> = err
        .lines()
        .filter(|l| {
            l.contains(&format!(
                "of Slurm job {id} ended CANCELLED without the result"
            ))
        })
        .collect();
    assert!(!named.is_empty(), "no lost task named: {err}");
    for l in &named {
        assert!(
            l.contains("/slurm/screening/sub_000/logs/task_"),
            "the log is not named: {l}"
        );
    }
    assert_eq!(answer(&lost), answer(&local));
    // No half-written result: every result file is a whole record.
    for f in std::fs::read_dir(lost.join("slurm/screening/results")).unwrap() {
        let p = f.unwrap().path();
        if p.extension().is_some_and(|e| e == "json") {
            let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&p).unwrap())
                .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            assert!(r["stage"].is_string(), "{}", p.display());
        }
    }
    drop(cl);
    let _ = std::fs::remove_dir_all(&root);
}

/// Refusals that need no cluster: a `--slurm-*` option without `--executor slurm`, and
/// `--executor slurm` where sbatch is not on PATH; both before anything runs or is
/// submitted (exit 2, nothing under OUT/slurm).
#[test]
fn slurm_options_are_refused_before_anything_is_submitted() {
    let root = std::env::temp_dir().join(format!("gpudem-slurm-refused-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(root.join("empty_path")).unwrap();
    let out = root.join("out");
    let o = calibrate(&out, None)
        .args(["--slurm-batch", "4"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--slurm-batch applies only with --executor slurm"),
        "{err}"
    );
    let o = calibrate(&out, None)
        .args(["--executor", "slurm"])
        .env("PATH", root.join("empty_path"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("cannot run `sbatch`") && err.contains("must be on PATH"),
        "{err}"
    );
    assert!(!out.join("slurm").exists() && !out.join("runs.jsonl").exists());
    let _ = std::fs::remove_dir_all(&root);
}

/// The worker alone (no cluster): a GPU task of two runs is one batch of worlds whose
/// results are the `run --backend gpu` results of the same seeds (batches do not change
/// a world's bits); a second start of the task skips what is written; a plan of another
/// version, a config that reads back with another hash, or a task the plan lacks is
/// refused (exit 1) with nothing written.
#[test]
fn the_worker_runs_a_gpu_task_as_one_batch_and_refuses_what_is_not_its_plan() {
    use gpudem::calibrate::slurm::{PLAN_FORMAT, Plan, PlanRun, WorkerBackend};
    if common::gpu_or_skip("worker GPU task").is_none() {
        return;
    }
    let root = std::env::temp_dir().join(format!("gpudem-worker-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    let cfg = gpudem::config::Config::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/tiny_calibration.toml"
    )))
    .unwrap();
    let run = |seed: u64| PlanRun {
        index: seed as usize,
        factors: Default::default(),
        seed,
        run_seed: seed,
        dir: root.join(format!("runs/w_{seed}")),
        config_hash: cfg.hash_hex(),
        scene: cfg.scene_json(),
        source: cfg.source.clone(),
    };
    let plan = Plan {
        format: PLAN_FORMAT.into(),
        gpudem_version: env!("CARGO_PKG_VERSION").into(),
        stage: "w".into(),
        backend: WorkerBackend::Gpu,
        adapter: None,
        results: root.join("results"),
        tasks: vec![vec![0, 1]],
        runs: vec![run(5), run(6)],
    };
    let write = |name: &str, p: &Plan| {
        let path = root.join(name);
        std::fs::write(&path, serde_json::to_string(p).unwrap()).unwrap();
        path
    };
    let worker = |plan: &Path, task: &str| {
        Command::new(env!("CARGO_BIN_EXE_gpudem"))
            .args(["worker", "--json", "--task", task, "--plan"])
            .arg(plan)
            .output()
            .unwrap()
    };
    let good = write("plan.json", &plan);
    let o = worker(&good, "0");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        (s["written"].as_u64(), s["skipped"].as_u64()),
        (Some(2), Some(0))
    );
    let mut results: Vec<serde_json::Value> = std::fs::read_dir(root.join("results"))
        .unwrap()
        .map(|f| serde_json::from_slice(&std::fs::read(f.unwrap().path()).unwrap()).unwrap())
        .collect();
    results.sort_by_key(|r| r["seed"].as_u64());
    for (r, seed) in results.iter().zip([5u64, 6]) {
        let o = Command::new(env!("CARGO_BIN_EXE_gpudem"))
            .args([
                "run",
                "--backend",
                "gpu",
                "--json",
                "--seed",
                &seed.to_string(),
            ])
            .arg(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/tests/data/tiny_calibration.toml"
            ))
            .arg("--out")
            .arg(root.join(format!("single_{seed}")))
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let single: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(r["error"], serde_json::Value::Null, "{r}");
        assert_eq!(r["angle_deg"], single["repose_angle_deg"], "seed {seed}");
        assert_eq!(
            r["bulk_density_kg_m3"], single["bulk_density_kg_m3"],
            "seed {seed}"
        );
    }
    let o = worker(&good, "0");
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        (s["written"].as_u64(), s["skipped"].as_u64()),
        (Some(0), Some(2))
    );

    // Refusals, each before a result is written.
    std::fs::remove_dir_all(root.join("results")).unwrap();
    let other_version = write(
        "v.json",
        &Plan {
            gpudem_version: "0.0.0-other".into(),
            ..plan.clone()
        },
    );
    let mut tampered = plan.clone();
    tampered.runs[1].config_hash = "0123456789abcdef".into();
    let tampered = write("h.json", &tampered);
    for (path, task, want) in [
        (&other_version, "0", "written by gpudem 0.0.0-other"),
        (&tampered, "0", "reads back with hash"),
        (&good, "1", "--task 1: the plan has 1 tasks"),
    ] {
        let o = worker(path, task);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert!(err.contains(want), "want {want:?}: {err}");
        assert!(
            !root.join("results").exists(),
            "{want}: something was written"
        );
    }
    let _ = std::fs::remove_dir_all(&root);
}
