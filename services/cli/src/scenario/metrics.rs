//! Scenario metrics, computed only from what the sim published (JointState, Distances
//! and SimEvent of every tick) plus the scenario file and the robot model. Pure.
//!
//! The definitions (also in `config/scenarios/README.md`, "Metrics"):
//! - the run's ticks are 1..=T with `T = round(duration_s / dt)`, at times `t = tick dt`;
//!   tick 0 (the start, before any step) is not counted;
//! - *tracking ticks* are the run's ticks with `t >= metrics_from_s`;
//! - percentiles are nearest-rank: the `ceil(p n)`-th smallest of `n` values;
//! - the *margin* of a point is `safety_distance_m` plus the largest robot capsule radius:
//!   a task target farther than that from every obstacle is *free*, and the task's
//!   *path* (its targets every [`PATH_SAMPLE_S`] over the tracking ticks' times) is *clear*
//!   at `t` when every point of it is free of the obstacles posed at `t`.

use serde::{Deserialize, Serialize};
use zenarm_config::scenario::Scenario;
use zenarm_geometry::PosedObstacle;
use zenarm_messages::{Distances, JointState, Pose, SimEvent, SimEventKind};
use zenarm_model::Robot;

use zenarm_geometry::wire_shape;

/// The task's path is sampled this often for `path_clear_from_s`, s of task time.
pub const PATH_SAMPLE_S: f64 = 0.05;
/// Within this of the task target the arm is back on it (`recovery_s`), m.
pub const RECOVERY_TOLERANCE_M: f64 = 0.002;

/// Everything recorded during a run.
#[derive(Debug, Clone, Default)]
pub struct RunRecord {
    /// Tick period, s.
    pub dt_s: f64,
    /// The JointState of ticks 0..=T, one each, in tick order.
    pub states: Vec<JointState>,
    /// The Distances of the same ticks.
    pub distances: Vec<Distances>,
    /// Every SimEvent published during the run.
    pub events: Vec<SimEvent>,
    /// Wall time the strategy spent computing each tick's command, us (the script: the
    /// driver's own time; a controller node: the `compute_us` of its statuses).
    pub controller_tick_us: Vec<f64>,
    /// The planner node's `compute_us` per tick of its statuses of ticks 0..T-1, us
    /// (empty without a planner node).
    pub planner_us: Vec<f64>,
    /// The planner node's re-plans: the last (largest) cumulative `replans` of those
    /// statuses (`None` without a planner node).
    pub planner_replans: Option<u64>,
    /// The planner node's late ticks: the last (largest) cumulative `late_ticks`.
    pub planner_late_ticks: Option<u64>,
    /// The sim's `compute_us` (physics step and distances) of ticks 1..=T, us.
    pub sim_tick_us: Vec<f64>,
    /// Solver iterations per answered tick, when the strategy has a solver.
    pub solver_iterations: Vec<f64>,
    /// Ticks the controller answered with its fallback (`None`: no controller node).
    pub fallback_ticks: Option<usize>,
    /// Ticks the controller answered degraded (`None`: no controller node).
    pub degraded_ticks: Option<usize>,
    /// The offline plan's solver statistics (the `sqp` strategy).
    pub plan: Option<zenarm_messages::SolverStats>,
    /// Wall time of the whole run, s.
    pub wall_time_s: f64,
}

/// The metrics of a run: one flat JSON object (`zenarm scenario run --json`).
///
/// The fields are declared in alphabetical order, which is the order of the JSON's keys
/// (the JSON text is that of the sorted map the metrics were before they were a struct).
/// A value that does not apply is `None` (`null`), e.g. clearance with no obstacle; a
/// computed figure that is not finite is `null` too (see [`finite`]). Counts are integers.
/// The definitions, with the run's ticks, tracking ticks and percentiles as in the module
/// documentation, are also in `config/scenarios/README.md` ("Metrics"): keep both in sync.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Metrics {
    /// Run's ticks k >= 2 with any joint's `abs(qd[k] - qd[k-1]) / dt` above its
    /// acceleration limit by more than 1e-9 rad/s^2.
    pub acceleration_limit_violation_ticks: u64,
    /// CommandClamped events of the commands answering ticks 0..T-1 (such an event is
    /// stamped with the tick the sim was at when its command came).
    pub clamped_commands: u64,
    /// Largest wall time the strategy spent computing a tick's command, us (see
    /// `controller_tick_us_p50`).
    pub controller_tick_us_max: Option<f64>,
    /// Median wall time the strategy spent computing a tick's command, us: for `script`
    /// the runner's own; for every other strategy the `compute_us` of its controller
    /// node's NodeStatus (`status/<strategy>`) answering ticks 0..T-1.
    pub controller_tick_us_p50: Option<f64>,
    /// 99th percentile of the same, us.
    pub controller_tick_us_p99: Option<f64>,
    /// Ticks of 0..T-1 the controller node answered with a `Degraded` status (the
    /// reactive QP's dampers relaxed; the hybrid's reactive layer without a valid plan,
    /// tracking the task alone); `None` for strategies without a controller node.
    pub degraded_ticks: Option<u64>,
    /// Ticks of 0..T-1 the controller node answered with a `Fallback` status (the
    /// reactive QP's braking fallback; the MPC holding or following an old plan after a
    /// failed or infeasible re-plan); `None` for `script`.
    pub fallback_ticks: Option<u64>,
    /// For each joint, the position over the run's ticks with its mean removed, times a
    /// Hann window; the largest single-sided amplitude-spectrum value above 2 Hz, over all
    /// joints, rad ([`spectral_peak_above`]). A sinusoid of amplitude A on a bin reads A.
    pub jitter_peak_above_2hz_rad: Option<f64>,
    /// Root mean square over consecutive run's ticks and all joints of
    /// `(qd[k] - qd[k-1]) / dt`, rad/s^2.
    pub joint_acc_rms: Option<f64>,
    /// Run's ticks with any joint position outside its limits by more than 1e-9 rad.
    pub joint_limit_violation_ticks: u64,
    /// When the run starts inside the safety distance (`start_clearance_m` below
    /// `safety_distance_m`): the time of the first run's tick whose clearance is at least
    /// `safety_distance_m`, s; `None` when it does not start inside or never gets out.
    pub margin_exit_s: Option<f64>,
    /// Smallest clearance (smallest signed capsule-obstacle distance of a tick, negative
    /// inside) over the run's ticks, m; `None` without obstacles.
    pub min_clearance_m: Option<f64>,
    /// LockstepMiss events (the sim stepped without every answer).
    pub missed_ticks: u64,
    /// When an obstacle leaves the task's path for good: the time of the first run's tick
    /// from which the path stays clear to the end of the run, after a tick where it was
    /// not, s; `None` when no obstacle comes within the margin of the path or one is still
    /// there at the last tick.
    pub path_clear_from_s: Option<f64>,
    /// Run's ticks whose clearance is below 0.
    pub penetration_ticks: u64,
    /// The offline plan's SQP iterations (`None` except for `sqp`).
    pub plan_iterations: Option<u32>,
    /// The offline plan's smallest exact capsule-obstacle distance over its waypoints, m
    /// (`None` except for `sqp`).
    pub plan_min_clearance_m: Option<f64>,
    /// Wall time of the offline plan, s (`None` except for `sqp`).
    pub plan_solve_s: Option<f64>,
    /// The offline plan's solver status: `converged`, `infeasible`, `iterationlimit` or
    /// `failed` (`None` except for `sqp`).
    pub plan_status: Option<String>,
    /// Median `compute_us` of the planner node's NodeStatus (`status/<planner>`: `sqp`,
    /// `mpc`, the hybrid's `hybrid-planner`) of ticks 0..T-1, us; `None` without a planner
    /// node.
    pub planner_compute_us_p50: Option<f64>,
    /// 99th percentile of the same, us.
    pub planner_compute_us_p99: Option<f64>,
    /// The planner node's `late_ticks` (ticks answered after the next state had arrived,
    /// and states passed over unanswered), its last cumulative value; `None` without a
    /// planner node.
    pub planner_late_ticks: Option<u64>,
    /// The planner node's `replans` (re-plans since it started), its last cumulative
    /// value; `None` without a planner node.
    pub planner_replans: Option<u64>,
    /// `duration_s / wall_time_s`.
    pub realtime_factor: Option<f64>,
    /// From `path_clear_from_s`, the time until the tracking error is within
    /// [`RECOVERY_TOLERANCE_M`] (2 mm) and stays within it to the end of the run, s;
    /// `None` when the path never clears or the error does not settle.
    pub recovery_s: Option<f64>,
    /// CommandRejected events.
    pub rejected_commands: u64,
    /// The scenario's name.
    pub scenario: String,
    /// Largest sim step time, us (see `sim_tick_us_p50`).
    pub sim_tick_us_max: Option<f64>,
    /// Median of the sim's `compute_us` (physics step plus distance queries, from its
    /// NodeStatus on `status/sim`) of the steps producing ticks 1..=T, us.
    pub sim_tick_us_p50: Option<f64>,
    /// 99th percentile of the same, us.
    pub sim_tick_us_p99: Option<f64>,
    /// Most solver iterations of an answered tick (see `solver_iterations_p50`).
    pub solver_iterations_max: Option<f64>,
    /// Median of the controller's solver iterations per answered tick (the IK iterations
    /// for `seed`, one per re-plan for `mpc`; `None` for `script` and `sqp`).
    pub solver_iterations_p50: Option<f64>,
    /// 99th percentile of the same.
    pub solver_iterations_p99: Option<f64>,
    /// Clearance of the first run's tick (tick 1, the first with the obstacles in the
    /// sim's world), m; `None` without obstacles. `min_clearance_m` below it means the arm
    /// came deeper than at the start.
    pub start_clearance_m: Option<f64>,
    /// The strategy's name.
    pub strategy: String,
    /// T, the number of the run's ticks recorded.
    pub ticks: u64,
    /// Run's ticks whose clearance is below the scenario's `safety_distance_m`.
    pub ticks_below_safety: u64,
    /// Number of tracking ticks whose target is free (see `tracking_rms_free_m`).
    pub tracking_free_ticks: u64,
    /// Largest tracking error (flange position to task target at `t`) over the tracking
    /// ticks, m.
    pub tracking_max_m: Option<f64>,
    /// Root mean square of the tracking error over only the tracking ticks whose task
    /// target is farther than `safety_distance_m` plus the largest robot capsule radius
    /// from every obstacle (posed by the scenario's motion at `t`), m.
    pub tracking_rms_free_m: Option<f64>,
    /// Root mean square of the tracking error over the tracking ticks, m.
    pub tracking_rms_m: Option<f64>,
    /// Number of tracking ticks.
    pub tracking_ticks: u64,
    /// Run's ticks with any joint speed above its limit by more than 1e-9 rad/s.
    pub velocity_limit_violation_ticks: u64,
    /// Wall time from the first tick answered to the last tick received, s.
    pub wall_time_s: Option<f64>,
    /// WatchdogHold events.
    pub watchdog_holds: u64,
}

impl Metrics {
    /// These metrics without the wall-clock figures, which differ between any two runs:
    /// the controller's, the planner's and the sim's tick times, the plan's solve time,
    /// the wall time and the real-time factor (`None`).
    pub fn without_timings(self) -> Self {
        Self {
            controller_tick_us_max: None,
            controller_tick_us_p50: None,
            controller_tick_us_p99: None,
            plan_solve_s: None,
            planner_compute_us_p50: None,
            planner_compute_us_p99: None,
            realtime_factor: None,
            sim_tick_us_max: None,
            sim_tick_us_p50: None,
            sim_tick_us_p99: None,
            wall_time_s: None,
            ..self
        }
    }
}

/// `value` if it is a finite number: the metrics carry no NaN or infinity (JSON has
/// none), such a figure is `null`.
pub fn finite(value: Option<f64>) -> Option<f64> {
    value.filter(|v| v.is_finite())
}

/// Nearest-rank percentile of `values` (`p` in (0, 1]); `None` when empty.
pub fn percentile(values: &[f64], p: f64) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let rank = ((p * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    Some(sorted[rank - 1])
}

/// The largest single-sided amplitude-spectrum peak above `min_hz` of `x` sampled every
/// `dt` s: mean removed, Hann window, amplitudes normalised by the window's sum so a
/// sinusoid of amplitude A on a bin reads A. A direct DFT (exact, O(n^2)).
pub fn spectral_peak_above(x: &[f64], dt: f64, min_hz: f64) -> f64 {
    let n = x.len();
    if n < 4 {
        return 0.0;
    }
    let mean = x.iter().sum::<f64>() / n as f64;
    let window: Vec<f64> = (0..n)
        .map(|i| 0.5 * (1.0 - (2.0 * std::f64::consts::PI * i as f64 / (n - 1) as f64).cos()))
        .collect();
    let gain: f64 = window.iter().sum();
    let y: Vec<f64> = x.iter().zip(&window).map(|(v, w)| (v - mean) * w).collect();
    let mut peak: f64 = 0.0;
    for k in 1..=n / 2 {
        let f = k as f64 / (n as f64 * dt);
        if f <= min_hz {
            continue;
        }
        let (mut re, mut im) = (0.0, 0.0);
        let step = -2.0 * std::f64::consts::PI * k as f64 / n as f64;
        for (i, v) in y.iter().enumerate() {
            let (s, c) = (step * i as f64).sin_cos();
            re += v * c;
            im += v * s;
        }
        peak = peak.max(2.0 * (re * re + im * im).sqrt() / gain);
    }
    peak
}

/// The obstacles of a scenario, each posed by its motion (at its start when built; at
/// time `t` in [`ScenarioObstacles::clear_of_all`]).
struct ScenarioObstacles {
    obstacles: Vec<PosedObstacle>,
}

impl ScenarioObstacles {
    fn new(scenario: &Scenario) -> Self {
        Self {
            obstacles: scenario
                .obstacles
                .iter()
                .map(|o| {
                    PosedObstacle::new(&Pose::at(o.motion.position(0.0)), &wire_shape(&o.shape))
                })
                .collect(),
        }
    }

    /// Whether the point `p` is farther than `margin` from every obstacle, each moved to
    /// where its motion has it at time `t`.
    fn clear_of_all(&mut self, scenario: &Scenario, t: f64, p: [f64; 3], margin: f64) -> bool {
        self.all_clear(scenario, t, std::slice::from_ref(&p), margin)
    }

    /// Whether every point of `points` is farther than `margin` from every obstacle, each
    /// moved to where its motion has it at time `t`.
    fn all_clear(&mut self, scenario: &Scenario, t: f64, points: &[[f64; 3]], margin: f64) -> bool {
        self.obstacles
            .iter_mut()
            .zip(&scenario.obstacles)
            .all(|(obstacle, o)| {
                obstacle.set_pose(&Pose::at(o.motion.position(t)));
                points.iter().all(|p| obstacle.point_distance(p) > margin)
            })
    }
}

/// The index in `run` and the time of the first run's tick from which the task's path
/// stays clear of every obstacle (by more than `margin`) to the end of the run, after a
/// tick where it was not; `None` when it never was, or still is not at the last tick.
/// Scans back from the last tick.
fn path_clear_from(
    scenario: &Scenario,
    run: &[(&JointState, &Distances)],
    dt: f64,
    obstacles: &mut ScenarioObstacles,
    margin: f64,
) -> Option<(usize, f64)> {
    if scenario.obstacles.is_empty() {
        return None;
    }
    let from = scenario.metrics_from_s;
    let samples = ((scenario.duration_s - from) / PATH_SAMPLE_S)
        .floor()
        .max(0.0) as usize;
    let path: Vec<[f64; 3]> = (0..=samples)
        .map(|i| scenario.task.target(from + i as f64 * PATH_SAMPLE_S))
        .collect();
    let blocked = run
        .iter()
        .rposition(|(s, _)| !obstacles.all_clear(scenario, s.tick as f64 * dt, &path, margin))?;
    let k = blocked + 1;
    run.get(k).map(|(s, _)| (k, s.tick as f64 * dt))
}

/// Computes the metrics of a run.
pub fn compute(scenario: &Scenario, strategy: &str, robot: &Robot, record: &RunRecord) -> Metrics {
    let dt = record.dt_s;
    let last_tick = (scenario.duration_s / dt).round() as u64;
    let run: Vec<(&JointState, &Distances)> = record
        .states
        .iter()
        .zip(&record.distances)
        .filter(|(s, _)| s.tick >= 1 && s.tick <= last_tick)
        .collect();
    let count = |n: usize| n as u64;

    // Clearance.
    let minima: Vec<f64> = run.iter().filter_map(|(_, d)| d.min_distance()).collect();

    // Tracking.
    let mut obstacles = ScenarioObstacles::new(scenario);
    let largest_radius = robot
        .capsules()
        .iter()
        .map(|c| c.radius)
        .fold(0.0, f64::max);
    let margin = scenario.safety_distance_m + largest_radius;
    let mut errors = Vec::new();
    let mut free_errors = Vec::new();
    // The tracking error of every run's tick, for the recovery.
    let mut run_errors = Vec::with_capacity(run.len());
    for (state, _) in &run {
        let t = state.tick as f64 * dt;
        let target = scenario.task.target(t);
        let p = state.flange.position;
        let e =
            ((p[0] - target[0]).powi(2) + (p[1] - target[1]).powi(2) + (p[2] - target[2]).powi(2))
                .sqrt();
        run_errors.push(e);
        if t < scenario.metrics_from_s {
            continue;
        }
        errors.push(e);
        if obstacles.clear_of_all(scenario, t, target, margin) {
            free_errors.push(e);
        }
    }

    // The start inside the margin, and the way back to the task once the path clears.
    let start_clearance = run.first().and_then(|(_, d)| d.min_distance());
    let margin_exit = start_clearance
        .filter(|c| *c < scenario.safety_distance_m)
        .and_then(|_| {
            run.iter()
                .find(|(_, d)| {
                    d.min_distance()
                        .is_some_and(|c| c >= scenario.safety_distance_m)
                })
                .map(|(s, _)| s.tick as f64 * dt)
        });
    let path_clear = path_clear_from(scenario, &run, dt, &mut obstacles, margin);
    let recovery = path_clear.and_then(|(k, t_clear)| {
        // The first tick from which the error stays within the tolerance to the end.
        let settled = run_errors[k..]
            .iter()
            .rposition(|e| *e > RECOVERY_TOLERANCE_M)
            .map_or(k, |i| k + i + 1);
        run.get(settled)
            .map(|(s, _)| (s.tick as f64 * dt - t_clear).max(0.0))
    });
    let rms = |v: &[f64]| {
        (!v.is_empty()).then(|| (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt())
    };

    // Limits.
    let limits = robot.limits();
    let tolerance = 1e-9;
    let mut acc_sq = Vec::new();
    let mut acc_violations = 0;
    for pair in run.windows(2) {
        let (a, b) = (pair[0].0, pair[1].0);
        let mut violated = false;
        for ((va, vb), l) in a.qd.iter().zip(&b.qd).zip(&limits) {
            let acc = (vb - va) / dt;
            acc_sq.push(acc * acc);
            violated |= acc.abs() > l.acceleration + tolerance;
        }
        acc_violations += usize::from(violated);
    }
    let joints = run.first().map_or(0, |(s, _)| s.q.len());
    let jitter = (0..joints)
        .map(|j| {
            let x: Vec<f64> = run.iter().map(|(s, _)| s.q[j]).collect();
            spectral_peak_above(&x, dt, 2.0)
        })
        .fold(0.0, f64::max);

    // Timing and events.
    let us = &record.controller_tick_us;
    let planner_us = &record.planner_us;
    let sim = &record.sim_tick_us;
    let it = &record.solver_iterations;
    let plan = record.plan.as_ref();
    let events =
        |f: fn(&SimEventKind) -> bool| count(record.events.iter().filter(|e| f(&e.kind)).count());
    Metrics {
        acceleration_limit_violation_ticks: count(acc_violations),
        clamped_commands: events(|k| matches!(k, SimEventKind::CommandClamped { .. })),
        controller_tick_us_max: finite(us.iter().copied().reduce(f64::max)),
        controller_tick_us_p50: finite(percentile(us, 0.5)),
        controller_tick_us_p99: finite(percentile(us, 0.99)),
        fallback_ticks: record.fallback_ticks.map(count),
        degraded_ticks: record.degraded_ticks.map(count),
        jitter_peak_above_2hz_rad: finite(Some(jitter)),
        joint_acc_rms: finite(
            (!acc_sq.is_empty()).then(|| (acc_sq.iter().sum::<f64>() / acc_sq.len() as f64).sqrt()),
        ),
        joint_limit_violation_ticks: count(
            run.iter()
                .filter(|(s, _)| {
                    s.q.iter()
                        .zip(&limits)
                        .any(|(q, l)| *q < l.lower - tolerance || *q > l.upper + tolerance)
                })
                .count(),
        ),
        margin_exit_s: finite(margin_exit),
        min_clearance_m: finite(minima.iter().copied().reduce(f64::min)),
        missed_ticks: events(|k| matches!(k, SimEventKind::LockstepMiss { .. })),
        path_clear_from_s: finite(path_clear.map(|(_, t)| t)),
        penetration_ticks: count(minima.iter().filter(|d| **d < 0.0).count()),
        plan_iterations: plan.map(|p| p.iterations),
        plan_min_clearance_m: finite(plan.map(|p| p.min_clearance_m)),
        plan_solve_s: finite(plan.map(|p| p.solve_time_s)),
        plan_status: plan.map(|p| format!("{:?}", p.status).to_lowercase()),
        planner_compute_us_p50: finite(percentile(planner_us, 0.5)),
        planner_compute_us_p99: finite(percentile(planner_us, 0.99)),
        planner_late_ticks: record.planner_late_ticks,
        planner_replans: record.planner_replans,
        realtime_factor: finite(
            (record.wall_time_s > 0.0).then(|| scenario.duration_s / record.wall_time_s),
        ),
        recovery_s: finite(recovery),
        rejected_commands: events(|k| matches!(k, SimEventKind::CommandRejected { .. })),
        scenario: scenario.name.clone(),
        sim_tick_us_max: finite(sim.iter().copied().reduce(f64::max)),
        sim_tick_us_p50: finite(percentile(sim, 0.5)),
        sim_tick_us_p99: finite(percentile(sim, 0.99)),
        solver_iterations_max: finite(it.iter().copied().reduce(f64::max)),
        solver_iterations_p50: finite(percentile(it, 0.5)),
        solver_iterations_p99: finite(percentile(it, 0.99)),
        start_clearance_m: finite(start_clearance),
        strategy: strategy.to_owned(),
        ticks: count(run.len()),
        ticks_below_safety: count(
            minima
                .iter()
                .filter(|d| **d < scenario.safety_distance_m)
                .count(),
        ),
        tracking_free_ticks: count(free_errors.len()),
        tracking_max_m: finite(errors.iter().copied().reduce(f64::max)),
        tracking_rms_free_m: finite(rms(&free_errors)),
        tracking_rms_m: finite(rms(&errors)),
        tracking_ticks: count(errors.len()),
        velocity_limit_violation_ticks: count(
            run.iter()
                .filter(|(s, _)| {
                    s.qd.iter()
                        .zip(&limits)
                        .any(|(v, l)| v.abs() > l.velocity + tolerance)
                })
                .count(),
        ),
        wall_time_s: finite(Some(record.wall_time_s)),
        watchdog_holds: events(|k| matches!(k, SimEventKind::WatchdogHold { .. })),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_are_nearest_rank() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(percentile(&v, 0.5), Some(50.0));
        assert_eq!(percentile(&v, 0.99), Some(99.0));
        assert_eq!(percentile(&v, 1.0), Some(100.0));
        assert_eq!(percentile(&[3.0], 0.5), Some(3.0));
        assert_eq!(percentile(&[], 0.5), None);
    }

    #[test]
    fn a_sinusoid_of_amplitude_a_reads_a_and_slow_motion_reads_nothing() {
        let dt = 1.0 / 240.0;
        let n = 2400; // 10 s: 5 Hz and 0.5 Hz fall on bins
        let fast: Vec<f64> = (0..n)
            .map(|i| 0.7 + 0.002 * (2.0 * std::f64::consts::PI * 5.0 * i as f64 * dt).sin())
            .collect();
        let peak = spectral_peak_above(&fast, dt, 2.0);
        assert!((peak - 0.002).abs() < 2e-5, "5 Hz, 2 mrad reads {peak}");
        let slow: Vec<f64> = (0..n)
            .map(|i| 0.3 * (2.0 * std::f64::consts::PI * 0.5 * i as f64 * dt).sin())
            .collect();
        let leak = spectral_peak_above(&slow, dt, 2.0);
        assert!(leak < 1e-4, "a 0.5 Hz motion leaks {leak} above 2 Hz");
    }

    fn empty_run_metrics(wall_time_s: f64) -> Metrics {
        let scenario = Scenario::from_toml_str(
            include_str!("../../../../config/scenarios/front-circle-static-sphere.toml"),
            std::path::Path::new("front-circle-static-sphere.toml"),
        )
        .expect("the shipped scenario parses");
        let record = RunRecord {
            dt_s: 1.0 / 240.0,
            wall_time_s,
            ..RunRecord::default()
        };
        compute(&scenario, "script", &Robot::panda(), &record)
    }

    #[test]
    fn the_json_is_one_flat_object_with_its_keys_sorted_as_the_map_it_was() {
        let m = empty_run_metrics(2.0);
        let text = serde_json::to_string_pretty(&m).expect("serialises");
        let keys: Vec<&str> = text
            .lines()
            .filter_map(|l| l.trim_start().strip_prefix('"'))
            .filter_map(|l| l.split('"').next())
            .collect();
        assert_eq!(keys.len(), 45, "{text}");
        let mut sorted = keys.clone();
        sorted.sort_unstable();
        sorted.dedup();
        assert_eq!(keys, sorted, "keys in byte order, each once");
        // The same text as the sorted map of JSON values the metrics used to be.
        let map: std::collections::BTreeMap<String, serde_json::Value> =
            serde_json::from_str(&text).expect("a flat object");
        assert_eq!(serde_json::to_string_pretty(&map).ok(), Some(text.clone()));
        // Counts are integers, what does not apply is null.
        assert!(text.contains("\"ticks\": 0,"), "{text}");
        assert!(text.contains("\"min_clearance_m\": null,"), "{text}");
        assert!(text.contains("\"plan_status\": null,"), "{text}");
        assert!(text.contains("\"realtime_factor\": 6.0,"), "{text}");
        let back: Metrics = serde_json::from_str(&text).expect("reads back");
        assert_eq!(back, m);
    }

    #[test]
    fn a_figure_that_is_not_finite_is_null() {
        let m = empty_run_metrics(f64::NAN);
        assert_eq!((m.wall_time_s, m.realtime_factor), (None, None));
        let m = empty_run_metrics(f64::INFINITY);
        assert_eq!(m.wall_time_s, None);
        assert_eq!(m.realtime_factor, Some(0.0));
        assert_eq!(finite(Some(f64::NEG_INFINITY)), None);
        assert_eq!(finite(Some(-1.5)), Some(-1.5));
    }

    /// A run of ticks 0..=10 every 0.1 s: the flange's error to the task and the tick's
    /// clearance for ticks 1..=10 as given (tick 0 has no obstacle yet).
    fn synthetic(scenario: &Scenario, errors: [f64; 10], clearances: [f64; 10]) -> Metrics {
        use zenarm_messages::{CapsuleDistance, ObstacleDistances};
        let dt = 0.1;
        let mut record = RunRecord {
            dt_s: dt,
            ..RunRecord::default()
        };
        for tick in 0..=10u64 {
            let t = tick as f64 * dt;
            let target = scenario.task.target(t);
            let k = tick.saturating_sub(1) as usize;
            let e = if tick == 0 { 0.0 } else { errors[k] };
            record.states.push(JointState {
                tick,
                sim_time_s: t,
                q: vec![0.0; 7],
                qd: vec![0.0; 7],
                torque: vec![0.0; 7],
                flange: Pose::at([target[0] + e, target[1], target[2]]),
            });
            let capsule = CapsuleDistance {
                link_index: 4,
                capsule_index: 4,
                distance_m: clearances[k],
                point_on_robot: [0.0; 3],
                point_on_obstacle: [0.0; 3],
                normal: [0.0, 0.0, 1.0],
            };
            record.distances.push(Distances {
                tick,
                sim_time_s: t,
                obstacles: if tick == 0 {
                    Vec::new()
                } else {
                    vec![ObstacleDistances {
                        obstacle_id: "ball".into(),
                        closest: 0,
                        capsules: vec![capsule],
                    }]
                },
            });
        }
        compute(scenario, "qp", &Robot::panda(), &record)
    }

    fn held_point_with(motion: &str) -> Scenario {
        let text = format!(
            "name = \"x\"\nduration_s = 1.0\nstart = [0.0, 0.0, 0.0, -0.07, 0.0, 0.0, 0.0]\n\
             safety_distance_m = 0.05\n[task]\nkind = \"hold\"\np = [0.5, 0.0, 0.5]\n\
             [[obstacles]]\nid = \"ball\"\nshape = {{ kind = \"sphere\", radius_m = 0.05 }}\n\
             motion = {motion}\n"
        );
        Scenario::from_toml_str(&text, std::path::Path::new("x.toml")).expect("parses")
    }

    #[test]
    fn the_start_inside_the_margin_the_path_clearing_and_the_way_back_are_timed() {
        // The sphere sits on the held point and leaves at 2 m/s from t = 0.2 s: more than
        // 0.11 m (safety 0.05 + the Panda's largest capsule radius 0.06) from the point
        // once y > 0.16 m, at t = 0.28 s: the path is clear from tick 3 (t = 0.3 s).
        let s = held_point_with(
            "{ kind = \"linear\", from = [0.5, 0.0, 0.5], to = [0.5, 1.0, 0.5], t0_s = 0.2, t1_s = 0.7 }",
        );
        let errors = [
            0.05, 0.05, 0.05, 0.01, 0.003, 0.001, 0.004, 0.0015, 0.001, 0.0005,
        ];
        let clearances = [0.02, 0.015, 0.04, 0.05, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1];
        let m = synthetic(&s, errors, clearances);
        assert_eq!(m.start_clearance_m, Some(0.02));
        assert_eq!(m.min_clearance_m, Some(0.015), "deeper than at the start");
        let near = |v: Option<f64>, want: f64| v.is_some_and(|v| (v - want).abs() < 1e-12);
        // Out of the margin at tick 4, the first at the safety distance.
        assert!(near(m.margin_exit_s, 0.4), "{m:?}");
        assert!(near(m.path_clear_from_s, 0.3), "{m:?}");
        // Within 2 mm for good from tick 8 (tick 7 is 4 mm off): 0.5 s after tick 3.
        assert!(near(m.recovery_s, 0.5), "{m:?}");

        // Back within 2 mm before the path clears: no time to recover.
        let m = synthetic(&s, [0.001; 10], clearances);
        assert!(near(m.recovery_s, 0.0), "{m:?}");
        // The error does not settle: no recovery time; a start outside the margin: no
        // exit time.
        let mut late = [0.001; 10];
        late[9] = 0.003;
        let m = synthetic(&s, late, [0.06; 10]);
        assert_eq!((m.recovery_s, m.margin_exit_s), (None, None), "{m:?}");
        assert_eq!(m.start_clearance_m, Some(0.06));
        // Never out of the margin: no exit time either.
        let m = synthetic(&s, errors, [0.01; 10]);
        assert_eq!(m.margin_exit_s, None, "{m:?}");
    }

    #[test]
    fn a_path_never_blocked_or_still_blocked_at_the_end_has_no_clearing_time() {
        let far = held_point_with("{ kind = \"static\", position = [0.5, 0.5, 0.5] }");
        let on = held_point_with("{ kind = \"static\", position = [0.5, 0.0, 0.6] }");
        for s in [far, on] {
            let m = synthetic(&s, [0.0; 10], [0.1; 10]);
            assert_eq!((m.path_clear_from_s, m.recovery_s), (None, None), "{m:?}");
        }
    }
}
