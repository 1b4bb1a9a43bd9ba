//! What the runner tests share: the scenario files, the short sweep the planning
//! strategies run and the safety figures every strategy must keep. (Each test binary
//! uses a part.)
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use zenarm_cli::scenario::Metrics;
use zenarm_config::scenario::{Motion, Scenario};

/// The shipped sweeping sphere, shortened to 5 s: the sphere crosses at 0.2 m/s from
/// t = 0.5 s (y from -0.5 m to 0.5 m by t = 5.5 s), over the circle's centre at 3 s.
pub fn short_sweep() -> anyhow::Result<Scenario> {
    let mut s = shortened("front-circle-sweeping-sphere.toml", 5.0)?;
    let Motion::Linear { t0_s, t1_s, .. } = &mut s.obstacles[0].motion else {
        anyhow::bail!("the shipped sweep is linear");
    };
    (*t0_s, *t1_s) = (0.5, 5.5);
    Ok(s)
}

/// `config/scenarios/<name>` (a shipped scenario, or one of `checks/`).
pub fn scenario_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../config/scenarios")
        .join(name)
}

/// That scenario, loaded and cut to `duration_s`.
pub fn shortened(name: &str, duration_s: f64) -> anyhow::Result<Scenario> {
    let mut s = Scenario::load(&scenario_path(name))?;
    s.duration_s = duration_s;
    Ok(s)
}

pub fn number(value: Option<f64>, what: &str, m: &Metrics) -> f64 {
    value.unwrap_or_else(|| panic!("{what} is null in {m:?}"))
}

/// No penetration, the safety distance kept within 2 mm, every limit held, every tick
/// answered in time ([`within_limits`]).
pub fn safe_within_limits(s: &Scenario, m: &Metrics) {
    assert_eq!(m.penetration_ticks, 0, "{m:?}");
    assert!(
        number(m.min_clearance_m, "min_clearance_m", m) >= s.safety_distance_m - 0.002,
        "{m:?}"
    );
    within_limits(m);
}

/// Every joint, velocity and acceleration limit held, no command clamped or rejected,
/// every tick answered in time.
pub fn within_limits(m: &Metrics) {
    for (key, n) in [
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
        ("rejected_commands", m.rejected_commands),
        ("missed_ticks", m.missed_ticks),
        ("watchdog_holds", m.watchdog_holds),
    ] {
        assert_eq!(n, 0, "{key}: {m:?}");
    }
}
