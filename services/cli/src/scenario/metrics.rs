//! Scenario metrics, computed only from what the sim published (JointState, Distances
//! and SimEvent of every tick) plus the scenario file and the robot model. Pure.
//!
//! The definitions (also in `config/scenarios/README.md`, "Metrics"):
//! - the run's ticks are 1..=T with `T = round(duration_s / dt)`, at times `t = tick dt`;
//!   tick 0 (the start, before any step) is not counted;
//! - *tracking ticks* are the run's ticks with `t >= metrics_from_s`;
//! - percentiles are nearest-rank: the `ceil(p n)`-th smallest of `n` values.

use std::collections::BTreeMap;

use zenarm_config::scenario::Scenario;
use zenarm_messages::{Distances, JointState, Pose, SimEvent, SimEventKind};
use zenarm_model::Robot;
use zenarm_sim::obstacles::{Part, parts_of, pose_from_wire};

use super::shapes::wire_shape;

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
    /// The sim's `compute_us` (physics step and distances) of ticks 1..=T, us.
    pub sim_tick_us: Vec<f64>,
    /// Solver iterations per answered tick, when the strategy has a solver.
    pub solver_iterations: Vec<f64>,
    /// Ticks the controller answered with its fallback (`None`: no controller node).
    pub fallback_ticks: Option<usize>,
    /// The offline plan's solver statistics (the `sqp` strategy).
    pub plan: Option<zenarm_messages::SolverStats>,
    /// Wall time of the whole run, s.
    pub wall_time_s: f64,
}

/// The metrics: one flat JSON object (`None` values are `null`: not applicable, e.g.
/// clearance with no obstacle).
pub type Metrics = BTreeMap<String, serde_json::Value>;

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

fn put(m: &mut Metrics, key: &str, value: Option<f64>) {
    let v = value
        .filter(|v| v.is_finite())
        .and_then(serde_json::Number::from_f64)
        .map_or(serde_json::Value::Null, serde_json::Value::Number);
    m.insert(key.to_owned(), v);
}

fn put_count(m: &mut Metrics, key: &str, value: usize) {
    m.insert(key.to_owned(), serde_json::Value::from(value as u64));
}

/// The obstacles of a scenario as parry parts, posed at time `t`.
struct ScenarioObstacles {
    parts: Vec<(Vec<Part>, usize)>,
}

impl ScenarioObstacles {
    fn new(scenario: &Scenario) -> Self {
        Self {
            parts: scenario
                .obstacles
                .iter()
                .enumerate()
                .map(|(i, o)| (parts_of(&wire_shape(&o.shape)), i))
                .collect(),
        }
    }

    /// Whether the point `p` is farther than `margin` from every obstacle at time `t`.
    fn clear_of_all(&self, scenario: &Scenario, t: f64, p: [f64; 3], margin: f64) -> bool {
        use zenarm_sim::obstacles::point_distance;
        self.parts.iter().all(|(parts, i)| {
            let pose = pose_from_wire(&Pose::at(scenario.obstacles[*i].motion.position(t)));
            point_distance(&p, &pose, parts) > margin
        })
    }
}

/// Computes the metrics of a run.
pub fn compute(scenario: &Scenario, strategy: &str, robot: &Robot, record: &RunRecord) -> Metrics {
    let mut m = Metrics::new();
    m.insert("scenario".into(), scenario.name.clone().into());
    m.insert("strategy".into(), strategy.into());
    let dt = record.dt_s;
    let last_tick = (scenario.duration_s / dt).round() as u64;
    let run: Vec<(&JointState, &Distances)> = record
        .states
        .iter()
        .zip(&record.distances)
        .filter(|(s, _)| s.tick >= 1 && s.tick <= last_tick)
        .collect();
    put_count(&mut m, "ticks", run.len());

    // Clearance.
    let minima: Vec<f64> = run.iter().filter_map(|(_, d)| d.min_distance()).collect();
    put(
        &mut m,
        "min_clearance_m",
        minima.iter().copied().reduce(f64::min),
    );
    put_count(
        &mut m,
        "ticks_below_safety",
        minima
            .iter()
            .filter(|d| **d < scenario.safety_distance_m)
            .count(),
    );
    put_count(
        &mut m,
        "penetration_ticks",
        minima.iter().filter(|d| **d < 0.0).count(),
    );

    // Tracking.
    let obstacles = ScenarioObstacles::new(scenario);
    let largest_radius = robot
        .capsules()
        .iter()
        .map(|c| c.radius)
        .fold(0.0, f64::max);
    let margin = scenario.safety_distance_m + largest_radius;
    let mut errors = Vec::new();
    let mut free_errors = Vec::new();
    for (state, _) in &run {
        let t = state.tick as f64 * dt;
        if t < scenario.metrics_from_s {
            continue;
        }
        let target = scenario.task.target(t);
        let p = state.flange.position;
        let e =
            ((p[0] - target[0]).powi(2) + (p[1] - target[1]).powi(2) + (p[2] - target[2]).powi(2))
                .sqrt();
        errors.push(e);
        if obstacles.clear_of_all(scenario, t, target, margin) {
            free_errors.push(e);
        }
    }
    let rms = |v: &[f64]| {
        (!v.is_empty()).then(|| (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt())
    };
    put(&mut m, "tracking_rms_m", rms(&errors));
    put(
        &mut m,
        "tracking_max_m",
        errors.iter().copied().reduce(f64::max),
    );
    put(&mut m, "tracking_rms_free_m", rms(&free_errors));
    put_count(&mut m, "tracking_ticks", errors.len());
    put_count(&mut m, "tracking_free_ticks", free_errors.len());

    // Limits.
    let limits = robot.limits();
    let tolerance = 1e-9;
    put_count(
        &mut m,
        "joint_limit_violation_ticks",
        run.iter()
            .filter(|(s, _)| {
                s.q.iter()
                    .zip(&limits)
                    .any(|(q, l)| *q < l.lower - tolerance || *q > l.upper + tolerance)
            })
            .count(),
    );
    put_count(
        &mut m,
        "velocity_limit_violation_ticks",
        run.iter()
            .filter(|(s, _)| {
                s.qd.iter()
                    .zip(&limits)
                    .any(|(v, l)| v.abs() > l.velocity + tolerance)
            })
            .count(),
    );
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
    put_count(&mut m, "acceleration_limit_violation_ticks", acc_violations);
    put(
        &mut m,
        "joint_acc_rms",
        (!acc_sq.is_empty()).then(|| (acc_sq.iter().sum::<f64>() / acc_sq.len() as f64).sqrt()),
    );
    let joints = run.first().map_or(0, |(s, _)| s.q.len());
    let jitter = (0..joints)
        .map(|j| {
            let x: Vec<f64> = run.iter().map(|(s, _)| s.q[j]).collect();
            spectral_peak_above(&x, dt, 2.0)
        })
        .fold(0.0, f64::max);
    put(&mut m, "jitter_peak_above_2hz_rad", Some(jitter));

    // Timing and events.
    let us = &record.controller_tick_us;
    put(&mut m, "controller_tick_us_p50", percentile(us, 0.5));
    put(&mut m, "controller_tick_us_p99", percentile(us, 0.99));
    put(
        &mut m,
        "controller_tick_us_max",
        us.iter().copied().reduce(f64::max),
    );
    let sim = &record.sim_tick_us;
    put(&mut m, "sim_tick_us_p50", percentile(sim, 0.5));
    put(&mut m, "sim_tick_us_p99", percentile(sim, 0.99));
    put(
        &mut m,
        "sim_tick_us_max",
        sim.iter().copied().reduce(f64::max),
    );
    let it = &record.solver_iterations;
    put(&mut m, "solver_iterations_p50", percentile(it, 0.5));
    put(&mut m, "solver_iterations_p99", percentile(it, 0.99));
    put(
        &mut m,
        "solver_iterations_max",
        it.iter().copied().reduce(f64::max),
    );
    m.insert(
        "fallback_ticks".into(),
        record
            .fallback_ticks
            .map_or(serde_json::Value::Null, |n| (n as u64).into()),
    );
    let plan = record.plan.as_ref();
    m.insert(
        "plan_status".into(),
        plan.map_or(serde_json::Value::Null, |p| {
            format!("{:?}", p.status).to_lowercase().into()
        }),
    );
    m.insert(
        "plan_iterations".into(),
        plan.map_or(serde_json::Value::Null, |p| p.iterations.into()),
    );
    put(&mut m, "plan_solve_s", plan.map(|p| p.solve_time_s));
    put(
        &mut m,
        "plan_min_clearance_m",
        plan.map(|p| p.min_clearance_m),
    );
    let count = |f: fn(&SimEventKind) -> bool| record.events.iter().filter(|e| f(&e.kind)).count();
    put_count(
        &mut m,
        "missed_ticks",
        count(|k| matches!(k, SimEventKind::LockstepMiss { .. })),
    );
    put_count(
        &mut m,
        "watchdog_holds",
        count(|k| matches!(k, SimEventKind::WatchdogHold { .. })),
    );
    put_count(
        &mut m,
        "rejected_commands",
        count(|k| matches!(k, SimEventKind::CommandRejected { .. })),
    );
    put_count(
        &mut m,
        "clamped_commands",
        count(|k| matches!(k, SimEventKind::CommandClamped { .. })),
    );
    put(&mut m, "wall_time_s", Some(record.wall_time_s));
    put(
        &mut m,
        "realtime_factor",
        (record.wall_time_s > 0.0).then(|| scenario.duration_s / record.wall_time_s),
    );
    m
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
}
