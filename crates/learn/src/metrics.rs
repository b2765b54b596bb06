//! A flat `name → value` record with stable metric names (CleanRL style:
//! `charts/success_rate`, `eval/success_rate`, `losses/td`, …).

use std::borrow::Cow;
use std::collections::BTreeMap;

/// Metrics of one update or episode.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Metrics(pub BTreeMap<Cow<'static, str>, f64>);

impl Metrics {
    /// Sets `name` to `value`.
    pub fn set(&mut self, name: &'static str, value: f64) {
        self.0.insert(Cow::Borrowed(name), value);
    }
    /// The value of `name`, if set.
    pub fn get(&self, name: &str) -> Option<f64> {
        self.0.get(name).copied()
    }
}
