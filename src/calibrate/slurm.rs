//! The Slurm executor of the [`runner`](super::runner): each stage's runs as one
//! `sbatch --array` job, with nothing home-made between the orchestrator and the cluster
//! (no daemon, no protocol of our own): only `sbatch`, `squeue` and a folder every node
//! sees.
//!
//! Layout of a stage, under the output folder (`OUT`):
//!
//! ```text
//! OUT/slurm/STAGE/sub_000/plan.json     the runs of one submission and their tasks
//! OUT/slurm/STAGE/sub_000/task.sh       the batch script: gpudem worker --plan ... --task $SLURM_ARRAY_TASK_ID
//! OUT/slurm/STAGE/sub_000/job_id        Slurm's job id, recorded once sbatch accepted the array
//! OUT/slurm/STAGE/sub_000/logs/task_I.log   the log of array task I
//! OUT/slurm/STAGE/results/NAME.json     one run record per finished run (written by a task)
//! OUT/runs/STAGE_INDEX/                 each run's own output, as with the local executor
//! ```
//!
//! A task writes each result to a temporary name and renames it, so a result is whole or
//! absent. The orchestrator polls `squeue` (with a back-off) until every run it waits for
//! has its result or every job it waits on has ended, merges the results into
//! `runs.jsonl` (the same records, in the same store, as the local executor), and goes on.
//! A run whose task ended without its result (node failure, time limit, `scancel`) is
//! named with its task, the task's Slurm state and its log, and rerun once in a new
//! submission (lost again, the stage stops; losses before a restart count as one, so a
//! restart always tries once more); a run that finished with an error is rerun once with
//! another factory seed, the local rule.
//!
//! Resuming: a killed orchestrator started again into the same folder first takes the
//! results already written, then finds its submissions again (by the job id in each
//! `sub_NNN`, or by the job's name when it was killed between `sbatch` and recording the
//! id), waits on those still queued or running, and submits only the runs that no live
//! submission holds.

use super::runner::{Job, RunRecord, Store, checked, job_config, simulate_cpu};
use crate::config::Config;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

/// The engine the array tasks simulate on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WorkerBackend {
    /// The CPU reference, on the task's CPUs (`--slurm-cpus-per-task`).
    Cpu,
    /// The WGSL pipeline, a task's runs batched as worlds on its GPU.
    Gpu,
}

impl WorkerBackend {
    /// `cpu` or `gpu`, as in a calibration's identity.
    pub fn name(self) -> &'static str {
        match self {
            WorkerBackend::Cpu => "cpu",
            WorkerBackend::Gpu => "gpu",
        }
    }
}

/// What every job array asks of Slurm.
#[derive(Debug, Clone, PartialEq)]
pub struct SlurmOptions {
    /// `sbatch --partition` (None: the cluster's default partition).
    pub partition: Option<String>,
    /// `sbatch --gpus-per-task` (0: none requested).
    pub gpus_per_task: u32,
    /// `sbatch --cpus-per-task`: the CPU reference's worker threads in each task.
    pub cpus_per_task: u32,
    /// `sbatch --time` of each task, in Slurm's formats ("30" minutes, "2:00:00"; None:
    /// the partition's default).
    pub time: Option<String>,
    /// Runs per array task (at least 1): on a GPU task, batched as worlds of one batch;
    /// on a CPU task, shared by its threads.
    pub batch: usize,
    /// Longest wait between two polls of `squeue`, s (the first wait is 0.5 s, each next
    /// one 1.5 times longer up to this).
    pub poll_max_s: f64,
}

impl Default for SlurmOptions {
    fn default() -> Self {
        SlurmOptions {
            partition: None,
            gpus_per_task: 0,
            cpus_per_task: 1,
            time: None,
            batch: 1,
            poll_max_s: 15.0,
        }
    }
}

/// The Slurm executor: the job options, the engine of the tasks and the binary they run.
#[derive(Debug, Clone)]
pub struct SlurmExecutor {
    /// Job options.
    pub options: SlurmOptions,
    /// The tasks' engine.
    pub backend: WorkerBackend,
    /// The tasks' adapter choice (a substring of its name; GPU tasks only).
    pub adapter: Option<String>,
    /// The gpudem binary the tasks run: this one, at the same path on every node.
    pub exe: PathBuf,
}

impl SlurmExecutor {
    /// An executor whose options `sbatch` accepts: checks that Slurm's client commands are
    /// on PATH and asks `sbatch --test-only` about a one-task array with these options, so
    /// that a missing Slurm, an unknown partition, a bad time limit or a GPU request the
    /// cluster cannot meet is an error before anything is submitted.
    pub fn new(
        options: SlurmOptions,
        backend: WorkerBackend,
        adapter: Option<String>,
    ) -> anyhow::Result<SlurmExecutor> {
        if options.batch == 0 {
            anyhow::bail!("--slurm-batch = 0: a task runs at least one run");
        }
        if options.cpus_per_task == 0 {
            anyhow::bail!("--slurm-cpus-per-task = 0: a task needs at least one CPU");
        }
        if !(options.poll_max_s.is_finite() && options.poll_max_s >= 0.5) {
            anyhow::bail!(
                "--slurm-poll-max = {}: must be at least 0.5 s",
                options.poll_max_s
            );
        }
        for tool in ["sbatch", "squeue"] {
            if let Err(e) = Command::new(tool).arg("--version").output() {
                anyhow::bail!(
                    "--executor slurm: cannot run `{tool}` ({e}); Slurm's client commands (sbatch, squeue) must be on PATH"
                );
            }
        }
        let exe = std::env::current_exe()
            .map_err(|e| anyhow::anyhow!("cannot locate the gpudem binary for the tasks: {e}"))?;
        let ex = SlurmExecutor {
            options,
            backend,
            adapter,
            exe,
        };
        let mut cmd = Command::new("sbatch");
        cmd.arg("--test-only").arg("--array=0-0");
        ex.job_options(&mut cmd);
        let o = pipe_script(cmd, "#!/bin/sh\ntrue\n")?;
        if !o.status.success() {
            anyhow::bail!(
                "--executor slurm: sbatch refuses these job options ({}): {}",
                ex.describe(),
                String::from_utf8_lossy(&o.stderr).trim()
            );
        }
        Ok(ex)
    }

    /// The job options as sbatch flags.
    fn job_options(&self, cmd: &mut Command) {
        let o = &self.options;
        if let Some(p) = &o.partition {
            cmd.arg(format!("--partition={p}"));
        }
        if let Some(t) = &o.time {
            cmd.arg(format!("--time={t}"));
        }
        if o.gpus_per_task > 0 {
            cmd.arg(format!("--gpus-per-task={}", o.gpus_per_task));
        }
        cmd.arg(format!("--cpus-per-task={}", o.cpus_per_task));
    }

    /// The options in words, for messages.
    pub fn describe(&self) -> String {
        let o = &self.options;
        format!(
            "partition {}, {} GPU(s) and {} CPU(s) per task, time limit {}, {} run(s) per task, tasks on the {} engine",
            o.partition.as_deref().unwrap_or("(default)"),
            o.gpus_per_task,
            o.cpus_per_task,
            o.time.as_deref().unwrap_or("(partition default)"),
            o.batch,
            self.backend.name()
        )
    }
}

/// Run `cmd` with `script` on its standard input.
fn pipe_script(mut cmd: Command, script: &str) -> anyhow::Result<std::process::Output> {
    use std::io::Write;
    use std::process::Stdio;
    let mut child = cmd
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| anyhow::anyhow!("cannot run sbatch: {e}"))?;
    child
        .stdin
        .take()
        .expect("piped")
        .write_all(script.as_bytes())?;
    Ok(child.wait_with_output()?)
}

/// Format tag of a plan file.
pub const PLAN_FORMAT: &str = "gpudem-slurm-plan-v1";

/// The runs of one submission: what each array task runs, and where results go.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Plan {
    /// [`PLAN_FORMAT`].
    pub format: String,
    /// The gpudem version that wrote it; a worker of another version refuses it.
    pub gpudem_version: String,
    /// The stage.
    pub stage: String,
    /// The tasks' engine.
    pub backend: WorkerBackend,
    /// The tasks' adapter choice.
    pub adapter: Option<String>,
    /// The folder of result files.
    pub results: PathBuf,
    /// Per array task, the indices into `runs` it runs.
    pub tasks: Vec<Vec<usize>>,
    /// The runs.
    pub runs: Vec<PlanRun>,
}

/// One run of a plan.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PlanRun {
    /// Run index within the stage.
    pub index: usize,
    /// Factor values (or a planned run's labels), by name.
    pub factors: BTreeMap<String, f64>,
    /// The run's planned factory seed (its key in the store).
    pub seed: u64,
    /// The factory seed to run with (`seed`, or `seed` + 1,000,000 for a failed run's rerun).
    pub run_seed: u64,
    /// The run's output folder.
    pub dir: PathBuf,
    /// [`Config::hash_hex`] of the run's config, checked by the worker after reading it.
    pub config_hash: String,
    /// The run's config ([`Config::scene_json`]).
    pub scene: serde_json::Value,
    /// Where the config came from (absolute where it is a file): the files it names (its
    /// meshes) are found from there, and their contents are part of `config_hash`.
    pub source: String,
}

impl PlanRun {
    /// The name of its result file: stage, index, seed run with, and a hash of its config
    /// and factor values.
    fn result_name(&self, stage: &str) -> String {
        result_name(
            stage,
            self.index,
            self.run_seed,
            &self.config_hash,
            &self.factors,
        )
    }
}

fn result_name(
    stage: &str,
    index: usize,
    run_seed: u64,
    config_hash: &str,
    factors: &BTreeMap<String, f64>,
) -> String {
    let id = format!(
        "{config_hash} {}",
        serde_json::to_string(factors).expect("factors serialise")
    );
    format!(
        "{stage}_{index}_{run_seed}_{:016x}.json",
        crate::util::fnv1a64(id.as_bytes())
    )
}

/// What `gpudem worker` did.
#[derive(Debug, Clone, Serialize)]
pub struct WorkSummary {
    /// The stage.
    pub stage: String,
    /// The array task.
    pub task: usize,
    /// Results written by this task.
    pub written: usize,
    /// Runs skipped because their result was already there (a rerun task).
    pub skipped: usize,
    /// Runs that finished with an error (recorded in their result files).
    pub failed: usize,
}

/// `gpudem worker`: run array task `task` of the plan at `plan_path` (its runs not yet
/// written), writing each result the moment it finishes. CPU runs share `threads` threads.
/// A run's own failure is a result (its error recorded); an error here means the task
/// could not do its work (unreadable plan, another version, no adapter).
pub fn work(plan_path: &Path, task: usize, threads: usize) -> anyhow::Result<WorkSummary> {
    let bytes = crate::util::read_bounded(plan_path, crate::util::limits::STORE_BYTES, "plan")
        .map_err(|e| anyhow::anyhow!("{}", e.reason()))?;
    let plan: Plan = serde_json::from_slice(&bytes)
        .map_err(|e| anyhow::anyhow!("{}: not a gpudem plan: {e}", plan_path.display()))?;
    if plan.format != PLAN_FORMAT {
        anyhow::bail!(
            "{}: format {:?}, this worker reads {PLAN_FORMAT:?}",
            plan_path.display(),
            plan.format
        );
    }
    if plan.gpudem_version != env!("CARGO_PKG_VERSION") {
        anyhow::bail!(
            "{}: written by gpudem {}, this worker is {}: run the same binary on every node",
            plan_path.display(),
            plan.gpudem_version,
            env!("CARGO_PKG_VERSION")
        );
    }
    let Some(mine) = plan.tasks.get(task) else {
        anyhow::bail!(
            "--task {task}: the plan has {} tasks (0 to {})",
            plan.tasks.len(),
            plan.tasks.len().saturating_sub(1)
        );
    };
    let mut todo = Vec::new();
    let mut skipped = 0;
    for &k in mine {
        let run = plan
            .runs
            .get(k)
            .ok_or_else(|| anyhow::anyhow!("task {task} names run {k}, which the plan lacks"))?;
        let cfg = Config::from_scene_json(run.scene.clone(), &run.source)
            .map_err(|e| anyhow::anyhow!("{} run {k}: {e}", plan_path.display()))?;
        if cfg.hash_hex() != run.config_hash {
            anyhow::bail!(
                "{} run {k}: its config reads back with hash {} instead of {} (a mesh file it names differs on this node, or another gpudem wrote the plan)",
                plan_path.display(),
                cfg.hash_hex(),
                run.config_hash
            );
        }
        let path = plan.results.join(run.result_name(&plan.stage));
        let done = std::fs::read(&path)
            .ok()
            .and_then(|b| serde_json::from_slice::<RunRecord>(&b).ok())
            .is_some_and(|r| {
                r.stage == plan.stage
                    && r.index == run.index
                    && r.seed == run.seed
                    && r.factors == run.factors
                    && r.run_seed.unwrap_or(r.seed) == run.run_seed
            });
        if done {
            skipped += 1;
            continue;
        }
        todo.push((run, cfg, path));
    }
    std::fs::create_dir_all(&plan.results)
        .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", plan.results.display()))?;
    let job_of = |run: &PlanRun| Job {
        index: run.index,
        factors: run.factors.clone(),
        seed: run.seed,
        cfg: None,
    };
    let write =
        |run: &PlanRun, path: &Path, res: &anyhow::Result<super::runner::Outcome>, wall_s| {
            let rec = RunRecord::of(&plan.stage, &job_of(run), run.run_seed, res, wall_s);
            let line = serde_json::to_string(&rec)? + "\n";
            crate::util::write_atomically(path, line.as_bytes())?;
            eprintln!(
                "gpudem worker: {} #{} seed {}: {}",
                plan.stage,
                run.index,
                run.run_seed,
                match &rec.error {
                    None => "done".to_string(),
                    Some(e) => format!("failed: {e}"),
                }
            );
            anyhow::Ok(rec.error.is_some())
        };
    let failed = std::sync::atomic::AtomicUsize::new(0);
    let count = |bad: bool| {
        if bad {
            failed.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        }
    };
    match plan.backend {
        WorkerBackend::Cpu => {
            let next = std::sync::atomic::AtomicUsize::new(0);
            let error: std::sync::Mutex<Option<anyhow::Error>> = std::sync::Mutex::new(None);
            std::thread::scope(|sc| {
                for _ in 0..threads.clamp(1, todo.len().max(1)) {
                    sc.spawn(|| {
                        loop {
                            let k = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                            let Some((run, cfg, path)) = todo.get(k) else {
                                break;
                            };
                            let t = Instant::now();
                            let res = simulate_cpu(cfg, run.run_seed, &run.dir);
                            match write(run, path, &res, t.elapsed().as_secs_f64()) {
                                Ok(bad) => count(bad),
                                Err(e) => {
                                    *error.lock().expect("lock") = Some(e);
                                    break;
                                }
                            }
                        }
                    });
                }
            });
            if let Some(e) = error.into_inner().expect("lock") {
                return Err(e);
            }
        }
        WorkerBackend::Gpu => {
            if !todo.is_empty() {
                let ctx = crate::gpu::GpuContext::new(plan.adapter.as_deref())?;
                let pipes = crate::gpu::dem::DemPipelines::new(&ctx)?;
                let runs: Vec<(Config, u64, PathBuf)> = todo
                    .iter()
                    .map(|(r, c, _)| (c.clone(), r.run_seed, r.dir.clone()))
                    .collect();
                let t = Instant::now();
                let error: std::sync::Mutex<Option<anyhow::Error>> = std::sync::Mutex::new(None);
                crate::run::run_repose_batch(&ctx, &pipes, &runs, &|i, res| {
                    let (run, _, path) = &todo[i];
                    let res = res
                        .as_ref()
                        .map_err(|e| anyhow::anyhow!("{e}"))
                        .and_then(checked);
                    match write(run, path, &res, t.elapsed().as_secs_f64()) {
                        Ok(bad) => count(bad),
                        Err(e) => *error.lock().expect("lock") = Some(e),
                    }
                })?;
                if let Some(e) = error.into_inner().expect("lock") {
                    return Err(e);
                }
            }
        }
    }
    Ok(WorkSummary {
        stage: plan.stage.clone(),
        task,
        written: todo.len(),
        skipped,
        failed: failed.into_inner(),
    })
}

/// One submission of a stage: its folder, plan and Slurm job.
struct Submission {
    dir: PathBuf,
    plan: Plan,
    /// Slurm's job id; None when none is recorded and none was found by name (never
    /// submitted: the orchestrator died before sbatch answered).
    job_id: Option<String>,
    /// The last states `squeue` gave its array tasks, by task.
    states: BTreeMap<usize, String>,
    /// Whether some task may still run (queued, running, completing...).
    active: bool,
    /// Submitted by this start of the orchestrator (not found from an earlier one).
    ours: bool,
}

impl Submission {
    fn log(&self, task: usize) -> PathBuf {
        self.dir.join("logs").join(format!("task_{task}.log"))
    }

    /// The job's name: the stage and a hash of the submission's folder, so that a job
    /// whose id was never recorded is found again by name.
    fn name_for(dir: &Path, stage: &str) -> String {
        format!(
            "gpudem-{stage}-{:08x}",
            crate::util::fnv1a64(dir.to_string_lossy().as_bytes()) as u32
        )
    }

    /// The task of the plan that holds the run whose result is `name`.
    fn task_of(&self, name: &str) -> Option<usize> {
        let k = self
            .plan
            .runs
            .iter()
            .position(|r| r.result_name(&self.plan.stage) == name)?;
        self.plan.tasks.iter().position(|t| t.contains(&k))
    }
}

/// Slurm job states in which a task may still run or write.
fn is_live(state: &str) -> bool {
    !matches!(
        state,
        "COMPLETED"
            | "CANCELLED"
            | "FAILED"
            | "TIMEOUT"
            | "NODE_FAIL"
            | "PREEMPTED"
            | "BOOT_FAIL"
            | "DEADLINE"
            | "OUT_OF_MEMORY"
            | "REVOKED"
            | "SPECIAL_EXIT"
    )
}

/// `squeue` with a few tries (a controller busy or restarting answers late).
fn squeue(args: &[&str]) -> anyhow::Result<std::process::Output> {
    let mut last = String::new();
    for attempt in 0..5 {
        if attempt > 0 {
            std::thread::sleep(Duration::from_secs(1 << attempt));
        }
        let o = Command::new("squeue")
            .args(args)
            .output()
            .map_err(|e| anyhow::anyhow!("cannot run squeue: {e}"))?;
        let err = String::from_utf8_lossy(&o.stderr);
        if o.status.success() || err.contains("Invalid job id") {
            return Ok(o);
        }
        last = err.trim().to_string();
    }
    anyhow::bail!("squeue {} failed five times: {last}", args.join(" "))
}

/// The states of job `id`'s array tasks; None when Slurm no longer lists the job.
fn task_states(id: &str) -> anyhow::Result<Option<BTreeMap<usize, String>>> {
    let o = squeue(&["-h", "-r", "--states=all", "-j", id, "-o", "%i|%T"])?;
    if !o.status.success() {
        return Ok(None);
    }
    let mut states = BTreeMap::new();
    for line in String::from_utf8_lossy(&o.stdout).lines() {
        let Some((jid, state)) = line.trim().split_once('|') else {
            continue;
        };
        if let Some(t) = jid.rsplit_once('_').and_then(|(_, t)| t.parse().ok()) {
            states.insert(t, state.to_string());
        }
    }
    Ok((!states.is_empty()).then_some(states))
}

/// Poll the submission's job once: its tasks' states and whether it is still active.
fn refresh(sub: &mut Submission) -> anyhow::Result<()> {
    if sub.job_id.is_none() {
        // Killed between sbatch and recording the id? Look the job up by its name.
        let name = Submission::name_for(&sub.dir, &sub.plan.stage);
        let o = squeue(&["-h", "--states=all", &format!("--name={name}"), "-o", "%A"])?;
        let ids: BTreeSet<String> = String::from_utf8_lossy(&o.stdout)
            .lines()
            .map(|l| l.trim().to_string())
            .filter(|l| !l.is_empty())
            .collect();
        if let Some(id) = ids.into_iter().next() {
            crate::util::write_atomically(&sub.dir.join("job_id"), id.as_bytes())?;
            sub.job_id = Some(id);
        } else {
            sub.active = false;
            return Ok(());
        }
    }
    let id = sub.job_id.clone().expect("set above");
    match task_states(&id)? {
        Some(states) => {
            sub.active = states.values().any(|s| is_live(s));
            sub.states = states;
        }
        None => sub.active = false,
    }
    Ok(())
}

/// The submissions recorded under `sdir`, oldest first, each polled once.
fn load_submissions(sdir: &Path) -> anyhow::Result<Vec<Submission>> {
    let mut dirs: Vec<PathBuf> = match std::fs::read_dir(sdir) {
        Ok(rd) => rd
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with("sub_"))
            })
            .collect(),
        Err(_) => Vec::new(),
    };
    dirs.sort();
    let mut subs = Vec::new();
    for dir in dirs {
        let plan_path = dir.join("plan.json");
        let Ok(bytes) =
            crate::util::read_bounded(&plan_path, crate::util::limits::STORE_BYTES, "plan")
        else {
            continue; // a folder whose plan was never written: nothing was submitted from it
        };
        let plan: Plan = serde_json::from_slice(&bytes)
            .map_err(|e| anyhow::anyhow!("{}: not a gpudem plan: {e}", plan_path.display()))?;
        let job_id = std::fs::read_to_string(dir.join("job_id"))
            .ok()
            .map(|s| s.trim().to_string())
            .filter(|s| !s.is_empty());
        let mut sub = Submission {
            dir,
            plan,
            job_id,
            states: BTreeMap::new(),
            active: true,
            ours: false,
        };
        refresh(&mut sub)?;
        subs.push(sub);
    }
    Ok(subs)
}

/// Quote `s` for a POSIX shell.
fn sh_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// Submit `runs` (job, seed to run with) of `stage` as a new job array in `sdir`.
fn submit(
    base: &Config,
    stage: &str,
    runs: &[(&Job, u64)],
    out: &Path,
    sdir: &Path,
    results: &Path,
    ex: &SlurmExecutor,
    number: usize,
) -> anyhow::Result<Submission> {
    let dir = sdir.join(format!("sub_{number:03}"));
    std::fs::create_dir_all(dir.join("logs"))
        .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", dir.display()))?;
    let mut plan_runs = Vec::new();
    for (job, seed) in runs {
        let cfg = job_config(base, job)?;
        plan_runs.push(PlanRun {
            index: job.index,
            factors: job.factors.clone(),
            seed: job.seed,
            run_seed: *seed,
            dir: out.join("runs").join(format!("{stage}_{:02}", job.index)),
            config_hash: cfg.hash_hex(),
            scene: cfg.scene_json(),
            source: if cfg.source.starts_with('<') {
                cfg.source.clone()
            } else {
                std::path::absolute(&cfg.source)
                    .map_or_else(|_| cfg.source.clone(), |p| p.display().to_string())
            },
        });
    }
    let tasks: Vec<Vec<usize>> = (0..plan_runs.len())
        .collect::<Vec<_>>()
        .chunks(ex.options.batch)
        .map(<[usize]>::to_vec)
        .collect();
    let plan = Plan {
        format: PLAN_FORMAT.to_string(),
        gpudem_version: env!("CARGO_PKG_VERSION").to_string(),
        stage: stage.to_string(),
        backend: ex.backend,
        adapter: ex.adapter.clone(),
        results: results.to_path_buf(),
        tasks,
        runs: plan_runs,
    };
    let plan_path = dir.join("plan.json");
    let script = format!(
        "#!/bin/sh\n# Array task of gpudem's Slurm executor: stage {stage}, {}.\nexec {} worker --plan {} --task \"$SLURM_ARRAY_TASK_ID\"\n",
        dir.display(),
        sh_quote(&ex.exe.to_string_lossy()),
        sh_quote(&plan_path.to_string_lossy())
    );
    crate::util::write_atomically(&dir.join("task.sh"), script.as_bytes())?;
    // The plan last: a folder with a plan is a submission (maybe submitted, see `refresh`).
    crate::util::write_atomically(&plan_path, serde_json::to_string(&plan)?.as_bytes())?;
    let name = Submission::name_for(&dir, stage);
    let mut cmd = Command::new("sbatch");
    cmd.arg("--parsable")
        .arg(format!("--array=0-{}", plan.tasks.len() - 1))
        .arg(format!("--job-name={name}"))
        .arg(format!(
            "--output={}",
            dir.join("logs").join("task_%a.log").display()
        ));
    ex.job_options(&mut cmd);
    cmd.arg(dir.join("task.sh"));
    let o = cmd
        .output()
        .map_err(|e| anyhow::anyhow!("cannot run sbatch: {e}"))?;
    if !o.status.success() {
        // Nothing was submitted: the folder must not read as a submission on resume.
        let _ = std::fs::remove_file(&plan_path);
        anyhow::bail!(
            "sbatch refused the job array of stage {stage} ({} runs): {}",
            plan.runs.len(),
            String::from_utf8_lossy(&o.stderr).trim()
        );
    }
    let answer = String::from_utf8_lossy(&o.stdout);
    let id = answer
        .trim()
        .split(';')
        .next()
        .filter(|s| !s.is_empty() && s.chars().all(|c| c.is_ascii_digit()))
        .ok_or_else(|| anyhow::anyhow!("sbatch --parsable answered {answer:?}, not a job id"))?
        .to_string();
    crate::util::write_atomically(&dir.join("job_id"), id.as_bytes())?;
    eprintln!(
        "gpudem: stage {stage}: {} runs submitted as Slurm job {id} ({} array tasks of up to {} runs); logs in {}",
        plan.runs.len(),
        plan.tasks.len(),
        ex.options.batch,
        dir.join("logs").display()
    );
    Ok(Submission {
        dir,
        plan,
        job_id: Some(id),
        states: BTreeMap::new(),
        active: true,
        ours: true,
    })
}

/// The result file `path` as the record of `job` run with `seed`; None when it is absent
/// or is not that run's record (then it is redone, and the redo replaces it).
fn read_result(path: &Path, stage: &str, job: &Job, seed: u64) -> Option<RunRecord> {
    let bytes = std::fs::read(path).ok()?;
    match serde_json::from_slice::<RunRecord>(&bytes) {
        Ok(r)
            if r.stage == stage
                && r.index == job.index
                && r.seed == job.seed
                && r.factors == job.factors
                && r.run_seed.unwrap_or(r.seed) == seed =>
        {
            Some(r)
        }
        _ => {
            eprintln!(
                "gpudem: warning: {} is not the result of run {stage} #{} seed {seed}; it will be redone",
                path.display(),
                job.index
            );
            None
        }
    }
}

/// The Slurm side of [`super::runner::run_stage`]: `todo`'s runs as job arrays, their
/// results merged into `store`, with the rules of the module doc.
pub(crate) fn run_stage(
    base: &Config,
    stage: &str,
    todo: &[&Job],
    store: &Store,
    out: &Path,
    ex: &SlurmExecutor,
) -> anyhow::Result<()> {
    if ex.backend == WorkerBackend::Gpu
        && (super::runner::has_meshes(base)
            || todo
                .iter()
                .any(|j| j.cfg.as_ref().is_some_and(super::runner::has_meshes)))
    {
        anyhow::bail!(
            "stage {stage}: the scene has mesh walls (a seed meter, a mesh cylinder or [[geometry.meshes]]), which the Slurm GPU worker does not take yet (run locally with --backend gpu, or run CPU tasks: leave out --slurm-gpus-per-task)"
        );
    }
    let out = std::path::absolute(out)
        .map_err(|e| anyhow::anyhow!("cannot make {} absolute: {e}", out.display()))?;
    let sdir = out.join("slurm").join(stage);
    let results = sdir.join("results");
    std::fs::create_dir_all(&results)
        .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", results.display()))?;
    let mut subs = load_submissions(&sdir)?;
    let live = subs.iter().filter(|s| s.active).count();
    if live > 0 {
        eprintln!(
            "gpudem: stage {stage}: {live} Slurm job(s) of an earlier start still queued or running; waiting on them"
        );
    }
    let names = |job: &Job, seed: u64| -> anyhow::Result<String> {
        let cfg = job_config(base, job)?;
        Ok(result_name(
            stage,
            job.index,
            seed,
            &cfg.hash_hex(),
            &job.factors,
        ))
    };
    // What was said already (failed runs by result name; lost tasks by submission and task).
    let mut told: BTreeSet<String> = BTreeSet::new();
    let mut reported: BTreeSet<(PathBuf, usize)> = BTreeSet::new();
    loop {
        // 1. Merge what is there; what each run still needs.
        let mut needs: Vec<(&Job, u64, String)> = Vec::new();
        for job in todo {
            let mut seed = job.seed;
            for attempt in 0..2 {
                let name = names(job, seed)?;
                let Some(rec) = read_result(&results.join(&name), stage, job, seed) else {
                    needs.push((job, seed, name));
                    break;
                };
                if !store.holds(&rec) {
                    store.append(&rec)?;
                }
                if rec.error.is_none() {
                    break;
                }
                if attempt == 1 {
                    anyhow::bail!(
                        "run {stage} #{} failed twice: {}",
                        job.index,
                        rec.error.unwrap_or_default()
                    );
                }
                if told.insert(name.clone()) {
                    eprintln!(
                        "gpudem: stage {stage}: run #{} failed ({}); rerunning it once with factory seed {}",
                        job.index,
                        rec.error.as_deref().unwrap_or_default(),
                        seed + 1_000_000
                    );
                }
                seed += 1_000_000; // the rule: rerun once with another factory seed
            }
        }
        if needs.is_empty() {
            return Ok(());
        }
        // 2. Runs held by live submissions are waited for; the others are (re)submitted,
        // once more at most when their task died.
        let held: BTreeSet<String> = subs
            .iter()
            .filter(|s| s.active)
            .flat_map(|s| s.plan.runs.iter().map(|r| r.result_name(stage)))
            .collect();
        let mut fresh: Vec<(&Job, u64)> = Vec::new();
        for (job, seed, name) in &needs {
            if held.contains(name) {
                continue;
            }
            let died: Vec<(&Submission, usize)> = subs
                .iter()
                .filter(|s| !s.active && s.job_id.is_some())
                .filter_map(|s| s.task_of(name).map(|t| (s, t)))
                .collect();
            let describe = |(s, t): &(&Submission, usize)| {
                let log = s.log(*t);
                format!(
                    "task {t} of Slurm job {} ended {} without the result (log: {}{})",
                    s.job_id.as_deref().unwrap_or("?"),
                    s.states
                        .get(t)
                        .map_or("in a state Slurm no longer lists", String::as_str),
                    log.display(),
                    if log.exists() {
                        ""
                    } else {
                        ", not written: the task never started"
                    }
                )
            };
            // Losses before this start count once: starting the orchestrator again is
            // the user's way of saying "try once more" (the local rule resets the same way).
            let losses = died.iter().filter(|(s, _)| s.ours).count()
                + usize::from(died.iter().any(|(s, _)| !s.ours));
            if losses >= 2 {
                anyhow::bail!(
                    "run {stage} #{} (seed {seed}) was lost twice: {}",
                    job.index,
                    died.iter().map(describe).collect::<Vec<_>>().join("; ")
                );
            }
            if let Some(d) = died.first()
                && reported.insert((d.0.dir.clone(), d.1))
            {
                eprintln!(
                    "gpudem: warning: stage {stage}: {}; its runs are rerun once",
                    describe(d)
                );
            }
            fresh.push((job, *seed));
        }
        if !fresh.is_empty() {
            let number = subs
                .iter()
                .filter_map(|s| {
                    s.dir
                        .file_name()?
                        .to_str()?
                        .strip_prefix("sub_")?
                        .parse::<usize>()
                        .ok()
                })
                .max()
                .map_or(0, |n| n + 1);
            subs.push(submit(
                base, stage, &fresh, &out, &sdir, &results, ex, number,
            )?);
        }
        // 3. Wait until every needed result is there or no submission is live.
        wait(stage, &mut subs, &results, &needs, ex.options.poll_max_s)?;
    }
}

/// Poll with a back-off until all of `needs` have result files or no submission is live;
/// a progress bar counts the results.
fn wait(
    stage: &str,
    subs: &mut [Submission],
    results: &Path,
    needs: &[(&Job, u64, String)],
    poll_max_s: f64,
) -> anyhow::Result<()> {
    let bar = std::io::IsTerminal::is_terminal(&std::io::stderr()).then(|| {
        let b = indicatif::ProgressBar::new(needs.len() as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{msg} [{elapsed_precise}] {bar:30} {pos}/{len} runs on Slurm",
            )
            .expect("template"),
        );
        b.set_message(stage.to_string());
        b
    });
    let mut delay = 0.5f64;
    loop {
        let there = needs
            .iter()
            .filter(|(_, _, name)| results.join(name).exists())
            .count();
        if let Some(b) = &bar {
            b.set_position(there as u64);
        }
        if there == needs.len() {
            break;
        }
        for s in subs.iter_mut().filter(|s| s.active) {
            refresh(s)?;
        }
        if !subs.iter().any(|s| s.active) {
            break;
        }
        std::thread::sleep(Duration::from_secs_f64(delay));
        delay = (delay * 1.5).min(poll_max_s);
    }
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_result_name_changes_with_each_part_of_the_runs_identity() {
        let f = BTreeMap::from([("E".to_string(), 0.75)]);
        let g = BTreeMap::from([("E".to_string(), 0.775)]);
        let a = result_name("ccd", 3, 7, "00ff", &f);
        assert_eq!(a, result_name("ccd", 3, 7, "00ff", &f.clone()));
        for other in [
            result_name("ccd_r2", 3, 7, "00ff", &f),
            result_name("ccd", 4, 7, "00ff", &f),
            result_name("ccd", 3, 1_000_007, "00ff", &f),
            result_name("ccd", 3, 7, "00fe", &f),
            result_name("ccd", 3, 7, "00ff", &g),
        ] {
            assert_ne!(a, other);
        }
    }

    #[test]
    fn a_config_survives_the_plans_round_trip_with_its_hash() {
        let cfg = Config::embedded_default()
            .with_parameter("interactions.seed_seed.static_friction", 0.1 + 0.2)
            .unwrap();
        let back = Config::from_scene_json(cfg.scene_json(), "test").unwrap();
        assert_eq!(back.hash_hex(), cfg.hash_hex());
        assert_eq!(back.scene(), cfg.scene());
    }

    #[test]
    fn shell_quoting_keeps_a_path_with_quotes_and_spaces_whole() {
        assert_eq!(sh_quote("/a b/c'd"), r"'/a b/c'\''d'");
    }

    #[test]
    fn only_the_end_states_of_slurm_read_as_ended() {
        for s in [
            "PENDING",
            "RUNNING",
            "COMPLETING",
            "CONFIGURING",
            "SUSPENDED",
        ] {
            assert!(is_live(s), "{s}");
        }
        for s in ["COMPLETED", "CANCELLED", "FAILED", "TIMEOUT", "NODE_FAIL"] {
            assert!(!is_live(s), "{s}");
        }
    }
}
