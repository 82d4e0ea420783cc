//! What can go wrong, one line each, naming the file.

use std::path::PathBuf;

/// Why a figure could not be drawn or its data read.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// A log, CSV or `.hgrm` file that cannot be read or makes no sense.
    #[error("{path}: {reason}")]
    Read {
        /// The file or directory.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// A figure file (or its directory) that cannot be written.
    #[error("{path}: {reason}")]
    Write {
        /// The file or directory.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// A series whose columns do not line up with its time column.
    #[error("series {label}: {reason}")]
    Data {
        /// The series' label.
        label: String,
        /// Why.
        reason: String,
    },
    /// No usable font for the labels.
    #[error("{0}")]
    Font(String),
}

impl PlotError {
    pub(crate) fn read(path: impl Into<PathBuf>, reason: impl ToString) -> Self {
        Self::Read {
            path: path.into(),
            reason: reason.to_string(),
        }
    }

    pub(crate) fn write(path: impl Into<PathBuf>, reason: impl ToString) -> Self {
        Self::Write {
            path: path.into(),
            reason: reason.to_string(),
        }
    }
}
