//! The `sqp` strategy (an offline SQP plan of the whole scenario, then 240 Hz playback)
//! and the `mpc` strategy (receding-horizon re-plans every tick) through `zenarm scenario
//! run`'s runner, lockstep, on the shipped scenarios with obstacles.

use std::path::Path;

use zenarm_cli::scenario::{self, Metrics};
use zenarm_config::Config;
use zenarm_config::scenario::Scenario;

fn run(name: &str) -> anyhow::Result<(Scenario, Metrics)> {
    let file = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../config/scenarios")
        .join(format!("{name}.toml"));
    let s = Scenario::load(&file)?;
    let (metrics, _) = scenario::run(&Config::default(), &s, "sqp", false)?;
    Ok((s, metrics))
}

fn number(m: &Metrics, key: &str) -> f64 {
    m.get(key)
        .and_then(serde_json::Value::as_f64)
        .unwrap_or_else(|| panic!("{key} is not a number in {m:?}"))
}

fn check(name: &str) -> anyhow::Result<()> {
    let (s, m) = run(name)?;
    assert_eq!(number(&m, "penetration_ticks"), 0.0, "{m:?}");
    assert!(
        number(&m, "min_clearance_m") >= s.safety_distance_m - 0.002,
        "{m:?}"
    );
    assert!(number(&m, "jitter_peak_above_2hz_rad") <= 0.001, "{m:?}");
    for key in [
        "joint_limit_violation_ticks",
        "velocity_limit_violation_ticks",
        "acceleration_limit_violation_ticks",
        "clamped_commands",
        "missed_ticks",
    ] {
        assert_eq!(number(&m, key), 0.0, "{key}: {m:?}");
    }
    // The plan's own figures are in the metrics, its clearance checked exactly.
    assert!(number(&m, "plan_iterations") >= 1.0);
    assert!(number(&m, "plan_solve_s") > 0.0);
    assert!(
        number(&m, "plan_min_clearance_m") >= s.safety_distance_m,
        "{m:?}"
    );
    assert_ne!(m["plan_status"], "infeasible", "{m:?}");
    Ok(())
}

#[test]
fn mpc_keeps_clear_of_both_spheres_within_every_limit() -> anyhow::Result<()> {
    // The figures, re-planned every tick: clearance, limits and smoothness.
    for name in ["front-circle-static-sphere", "front-circle-sweeping-sphere"] {
        let file = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../config/scenarios")
            .join(format!("{name}.toml"));
        let s = Scenario::load(&file)?;
        let (m, _) = scenario::run(&Config::default(), &s, "mpc", false)?;
        assert_eq!(number(&m, "penetration_ticks"), 0.0, "{m:?}");
        assert!(
            number(&m, "min_clearance_m") >= s.safety_distance_m - 0.002,
            "{m:?}"
        );
        for key in [
            "joint_limit_violation_ticks",
            "velocity_limit_violation_ticks",
            "acceleration_limit_violation_ticks",
            "clamped_commands",
            "missed_ticks",
        ] {
            assert_eq!(number(&m, key), 0.0, "{key}: {m:?}");
        }
        assert!(number(&m, "solver_iterations_p50") >= 1.0);
        assert!(
            number(&m, "jitter_peak_above_2hz_rad") <= 0.001,
            "jitter: {m:?}"
        );
    }
    Ok(())
}

#[test]
fn sqp_plans_around_a_static_sphere_on_the_path() -> anyhow::Result<()> {
    check("front-circle-static-sphere")
}

#[test]
fn sqp_plans_around_a_sphere_sweeping_across_the_arm() -> anyhow::Result<()> {
    check("front-circle-sweeping-sphere")
}
