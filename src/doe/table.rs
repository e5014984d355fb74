//! A numeric table of runs read from CSV (the input of `doe analyze`), with the row and
//! column of every refused cell.

use super::DoeError;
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

    pub(super) fn col(&self, name: &str) -> Result<usize, DoeError> {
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
