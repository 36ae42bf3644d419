//! The crate's error type.

use std::fmt;
use std::path::PathBuf;

use crate::Eye;

/// Where in the input a problem sits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Location {
    /// A 1-based line of a CSV file (the header is line 1).
    Line(u64),
    /// A 0-based sample index of an in-memory trajectory.
    Sample(usize),
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Location::Line(l) => write!(f, "line {l}"),
            Location::Sample(s) => write!(f, "sample {s}"),
        }
    }
}

/// Everything that can go wrong reading a trajectory or writing an analysis.
#[derive(Debug, thiserror::Error)]
pub enum AnalysisError {
    /// A file or directory could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The CSV itself is malformed (e.g. a row with the wrong number of fields).
    #[error("CSV{}: {message}", line.map_or_else(String::new, |l| format!(" line {l}")))]
    Csv {
        /// The 1-based file line, when known.
        line: Option<u64>,
        /// What the CSV reader reported.
        message: String,
    },
    /// A required column is not in the header.
    #[error("missing column `{column}`")]
    MissingColumn {
        /// The column's name.
        column: String,
    },
    /// A value does not parse as a number.
    #[error("{location}, column `{column}`: `{value}` is not a number")]
    Unparsable {
        /// Where.
        location: Location,
        /// The column's name.
        column: String,
        /// The text found.
        value: String,
    },
    /// A value is NaN or infinite.
    #[error("{location}, column `{column}`: non-finite value {value}")]
    NonFinite {
        /// Where.
        location: Location,
        /// The column's name.
        column: String,
        /// The value found.
        value: f64,
    },
    /// Time does not strictly increase from one row to the next.
    #[error("{location}: time {time_s} s does not follow the previous {previous_s} s (time must strictly increase)")]
    TimeNotIncreasing {
        /// Where the later of the two rows sits.
        location: Location,
        /// The previous row's time (s).
        previous_s: f64,
        /// This row's time (s).
        time_s: f64,
    },
    /// Fewer rows than the analysis needs.
    #[error("{rows} rows: at least 3 are needed")]
    TooFewRows {
        /// How many rows there are.
        rows: usize,
    },
    /// Per-sample vectors of an in-memory trajectory differ in length.
    #[error("`{what}` has {found} samples, `time` has {expected}")]
    LengthMismatch {
        /// Which vector.
        what: String,
        /// The number of time samples.
        expected: usize,
        /// The vector's length.
        found: usize,
    },
    /// The point of gaze coincides with the eye centre, so there is no gaze direction.
    #[error("{location}: the {eye} eye's point of gaze coincides with its centre")]
    DegenerateGaze {
        /// Which eye.
        eye: Eye,
        /// Where.
        location: Location,
    },
    /// An analysis parameter is out of range.
    #[error("invalid parameter `{name}`: {why}")]
    InvalidParameter {
        /// The parameter's name.
        name: &'static str,
        /// What is wrong with it.
        why: String,
    },
    /// The output path exists and is not a directory.
    #[error("{}: exists and is not a directory", path.display())]
    NotADirectory {
        /// The output path.
        path: PathBuf,
    },
    /// A figure could not be drawn.
    #[error("drawing {file}: {message}")]
    Plot {
        /// The figure's file name.
        file: String,
        /// What the plotting library reported.
        message: String,
    },
    /// A result could not be serialised.
    #[error("serialising {file}: {source}")]
    Json {
        /// The JSON file's name.
        file: String,
        /// The underlying error.
        source: serde_json::Error,
    },
}

impl AnalysisError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        AnalysisError::Io {
            path: path.into(),
            source,
        }
    }
}
