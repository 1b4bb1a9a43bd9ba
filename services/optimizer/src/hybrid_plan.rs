//! One re-plan of the hybrid planner as a job: everything it needs, owned, so that the
//! node can run it on a worker thread (realtime) or the core at once (lockstep), and
//! the plan it gives.
//!
//! A plan covers the task over `horizon_steps` knots `dt_s` apart (`q_0..q_T`), solved by
//! the SQP ([`crate::sqp::solve`]) with a fixed start, the start's velocity and
//! acceleration given (so the smoothness terms reach back to it), the obstacles as
//! sensed and predicted at every knot ([`Sensing::path`]: at their estimated constant
//! velocity; one faster than `slow_obstacle_m_s` only until it has travelled
//! `fast_obstacle_travel_m`, held there after: a drop or a dash extrapolated over the
//! whole horizon would sweep the obstacle through the arm's workspace, while where it
//! stops is the next snapshots' to tell and the reactive layer's to handle now), warm-started from the previous plan at the new knots' times (moved onto a start off it, the offset fading out over 10 knots). Its first knot is where the arm will be when
//! the plan starts ([`Start`]): while the arm follows the previous plan, the first knot
//! of that plan's time grid at least `lead_s` after now, with that plan's position,
//! velocity and acceleration there; else the measured state extrapolated over the lead
//! at its velocity. A new plan thus joins the one before without a jump in position or
//! velocity.
//!
//! The plan is played as the C2 spline of [`Playback::with_slopes`] through its knots,
//! starting at the start's velocity and ending at the last step's velocity (it does not
//! brake at its horizon), and published as a [`PlannedTrajectory`] whose knot velocities
//! are that spline's: the receiver's cubic Hermite between two knots is then the
//! spline's cubic itself.
//!
//! Pure: no Zenoh, no clock.

use nalgebra::Vector3;
use zenarm_config::optimizer::HybridConfig;
use zenarm_config::scenario::Task;
use zenarm_messages::{PlanObjective, PlanWeights, PlannedTrajectory, SolveStatus, SolverStats};
use zenarm_model::Robot;

use crate::playback::{Playback, no_further_out};
use crate::problem::{Posture, Problem};
use crate::sensed::SensedObstacles;
use crate::sqp::{QpSolver, SqpSettings, solve};
use crate::warm_start;
use zenarm_geometry::Pose;

/// Weight of the plans' tracking term, 1/m^2 per knot: three times the MPC's (1000).
/// The reactive layer follows a plan as it is, so the plan's own bias (its smoothness
/// terms against the task) is the task error: at 1000 it was 1.5 to 2 mm where the
/// circle passes nearest the base, at 3000 about 0.7 mm (BENCHMARKS.md, session 14).
pub const TRACKING_WEIGHT: f64 = 3000.0;

/// The hybrid planner's parameters: `[optimizer.hybrid]` and the formulation's
/// constants (units in the names).
#[derive(Debug, Clone, PartialEq)]
pub struct HybridSettings {
    /// Knots after the first (the plan covers `horizon_steps * dt_s`).
    pub horizon_steps: usize,
    /// Time between knots, s.
    pub dt_s: f64,
    /// SQP iterations of a re-plan warm-started from the previous plan.
    pub iterations: u32,
    /// SQP iterations of a plan without a previous one, or of the retry of a failed
    /// re-plan (cold).
    pub cold_iterations: u32,
    /// A plan starts at least this long after the state it is planned from, s.
    pub lead_s: f64,
    /// Re-plan at least this often, s.
    pub replan_period_s: f64,
    /// Re-plan when the plan covers less than this beyond now, s.
    pub min_remaining_s: f64,
    /// Re-plan when a sensed obstacle is further than this from its predicted position, m.
    pub deviation_threshold_m: f64,
    /// An obstacle up to this speed is predicted at constant velocity over the whole
    /// plan, m/s.
    pub slow_obstacle_m_s: f64,
    /// A faster one is predicted to move at most this far from its last sighting, m
    /// (held there after).
    pub fast_obstacle_travel_m: f64,
    /// Whether an obstacle that turns steadily is predicted along its arc
    /// ([`crate::sensed::SensedObstacles::with_turns`]).
    pub predict_turns: bool,
    /// Minimum capsule-obstacle distance, m.
    pub safety_distance_m: f64,
    /// A re-plan starts from the previous plan while the arm is within this of it on
    /// every joint, rad.
    pub follow_plan_within_rad: f64,
    /// Cost weights: the MPC's smoothness terms (the velocity term holds the
    /// self-motion, the acceleration and jerk terms, reaching back to the start's
    /// velocity and acceleration, keep successive plans from changing the acceleration
    /// in steps) and a tracking weight three times the MPC's ([`TRACKING_WEIGHT`]).
    pub weights: PlanWeights,
    /// Fraction of the joint velocity and acceleration limits the plan uses (the rest is
    /// the reactive layer's, to move away from obstacles as they are now).
    pub limit_scale: f64,
    /// The plan stays this far inside the joint position limits, rad.
    pub joint_margin_rad: f64,
    /// Trust radius of a warm re-plan, rad (the warm start is close).
    pub trust_radius_rad: f64,
    /// Trust radius of a cold plan (none before it, or the retry of a failed re-plan),
    /// rad.
    pub cold_trust_radius_rad: f64,
    /// The subproblems' solver.
    pub qp_solver: QpSolver,
    /// The pull towards the home posture (`None`: `posture_weight` 0).
    pub posture: Option<Posture>,
    /// The jerk weight while every sensed obstacle has been slower than
    /// `slow_obstacle_m_s` over the speed memory (`weights.jerk` otherwise).
    pub slow_world_jerk_weight: f64,
    /// How long an obstacle's speed is remembered, s (time constant).
    pub obstacle_speed_memory_s: f64,
}

impl HybridSettings {
    /// The settings of `[optimizer.hybrid]`, the formulation's constants beside them;
    /// `home` (`robot.home`) is the posture the plans pull towards.
    pub fn from_config(config: &HybridConfig, home: &[f64]) -> Self {
        Self {
            horizon_steps: ((config.horizon_s / config.knot_dt_s).round() as usize).max(2),
            dt_s: config.knot_dt_s,
            iterations: config.iterations.max(1),
            cold_iterations: config.cold_iterations.max(1),
            lead_s: config.lead_s,
            replan_period_s: config.replan_period_s,
            min_remaining_s: config.min_remaining_s,
            deviation_threshold_m: config.deviation_threshold_m,
            slow_obstacle_m_s: config.slow_obstacle_m_s,
            fast_obstacle_travel_m: config.fast_obstacle_travel_m,
            predict_turns: config.predict_turns,
            safety_distance_m: config.safety_distance_m,
            follow_plan_within_rad: config.follow_plan_within_rad,
            weights: PlanWeights {
                tracking: TRACKING_WEIGHT,
                velocity: 0.1,
                acceleration: 0.05,
                jerk: 1e-3,
            },
            limit_scale: 0.6,
            joint_margin_rad: 0.02,
            trust_radius_rad: 0.2,
            cold_trust_radius_rad: 0.5,
            qp_solver: QpSolver::Banded,
            posture: (config.posture_weight > 0.0).then(|| Posture {
                reference: home.to_vec(),
                weight: config.posture_weight,
            }),
            slow_world_jerk_weight: config.slow_world_jerk_weight,
            obstacle_speed_memory_s: config.obstacle_speed_memory_s,
        }
    }

    /// Length of a plan, s.
    pub fn horizon_s(&self) -> f64 {
        self.horizon_steps as f64 * self.dt_s
    }
}

impl Default for HybridSettings {
    fn default() -> Self {
        Self::from_config(
            &HybridConfig::default(),
            &zenarm_config::RobotConfig::default().home,
        )
    }
}

/// A plan's cost weights: `settings.weights`, with the jerk weight
/// `slow_world_jerk_weight` when the plan continues the previous one (`from_plan`: the
/// arm follows its plans) and every obstacle sensed has been slower than
/// `slow_obstacle_m_s` over the speed memory. Smoother dodges round slow obstacles (the
/// jitter figure's class: the orbiting sphere of `checks/` 3.71 -> 0.99 mrad); an
/// obstacle seen fast, parked since or not, keeps the agile plans that get the arm back
/// on the task within 1 s after it leaves, and so does an arm off its plan (pushed out
/// of an obstacle's margin at the start: 0.86 -> 2.44 mm of free tracking with the
/// smoother plans there; BENCHMARKS.md, session 23).
pub fn plan_weights(
    settings: &HybridSettings,
    sensed: &SensedObstacles,
    from_plan: bool,
) -> PlanWeights {
    if from_plan && sensed.slower_than(settings.slow_obstacle_m_s) {
        PlanWeights {
            jerk: settings.slow_world_jerk_weight,
            ..settings.weights
        }
    } else {
        settings.weights
    }
}

/// Where a plan starts: the time of its first knot and the arm's state there.
#[derive(Debug, Clone, PartialEq)]
pub struct Start {
    /// Sim time of the first knot, s.
    pub time_s: f64,
    /// Joint positions, rad.
    pub q: Vec<f64>,
    /// Joint velocities, rad/s.
    pub qd: Vec<f64>,
    /// Joint accelerations, rad/s^2 (`None`: zero, for a measured start).
    pub qdd: Option<Vec<f64>>,
    /// Whether this continues the previous plan (its knot, its state there) rather
    /// than the measured state extrapolated.
    pub from_plan: bool,
}

/// A plan the core holds: what was published and what the next re-plan needs of it.
#[derive(Debug, Clone)]
pub struct Plan {
    trajectory: PlannedTrajectory,
    playback: Playback,
    stats: SolverStats,
    /// Obstacle ids and where the plan predicted them: (sim time, position) samples in
    /// time order, from the sighting it was planned from (and, for a fast obstacle, where
    /// its prediction stops moving, when that is before the first knot) through every
    /// knot; linear between samples.
    predicted: Vec<(String, Vec<TimedPosition>)>,
}

/// A sim time, s, and a position there, m.
type TimedPosition = (f64, [f64; 3]);

impl Plan {
    /// The plan as published (its `sequence` is the core's to set).
    pub fn trajectory(&self) -> &PlannedTrajectory {
        &self.trajectory
    }

    /// Numbers the plan (the core counts the plans it publishes).
    pub(crate) fn set_sequence(&mut self, sequence: u64) {
        self.trajectory.sequence = sequence;
    }

    /// How its solve went.
    pub fn stats(&self) -> &SolverStats {
        &self.stats
    }

    /// Sim time of its first knot, s.
    pub fn start_s(&self) -> f64 {
        self.trajectory.start_time_s
    }

    /// Sim time of its last knot, s.
    pub fn end_s(&self) -> f64 {
        self.trajectory.end_time_s()
    }

    /// Number of knots.
    pub fn knots(&self) -> usize {
        self.trajectory.positions.len()
    }

    /// Position and velocity at sim time `t` (the spline; held at rest outside it).
    pub fn sample(&self, t: f64) -> (Vec<f64>, Vec<f64>) {
        self.playback.sample(t - self.start_s())
    }

    /// Acceleration at sim time `t` (the spline's; zero outside it).
    pub fn acceleration(&self, t: f64) -> Vec<f64> {
        self.playback.acceleration(t - self.start_s())
    }

    /// The obstacles it was planned around, by id (sorted).
    pub fn obstacle_ids(&self) -> impl Iterator<Item = &str> {
        self.predicted.iter().map(|(id, _)| id.as_str())
    }

    /// Where the plan predicted obstacle `id` at sim time `t`: from the sighting it was
    /// planned from through its knots, linear between them (between the sighting and the
    /// first knot too: the lead, which the plan covers), held before the sighting and
    /// after the last knot (`None`: the plan does not know the obstacle).
    pub fn predicted_position(&self, id: &str, t: f64) -> Option<[f64; 3]> {
        let (_, samples) = self.predicted.iter().find(|(i, _)| i == id)?;
        let (t_first, first) = *samples.first()?;
        if t.is_nan() || t <= t_first {
            // Before the sighting (or a non-finite time): the sighting.
            return Some(first);
        }
        let next = samples.partition_point(|(ts, _)| *ts <= t);
        let Some(&(t_b, b)) = samples.get(next) else {
            return samples.last().map(|(_, p)| *p);
        };
        let (t_a, a) = samples[next - 1];
        let u = if t_b > t_a {
            (t - t_a) / (t_b - t_a)
        } else {
            1.0
        };
        Some(std::array::from_fn(|i| a[i] + (b[i] - a[i]) * u))
    }
}

/// A re-plan ready to run: the problem, its warm start and settings, and what the core
/// needs to take its result back.
#[derive(Debug, Clone)]
pub struct PlanJob {
    /// The core's epoch when it was made (a result from an older epoch, made before a
    /// sim reset or loss, is dropped).
    pub epoch: u64,
    /// The tick of the state it was planned from.
    pub planned_at_tick: u64,
    /// The sim time of that state, s.
    pub planned_at_s: f64,
    /// Where the plan starts.
    pub start: Start,
    problem: Problem,
    initial: Vec<Vec<f64>>,
    sqp: SqpSettings,
    ids: Vec<String>,
    /// Per obstacle (as `ids`), where it is predicted before the first knot: at the
    /// sighting and, for a fast one, where its prediction stops moving.
    lead_in: Vec<Vec<TimedPosition>>,
}

/// A re-plan's outcome.
#[derive(Debug, Clone)]
pub struct PlanResult {
    /// The job's epoch.
    pub epoch: u64,
    /// The tick of the state it was planned from.
    pub planned_at_tick: u64,
    /// Where the plan starts.
    pub start: Start,
    /// How the solve went (`solve_time_s` 0: the caller times it).
    pub stats: SolverStats,
    /// The plan (`None` when the solve failed: nothing to follow).
    pub plan: Option<Plan>,
}

/// The obstacles as sensed, and the sim time of the snapshot that showed them.
#[derive(Debug, Clone, Copy)]
pub struct Sensing<'a> {
    /// The estimate.
    pub obstacles: &'a SensedObstacles,
    /// Sim time of the last snapshot, s.
    pub seen_s: f64,
}

impl Sensing<'_> {
    /// Per obstacle (in the order of [`path`](Self::path)'s poses), the prediction
    /// before `t0` as (sim time, position) samples: the last sighting, and for one
    /// faster than `slow_m_s` the point where it has travelled `travel_m`, when that is
    /// before `t0`. With the poses of `path` after them, the prediction at any time from
    /// the sighting on.
    pub fn lead_in(&self, t0: f64, slow_m_s: f64, travel_m: f64) -> Vec<Vec<TimedPosition>> {
        let n = self.obstacles.len();
        let seen = self.obstacles.positions_at(&vec![self.seen_s; n]);
        let stops = self.obstacles.stop_times(slow_m_s, travel_m);
        let at_stop = self.obstacles.positions_at(&stops);
        (0..n)
            .map(|o| {
                let mut samples = Vec::with_capacity(2);
                if self.seen_s < t0 {
                    samples.push((self.seen_s, seen[o]));
                    if stops[o] < t0 {
                        samples.push((stops[o], at_stop[o]));
                    }
                }
                samples
            })
            .collect()
    }

    /// The obstacles' predicted poses at `t0 + k dt`, `k = 0..=steps`: each at its
    /// estimated constant velocity from the last sighting; one faster than `slow_m_s`
    /// only until it has travelled `travel_m`, held there after (orientation held
    /// throughout).
    pub fn path(
        &self,
        t0: f64,
        dt: f64,
        steps: usize,
        slow_m_s: f64,
        travel_m: f64,
    ) -> Vec<Vec<Pose>> {
        self.obstacles
            .path_bounded(t0, dt, steps, slow_m_s, travel_m)
    }
}

/// The arm at sim time `now`, as measured.
#[derive(Debug, Clone, Copy)]
pub struct Measured<'a> {
    /// Sim time, s.
    pub now_s: f64,
    /// Joint positions, rad.
    pub q: &'a [f64],
    /// Joint velocities, rad/s.
    pub qd: &'a [f64],
}

/// Where a plan made at `arm.now_s` starts: on `previous`'s grid while the arm follows
/// it (or before it has started: the arm is then on the plan before it, which joins it),
/// else the measured state extrapolated over the lead.
pub fn start(
    robot: &Robot,
    settings: &HybridSettings,
    arm: Measured<'_>,
    previous: Option<&Plan>,
) -> Start {
    let earliest = arm.now_s + settings.lead_s;
    if let Some(p) = previous {
        let following = arm.now_s < p.start_s()
            || (arm.now_s <= p.end_s() && {
                let (plan_q, _) = p.sample(arm.now_s);
                plan_q
                    .iter()
                    .zip(arm.q)
                    .all(|(a, b)| (a - b).abs() <= settings.follow_plan_within_rad)
            });
        let dt = p.trajectory.dt_s;
        // The first knot at or after `earliest` (a nudge keeps a time on a knot there).
        let k = ((earliest - p.start_s()) / dt - 1e-9).ceil().max(0.0) as usize;
        // Not the last knot: the spline is held there, its acceleration not its own.
        if following && k + 1 < p.knots() {
            let t = &p.trajectory;
            return Start {
                time_s: p.start_s() + k as f64 * dt,
                q: t.positions[k].clone(),
                qd: t.velocities[k].clone(),
                qdd: Some(p.playback.acceleration(k as f64 * dt)),
                from_plan: true,
            };
        }
    }
    let mut q: Vec<f64> = arm
        .q
        .iter()
        .zip(arm.qd)
        .map(|(q, v)| q + v * settings.lead_s)
        .collect();
    let raw = q.clone();
    robot.clamp_to_limits(&mut q);
    let qd = arm
        .qd
        .iter()
        .zip(robot.limits())
        .zip(raw.iter().zip(&q))
        .map(|((v, l), (raw, clamped))| {
            no_further_out(v.clamp(-l.velocity, l.velocity), *raw, *clamped)
        })
        .collect();
    Start {
        time_s: earliest,
        q,
        qd,
        qdd: None,
        from_plan: false,
    }
}

impl PlanJob {
    /// The re-plan of `task` for the arm measured at `arm` with the obstacles as
    /// `sensed` (their predicted path over the plan's knots, [`Sensing::path`]),
    /// starting on `previous`'s grid while the arm follows it ([`start`]), and
    /// warm-started from `previous` when `warm` (cold, the start held as the first
    /// guess with the cold iterations and trust radius, without one or when not
    /// `warm`: the retry of a failed re-plan).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        robot: &Robot,
        settings: &HybridSettings,
        task: &Task,
        sensed: Sensing<'_>,
        arm: Measured<'_>,
        previous: Option<&Plan>,
        warm: bool,
        epoch: u64,
        planned_at_tick: u64,
    ) -> Self {
        let s = settings;
        let h = s.horizon_steps.max(2);
        let start = start(robot, s, arm, previous);
        let t0 = start.time_s;
        let mut limits = robot.limits();
        for ((l, q0), v0) in limits.iter_mut().zip(&start.q).zip(&start.qd) {
            // The start's velocity is the previous plan's (or the measured one): within
            // the rows of the first step even where it is above the scaled limit.
            l.velocity = (l.velocity * s.limit_scale).max(v0.abs());
            l.acceleration *= s.limit_scale;
            l.lower = (l.lower + s.joint_margin_rad).min(*q0);
            l.upper = (l.upper - s.joint_margin_rad).max(*q0);
        }
        let obstacles = sensed.obstacles.obstacles();
        let ids: Vec<String> = obstacles.iter().map(|o| o.id.clone()).collect();
        let obstacle_path = (!obstacles.is_empty())
            .then(|| sensed.path(t0, s.dt_s, h, s.slow_obstacle_m_s, s.fast_obstacle_travel_m));
        let lead_in = sensed.lead_in(t0, s.slow_obstacle_m_s, s.fast_obstacle_travel_m);
        let guess = previous.filter(|_| warm);
        let cold = guess.is_none();
        let problem = Problem {
            start: start.q.clone(),
            free_start: false,
            targets: (0..=h)
                .map(|k| Vector3::from(task.target(t0 + k as f64 * s.dt_s)))
                .collect(),
            dt: s.dt_s,
            weights: plan_weights(s, sensed.obstacles, start.from_plan),
            safety_distance_m: s.safety_distance_m,
            obstacles,
            objective: PlanObjective::Constrained,
            max_iterations: if cold {
                s.cold_iterations
            } else {
                s.iterations
            },
            limits: limits.clone(),
            obstacle_path,
            start_velocity: Some(start.qd.clone()),
            start_acceleration: start.qdd.clone(),
            posture: s.posture.clone(),
        };
        // Warm start: the previous plan at the new knots' times (held past its end),
        // moved onto a start from the measured arm, pushed off the plan by the reactive
        // layer ([`warm_start`]). A start on the previous plan (its knot) is not moved.
        // Cold: the start held.
        let offset: Option<Vec<f64>> = guess
            .filter(|_| !start.from_plan)
            .map(|p| warm_start::offset(&start.q, &p.sample(t0).0));
        let initial: Vec<Vec<f64>> = (0..=h)
            .map(|k| match (k, guess) {
                (0, _) | (_, None) => start.q.clone(),
                (_, Some(p)) => {
                    let (mut q, _) = p.sample(t0 + k as f64 * s.dt_s);
                    if let Some(offset) = &offset {
                        warm_start::move_by_fading(&mut q, offset, k);
                    }
                    for (v, l) in q.iter_mut().zip(&limits) {
                        *v = l.clamp(*v);
                    }
                    q
                }
            })
            .collect();
        let sqp = SqpSettings {
            trust_radius_rad: if cold {
                s.cold_trust_radius_rad
            } else {
                s.trust_radius_rad
            },
            penalty: 1e4,
            qp_tolerance: 1e-6,
            qp_refinement_passes: 1,
            qp_equilibration: false,
            qp_solver: s.qp_solver,
            ..SqpSettings::default()
        };
        Self {
            epoch,
            planned_at_tick,
            planned_at_s: arm.now_s,
            start,
            problem,
            initial,
            sqp,
            ids,
            lead_in,
        }
    }

    /// The problem it solves.
    pub fn problem(&self) -> &Problem {
        &self.problem
    }

    /// Solves it for `robot` (the robot it was made for).
    pub fn run(self, robot: &Robot) -> PlanResult {
        let solution = solve(robot, &self.problem, Some(&self.initial), &self.sqp);
        let stats = solution.stats.clone();
        let plan = (stats.status != SolveStatus::Failed).then(|| self.plan(robot, solution));
        PlanResult {
            epoch: self.epoch,
            planned_at_tick: self.planned_at_tick,
            start: self.start,
            stats,
            plan,
        }
    }

    /// The solution as a plan: the spline from the start's velocity to the last step's,
    /// its velocities at the knots, the obstacles' predicted positions.
    fn plan(&self, robot: &Robot, solution: crate::sqp::Solution) -> Plan {
        let dt = self.problem.dt;
        let w = solution.waypoints;
        let h = w.len() - 1;
        let end: Vec<f64> = (0..w[h].len())
            .map(|j| (w[h][j] - w[h - 1][j]) / dt)
            .collect();
        let limits = robot.limits();
        let playback = Playback::with_slopes(
            w.clone(),
            dt,
            limits.clone(),
            Some(&self.start.qd),
            Some(&end),
        );
        // The spline's velocity at every knot; at the last, its end slope (the playback
        // holds the plan at rest from there, which is not the spline).
        let velocities: Vec<Vec<f64>> = (0..=h)
            .map(|k| {
                if k < h {
                    playback.sample(k as f64 * dt).1
                } else {
                    end.iter()
                        .zip(&limits)
                        .map(|(v, l)| v.clamp(-l.velocity, l.velocity))
                        .collect()
                }
            })
            .collect();
        // The start's velocity exactly (the spline reproduces it up to rounding).
        let mut velocities = velocities;
        velocities[0] = self.start.qd.clone();
        let predicted = self
            .ids
            .iter()
            .enumerate()
            .map(|(o, id)| {
                let lead_in = self.lead_in.get(o).map_or(&[][..], |l| l.as_slice());
                let knots = (0..=h).map(|k| {
                    let p = self.problem.obstacle_pose(o, k).translation;
                    (self.start.time_s + k as f64 * dt, [p.x, p.y, p.z])
                });
                (id.clone(), lead_in.iter().copied().chain(knots).collect())
            })
            .collect();
        Plan {
            trajectory: PlannedTrajectory {
                sequence: 0,
                planned_at_tick: self.planned_at_tick,
                start_time_s: self.start.time_s,
                dt_s: dt,
                positions: w,
                velocities,
                status: solution.stats.status,
                min_clearance_m: solution.stats.min_clearance_m,
            },
            playback,
            stats: solution.stats,
            predicted,
        }
    }
}
