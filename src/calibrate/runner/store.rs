//! The run store, `runs.jsonl`: one record per finished run, appended whole, repaired on
//! open (a torn or foreign line is set aside, never spread).

use super::*;

/// `runs.jsonl` open for appending, with the records it holds.
pub(crate) struct Store {
    file: Mutex<std::fs::File>,
    pub(super) done: Mutex<Vec<RunRecord>>,
}

impl Store {
    /// Open (and repair) `dir`/runs.jsonl.
    pub(crate) fn open(dir: &Path) -> anyhow::Result<Store> {
        std::fs::create_dir_all(dir)?;
        let path = dir.join("runs.jsonl");
        let (done, warnings) = repair_store(&path)?;
        for w in warnings {
            eprintln!("gpudem: warning: {w}");
        }
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)?;
        Ok(Store {
            file: Mutex::new(file),
            done: Mutex::new(done),
        })
    }

    /// The latest record of the run `job` of `stage`: same index, seed and factor values
    /// (a record made with other factor values, e.g. by an older version of the chain that
    /// reached another optimum, is not this run's).
    pub(super) fn find(&self, stage: &str, job: &Job) -> Option<RunRecord> {
        self.done
            .lock()
            .expect("lock")
            .iter()
            .rev()
            .find(|r| r.answers(stage, job))
            .cloned()
    }

    /// Whether the store holds `r` already (the same run, seed and outcome): a result
    /// file merged once is not appended again when a resumed job reads it anew.
    pub(crate) fn holds(&self, r: &RunRecord) -> bool {
        self.done.lock().expect("lock").iter().any(|d| {
            d.stage == r.stage
                && d.index == r.index
                && d.seed == r.seed
                && d.run_seed == r.run_seed
                && d.factors == r.factors
                && d.angle_deg == r.angle_deg
                && d.bulk_density_kg_m3 == r.bulk_density_kg_m3
                && d.responses == r.responses
                && d.error == r.error
        })
    }

    pub(crate) fn append(&self, r: &RunRecord) -> anyhow::Result<()> {
        let line = serde_json::to_string(r)? + "\n";
        let mut f = self.file.lock().expect("lock");
        f.write_all(line.as_bytes())?;
        f.sync_data()?;
        self.done.lock().expect("lock").push(r.clone());
        Ok(())
    }
}

/// Read a run store before appending to it. A last line without its newline is a write
/// cut short (a kill, a full disk): it is moved to `runs.jsonl.torn` and cut from the
/// store, so that the next record starts on a line of its own. A complete line that is
/// not a record is left in place. Both are reported in the returned warnings, and the
/// runs they held are redone.
pub(super) fn repair_store(path: &Path) -> anyhow::Result<(Vec<RunRecord>, Vec<String>)> {
    if !path.exists() {
        return Ok((Vec::new(), Vec::new()));
    }
    let bytes = crate::util::read_bounded(path, crate::util::limits::STORE_BYTES, "run store")?;
    let mut warnings = Vec::new();
    let complete = bytes.iter().rposition(|b| *b == b'\n').map_or(0, |k| k + 1);
    if complete < bytes.len() {
        let torn = &bytes[complete..];
        let aside = path.with_extension("jsonl.torn");
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&aside)
            .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", aside.display()))?;
        f.write_all(torn)?;
        f.write_all(b"\n")?;
        f.sync_data()?;
        std::fs::OpenOptions::new()
            .write(true)
            .open(path)?
            .set_len(complete as u64)?;
        warnings.push(format!(
            "{}: the last line was cut short ({} bytes without a newline: a write was interrupted); moved to {} and removed from the store, its run will be redone",
            path.display(),
            torn.len(),
            aside.display()
        ));
    }
    let mut done = Vec::new();
    for (k, line) in bytes[..complete].split(|b| *b == b'\n').enumerate() {
        if line.iter().all(u8::is_ascii_whitespace) {
            continue;
        }
        match std::str::from_utf8(line)
            .map_err(|e| e.to_string())
            .and_then(|t| serde_json::from_str::<RunRecord>(t).map_err(|e| e.to_string()))
        {
            Ok(r) => done.push(r),
            Err(e) => warnings.push(format!(
                "{} line {}: not a run record ({e}); ignored, its run will be redone",
                path.display(),
                k + 1
            )),
        }
    }
    Ok((done, warnings))
}
