//! `gpudem doe run`: a design's rows as simulations of a scene through the resumable
//! runner, the design written back with the responses.

use crate::calibrate::runner::RunRecord;
use crate::commands::{CmdError, CmdResult, print_json};
use clap::Args;
use std::collections::BTreeMap;
use std::path::PathBuf;

/// Arguments of `doe run`.
#[derive(Args, Debug)]
pub struct RunArgs {
    /// The design: a CSV with a header row (as `doe design --csv` writes). Factor columns
    /// are config paths (`interactions.seed_seed.static_friction`,
    /// `geometry.meshes.wheel.motion.rpm`, ...) in actual units; where a column `P_actual`
    /// exists it is used for `P` (and `P` is taken as coded). Any other numeric field of
    /// the scene is a factor too, by its dotted path as `run --set` takes it
    /// (`meter.factory.count`, `meter.fill_zone_deg.1`); a meter's dimensions regenerate
    /// its STL files per row (under OUT/geometry/). A dotted column that names no number
    /// of the scene is refused; other columns are kept.
    pub design: PathBuf,
    /// The scene config the rows modify.
    #[arg(long)]
    pub scene: PathBuf,
    /// Output folder: design_results.csv, runs.jsonl and each run's output (re-running into
    /// it resumes).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Factory seed of the first row (row k runs with seed_base + k).
    #[arg(long, default_value_t = 1)]
    pub seed_base: u64,
    /// Engine: auto, gpu, cpu.
    #[arg(long, value_enum, default_value_t = crate::backend::BackendChoice::Auto)]
    pub backend: crate::backend::BackendChoice,
    /// Adapter substring.
    #[arg(long)]
    pub adapter: Option<String>,
    /// Worker threads of the CPU reference (default: all cores).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub threads: Option<u64>,
    /// Where the runs run (`--executor`, `--slurm-*`).
    #[command(flatten)]
    pub exec: crate::commands::ExecArgs,
    /// Print one JSON document (the rows with their responses).
    #[arg(long)]
    pub json: bool,
}

/// The response columns `doe run` writes.
pub const RESPONSE_COLUMNS: [&str; 2] = ["repose_angle_deg", "bulk_density_kg_m3"];

/// `gpudem doe run DESIGN --scene CONFIG`.
pub fn run_cmd(a: &RunArgs) -> CmdResult {
    let cfg = crate::config::Config::load(&a.scene)?;
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out/doe_run"));
    let mut design = read_design(a, &cfg)?;
    crate::util::ensure_writable_dir(&out, "--out").map_err(CmdError::BadInput)?;
    if design.geometry {
        // Each row's meter STL files, under OUT/geometry/ by their contents' digest.
        for run in &mut design.runs {
            run.cfg = crate::optimize::with_generated_geometry(&run.cfg, &out)
                .map_err(CmdError::Other)?;
        }
    }
    let meter = cfg.scene().meter.is_some();
    let sim = crate::commands::SimOptions {
        backend: a.backend,
        adapter: a.adapter.clone(),
    };
    let (slurm, backend, _) = a.exec.options().engines(&sim)?;
    let pipes = crate::commands::pipelines_for(&backend)?;
    let gpu = crate::commands::gpu_engine(&backend, &pipes);
    let threads = a
        .threads
        .map(|t| t as usize)
        .unwrap_or_else(crate::parallel::available_threads);
    let (opt, on) = crate::commands::stage_options(&out, threads, gpu, slurm, &backend);
    eprintln!(
        "gpudem: doe run: {} rows of {} factor(s) ({}) on {}",
        design.runs.len(),
        design.factors.len(),
        design
            .factors
            .iter()
            .map(|f| f.1.as_str())
            .collect::<Vec<_>>()
            .join(", "),
        on
    );
    let recs = crate::calibrate::run_planned("doe", &design.runs, &opt).map_err(CmdError::Other)?;
    let names: Vec<&str> = if meter {
        crate::calibrate::runner::METER_RESPONSES.to_vec()
    } else {
        RESPONSE_COLUMNS.to_vec()
    };
    let values = |rec: &RunRecord| -> Vec<Option<f64>> {
        if meter {
            names
                .iter()
                .map(|n| rec.responses.get(*n).copied())
                .collect()
        } else {
            vec![rec.angle_deg, rec.bulk_density_kg_m3]
        }
    };
    let (path, table) = write_results(&design, &recs, &names, &values, &out)?;
    // One factor: each response against it, as a chart.
    let mut chart = None;
    if let [(_, factor)] = design.factors.as_slice() {
        let points: Vec<(f64, Vec<Option<f64>>)> = recs
            .iter()
            .map(|r| {
                (
                    r.factors.get(factor).copied().unwrap_or(f64::NAN),
                    values(r),
                )
            })
            .collect();
        let file = out.join("responses.png");
        crate::doe::charts::sweep_chart(factor, &names, &points, meter, &file)
            .map_err(|e| CmdError::Other(anyhow::anyhow!("{e}")))?;
        chart = Some(file);
    }
    if a.json {
        print_json(&serde_json::json!({ "results": path, "chart": chart, "rows": table }))?;
    } else {
        for t in &table {
            println!("{t}");
        }
        println!("results: {}", path.display());
        if let Some(c) = chart {
            println!("chart: {}", c.display());
        }
    }
    Ok(())
}

/// A design read against its scene: the CSV's header and rows, its factor columns
/// (column index, config path) and one planned run per row.
struct DesignRows {
    headers: Vec<String>,
    factors: Vec<(usize, String)>,
    /// Whether a factor is one of a meter's dimensions (its STL files made per row).
    geometry: bool,
    rows: Vec<Vec<String>>,
    runs: Vec<crate::calibrate::PlannedRun>,
}

/// The design CSV of `a`, each row applied to `cfg`: every bad cell named by line and
/// column, a column that names no parameter refused.
fn read_design(a: &RunArgs, cfg: &crate::config::Config) -> Result<DesignRows, CmdError> {
    let text = crate::util::read_text_bounded(&a.design, crate::util::limits::CSV_BYTES, "design")
        .map_err(|e| CmdError::BadInput(e.to_string()))?;
    let mut rd = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let headers: Vec<String> = rd
        .headers()
        .map_err(|e| CmdError::BadInput(format!("{}: {e}", a.design.display())))?
        .iter()
        .map(str::to_string)
        .collect();
    let factors = factor_columns(a, cfg, &headers)?;
    let geometry = factors
        .iter()
        .any(|(_, p)| crate::optimize::spec::is_geometry_path(p));
    let mut rows: Vec<Vec<String>> = Vec::new();
    let mut runs = Vec::new();
    for (r, rec) in rd.records().enumerate() {
        let line = r + 2;
        let rec = rec.map_err(|e| CmdError::BadInput(format!("{}: {e}", a.design.display())))?;
        let row: Vec<String> = rec.iter().map(str::to_string).collect();
        let mut run_cfg = cfg.clone();
        let mut labels = BTreeMap::new();
        let mut sets = Vec::new();
        for (k, path) in &factors {
            let cell = row.get(*k).map(String::as_str).unwrap_or("");
            let v: f64 = cell.parse().map_err(|_| {
                CmdError::BadInput(format!(
                    "{} line {line}, column `{}` = {cell:?}: not a number",
                    a.design.display(),
                    headers[*k]
                ))
            })?;
            if cfg.parameter(path).is_some() {
                run_cfg = run_cfg.with_model_parameter(path, v).map_err(|e| {
                    CmdError::BadInput(format!("{} line {line}: {e}", a.design.display()))
                })?;
            } else {
                sets.push(format!("{path}={cell}"));
            }
            labels.insert(path.clone(), v);
        }
        run_cfg = run_cfg
            .with_settings(&sets)
            .map_err(|e| CmdError::BadInput(format!("{} line {line}: {e}", a.design.display())))?;
        if geometry {
            // The generator's own rules at this row, before anything is written.
            crate::scene::meter::geometry_files(&run_cfg).map_err(|e| {
                CmdError::BadInput(format!("{} line {line}: {e}", a.design.display()))
            })?;
        }
        runs.push(crate::calibrate::PlannedRun {
            key: format!("doe/row{r}"),
            cfg: run_cfg,
            seed: a.seed_base + r as u64,
            labels,
        });
        rows.push(row);
    }
    if runs.is_empty() {
        return Err(CmdError::BadInput(format!(
            "{}: no rows",
            a.design.display()
        )));
    }
    Ok(DesignRows {
        headers,
        factors,
        geometry,
        rows,
        runs,
    })
}

/// The factor columns of `headers` (column index, config path): a column named by a
/// parameter of `cfg`, or its `_actual` twin where one exists; response columns skipped.
fn factor_columns(
    a: &RunArgs,
    cfg: &crate::config::Config,
    headers: &[String],
) -> Result<Vec<(usize, String)>, CmdError> {
    let mut factors: Vec<(usize, String)> = Vec::new();
    for (k, h) in headers.iter().enumerate() {
        if RESPONSE_COLUMNS.contains(&h.as_str())
            || crate::calibrate::runner::METER_RESPONSES.contains(&h.as_str())
        {
            continue;
        }
        let path = match h.strip_suffix("_actual") {
            Some(p) => p.to_string(),
            None if headers.iter().any(|o| *o == format!("{h}_actual")) => continue,
            None => h.clone(),
        };
        if cfg.parameter(&path).is_some() || cfg.has_numeric_field(&path) {
            factors.push((k, path));
        } else if h.ends_with("_actual") || path.contains('.') {
            return Err(CmdError::BadInput(format!(
                "{}: column `{h}`: `{path}` is not a numeric parameter of {} (one of {}, the effect strengths, geometry.meshes.NAME.scale / .motion.rpm / .motion.start / .motion.stop / .yield_force, or any number of the scene by its dotted path as `run --set` takes it)",
                a.design.display(),
                a.scene.display(),
                crate::config::CALIBRATABLE_PARAMETERS.join(", ")
            )));
        }
    }
    if factors.is_empty() {
        return Err(CmdError::BadInput(format!(
            "{}: no factor columns: name them by config path ({}, ...), in actual units or with a `_actual` twin",
            a.design.display(),
            crate::config::CALIBRATABLE_PARAMETERS.join(", ")
        )));
    }
    Ok(factors)
}

/// `design_results.csv` in `out`: the design with the responses, replaced where the
/// design had those columns, else appended. Returns its path and the rows as JSON.
fn write_results(
    design: &DesignRows,
    recs: &[RunRecord],
    names: &[&str],
    values: &dyn Fn(&RunRecord) -> Vec<Option<f64>>,
    out: &std::path::Path,
) -> Result<(PathBuf, Vec<serde_json::Value>), CmdError> {
    let mut cols = design.headers.clone();
    let at: Vec<usize> = names
        .iter()
        .map(|c| {
            cols.iter().position(|h| h == c).unwrap_or_else(|| {
                cols.push(c.to_string());
                cols.len() - 1
            })
        })
        .collect();
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(&cols)
        .map_err(|e| CmdError::Other(e.into()))?;
    let mut table = Vec::new();
    for (row, rec) in design.rows.iter().zip(recs) {
        let mut row = row.clone();
        row.resize(cols.len(), String::new());
        let values = values(rec);
        for (k, v) in at.iter().zip(&values) {
            row[*k] = v.map_or(String::new(), |x| format!("{x}"));
        }
        w.write_record(&row)
            .map_err(|e| CmdError::Other(e.into()))?;
        let mut entry = serde_json::json!({
            "factors": rec.factors,
            "seed": rec.seed_run(),
        });
        for (n, v) in names.iter().zip(&values) {
            entry[*n] = serde_json::json!(v);
        }
        table.push(entry);
    }
    let bytes = w
        .into_inner()
        .map_err(|e| CmdError::Other(anyhow::anyhow!("{e}")))?;
    let path = out.join("design_results.csv");
    crate::util::write_atomically(&path, &bytes).map_err(CmdError::Other)?;
    Ok((path, table))
}
