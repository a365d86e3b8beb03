//! Errors of the benchmark.

use thiserror::Error;

/// What can go wrong in a benchmark run.
#[derive(Debug, Error)]
pub enum BenchError {
    /// A scenario file is unreadable or malformed.
    #[error("scenario: {0}")]
    Scenario(String),
    /// A file could not be read or written.
    #[error("{0}")]
    Io(String),
    /// The ground-truth simulator refused a scenario.
    #[error("ground truth of {scenario}: {message}")]
    Truth {
        /// The scenario.
        scenario: String,
        /// The simulator's error.
        message: String,
    },
    /// The reconstruction refused its input.
    #[error("reconstruction of {scenario}: {message}")]
    Reconstruct {
        /// The scenario.
        scenario: String,
        /// The reconstruction's error.
        message: String,
    },
    /// The scipy peer could not be installed or run, or returned something malformed.
    #[error("peer: {0}")]
    Peer(String),
    /// The plot could not be drawn.
    #[error("plot: {0}")]
    Plot(String),
}

impl BenchError {
    pub(crate) fn truth(scenario: &str, e: impl std::fmt::Display) -> Self {
        BenchError::Truth {
            scenario: scenario.to_string(),
            message: e.to_string(),
        }
    }

    pub(crate) fn reconstruct(scenario: &str, e: impl std::fmt::Display) -> Self {
        BenchError::Reconstruct {
            scenario: scenario.to_string(),
            message: e.to_string(),
        }
    }
}

/// The benchmark's result type.
pub type Result<T> = std::result::Result<T, BenchError>;
