//! Errors of the simulator crate.

use thiserror::Error;

/// Everything that can go wrong when building or driving an environment.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum EnvError {
    /// A configuration value is outside what the simulator accepts.
    #[error("invalid value for `{field}`: {value} (allowed: {allowed})")]
    InvalidConfig {
        /// Dotted path of the offending key, e.g. `target.max_speed`.
        field: String,
        /// The value that was given, as text.
        value: String,
        /// What would have been accepted.
        allowed: String,
    },
    /// A scenario TOML file could not be parsed (syntax, types or unknown keys).
    #[error("cannot parse scenario: {0}")]
    Parse(String),
    /// No scenario is registered under this id.
    #[error("unknown scenario `{id}` (registered: {known})")]
    UnknownScenario {
        /// The id that was asked for.
        id: String,
        /// Comma-separated registered ids.
        known: String,
    },
    /// Rejection sampling could not place the entities of a reset.
    #[error("cannot place {what} after {tries} tries: the arena is too crowded for these counts and clearances")]
    Placement {
        /// Which kind of entity could not be placed.
        what: &'static str,
        /// How many samples were tried.
        tries: usize,
    },
    /// An action vector had the wrong length or an action index out of range.
    #[error("invalid action for {who}: {detail}")]
    InvalidAction {
        /// `uav`, `target`, `adversary` or `good`.
        who: &'static str,
        /// What exactly was wrong.
        detail: String,
    },
    /// `step` was called after the episode ended without a `reset`.
    #[error("step called on a finished episode: call reset first")]
    EpisodeOver,
}

/// Shorthand for results of this crate.
pub type Result<T> = std::result::Result<T, EnvError>;

pub(crate) fn invalid(field: &str, value: impl std::fmt::Display, allowed: &str) -> EnvError {
    EnvError::InvalidConfig {
        field: field.to_string(),
        value: value.to_string(),
        allowed: allowed.to_string(),
    }
}
