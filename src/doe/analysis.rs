//! Analysis of a CSV of runs: choose factors and response, code them, fit, and report
//! coefficients (coded and actual), ANOVA, fit statistics, screening effects, optional
//! hierarchical stepwise reduction, residual diagnostics, and a saved model for `optimize`.

use super::DoeError;
use super::design::actual_to_coded;
use super::fit::{AnovaRow, Coefficient, Fit, RunDiagnostic, fit};
use super::model::{ModelSpec, Term, build_terms};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// Columns that describe runs, never factors or responses.
pub const META_COLUMNS: [&str; 6] = ["std_order", "run_order", "run", "no", "point_type", "block"];

/// A numeric table read from CSV.
#[derive(Debug, Clone)]
pub struct Table {
    /// Column names, in file order.
    pub names: Vec<String>,
    /// Rows of values (meta columns that are not numeric are kept as NaN).
    pub rows: Vec<Vec<f64>>,
    /// File name for messages.
    pub file: String,
}

/// Largest magnitude a CSV value may have: sums of squares of a few thousand such values
/// stay far inside double precision (1e100 squared is 1e200; f64 overflows at 1.8e308).
pub const MAX_MAGNITUDE: f64 = 1e100;

impl Table {
    /// Read a CSV with a header row. Every non-meta cell must be a finite number.
    pub fn read_csv(path: &Path) -> Result<Table, DoeError> {
        let text = crate::util::read_text_bounded(path, crate::util::limits::CSV_BYTES, "CSV")
            .map_err(|e| DoeError::Read(e.to_string()))?;
        Self::parse_csv(&text, &path.display().to_string())
    }

    /// Parse CSV text (see [`Table::read_csv`]).
    pub fn parse_csv(text: &str, file: &str) -> Result<Table, DoeError> {
        let mut rdr = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .flexible(false)
            .from_reader(text.as_bytes());
        let err = |row: usize, column: &str, reason: String| DoeError::Csv {
            file: file.to_string(),
            row,
            column: column.to_string(),
            reason,
        };
        let headers = rdr
            .headers()
            .map_err(|e| err(1, "", format!("bad header: {e}")))?
            .clone();
        let names: Vec<String> = headers.iter().map(str::to_string).collect();
        if names.is_empty() || (names.len() == 1 && names[0].is_empty()) {
            return Err(err(
                1,
                "",
                "the file is empty: expected a header row of column names, then data rows".into(),
            ));
        }
        for (i, n) in names.iter().enumerate() {
            if n.eq_ignore_ascii_case("intercept") {
                return Err(err(
                    1,
                    n,
                    "`Intercept` is the name of the model's constant term; rename the column"
                        .into(),
                ));
            }
            if n.is_empty() {
                return Err(err(1, &format!("#{}", i + 1), "empty column name".into()));
            }
            if names[..i].iter().any(|m| m.eq_ignore_ascii_case(n)) {
                return Err(err(
                    1,
                    n,
                    "column name used twice (names are compared case-insensitively)".into(),
                ));
            }
            if n.contains('*') || n.contains('^') || n.contains(',') {
                return Err(err(
                    1,
                    n,
                    "factor names may not contain '*', '^' or ','".into(),
                ));
            }
        }
        let mut rows = Vec::new();
        for (r, rec) in rdr.records().enumerate() {
            let line = r + 2;
            let rec = rec.map_err(|e| err(line, "", format!("{e}")))?;
            let mut row = Vec::with_capacity(names.len());
            for (c, cell) in rec.iter().enumerate() {
                let meta = META_COLUMNS.contains(&names[c].to_lowercase().as_str());
                if cell.is_empty() {
                    if meta {
                        row.push(f64::NAN);
                        continue;
                    }
                    return Err(err(line, &names[c], "missing value".into()));
                }
                match cell.parse::<f64>() {
                    Ok(v) if v.is_finite() && v.abs() > MAX_MAGNITUDE && !meta => {
                        return Err(err(
                            line,
                            &names[c],
                            format!(
                                "{cell}: magnitude above {MAX_MAGNITUDE:e}, whose squares overflow the sums of squares; rescale the column"
                            ),
                        ));
                    }
                    Ok(v) if v.is_finite() => row.push(v),
                    _ if meta => row.push(f64::NAN),
                    _ => {
                        return Err(err(
                            line,
                            &names[c],
                            format!("{cell:?} is not a finite number"),
                        ));
                    }
                }
            }
            rows.push(row);
        }
        if rows.is_empty() {
            return Err(err(2, "", "no data rows after the header".into()));
        }
        Ok(Table {
            names,
            rows,
            file: file.to_string(),
        })
    }

    fn col(&self, name: &str) -> Result<usize, DoeError> {
        self.names
            .iter()
            .position(|n| n == name)
            .ok_or_else(|| DoeError::Csv {
                file: self.file.clone(),
                row: 1,
                column: name.to_string(),
                reason: format!("no such column (columns: {})", self.names.join(", ")),
            })
    }
}

/// How factor columns are given.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Units {
    /// Already coded (-1 / +1 at the range ends).
    Coded,
    /// Actual units; coded with the ranges (given, or the columns' min/max).
    Actual,
}

/// What to analyse.
#[derive(Debug, Clone)]
pub struct AnalysisRequest {
    /// Model.
    pub model: ModelSpec,
    /// Response column (default: the last non-meta column).
    pub response: Option<String>,
    /// Factor columns (default: every other non-meta, non-dummy column).
    pub factors: Option<Vec<String>>,
    /// Dummy columns: excluded from the model, reported as screening dummies.
    pub dummies: Vec<String>,
    /// Units of the factor columns.
    pub units: Units,
    /// Ranges (low, high) per factor, actual units; required to report actual coefficients
    /// from coded data, inferred as min/max of factorial levels for actual data otherwise.
    pub ranges: BTreeMap<String, (f64, f64)>,
    /// Hierarchical backward elimination at this p-to-remove (e.g. 0.1).
    pub stepwise_alpha: Option<f64>,
}

/// One screening effect (two-level designs).
#[derive(Debug, Clone, Serialize)]
pub struct Effect {
    /// Factor.
    pub factor: String,
    /// Effect = mean at +1 - mean at -1 = 2 x coded coefficient.
    pub effect: f64,
    /// Partial sum of squares.
    pub ss: f64,
    /// Percent of the total (corrected) sum of squares.
    pub contribution_percent: f64,
    /// Rank by sum of squares among the real factors (1 = largest); None for dummies.
    pub rank: Option<usize>,
    /// p value against the residual (dummies and curvature pooled).
    pub p: Option<f64>,
    /// True for a dummy (virtual) factor.
    pub dummy: bool,
}

/// Coefficient in actual units.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ActualCoefficient {
    /// Term name.
    pub term: String,
    /// Coefficient multiplying the term in actual units.
    pub estimate: f64,
}

/// Everything `doe optimize` needs to predict: the model in coded units plus its ranges.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SavedModel {
    /// Response name.
    pub response: String,
    /// Factor names.
    pub factors: Vec<String>,
    /// Ranges (low, high) per factor, actual units, when known.
    pub ranges: Option<Vec<(f64, f64)>>,
    /// Term exponents, in coefficient order.
    pub terms: Vec<Term>,
    /// Term names.
    pub term_names: Vec<String>,
    /// Coded coefficients.
    pub coefficients: Vec<f64>,
    /// Smallest and largest observed response (default desirability limits).
    pub response_range: (f64, f64),
    /// Largest |coded| value of each factor in the design (the design region).
    pub design_extent: Vec<f64>,
}

impl SavedModel {
    /// Check that the file describes a model that can be evaluated: at least one factor,
    /// names unique and non-empty, one coefficient and one name per term, each term with
    /// one exponent per factor (at most 6), finite coefficients, ranges (if any) one
    /// finite low < high per factor, a finite response range low <= high and one
    /// positive finite design extent per factor. Each broken rule is named with its field.
    pub fn check(&self) -> Result<(), DoeError> {
        let k = self.factors.len();
        let bad = |field: &str, rule: String| Err(DoeError::Model(format!("{field}: {rule}")));
        if k == 0 {
            return bad(
                "factors",
                "is empty; a model needs at least one factor".into(),
            );
        }
        for (i, f) in self.factors.iter().enumerate() {
            if f.trim().is_empty() {
                return bad(&format!("factors[{i}]"), "is an empty name".into());
            }
            if self.factors[..i].iter().any(|g| g.eq_ignore_ascii_case(f)) {
                return bad(&format!("factors[{i}]"), format!("{f:?} is used twice"));
            }
        }
        if self.terms.is_empty() {
            return bad("terms", "is empty".into());
        }
        if self.coefficients.len() != self.terms.len() {
            return bad(
                "coefficients",
                format!(
                    "has {} values for {} terms; there must be one per term",
                    self.coefficients.len(),
                    self.terms.len()
                ),
            );
        }
        if self.term_names.len() != self.terms.len() {
            return bad(
                "term_names",
                format!(
                    "has {} names for {} terms; there must be one per term",
                    self.term_names.len(),
                    self.terms.len()
                ),
            );
        }
        for (i, t) in self.terms.iter().enumerate() {
            if t.powers.len() != k {
                return bad(
                    &format!("terms[{i}].powers"),
                    format!("has {} exponents for {k} factors", t.powers.len()),
                );
            }
            if t.degree() > 6 {
                return bad(
                    &format!("terms[{i}].powers"),
                    format!("degree {} is above 6", t.degree()),
                );
            }
            if self.terms[..i].contains(t) {
                return bad(
                    &format!("terms[{i}]"),
                    "is the same term as an earlier one".into(),
                );
            }
        }
        if let Some((i, c)) = self
            .coefficients
            .iter()
            .enumerate()
            .find(|(_, c)| !c.is_finite())
        {
            return bad(&format!("coefficients[{i}]"), format!("{c} is not finite"));
        }
        if let Some(r) = &self.ranges {
            if r.len() != k {
                return bad("ranges", format!("has {} ranges for {k} factors", r.len()));
            }
            for (i, (lo, hi)) in r.iter().enumerate() {
                if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                    return bad(
                        &format!("ranges[{i}]"),
                        format!("[{lo}, {hi}]: needs finite low < high"),
                    );
                }
            }
        }
        let (lo, hi) = self.response_range;
        if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
            return bad(
                "response_range",
                format!("[{lo}, {hi}]: needs finite low <= high"),
            );
        }
        if self.design_extent.len() != k {
            return bad(
                "design_extent",
                format!("has {} values for {k} factors", self.design_extent.len()),
            );
        }
        if let Some((i, e)) = self
            .design_extent
            .iter()
            .enumerate()
            .find(|(_, e)| !(**e > 0.0 && **e <= crate::doe::optimize::MAX_CODED_REGION))
        {
            return bad(
                &format!("design_extent[{i}]"),
                format!(
                    "{e}: must be > 0 and at most {} coded units",
                    crate::doe::optimize::MAX_CODED_REGION
                ),
            );
        }
        Ok(())
    }

    /// Prediction at a coded point.
    pub fn predict(&self, x: &[f64]) -> f64 {
        self.terms
            .iter()
            .zip(&self.coefficients)
            .map(|(t, b)| b * t.eval(x))
            .sum()
    }
}

/// The analysis report. JSON keys read by checks: `coefficients`, `anova`, `r2`, `adj_r2`,
/// `pred_r2`, `adeq_precision`, `cv_percent`, `std_dev`, `mean`.
#[derive(Debug, Clone, Serialize)]
pub struct Analysis {
    /// Response.
    pub response: String,
    /// Factors in the model.
    pub factors: Vec<String>,
    /// Units of the input.
    pub units: Units,
    /// Runs.
    pub n: usize,
    /// Coded coefficients.
    pub coefficients: Vec<Coefficient>,
    /// Actual-unit coefficients (when ranges are known).
    pub coefficients_actual: Option<Vec<ActualCoefficient>>,
    /// ANOVA.
    pub anova: Vec<AnovaRow>,
    /// R^2.
    pub r2: f64,
    /// Adjusted R^2.
    pub adj_r2: Option<f64>,
    /// Predicted R^2.
    pub pred_r2: Option<f64>,
    /// PRESS.
    pub press: Option<f64>,
    /// Adequate precision.
    pub adeq_precision: Option<f64>,
    /// CV %.
    pub cv_percent: Option<f64>,
    /// Standard deviation.
    pub std_dev: Option<f64>,
    /// Mean.
    pub mean: f64,
    /// Screening effects (when every factor has two levels besides centre points).
    pub effects: Option<Vec<Effect>>,
    /// Terms removed by stepwise reduction, in order, with their p when removed.
    pub removed_terms: Vec<(String, f64)>,
    /// Per-run diagnostics.
    pub diagnostics: Vec<RunDiagnostic>,
    /// The model for `doe optimize`.
    pub model: SavedModel,
    /// Coded factor values used (rows), for charts.
    #[serde(skip)]
    pub coded_runs: Vec<Vec<f64>>,
    /// The fit itself.
    #[serde(skip)]
    pub fit: Fit,
}

/// Backward elimination keeping hierarchy: repeatedly drop the term with the largest p
/// above `alpha` among those no other model term contains.
fn stepwise(
    factors: &[String],
    mut terms: Vec<Term>,
    x: &[Vec<f64>],
    y: &[f64],
    alpha: f64,
) -> Result<(Fit, Vec<(String, f64)>), DoeError> {
    let mut removed = Vec::new();
    loop {
        let f = fit(factors, &terms, x, y)?;
        let mut worst: Option<(usize, f64)> = None;
        for j in 1..terms.len() {
            let contained = terms
                .iter()
                .enumerate()
                .any(|(k, t)| k != j && t != &terms[j] && t.contains(&terms[j]));
            if contained {
                continue;
            }
            if let Some(p) = f.coefficients[j].p {
                if p > alpha && worst.is_none_or(|(_, wp)| p > wp) {
                    worst = Some((j, p));
                }
            }
        }
        match worst {
            Some((j, p)) if terms.len() > 2 => {
                removed.push((terms[j].name(factors), p));
                terms.remove(j);
            }
            _ => return Ok((f, removed)),
        }
    }
}

/// Multiply out the coded model into actual units: x_coded = (X - m) / h.
fn to_actual(terms: &[Term], coefs: &[f64], ranges: &[(f64, f64)]) -> Vec<(Vec<u32>, f64)> {
    let k = ranges.len();
    let mut poly: BTreeMap<Vec<u32>, f64> = BTreeMap::new();
    for (t, b) in terms.iter().zip(coefs) {
        // Start with the constant b and multiply by (a X_i + c)^p for each factor.
        let mut acc: BTreeMap<Vec<u32>, f64> = BTreeMap::from([(vec![0; k], *b)]);
        for (i, &p) in t.powers.iter().enumerate() {
            let (lo, hi) = ranges[i];
            let (a, c) = (2.0 / (hi - lo), -(lo + hi) / (hi - lo));
            for _ in 0..p {
                let mut next = BTreeMap::new();
                for (pw, v) in &acc {
                    let mut up = pw.clone();
                    up[i] += 1;
                    *next.entry(up).or_insert(0.0) += v * a;
                    *next.entry(pw.clone()).or_insert(0.0) += v * c;
                }
                acc = next;
            }
        }
        for (pw, v) in acc {
            *poly.entry(pw).or_insert(0.0) += v;
        }
    }
    poly.into_iter().collect()
}

/// Run an analysis of `table`.
pub fn analyze(table: &Table, req: &AnalysisRequest) -> Result<Analysis, DoeError> {
    let non_meta: Vec<&String> = table
        .names
        .iter()
        .filter(|n| !META_COLUMNS.contains(&n.to_lowercase().as_str()))
        .collect();
    let response = match &req.response {
        Some(r) => r.clone(),
        None => non_meta
            .last()
            .map(|s| s.to_string())
            .ok_or_else(|| DoeError::Data("no numeric columns".into()))?,
    };
    let ri = table.col(&response)?;
    for d in &req.dummies {
        table.col(d)?;
    }
    let factors: Vec<String> = match &req.factors {
        Some(f) => f.clone(),
        None => non_meta
            .iter()
            .filter(|n| **n != &response && !req.dummies.contains(n))
            .map(|s| s.to_string())
            .collect(),
    };
    if factors.is_empty() {
        return Err(DoeError::Data("no factor columns".into()));
    }
    if factors.contains(&response) {
        return Err(DoeError::Data(format!(
            "column {response:?} cannot be both a factor and the response"
        )));
    }
    let fi: Vec<usize> = factors
        .iter()
        .map(|f| table.col(f))
        .collect::<Result<_, _>>()?;
    let y: Vec<f64> = table.rows.iter().map(|r| r[ri]).collect();
    let raw: Vec<Vec<f64>> = table
        .rows
        .iter()
        .map(|r| fi.iter().map(|&c| r[c]).collect())
        .collect();

    // Ranges: given, or (actual data) the min/max of each column.
    let mut ranges: Option<Vec<(f64, f64)>> = None;
    if !req.ranges.is_empty() || req.units == Units::Actual {
        let mut v = Vec::new();
        for (j, f) in factors.iter().enumerate() {
            let r = match req.ranges.get(f) {
                Some(r) => *r,
                None if req.units == Units::Actual => {
                    let lo = raw.iter().map(|r| r[j]).fold(f64::INFINITY, f64::min);
                    let hi = raw.iter().map(|r| r[j]).fold(f64::NEG_INFINITY, f64::max);
                    (lo, hi)
                }
                None => {
                    return Err(DoeError::Data(format!(
                        "--ranges gives some factors but not {f:?}: give all or none"
                    )));
                }
            };
            if r.0.partial_cmp(&r.1) != Some(std::cmp::Ordering::Less) {
                return Err(DoeError::Data(format!(
                    "range of {f:?} = {}:{}: low must be below high",
                    r.0, r.1
                )));
            }
            v.push(r);
        }
        ranges = Some(v);
    }
    let x: Vec<Vec<f64>> = match (req.units, &ranges) {
        (Units::Actual, Some(rg)) => raw
            .iter()
            .map(|r| {
                r.iter()
                    .zip(rg)
                    .map(|(v, (lo, hi))| actual_to_coded(*v, *lo, *hi))
                    .collect()
            })
            .collect(),
        _ => raw.clone(),
    };

    let terms = build_terms(&req.model, &factors)?;
    let (f, removed) = match req.stepwise_alpha {
        Some(a) => stepwise(&factors, terms, &x, &y, a)?,
        None => (fit(&factors, &terms, &x, &y)?, Vec::new()),
    };

    // Screening effects: every factor at exactly two levels (+-c) apart from centre points.
    let two_level = (0..factors.len()).all(|j| {
        let mut lv: Vec<f64> = x.iter().map(|r| r[j]).filter(|v| v.abs() > 1e-9).collect();
        lv.sort_by(f64::total_cmp);
        lv.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
        lv.len() == 2 && (lv[0] + lv[1]).abs() < 1e-9
    });
    let sst = f.anova_row("Total").map(|r| r.ss).unwrap_or(f64::NAN);
    let effects = two_level.then(|| {
        let mut e: Vec<Effect> = f
            .terms
            .iter()
            .enumerate()
            .filter(|(_, t)| t.degree() == 1)
            .map(|(j, t)| {
                let name = t.name(&factors);
                let level = x
                    .iter()
                    .map(|r| r[t.powers.iter().position(|p| *p == 1).unwrap()].abs())
                    .fold(0.0, f64::max);
                let ss = f.anova_row(&name).map(|r| r.ss).unwrap_or(0.0);
                Effect {
                    factor: name,
                    effect: 2.0 * level * f.coefficients[j].estimate,
                    ss,
                    contribution_percent: 100.0 * ss / sst,
                    rank: None,
                    p: f.coefficients[j].p,
                    dummy: false,
                }
            })
            .collect();
        // Dummy columns: contrast estimates (valid for the orthogonal two-level designs).
        for d in &req.dummies {
            let c = table.col(d).expect("checked");
            let xs: Vec<f64> = table.rows.iter().map(|r| r[c]).collect();
            let sxx: f64 = xs.iter().map(|v| v * v).sum();
            let b = xs.iter().zip(&y).map(|(a, b)| a * b).sum::<f64>() / sxx;
            let ss = b * b * sxx;
            let level = xs.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            e.push(Effect {
                factor: d.clone(),
                effect: 2.0 * level * b,
                ss,
                contribution_percent: 100.0 * ss / sst,
                rank: None,
                p: None,
                dummy: true,
            });
        }
        let mut order: Vec<usize> = (0..e.len()).filter(|&i| !e[i].dummy).collect();
        order.sort_by(|&a, &b| e[b].ss.total_cmp(&e[a].ss));
        for (r, &i) in order.iter().enumerate() {
            e[i].rank = Some(r + 1);
        }
        e
    });

    let coefficients_actual = ranges.as_ref().map(|rg| {
        to_actual(
            &f.terms,
            &f.coefficients
                .iter()
                .map(|c| c.estimate)
                .collect::<Vec<_>>(),
            rg,
        )
        .into_iter()
        .map(|(pw, v)| ActualCoefficient {
            term: Term { powers: pw }.name(&factors),
            estimate: v,
        })
        .collect::<Vec<_>>()
    });
    // Order actual coefficients like the coded ones where the term exists in both.
    let coefficients_actual = coefficients_actual.map(|mut v| {
        let pos = |n: &str| {
            f.coefficients
                .iter()
                .position(|c| c.term == n)
                .unwrap_or(usize::MAX)
        };
        v.sort_by_key(|c| pos(&c.term));
        v
    });

    let ymin = y.iter().cloned().fold(f64::INFINITY, f64::min);
    let ymax = y.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let extent: Vec<f64> = (0..factors.len())
        .map(|j| x.iter().map(|r| r[j].abs()).fold(0.0, f64::max))
        .collect();
    let model = SavedModel {
        response: response.clone(),
        factors: factors.clone(),
        ranges: ranges.clone(),
        terms: f.terms.clone(),
        term_names: f.terms.iter().map(|t| t.name(&factors)).collect(),
        coefficients: f.coefficients.iter().map(|c| c.estimate).collect(),
        response_range: (ymin, ymax),
        design_extent: extent,
    };
    Ok(Analysis {
        response,
        factors,
        units: req.units,
        n: f.n,
        coefficients: f.coefficients.clone(),
        coefficients_actual,
        anova: f.anova.clone(),
        r2: f.r2,
        adj_r2: f.adj_r2,
        pred_r2: f.pred_r2,
        press: f.press,
        adeq_precision: f.adeq_precision,
        cv_percent: f.cv_percent,
        std_dev: f.std_dev,
        mean: f.mean,
        effects,
        removed_terms: removed,
        diagnostics: f.diagnostics.clone(),
        model,
        coded_runs: x,
        fit: f,
    })
}

fn fmt_opt(v: Option<f64>, prec: usize) -> String {
    match v {
        Some(x) => format!("{x:.prec$}"),
        None => "-".into(),
    }
}

fn fmt_p(v: Option<f64>) -> String {
    match v {
        Some(p) if p < 1e-4 => "< 0.0001".into(),
        Some(p) => format!("{p:.4}"),
        None => "-".into(),
    }
}

impl Analysis {
    /// The model's p value (the ANOVA's `Model` row), when defined.
    pub fn model_p(&self) -> Option<f64> {
        self.anova
            .iter()
            .find(|r| r.source == "Model")
            .and_then(|r| r.p)
    }

    /// The pure-error standard deviation of one run (sqrt of the ANOVA's `Pure Error`
    /// mean square), when the design has replicated points.
    pub fn pure_error_sd(&self) -> Option<f64> {
        self.anova
            .iter()
            .find(|r| r.source == "Pure Error")
            .and_then(|r| r.ms)
            .map(f64::sqrt)
    }

    /// The 95 % prediction interval of the mean of `runs` new runs at coded point `x`:
    /// yhat +- t(0.975, df_res) sqrt(MSE (1/runs + f(x)' (X'X)^-1 f(x))), with f(x) the
    /// model's terms at x. None when the residual has no degrees of freedom.
    pub fn prediction_interval(&self, x: &[f64], runs: usize) -> Option<(f64, f64)> {
        use statrs::distribution::{ContinuousCDF, StudentsT};
        let mse = self.fit.mse?;
        if self.fit.df_residual == 0 || runs == 0 || x.len() != self.factors.len() {
            return None;
        }
        let f: Vec<f64> = self.fit.terms.iter().map(|t| t.eval(x)).collect();
        let lev: f64 = (0..f.len())
            .map(|i| {
                (0..f.len())
                    .map(|j| f[i] * self.fit.xtx_inv[i][j] * f[j])
                    .sum::<f64>()
            })
            .sum();
        let t = StudentsT::new(0.0, 1.0, self.fit.df_residual as f64)
            .ok()?
            .inverse_cdf(0.975);
        let y = self.model.predict(x);
        let half = t * (mse * (1.0 / runs as f64 + lev)).sqrt();
        Some((y - half, y + half))
    }

    /// The report as terminal tables.
    pub fn to_text(&self) -> String {
        let mut s = String::new();
        s.push_str(&format!(
            "Response {} ({} runs), factors {} ({:?} units)\n\n",
            self.response,
            self.n,
            self.factors.join(", "),
            self.units
        ));
        if let Some(eff) = &self.effects {
            s.push_str("Screening effects (effect = mean(+) - mean(-); SS partial; rank by SS)\n");
            s.push_str(&format!(
                "{:<10} {:>10} {:>10} {:>9} {:>5} {:>9}\n",
                "factor", "effect", "SS", "contrib%", "rank", "p"
            ));
            for e in eff {
                s.push_str(&format!(
                    "{:<10} {:>10.4} {:>10.4} {:>9.2} {:>5} {:>9}\n",
                    if e.dummy {
                        format!("{} (dummy)", e.factor)
                    } else {
                        e.factor.clone()
                    },
                    e.effect,
                    e.ss,
                    e.contribution_percent,
                    e.rank.map(|r| r.to_string()).unwrap_or_else(|| "-".into()),
                    fmt_p(e.p)
                ));
            }
            s.push('\n');
        }
        s.push_str("ANOVA (partial sums of squares)\n");
        s.push_str(&format!(
            "{:<12} {:>12} {:>4} {:>12} {:>10} {:>9}\n",
            "source", "SS", "df", "MS", "F", "p"
        ));
        for r in &self.anova {
            s.push_str(&format!(
                "{:<12} {:>12.4} {:>4} {:>12} {:>10} {:>9}{}\n",
                r.source,
                r.ss,
                r.df,
                fmt_opt(r.ms, 4),
                fmt_opt(r.f, 2),
                fmt_p(r.p),
                r.note
                    .as_ref()
                    .map(|n| format!("  ({n})"))
                    .unwrap_or_default()
            ));
        }
        s.push_str(&format!(
            "\nStd dev {}  Mean {:.4}  CV% {}  R^2 {:.4}  Adj R^2 {}  Pred R^2 {}  Adeq precision {}  PRESS {}\n\n",
            fmt_opt(self.std_dev, 4),
            self.mean,
            fmt_opt(self.cv_percent, 2),
            self.r2,
            fmt_opt(self.adj_r2, 4),
            fmt_opt(self.pred_r2, 4),
            fmt_opt(self.adeq_precision, 3),
            fmt_opt(self.press, 4)
        ));
        s.push_str("Coefficients (coded)\n");
        s.push_str(&format!(
            "{:<12} {:>11} {:>10} {:>9} {:>9} {:>22}\n",
            "term", "estimate", "std err", "t", "p", "95% CI"
        ));
        for c in &self.coefficients {
            s.push_str(&format!(
                "{:<12} {:>11.5} {:>10} {:>9} {:>9} {:>22}\n",
                c.term,
                c.estimate,
                fmt_opt(c.std_error, 5),
                fmt_opt(c.t, 3),
                fmt_p(c.p),
                match (c.ci95_low, c.ci95_high) {
                    (Some(a), Some(b)) => format!("[{a:.4}, {b:.4}]"),
                    _ => "-".into(),
                }
            ));
        }
        if let Some(act) = &self.coefficients_actual {
            s.push_str("\nCoefficients (actual units)\n");
            for c in act {
                s.push_str(&format!("{:<12} {:>14.6}\n", c.term, c.estimate));
            }
        }
        if !self.removed_terms.is_empty() {
            s.push_str("\nStepwise (hierarchical backward elimination) removed: ");
            s.push_str(
                &self
                    .removed_terms
                    .iter()
                    .map(|(t, p)| format!("{t} (p {p:.4})"))
                    .collect::<Vec<_>>()
                    .join(", "),
            );
            s.push('\n');
        }
        let eq = self
            .coefficients
            .iter()
            .map(|c| {
                if c.term == "Intercept" {
                    format!("{:.4}", c.estimate)
                } else {
                    format!("{:+.4} {}", c.estimate, c.term)
                }
            })
            .collect::<Vec<_>>()
            .join(" ");
        s.push_str(&format!("\n{} = {}   (coded)\n", self.response, eq));
        s
    }
}
