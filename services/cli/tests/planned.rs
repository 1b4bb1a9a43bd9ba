//! The `sqp` strategy (an offline SQP plan of the whole scenario, then 240 Hz playback)
//! and the `mpc` strategy (receding-horizon re-plans every tick) through `zenarm scenario
//! run`'s runner, lockstep, on the shipped scenarios with obstacles.

use std::path::Path;

use zenarm_cli::scenario::{self, Metrics, Strategy};
use zenarm_config::Config;
use zenarm_config::scenario::Scenario;

fn run(name: &str) -> anyhow::Result<(Scenario, Metrics)> {
    let file = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../config/scenarios")
        .join(format!("{name}.toml"));
    let s = Scenario::load(&file)?;
    let (metrics, _) = scenario::run(&Config::default(), &s, Strategy::Sqp, false)?;
    Ok((s, metrics))
}

fn number(value: Option<f64>, what: &str, m: &Metrics) -> f64 {
    value.unwrap_or_else(|| panic!("{what} is null in {m:?}"))
}

/// The counts that stay 0 within every limit, by name.
fn limit_counts(m: &Metrics) -> [(&'static str, u64); 5] {
    [
        ("joint_limit_violation_ticks", m.joint_limit_violation_ticks),
        (
            "velocity_limit_violation_ticks",
            m.velocity_limit_violation_ticks,
        ),
        (
            "acceleration_limit_violation_ticks",
            m.acceleration_limit_violation_ticks,
        ),
        ("clamped_commands", m.clamped_commands),
        ("missed_ticks", m.missed_ticks),
    ]
}

fn check(name: &str) -> anyhow::Result<()> {
    let (s, m) = run(name)?;
    assert_eq!(m.penetration_ticks, 0, "{m:?}");
    assert!(
        number(m.min_clearance_m, "min_clearance_m", &m) >= s.safety_distance_m - 0.002,
        "{m:?}"
    );
    assert!(
        number(m.jitter_peak_above_2hz_rad, "jitter", &m) <= 0.001,
        "{m:?}"
    );
    for (key, n) in limit_counts(&m) {
        assert_eq!(n, 0, "{key}: {m:?}");
    }
    // The plan's own figures are in the metrics, its clearance checked exactly.
    assert!(m.plan_iterations.is_some_and(|n| n >= 1), "{m:?}");
    assert!(number(m.plan_solve_s, "plan_solve_s", &m) > 0.0);
    assert!(
        number(m.plan_min_clearance_m, "plan_min_clearance_m", &m) >= s.safety_distance_m,
        "{m:?}"
    );
    assert!(m.plan_status.is_some(), "{m:?}");
    assert_ne!(m.plan_status.as_deref(), Some("infeasible"), "{m:?}");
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
        let (m, _) = scenario::run(&Config::default(), &s, Strategy::Mpc, false)?;
        assert_eq!(m.penetration_ticks, 0, "{m:?}");
        assert!(
            number(m.min_clearance_m, "min_clearance_m", &m) >= s.safety_distance_m - 0.002,
            "{m:?}"
        );
        for (key, n) in limit_counts(&m) {
            assert_eq!(n, 0, "{key}: {m:?}");
        }
        assert!(number(m.solver_iterations_p50, "solver_iterations_p50", &m) >= 1.0);
        assert!(
            number(m.jitter_peak_above_2hz_rad, "jitter", &m) <= 0.001,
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
