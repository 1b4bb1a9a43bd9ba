//! Arbitrary text through the scenario parser (`Scenario::from_toml_str`, what
//! `zenarm scenario run <file>` calls).
//!
//! Invariants, for any input:
//! - parsing and validation never panic;
//! - a scenario that validates is usable as it stands: its task target and velocity, every
//!   obstacle's position and the script's joints are finite at every time of the run; its
//!   obstacle ids and shapes pass the wire validation (`validate_id`, `validate_shape`,
//!   `validate_pose`) the sim applies to what the runner sends;
//! - it serialises back to TOML that parses to the same scenario.

#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use zenarm_config::scenario::{Motion, Scenario, Task};
use zenarm_messages::{Pose, validate_id, validate_pose, validate_shape};

fn finite(what: &str, t: f64, v: &[f64]) {
    assert!(
        v.iter().all(|x| x.is_finite()),
        "a validated scenario gives a non-finite {what} at t = {t}: {v:?}"
    );
}

/// The times worth evaluating: the ends of the run, a few inside, and every time the
/// scenario names (where segments meet).
fn times(s: &Scenario) -> Vec<f64> {
    let mut t = vec![
        0.0,
        s.metrics_from_s,
        s.duration_s / 3.0,
        s.duration_s / 2.0,
        s.duration_s,
    ];
    if let Task::Waypoints { points } = &s.task {
        t.extend(points.iter().map(|p| p.t_s));
    }
    for o in &s.obstacles {
        match &o.motion {
            Motion::Linear { t0_s, t1_s, .. } => t.extend([*t0_s, *t1_s, (t0_s + t1_s) / 2.0]),
            Motion::Waypoints { points } => t.extend(points.iter().map(|p| p.t_s)),
            _ => {}
        }
    }
    if let Some(script) = &s.script {
        t.extend(script.waypoints.iter().map(|w| w.t_s));
    }
    // Bounded work per input.
    t.truncate(64);
    t.retain(|t| *t >= 0.0 && *t <= s.duration_s);
    t
}

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let path = Path::new("fuzz.toml");
    let Ok(scenario) = Scenario::from_toml_str(text, path) else {
        return;
    };
    for t in times(&scenario) {
        finite("task target", t, &scenario.task.target(t));
        finite("task velocity", t, &scenario.task.velocity(t));
        for o in &scenario.obstacles {
            let p = o.motion.position(t);
            finite("obstacle position", t, &p);
            if let Err(e) = validate_pose("pose", &Pose::at(p)) {
                panic!(
                    "obstacle {:?} at t = {t}: its wire pose is invalid: {e}",
                    o.id
                );
            }
        }
        if let Some(script) = &scenario.script {
            finite("script q", t, &script.q(t));
        }
    }
    for o in &scenario.obstacles {
        if let Err(e) = validate_id(&o.id) {
            panic!(
                "obstacle id {:?} validates here but not on the wire: {e}",
                o.id
            );
        }
        let shape = zenarm_geometry::wire_shape(&o.shape);
        if let Err(e) = validate_shape("shape", &shape) {
            panic!("obstacle {:?}: its wire shape is invalid: {e}", o.id);
        }
    }
    let again = toml::to_string(&scenario)
        .unwrap_or_else(|e| panic!("a validated scenario does not serialise: {e}"));
    match Scenario::from_toml_str(&again, path) {
        Ok(back) => assert_eq!(back, scenario, "the TOML round trip changed the scenario"),
        Err(e) => panic!("a validated scenario serialises to TOML that fails: {e}\n{again}"),
    }
});
