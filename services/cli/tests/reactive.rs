//! The reactive strategies through `zenarm scenario run`'s runner, lockstep, on the
//! shipped scenarios: the acceptance figures for `qp`, and the report's own
//! scenario under `seed` and `qp`.

mod common;

use common::{number, safe_within_limits, scenario_path, within_limits};
use zenarm_cli::scenario::{self, Metrics, Strategy};
use zenarm_config::Config;
use zenarm_config::scenario::Scenario;

fn run(name: &str, strategy: Strategy) -> anyhow::Result<(Scenario, Metrics)> {
    let s = Scenario::load(&scenario_path(&format!("{name}.toml")))?;
    let (metrics, _) = scenario::run(&Config::default(), &s, strategy, false)?;
    Ok((s, metrics))
}

/// Every limit held and no tick answered by the braking fallback.
fn no_limit_violated_and_no_fallback(m: &Metrics) {
    within_limits(m);
    assert_eq!(m.fallback_ticks, Some(0), "fallback_ticks: {m:?}");
}

#[test]
fn qp_tracks_the_free_front_circle_within_2_mm() -> anyhow::Result<()> {
    let (_, m) = run("front-circle-free", Strategy::Qp)?;
    assert!(
        number(m.tracking_rms_m, "tracking_rms_m", &m) <= 0.002,
        "{m:?}"
    );
    no_limit_violated_and_no_fallback(&m);
    // The timing figures come from the nodes' statuses.
    assert!(number(m.controller_tick_us_p50, "controller_tick_us_p50", &m) > 0.0);
    assert!(number(m.sim_tick_us_p50, "sim_tick_us_p50", &m) > 0.0);
    assert!(number(m.solver_iterations_p50, "solver_iterations_p50", &m) >= 1.0);
    Ok(())
}

#[test]
fn qp_goes_around_a_static_sphere_on_the_path() -> anyhow::Result<()> {
    let (s, m) = run("front-circle-static-sphere", Strategy::Qp)?;
    safe_within_limits(&s, &m);
    // 4.5 mm with `qp.velocity_weight` at 1e-5, 5.9 at 1e-3 (session 21: the regulariser
    // that stops a coasting self-motion costs a little tracking near the sphere).
    assert!(
        number(m.tracking_rms_free_m, "tracking_rms_free_m", &m) <= 0.0065,
        "{m:?}"
    );
    assert!(
        number(m.jitter_peak_above_2hz_rad, "jitter", &m) <= 0.001,
        "{m:?}"
    );
    assert_eq!(m.fallback_ticks, Some(0), "fallback_ticks: {m:?}");
    Ok(())
}

#[test]
fn qp_keeps_clear_of_a_sphere_sweeping_across_the_arm() -> anyhow::Result<()> {
    let (s, m) = run("front-circle-sweeping-sphere", Strategy::Qp)?;
    assert_eq!(m.penetration_ticks, 0, "{m:?}");
    assert!(
        number(m.min_clearance_m, "min_clearance_m", &m) >= s.safety_distance_m - 0.005,
        "{m:?}"
    );
    no_limit_violated_and_no_fallback(&m);
    Ok(())
}

/// A sphere dropped onto the elbow (or beside it) faster than the dampers allow: the qp
/// escapes without braking and keeps its clearance, and the flange stays near the task
/// meanwhile (`relaxation_allowance` 0.5: the escape leaves a share of its speed to the
/// task). With the least violation alone (0) the escape flung the flange up to 0.64 m
/// off: 177 mm and 46 mm rms over the runs, against 14 and 5.7 mm then (19.5 and 13.3
/// since session 21's velocity regulariser).
#[test]
fn qp_escapes_a_dropped_sphere_and_stays_near_the_task() -> anyhow::Result<()> {
    for name in ["front-circle-dropping-sphere", "front-circle-late-drop"] {
        let (s, m) = run(name, Strategy::Qp)?;
        safe_within_limits(&s, &m);
        assert!(
            number(m.tracking_rms_free_m, "tracking_rms_free_m", &m) <= 0.03,
            "{name}: {m:?}"
        );
        assert!(
            m.degraded_ticks.is_some_and(|n| n > 0),
            "{name}: it relaxed"
        );
        assert_eq!(m.fallback_ticks, Some(0), "fallback_ticks: {m:?}");
    }
    Ok(())
}

#[test]
fn the_reports_scenario_under_seed_and_qp() -> anyhow::Result<()> {
    let (s, seed) = run("report-helicopter-tree", Strategy::Seed)?;
    let (_, qp) = run("report-helicopter-tree", Strategy::Qp)?;
    // The report's controller: its IK ignores the joint limits (the sim clamps and
    // counts), and the body comes inside the distance it was told to keep.
    assert!(seed.clamped_commands > 0, "{seed:?}");
    assert!(seed.ticks_below_safety > 0, "{seed:?}");
    // The QP keeps every capsule at the safety distance and every limit.
    safe_within_limits(&s, &qp);
    // The arm reaches the tree's margin about as fast as the dampers and the
    // acceleration limits allow together (since panda_link4's inertia was repaired in
    // issue 14): before issue 15 the hard QP was infeasible there and the fallback braked
    // for 70 ticks; issue 15 relaxes the dampers on such ticks (Degraded) instead. That
    // was one tick here with 4 solver substeps every tick, and none since free motion
    // takes one (issue 17: the sim's integrator); the relaxation and its report are
    // tested where it is forced, in services/reactive/tests/issue_15_dampers_infeasible.rs.
    assert_eq!(qp.fallback_ticks, Some(0), "fallback_ticks: {qp:?}");
    Ok(())
}

#[test]
fn qp_resolves_the_pinch_without_joint_motion_above_2_hz() -> anyhow::Result<()> {
    // Two slow spheres pinch the arm: the bound, 1 mrad of joint motion above 2
    // Hz where the obstacles move no faster than 0.2 m/s. With the dampers' rate at 3.33
    // 1/s (influence band 0.15 m) the manoeuvre round them reached 1.18 mrad; at 2.5 1/s
    // (0.2 m, the default since session 15) 0.67; 0.76 with session 21's velocity
    // regulariser.
    let (s, m) = run("front-circle-pinch", Strategy::Qp)?;
    assert!(
        number(m.jitter_peak_above_2hz_rad, "jitter_peak_above_2hz_rad", &m) <= 1e-3,
        "{m:?}"
    );
    safe_within_limits(&s, &m);
    assert_eq!(m.fallback_ticks, Some(0), "fallback_ticks: {m:?}");
    Ok(())
}

/// Session 20: two spheres pinching the forearm from opposite sides at 0.4 m/s each
/// (`checks/pinch-fast.toml`, cut to 3 s: they close from t = 1.0 to 1.725 s). The
/// relaxation's least total violation was the same for every motion between them, and
/// the task carried the arm onto one: 32.9 mm of clearance under `qp`, 40.7 under
/// `hybrid`, where the safety distance is 50 mm. The least worst violation first keeps
/// the arm between them (49.5 and 49.8 mm).
#[test]
fn qp_and_hybrid_keep_their_clearance_between_two_spheres_closing_fast() -> anyhow::Result<()> {
    let s = common::shortened("checks/pinch-fast.toml", 3.0)?;
    for strategy in [Strategy::Qp, Strategy::Hybrid] {
        let (m, _) = scenario::run(&Config::default(), &s, strategy, false)?;
        safe_within_limits(&s, &m);
        assert_eq!(m.fallback_ticks, Some(0), "{strategy:?}: {m:?}");
    }
    Ok(())
}

/// Session 23: a sphere that arrives at 1 m/s, parks 12 cm off the circle and at 4.5 s
/// dashes 0.12 m on at 1 m/s into the hand's way (`checks/park-then-dash-at-hand.toml`,
/// to 6 s). Held to the safety distance by dampers that see only how it moves now, the
/// arm was reached (-0.1 mm, 4 penetration ticks, 52 ticks over a velocity or an
/// acceleration limit); with the margin of an obstacle seen fast
/// (`qp.fast_obstacle_braking_m_s2`) it gives way in time, within every limit, though
/// not yet by the safety distance (42.9 mm of 50; BENCHMARKS.md, session 23).
#[test]
fn qp_gives_way_to_a_fast_obstacle_that_parked_beside_the_path_and_dashes_on() -> anyhow::Result<()>
{
    let s = common::shortened("checks/park-then-dash-at-hand.toml", 6.0)?;
    let (m, _) = scenario::run(&Config::default(), &s, Strategy::Qp, false)?;
    assert_eq!(m.penetration_ticks, 0, "{m:?}");
    assert!(
        number(m.min_clearance_m, "min_clearance_m", &m) >= 0.04,
        "{m:?}"
    );
    no_limit_violated_and_no_fallback(&m);
    Ok(())
}

/// Session 21: a still sphere that starts inside the margin, at the side of the elbow
/// (`checks/start-inside-side.toml`, 15 mm off) or beside the hand
/// (`checks/start-inside-hand.toml`, 46 mm), and since session 25 beside the upper arm
/// near the shoulder, where the arm's surface moves slowly
/// (`checks/start-inside-upper-arm.toml`, 20 mm): the arm leaves the margin within 0.5 s,
/// never deeper than at the start, and without large swings of its self-motion. With
/// `qp.velocity_weight` at 1e-5 a self-motion the dampers started coasted for seconds
/// under the smoothing term: 1.60 and 1.21 mrad above 2 Hz (obstacles still: the
/// issue's 1 mrad applies); at 1e-3, 0.67 and 0.56 (the upper arm: 0.26). Out of the
/// margin in 0.27, 0.09 and 0.43 s.
#[test]
fn qp_leaves_a_start_inside_the_margin_without_swinging_its_self_motion() -> anyhow::Result<()> {
    for name in [
        "checks/start-inside-side",
        "checks/start-inside-hand",
        "checks/start-inside-upper-arm",
    ] {
        let (s, m) = run(name, Strategy::Qp)?;
        let start = number(m.start_clearance_m, "start_clearance_m", &m);
        assert!(start < s.safety_distance_m, "{name}: starts inside: {m:?}");
        assert!(
            number(m.margin_exit_s, "margin_exit_s", &m) <= 0.5,
            "{name}: {m:?}"
        );
        // Within 10 um (1.8 and 6.2 um below it beside the hand and the upper arm): in
        // lockstep tick 0's world has no obstacle, and the answer to it moves the arm
        // along the task for a tick before the dampers see the sphere.
        assert!(
            number(m.min_clearance_m, "min_clearance_m", &m) >= start - 1e-5,
            "{name}: never deeper than at the start: {m:?}"
        );
        assert_eq!(m.penetration_ticks, 0, "{name}: {m:?}");
        no_limit_violated_and_no_fallback(&m);
        assert!(
            number(m.jitter_peak_above_2hz_rad, "jitter_peak_above_2hz_rad", &m) <= 1e-3,
            "{name}: {m:?}"
        );
    }
    Ok(())
}
