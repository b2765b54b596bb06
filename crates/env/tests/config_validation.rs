//! Invalid scenarios get an error that names the field and the allowed range.

use roundup_env::registry::{roundup_scenario, scenario};
use roundup_env::{EnvError, RoundupEnv, ScenarioConfig};

fn err_of(toml: &str) -> String {
    ScenarioConfig::from_toml_str(toml).unwrap_err().to_string()
}

#[test]
fn too_few_uavs_names_the_field() {
    let e = err_of("uavs = 2");
    assert!(e.contains("`uavs`") && e.contains(">= 3"), "{e}");
}

#[test]
fn zero_targets_and_negative_counts_are_rejected() {
    let e = err_of("targets = 0");
    assert!(e.contains("`targets`"), "{e}");
    let e = err_of("obstacles = -1");
    assert!(e.contains("obstacles"), "{e}");
}

#[test]
fn non_positive_ranges_are_rejected() {
    let e = err_of("[uav]\ncomm_range = 0.0");
    assert!(e.contains("`uav.comm_range`") && e.contains("> 0"), "{e}");
    let e = err_of("[target]\nperception_range = -1.0");
    assert!(e.contains("`target.perception_range`"), "{e}");
    let e = err_of("[world]\ndamping = 1.5");
    assert!(e.contains("`world.damping`") && e.contains("[0, 1]"), "{e}");
}

#[test]
fn unknown_keys_are_rejected() {
    let e = err_of("uav_count = 6");
    assert!(
        e.contains("unknown field") && e.contains("uav_count"),
        "{e}"
    );
    let e = err_of("[uav]\nspeed = 1.0");
    assert!(e.contains("unknown field") && e.contains("speed"), "{e}");
}

#[test]
fn unplaceable_obstacles_are_rejected() {
    let e = err_of("obstacles = 40");
    assert!(e.contains("`obstacles`"), "{e}");
    // Passing the cheap area check but failing at placement: a clear error, not a hang.
    let mut c = ScenarioConfig {
        obstacles: 12,
        ..Default::default()
    };
    c.obstacle.min_separation = 0.9;
    if c.validate().is_ok() {
        let mut env = RoundupEnv::new(c).unwrap();
        match env.reset(0) {
            Ok(()) => {}
            Err(EnvError::Placement { what, .. }) => {
                assert!(what == "obstacles" || what == "uavs" || what == "targets")
            }
            Err(other) => panic!("unexpected error {other}"),
        }
    }
}

#[test]
fn unknown_scenario_lists_the_registered_ones() {
    let e = scenario("s9-v0").unwrap_err().to_string();
    assert!(
        e.contains("s2-simple-v0") && e.contains("mpe-tag-v0"),
        "{e}"
    );
}

#[test]
fn registered_scenarios_round_trip_through_toml() {
    for id in ["s2-simple-v0", "s2-complex-v0", "s3-simple-v0"] {
        let c = roundup_scenario(id).unwrap();
        let back = ScenarioConfig::from_toml_str(&c.to_toml_string()).unwrap();
        assert_eq!(c, back, "{id}");
    }
}

#[test]
fn shipped_scenario_files_parse() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/scenarios");
    let mut n = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let p = entry.unwrap().path();
        if p.extension().is_some_and(|e| e == "toml") {
            roundup_scenario(p.to_str().unwrap())
                .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            n += 1;
        }
    }
    assert!(n >= 3);
}

#[test]
fn empty_scenario_file_is_rejected_not_silently_the_default() {
    // Regression: an empty TOML (from a failed `scenarios --show > file`) ran as s2-simple-v0.
    let dir = std::env::temp_dir().join(format!("roundup-empty-scen-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let empty = dir.join("empty.toml");
    std::fs::write(&empty, "").unwrap();
    let err = roundup_env::registry::roundup_scenario(empty.to_str().unwrap())
        .unwrap_err()
        .to_string();
    assert!(err.contains("`id`") && err.contains("missing"), "{err}");
    let partial = dir.join("partial.toml");
    std::fs::write(&partial, "id = \"wide-v0\"\n[world]\nhalf_width = 3.0\n").unwrap();
    let c = roundup_env::registry::roundup_scenario(partial.to_str().unwrap()).unwrap();
    assert_eq!(c.id, "wide-v0");
    assert_eq!(c.world.half_width, 3.0);
    let _ = std::fs::remove_dir_all(dir);
}
