//! The `hybrid` strategy through `zenarm scenario run`'s runner, lockstep, over Zenoh: the
//! optimizer node planning (`hybrid-planner`, a lockstep participant) and the reactive
//! node tracking its plans, on a short run with a sphere sweeping through the arm's
//! workspace. The safety figures and the planner's own figures; and with the planner
//! stopped mid-run, the reactive node goes on tracking the task alone (as `qp` does,
//! `Degraded` in its statuses) and keeps every safety figure. And the way back to the
//! task after an unannounced sphere left the path, on the two shipped scenarios, and
//! after an escape from a sphere dropped onto the elbow.

mod common;

use common::{number, safe_within_limits, scenario_path, short_sweep, shortened};

use zenarm_cli::scenario::{self, RunOptions, Strategy};
use zenarm_config::Config;
use zenarm_config::scenario::Scenario;

#[test]
fn hybrid_plans_in_the_optimizer_node_and_tracks_in_the_reactive_one() -> anyhow::Result<()> {
    let s = short_sweep()?;
    let (m, _) = scenario::run(&Config::default(), &s, Strategy::Hybrid, false)?;
    safe_within_limits(&s, &m);
    // The planner is a node of its own: its statuses, not the controller's.
    let p50 = number(m.planner_compute_us_p50, "planner_compute_us_p50", &m);
    let p99 = number(m.planner_compute_us_p99, "planner_compute_us_p99", &m);
    assert!(p50 > 0.0 && p99 >= p50, "{m:?}");
    assert_ne!(m.planner_compute_us_p99, m.controller_tick_us_p99);
    // Re-planned during the run (every 0.25 s at least); its late ticks reported.
    let replans = m.planner_replans.expect("planner_replans");
    assert!((5..=m.ticks).contains(&replans), "{m:?}");
    assert!(m.planner_late_ticks.is_some(), "{m:?}");
    // No braking fallback: no numerical failure on this run.
    assert_eq!(m.fallback_ticks, Some(0), "{m:?}");
    // The controller's figures are the reactive node's.
    assert!(number(m.controller_tick_us_p50, "controller_tick_us_p50", &m) > 0.0);
    assert!(number(m.solver_iterations_p50, "solver_iterations_p50", &m) >= 1.0);
    Ok(())
}

#[test]
fn hybrid_with_its_planner_stopped_mid_run_tracks_the_task_alone_and_stays_safe()
-> anyhow::Result<()> {
    let s = short_sweep()?;
    let options = RunOptions {
        stop_planner_at_s: Some(2.0),
        ..RunOptions::default()
    };
    let (m, _) = scenario::run_with(&Config::default(), &s, Strategy::Hybrid, &options)?;
    // The sphere is over the circle's centre at 3 s, after the planner has gone.
    safe_within_limits(&s, &m);
    // Without a plan the reactive node says so in its statuses (Degraded: no valid
    // plan, tracking the task alone) on every tick after the planner's liveliness went:
    // at least the last half of the 3 s. It never brakes (no numerical failure).
    let after = m.ticks - 2 * 240;
    let degraded = m.degraded_ticks.expect("degraded_ticks");
    assert!(degraded >= after / 2, "{degraded} of {after}: {m:?}");
    assert_eq!(m.fallback_ticks, Some(0), "{m:?}");
    // The planner's statuses stop with it; what it made before is counted.
    assert!(m.planner_replans.is_some_and(|n| n >= 1), "{m:?}");
    Ok(())
}

#[test]
fn hybrid_runs_twice_in_lockstep_are_bit_identical() -> anyhow::Result<()> {
    // The planner reads the sim's world (Snapshot queries): an update for the next tick
    // waits for that tick's step, so both runs see the same worlds whatever the timing.
    let s = short_sweep()?;
    let (a, ra) = scenario::run(&Config::default(), &s, Strategy::Hybrid, false)?;
    let (b, rb) = scenario::run(&Config::default(), &s, Strategy::Hybrid, false)?;
    assert!(
        ra.states == rb.states && ra.distances == rb.distances,
        "the streams are bit-identical"
    );
    assert_eq!(a.without_timings(), b.without_timings());
    Ok(())
}

/// After an unannounced sphere leaves the path, the hybrid is back within 2 mm of the
/// task in at least 1 s (`recovery_s`, from `path_clear_from_s`), safely, on both
/// shipped unannounced scenarios: the sphere mid-circle and where the circle passes
/// nearest the base. Before the plans' posture pull and tracking weight (session 14)
/// the first took 2.23 s: the plans' own error near the base, 1.5 to 2 mm, never
/// settled under the tolerance.
#[test]
fn hybrid_is_back_on_the_task_within_a_second_of_an_unannounced_sphere_leaving()
-> anyhow::Result<()> {
    for name in [
        "front-circle-unannounced-sphere",
        "front-circle-unannounced-near-base",
    ] {
        let s = Scenario::load(&scenario_path(&format!("{name}.toml")))?;
        let (m, _) = scenario::run(&Config::default(), &s, Strategy::Hybrid, false)?;
        safe_within_limits(&s, &m);
        assert_eq!(m.fallback_ticks, Some(0), "{name}: {m:?}");
        assert!(m.path_clear_from_s.is_some(), "{name}: {m:?}");
        let recovery = number(m.recovery_s, "recovery_s", &m);
        assert!(recovery <= 1.0, "{name}: back in {recovery} s: {m:?}");
    }
    Ok(())
}

/// Session 16: an escape (the reactive QP relaxing its dampers as a sphere drops onto the
/// elbow faster than they allow) moves the arm off the plans made before it. Followed on,
/// they pulled the escaped arm back along their joints and the flange went 300 mm off the
/// task (tracking RMS 108.5 mm over this run); now the task alone is tracked, as `qp`
/// does, until a plan made after the escape starts (32.6 mm), and every safety figure
/// holds.
#[test]
fn hybrid_leaves_the_plans_an_escape_moved_the_arm_off() -> anyhow::Result<()> {
    // The drop at 2.6 to 3.0 s, the sphere over the elbow until 3.8 s and gone at 4.6 s.
    let s = shortened("front-circle-dropping-sphere.toml", 6.0)?;
    let (m, _) = scenario::run(&Config::default(), &s, Strategy::Hybrid, false)?;
    safe_within_limits(&s, &m);
    assert_eq!(m.fallback_ticks, Some(0), "{m:?}");
    let rms = number(m.tracking_rms_free_m, "tracking_rms_free_m", &m);
    assert!(rms < 0.05, "tracking RMS free {rms} m: {m:?}");
    Ok(())
}

/// Session 20: between two spheres held still either side of the forearm
/// (`checks/pinch-static-close.toml`, cut to 5 s) the planner finds no feasible plan, and
/// its plans stay 29 to 54 mm inside its safety distance. Followed, they pulled the arm
/// against the reactive layer's dampers and the two fought at 2 Hz (11.1 mrad above 2 Hz
/// over these 5 s; the obstacles are static, so the 1 mrad applies). A plan inside
/// the QP's own clearance is not followed: the task is tracked as `qp` does (0.46 mrad).
#[test]
fn hybrid_does_not_follow_plans_inside_its_dampers_between_two_still_spheres() -> anyhow::Result<()>
{
    let s = shortened("checks/pinch-static-close.toml", 5.0)?;
    let (m, _) = scenario::run(&Config::default(), &s, Strategy::Hybrid, false)?;
    safe_within_limits(&s, &m);
    assert_eq!(m.fallback_ticks, Some(0), "{m:?}");
    let jitter = number(m.jitter_peak_above_2hz_rad, "jitter_peak_above_2hz_rad", &m);
    assert!(jitter <= 1e-3, "{jitter} rad above 2 Hz: {m:?}");
    Ok(())
}

/// A sphere going round a circle of its own across the arm at 0.15 m/s
/// (`checks/circling-sphere-crossing.toml`). Predicted along the tangent over the 3 s
/// plans, it was put up to 0.37 m from where it would be, and the plans went round
/// where it never was: 4.60 mrad of joint motion above 2 Hz, 73 mm of tracking RMS away
/// from it (`optimizer.hybrid.predict_turns = false` gives those back). Predicted along
/// its arc (`SensedObstacles::with_turns`): 0.36 mrad, 2.4 mm.
#[test]
fn hybrid_predicts_a_circling_sphere_along_its_arc() -> anyhow::Result<()> {
    let m = smooth_among_slow_obstacles("checks/circling-sphere-crossing.toml")?;
    assert!(
        number(m.tracking_rms_free_m, "tracking_rms_free_m", &m) <= 5e-3,
        "{m:?}"
    );
    Ok(())
}

/// Session 23: the higher, faster circle past two still spheres
/// (`checks/high-circle-two-static.toml`). The hybrid's plans dodged them with 1.65 mrad
/// of joint motion above 2 Hz (the figure is 1 mrad where the obstacles move no
/// faster than 0.2 m/s); in a world where nothing sensed has moved fast the plans carry
/// a heavier jerk weight (`optimizer.hybrid.slow_world_jerk_weight`): 0.45 mrad.
#[test]
fn hybrid_goes_round_two_still_spheres_without_joint_motion_above_2_hz() -> anyhow::Result<()> {
    smooth_among_slow_obstacles("checks/high-circle-two-static.toml")?;
    Ok(())
}

/// Session 25: a sphere sweeping at 0.2 m/s across the upper arm near the shoulder
/// (`checks/sweep-shoulder.toml`), where no joint moves the arm's surface fast: the
/// `qp`, whose dampers see the sphere as it is, is relaxed on 220 ticks and has 2.83 mrad
/// above 2 Hz; the hybrid's plans go round it (0.38 mrad, 23 degraded ticks).
#[test]
fn hybrid_passes_a_sphere_sweeping_by_the_shoulder_without_joint_motion_above_2_hz()
-> anyhow::Result<()> {
    smooth_among_slow_obstacles("checks/sweep-shoulder.toml")?;
    Ok(())
}

/// The hybrid's run of the scenario file `name` (its obstacles no faster than 0.2 m/s),
/// checked against the figures for that class: safe, within the limits, no
/// fallback, at most 1 mrad of joint motion above 2 Hz.
fn smooth_among_slow_obstacles(name: &str) -> anyhow::Result<scenario::Metrics> {
    let s = Scenario::load(&scenario_path(name))?;
    let (m, _) = scenario::run(&Config::default(), &s, Strategy::Hybrid, false)?;
    safe_within_limits(&s, &m);
    assert_eq!(m.fallback_ticks, Some(0), "{m:?}");
    assert!(
        number(m.jitter_peak_above_2hz_rad, "jitter_peak_above_2hz_rad", &m) <= 1e-3,
        "{m:?}"
    );
    Ok(m)
}
