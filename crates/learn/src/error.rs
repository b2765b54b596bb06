//! Errors of the learning crate.

use thiserror::Error;

/// What can go wrong when configuring or running training.
#[derive(Debug, Error)]
pub enum LearnError {
    /// A configuration value is out of range.
    #[error("invalid value for `{field}`: {value} (allowed: {allowed})")]
    InvalidConfig {
        /// The key.
        field: String,
        /// The value given.
        value: String,
        /// What is accepted.
        allowed: String,
    },
    /// A config file could not be parsed.
    #[error("cannot parse training config: {0}")]
    Parse(String),
    /// The environment refused something.
    #[error(transparent)]
    Env(#[from] roundup_env::EnvError),
    /// Reading or writing the run directory failed.
    #[error("{path}: {source}")]
    Io {
        /// The file or directory.
        path: String,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A checkpoint or run directory is not what was expected.
    #[error("bad run directory {path}: {detail}")]
    BadRun {
        /// The directory.
        path: String,
        /// What is wrong.
        detail: String,
    },
    /// A packed replay (`checkpoint/replay.pack`) is damaged or does not rebuild exactly.
    #[error("replay pack: {0}")]
    BadPack(String),
    /// Training was stopped before its last episode.
    #[error("training stopped after episode {episode}; continue it with `roundup train --resume {run_dir}`")]
    Interrupted {
        /// The run directory.
        run_dir: String,
        /// Episodes finished.
        episode: usize,
    },
}

/// The error of a run-directory file that is not what it should be.
pub(crate) fn bad_run(path: &std::path::Path, detail: String) -> LearnError {
    LearnError::BadRun {
        path: path.display().to_string(),
        detail,
    }
}

/// Shorthand.
pub type Result<T> = std::result::Result<T, LearnError>;
