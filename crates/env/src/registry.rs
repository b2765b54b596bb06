//! Registered scenarios under versioned ids (JaxMARL style). Bump the version suffix
//! whenever dynamics, observations or rewards of a scenario change.

use crate::config::{PinProfile, ScenarioConfig, SuccessOn, TargetStrategy};
use crate::error::{EnvError, Result};
use crate::mpe_tag::MpeTagConfig;

/// A registered scenario: either a roundup world or the MPE `simple_tag` reproduction.
#[derive(Debug, Clone, PartialEq)]
#[allow(clippy::large_enum_variant)] // built once per run; boxing would only add noise
pub enum Scenario {
    /// A roundup world (paper §5.1).
    Roundup(ScenarioConfig),
    /// MPE `simple_tag` (predator–prey), reproducing `mpe2` 1.1.1.
    MpeTag(MpeTagConfig),
}

/// The scenario every command, `TrainConfig` and `scripts/reproduce.sh` use unless told
/// otherwise (docs/env.md, "Reward versions").
pub const DEFAULT_SCENARIO: &str = "s2-simple-v4";

/// Ids and one-line descriptions of every registered scenario.
pub const SCENARIOS: [(&str, &str); 19] = [
    ("s2-simple-v0", "6 UAVs, 2 targets, 2 obstacles; simple (flee) escape. The paper's main scenario, its reward as written (R_succ once, when all are rounded up)."),
    ("s2-complex-v0", "6 UAVs, 2 targets, 2 obstacles; randomized escape (the paper's 'complicated' scenario), paper reward."),
    ("s3-simple-v0", "9 UAVs, 3 targets, 3 obstacles; simple escape, paper reward."),
    ("s2-simple-v1", "s2-simple-v0 with R_succ paid at each target's roundup (docs/env.md, reward versions)."),
    ("s2-complex-v1", "s2-complex-v0 with R_succ paid at each target's roundup."),
    ("s3-simple-v1", "s3-simple-v0 with R_succ paid at each target's roundup."),
    ("s2-simple-v2", "s2-simple-v1 without the boundary penalty R_cross (the arena's walls hold the UAVs in) (docs/env.md, reward versions)."),
    ("s2-complex-v2", "s2-complex-v1 without the boundary penalty R_cross."),
    ("s3-simple-v2", "s3-simple-v1 without the boundary penalty R_cross."),
    ("s2-simple-v3", "s2-simple-v2 with no proximity bonus R_round near a target pressed against a wall (within 0.05), where no roundup is possible (docs/env.md, reward versions)."),
    ("s2-complex-v3", "s2-complex-v2 with no R_round near a target within 0.05 of a wall."),
    ("s3-simple-v3", "s3-simple-v2 with no R_round near a target within 0.05 of a wall."),
    ("s2-simple-v4", "s2-simple-v3 with a charge of 1 per step to every UAV within 0.75 of a target pinned to a wall; the default (docs/env.md, reward versions)."),
    ("s2-complex-v4", "s2-complex-v3 with the charge at a pinned target (1 per step within 0.75)."),
    ("s3-simple-v4", "s3-simple-v3 with the charge at a pinned target (1 per step within 0.75)."),
    ("s2-simple-v5", "s2-simple-v4 with the charge graded: 2·(1 − d/0.75) per step at distance d from the pinned target, so every step away pays (docs/env.md, reward versions)."),
    ("s2-complex-v5", "s2-complex-v4 with the graded charge at a pinned target (2·(1 − d/0.75))."),
    ("s3-simple-v5", "s3-simple-v4 with the graded charge at a pinned target (2·(1 − d/0.75))."),
    ("mpe-tag-v0", "MPE simple_tag: 3 adversaries, 1 good agent, 2 obstacles (mpe2 1.1.1 physics, rewards, observations)."),
];

/// `reward.round_wall_margin` of the `-v3` scenarios.
pub const WALL_MARGIN_V3: f64 = 0.05;

/// `reward.pin_penalty` and `reward.pin_reach` of the `-v4` scenarios.
pub const PIN_V4: (f64, f64) = (1.0, 0.75);

/// `reward.pin_penalty` of the `-v5` scenarios (their `reward.pin_profile` is linear; the
/// reach stays that of `-v4`).
pub const PIN_PENALTY_V5: f64 = 2.0;

/// A reward version: its id suffix, the suffix it builds on, and its one change.
type Version = (&'static str, &'static str, fn(&mut ScenarioConfig));

/// The scenario registered under `id`.
pub fn scenario(id: &str) -> Result<Scenario> {
    // Each version is the one before it with one reward change (docs/env.md, "Reward
    // versions"; the measurements in results/learnability.md):
    // `-v1`: R_succ paid at every capture (the `-v0` task: dynamics, ranges, roundup test,
    //   time limit);
    // `-v2`: no boundary penalty of eq. 38: the walls (spec A6) keep the UAVs in, and the
    //   penalty billed the wall-side flank that rounding up a target near a wall needs;
    // `-v3`: no proximity bonus of eq. 41 near a target within 0.05 of a wall: it cannot be
    //   strictly inside the hull of UAVs in the arena, and the bonus paid teams to keep it
    //   pinned there;
    // `-v4`: a charge of 1 per step to every UAV within 0.75 of a target pinned within that
    //   margin: the UAVs hold it there (it flees from every UAV within 0.5), and backing off,
    //   which frees it, lies beyond the horizon of γ = 0.9 without it;
    // `-v5`: that charge graded, `2·(1 − d/0.75)`: a flat charge bills every step away
    //   (R_dist) until the UAV is past the reach, a local optimum for a learner that
    //   follows its critic's action gradient; the graded one pays each step away at once.
    let versions: [Version; 5] = [
        ("-v5", "-v4", |c| {
            c.reward.pin_penalty = PIN_PENALTY_V5;
            c.reward.pin_profile = PinProfile::Linear;
        }),
        ("-v4", "-v3", |c| {
            (c.reward.pin_penalty, c.reward.pin_reach) = PIN_V4;
        }),
        ("-v3", "-v2", |c| {
            c.reward.round_wall_margin = WALL_MARGIN_V3
        }),
        ("-v2", "-v1", |c| c.reward.boundary_scale = 0.0),
        ("-v1", "-v0", |c| c.reward.success_on = SuccessOn::Each),
    ];
    for (suffix, previous, change) in versions {
        if let Some(base) = id.strip_suffix(suffix) {
            if let Ok(Scenario::Roundup(mut c)) = scenario(&format!("{base}{previous}")) {
                c.id = id.into();
                change(&mut c);
                return Ok(Scenario::Roundup(c));
            }
        }
    }
    let base = ScenarioConfig::default();
    let s = match id {
        "s2-simple-v0" => Scenario::Roundup(ScenarioConfig {
            id: id.into(),
            ..base
        }),
        "s2-complex-v0" => {
            let mut c = ScenarioConfig {
                id: id.into(),
                ..base
            };
            c.target.strategy = TargetStrategy::Randomized;
            Scenario::Roundup(c)
        }
        "s3-simple-v0" => Scenario::Roundup(ScenarioConfig {
            id: id.into(),
            uavs: 9,
            targets: 3,
            obstacles: 3,
            ..base
        }),
        "mpe-tag-v0" => Scenario::MpeTag(MpeTagConfig::default()),
        _ => {
            return Err(EnvError::UnknownScenario {
                id: id.into(),
                known: SCENARIOS.iter().map(|s| s.0).collect::<Vec<_>>().join(", "),
            })
        }
    };
    Ok(s)
}

/// Refuses a scenario that carries a registered id with other values (a file or
/// `--scenario-set` overrides that kept the id): its runs would be named, pooled and
/// tabled as the registered scenario's.
pub fn check_registered_values(cfg: &ScenarioConfig) -> Result<()> {
    match scenario(&cfg.id) {
        Ok(Scenario::Roundup(registered)) if registered != *cfg => Err(EnvError::InvalidConfig {
            field: "id".into(),
            value: format!("{:?}", cfg.id),
            allowed: format!(
                "an id of its own for values that differ from the registered `{}` (e.g. id = \"{}-custom\")",
                cfg.id, cfg.id
            ),
        }),
        _ => Ok(()),
    }
}

/// The roundup scenario registered under `id`, or loaded from a `.toml` file path.
pub fn roundup_scenario(id_or_path: &str) -> Result<ScenarioConfig> {
    if id_or_path.ends_with(".toml") {
        let text = crate::limits::read_text_bounded(
            std::path::Path::new(id_or_path),
            crate::limits::MAX_CONFIG_BYTES,
        )
        .map_err(|e| EnvError::Parse(format!("{id_or_path}: {e}")))?;
        // Every other key defaults to s2-simple-v0, but the id must be given: without it an
        // empty or truncated file would silently run (and be labelled) as s2-simple-v0.
        let has_id = text
            .parse::<toml::Table>()
            .map(|t| matches!(t.get("id"), Some(toml::Value::String(s)) if !s.is_empty()))
            .unwrap_or(true); // a syntax error is reported by the parser below
        if !has_id {
            return Err(EnvError::InvalidConfig {
                field: "id".into(),
                value: format!("missing in {id_or_path}"),
                allowed: "a non-empty scenario id string at the top of the file, e.g. id = \"my-arena-v0\" (it names run directories; unset keys take the s2-simple-v0 values)".into(),
            });
        }
        let cfg = ScenarioConfig::from_toml_str(&text).map_err(|e| match e {
            EnvError::Parse(m) => EnvError::Parse(format!("{id_or_path}: {m}")),
            other => other,
        })?;
        check_registered_values(&cfg)?;
        return Ok(cfg);
    }
    match scenario(id_or_path)? {
        Scenario::Roundup(c) => Ok(c),
        Scenario::MpeTag(_) => Err(EnvError::InvalidConfig {
            field: "scenario".into(),
            value: id_or_path.into(),
            allowed: "a roundup scenario (a registered id other than mpe-tag-v0, or a .toml file)"
                .into(),
        }),
    }
}
