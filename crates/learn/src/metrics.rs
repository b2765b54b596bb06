//! A flat `name → value` record with stable metric names (CleanRL style:
//! `charts/success_rate`, `eval/success_rate`, `losses/td`, …).

use std::collections::BTreeMap;

/// Metrics of one update or episode.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Metrics(pub BTreeMap<&'static str, f64>);

impl Metrics {
    /// Sets `name` to `value`.
    pub fn set(&mut self, name: &'static str, value: f64) {
        self.0.insert(name, value);
    }
    /// The value of `name`, if set.
    pub fn get(&self, name: &str) -> Option<f64> {
        self.0.get(name).copied()
    }
}
