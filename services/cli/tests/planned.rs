//! The planning strategies through their node, over Zenoh, lockstep: `mpc` (the optimizer
//! node tracking the task by MPC, the obstacles as the sim reports them) and `sqp` (the
//! plan of the whole scenario requested on `optimizer/plan` before the run, the obstacles'
//! motion in its request, played by the node). Each on a short run with a sphere sweeping
//! through the arm's workspace: the safety figures, and the planner node's own figures in
//! the metrics.

mod common;

use common::{number, safe_within_limits, short_sweep, shortened, within_limits};
use zenarm_cli::scenario::{self, Strategy};
use zenarm_config::Config;

#[test]
fn mpc_runs_in_the_optimizer_node_and_reports_its_figures() -> anyhow::Result<()> {
    let s = short_sweep()?;
    let (m, _) = scenario::run(&Config::default(), &s, Strategy::Mpc, false)?;
    safe_within_limits(&s, &m);
    assert!(
        number(m.jitter_peak_above_2hz_rad, "jitter", &m) <= 0.001,
        "{m:?}"
    );
    // The planner is the controller: one status stream, the same compute times.
    let p50 = number(m.planner_compute_us_p50, "planner_compute_us_p50", &m);
    let p99 = number(m.planner_compute_us_p99, "planner_compute_us_p99", &m);
    assert!(p50 > 0.0 && p99 >= p50, "{m:?}");
    assert_eq!(m.planner_compute_us_p50, m.controller_tick_us_p50);
    // Re-planned every tick (optimizer.mpc_replan_ticks 1), never late in lockstep.
    let replans = m.planner_replans.expect("planner_replans");
    assert!(replans >= m.ticks / 2 && replans <= m.ticks + 1, "{m:?}");
    assert_eq!(m.planner_late_ticks, Some(0), "{m:?}");
    assert!(number(m.solver_iterations_p50, "solver_iterations_p50", &m) >= 1.0);
    assert!(m.plan_status.is_none(), "no offline plan: {m:?}");
    // No braking fallback: no numerical failure on this run.
    assert_eq!(m.fallback_ticks, Some(0), "{m:?}");
    Ok(())
}

#[test]
fn sqp_plays_the_nodes_plan_that_knew_the_spheres_motion() -> anyhow::Result<()> {
    let s = short_sweep()?;
    let (m, _) = scenario::run(&Config::default(), &s, Strategy::Sqp, false)?;
    safe_within_limits(&s, &m);
    // The plan's own figures are the node's reply's, its clearance checked exactly
    // against the sphere's motion as the request gave it.
    assert!(m.plan_iterations.is_some_and(|n| n >= 1), "{m:?}");
    assert!(number(m.plan_solve_s, "plan_solve_s", &m) > 0.0);
    assert!(
        number(m.plan_min_clearance_m, "plan_min_clearance_m", &m) >= s.safety_distance_m,
        "{m:?}"
    );
    assert!(
        matches!(
            m.plan_status.as_deref(),
            Some("converged" | "iterationlimit")
        ),
        "{m:?}"
    );
    // The node played the plan: its statuses, one answer per tick; the one plan it made.
    assert!(number(m.planner_compute_us_p50, "planner_compute_us_p50", &m) > 0.0);
    assert_eq!(m.planner_replans, Some(1), "{m:?}");
    assert_eq!(m.planner_late_ticks, Some(0), "{m:?}");
    assert_eq!(m.fallback_ticks, Some(0), "{m:?}");
    // The sphere leaves the margin of the circle's path at y = 0.31 m (t = 4.55 s).
    let clear = number(m.path_clear_from_s, "path_clear_from_s", &m);
    assert!((4.5..4.6).contains(&clear), "{m:?}");
    Ok(())
}

#[test]
fn mpc_runs_twice_in_lockstep_are_bit_identical() -> anyhow::Result<()> {
    // The planner reads the sim's world (Snapshot queries): an update for the next tick
    // waits for that tick's step, so both runs see the same worlds whatever the timing.
    let s = short_sweep()?;
    let (a, ra) = scenario::run(&Config::default(), &s, Strategy::Mpc, false)?;
    let (b, rb) = scenario::run(&Config::default(), &s, Strategy::Mpc, false)?;
    assert!(
        ra.states == rb.states && ra.distances == rb.distances,
        "the streams are bit-identical"
    );
    assert_eq!(a.without_timings(), b.without_timings());
    Ok(())
}

/// `name` cut to `duration_s` under `mpc`: no penetration, the safety distance kept, every
/// limit held, no braking fallback.
fn mpc_safe_without_fallback(name: &str, duration_s: f64) -> anyhow::Result<()> {
    let s = shortened(name, duration_s)?;
    let (m, _) = scenario::run(&Config::default(), &s, Strategy::Mpc, false)?;
    safe_within_limits(&s, &m);
    assert_eq!(m.fallback_ticks, Some(0), "{m:?}");
    Ok(())
}

#[test]
fn mpc_changing_course_for_a_falling_sphere_keeps_the_acceleration_limits() -> anyhow::Result<()> {
    // The shipped dropping sphere, to 5 s (it falls at 0.8 m/s from t = 2.6 s onto the
    // elbow and rises from 3.8 s). The re-plans that first see it falling move the next
    // waypoint further than the drive can take the arm within the acceleration limits in
    // one tick (5 ticks over a limit before the target was kept within the drive's reach).
    mpc_safe_without_fallback("front-circle-dropping-sphere.toml", 5.0)
}

#[test]
fn mpc_gets_out_of_the_way_of_fast_drops_onto_the_elbow() -> anyhow::Result<()> {
    // The checks' drops at 1.2 and 1.8 m/s (config/scenarios/checks/), to 5 s. Predicted
    // at their speed over the whole 1 s horizon they swept through the arm: no re-plan
    // could keep clear, and the arm was reached (0.04 and 0.08 mm), 231 to 237 ticks over
    // a limit, 52 to 53 of the braking fallback. A fast obstacle is now predicted 0.25 m
    // on (optimizer.mpc_fast_obstacle_travel_m) and the re-plans move the arm out of its
    // way: 48.0 and 28.2 mm (the 1.8 m/s drop lands within the safety distance of where
    // the elbow can be by then; `qp` keeps 37.6 mm).
    for (file, least_m) in [
        ("checks/elbow-drop-fast.toml", 0.045),
        ("checks/elbow-drop-faster.toml", 0.02),
    ] {
        let s = shortened(file, 5.0)?;
        let (m, _) = scenario::run(&Config::default(), &s, Strategy::Mpc, false)?;
        assert_eq!(m.penetration_ticks, 0, "{file}: {m:?}");
        assert!(
            number(m.min_clearance_m, "min_clearance_m", &m) >= least_m,
            "{file}: {m:?}"
        );
        within_limits(&m);
        assert_eq!(m.fallback_ticks, Some(0), "{file}: {m:?}");
    }
    Ok(())
}

#[test]
fn mpc_keeps_the_acceleration_limits_as_a_sphere_leaves_into_the_hand() -> anyhow::Result<()> {
    // The shipped unannounced sphere near the base, to 8 s: at 7.2 s it leaves at 1 m/s
    // into the hand the MPC went around it by, and the re-plan turns the arm at speed.
    // The drive's target was within 0.9 of every acceleration limit, but the arm took 2.5
    // rad/s^2 more on joint 3 (the Coriolis terms the drive leaves uncancelled): 11.25 of
    // its 10 rad/s^2 on one tick. The drive model now keeps room for the bias the arm
    // showed on the tick before. Session 23: the sphere, parked after its 1 m/s arrival,
    // came within 32.9 mm of the arm as it left (safety 50 mm); a fast obstacle's margin
    // (optimizer.mpc_fast_obstacle_braking_m_s2) keeps the arm further from it.
    mpc_safe_without_fallback("front-circle-unannounced-near-base.toml", 8.0)
}

#[test]
fn mpc_keeps_clear_of_a_fast_obstacle_that_parked_beside_the_path_and_dashes_on()
-> anyhow::Result<()> {
    // checks/park-then-dash-at-hand.toml, to 6 s: a sphere arrives at 1 m/s, parks 12 cm
    // off the circle and at 4.5 s dashes 0.12 m on at 1 m/s into the hand's way. Held
    // still by the prediction, the parked sphere had the arm at the safety distance from
    // it, and the dash came within 12.0 mm; with the margin of an obstacle seen fast the
    // arm is far enough to give way.
    mpc_safe_without_fallback("checks/park-then-dash-at-hand.toml", 6.0)
}

/// Session 21: a reach over a box (`checks/reach-over-box.toml`, cut to 4 s) slides the
/// hand along the box's top and runs joint 7 towards its limit. Each re-plan allowed a
/// joint that started outside the plan's 0.02 rad margin to stay where it was; the
/// played-back spline bulged past such a bound between waypoints and the drive carried
/// the arm further, so the next re-plan's start, and bound, were further out: at 3.2 s
/// joint 7 met its hard limit (one tick over it, and a -44 rad/s^2 bounce). The playback
/// now holds the plan's own bounds. And at 0.76 s, making for the reach's first point
/// from the start pose, joint 3 took 10.09 of its 10 rad/s^2: the arm showed 6.1 rad/s^2
/// of bias along the drive's acceleration, and the drive model held it to half the limit
/// (now 0.75).
#[test]
fn mpc_keeps_a_joint_pressed_towards_its_limit_inside_it() -> anyhow::Result<()> {
    mpc_safe_without_fallback("checks/reach-over-box.toml", 4.0)
}

/// Session 22: from a stretched start (`checks/start-stretched.toml`, cut to 5.5 s) the
/// MPC runs joint 7 up towards its upper limit at 0.5 rad/s at 4.7 s. The sim's drive
/// gave that light joint a third of the acceleration its law asked for (its torque left
/// out the joint damping rapier makes implicit over each substep), so the plans' braking
/// did not brake it: it met the limit at 0.24 rad/s, -58 rad/s^2 on that tick.
#[test]
fn mpc_brakes_a_wrist_running_up_to_its_limit_short_of_it() -> anyhow::Result<()> {
    mpc_safe_without_fallback("checks/start-stretched.toml", 5.5)
}
