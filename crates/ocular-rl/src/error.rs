//! The crate's error type.

use thiserror::Error;

/// The errors of ocular-rl: files, tensors, configurations and
/// observations of every part (policies, replay, checkpoints, training).
#[derive(Debug, Error)]
pub enum RlError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// Path.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
    /// The safetensors data is malformed.
    #[error("invalid safetensors: {0}")]
    Format(String),
    /// A tensor is missing or has the wrong shape or type.
    #[error("tensor {name}: {why}")]
    Tensor {
        /// Tensor name.
        name: String,
        /// What is wrong.
        why: String,
    },
    /// A configuration value is out of range.
    #[error("invalid configuration: {0}")]
    Config(String),
    /// The observation has the wrong length or is not finite.
    #[error("observation has the wrong length or a value that is not finite")]
    Observation,
}
