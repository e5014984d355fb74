//! Design of experiments and response-surface statistics, pure host code: designs
//! ([`design`]), model terms ([`model`]), least squares with ANOVA ([`fit`]), the analysis
//! of a CSV of runs ([`table`], [`analysis`], [`saved_model`]), desirability optimisation ([`optimize`]) and charts
//! ([`charts`]). Reproduces the paper's Tables 9 and 13 and Eq. 5 (see `tests/doe_paper.rs`).

pub mod analysis;
pub mod batch;
pub mod charts;
pub mod design;
pub mod fit;
pub mod gp;
pub mod mcmc;
pub mod model;
pub mod optimize;
pub mod saved_model;
pub mod table;

/// Why a design, an analysis or an optimisation was refused.
#[derive(Debug, thiserror::Error)]
pub enum DoeError {
    /// A design request is impossible.
    #[error("{0}")]
    Design(String),
    /// A model specification is wrong.
    #[error("model: {0}")]
    Model(String),
    /// The data cannot support the model (too few runs, constant response...).
    #[error("{0}")]
    Data(String),
    /// A CSV cell or header is wrong: row (1-based, header = 1), column, reason.
    #[error("{file}: row {row}{}: {reason}", if column.is_empty() { String::new() } else { format!(", column {column:?}") })]
    Csv {
        /// File name.
        file: String,
        /// 1-based line number (the header is row 1).
        row: usize,
        /// Column name.
        column: String,
        /// What is wrong.
        reason: String,
    },
    /// Aliased (linearly dependent) model terms.
    #[error("singular design: {0}")]
    Singular(String),
    /// Writing a file failed (exit 1).
    #[error("{0}")]
    Io(String),
    /// An input file cannot be read: missing, not a regular file, too large, not text
    /// (bad input, exit 2).
    #[error("{0}")]
    Read(String),
}
