//! Receding-horizon MPC: every few ticks, the SQP over a short horizon from the arm's
//! current state (position, velocity and acceleration: the last plan's at its latest
//! waypoint time while the arm follows it, else the measured ones now), with the
//! obstacles where they are now or, through [`Mpc::solve_predicted`], where they are
//! predicted to be at each waypoint of the horizon, warm-started from the previous
//! solution shifted to the current time, for one or a few SQP iterations, the
//! subproblems solved by the banded interior-point method ([`crate::ipm`], Clarabel
//! taking any it refuses); the result is played back as a spline that starts at the
//! arm's velocity and does not brake at the horizon. While the arm follows its plan,
//! re-plans keep that plan's time grid: a re-plan between two of its waypoints starts
//! from the earlier one, so it can run every tick.
//!
//! Pure: the caller supplies the time, the state and the obstacles (and their
//! prediction), and times the call.

use nalgebra::Vector3;
use zenarm_config::scenario::Task;
use zenarm_geometry::Pose;
use zenarm_messages::{PlanObjective, PlanWeights, SolverStats};
use zenarm_model::{JointLimits, Robot};

use crate::playback::{Playback, no_further_out};
use crate::problem::{Obstacle, Problem};
use crate::sqp::{QpSolver, SqpSettings, solve};
use crate::warm_start;

/// MPC parameters (units in the names).
#[derive(Debug, Clone, PartialEq)]
pub struct MpcSettings {
    /// Steps in the horizon (waypoints after the current state).
    pub horizon: usize,
    /// Time between horizon waypoints, s.
    pub dt_s: f64,
    /// SQP iterations per re-solve.
    pub iterations: u32,
    /// Cost weights.
    pub weights: PlanWeights,
    /// Minimum capsule-obstacle distance, m.
    pub safety_distance_m: f64,
    /// Fraction of the joint velocity and acceleration limits the plan uses.
    pub limit_scale: f64,
    /// The plan stays this far inside the joint position limits, rad.
    pub joint_margin_rad: f64,
    /// Trust radius of each re-solve, rad (small: the warm start is close).
    pub trust_radius_rad: f64,
    /// Clarabel's tolerance (looser than an offline plan's: the next re-solve refines).
    pub qp_tolerance: f64,
    /// Clarabel's iterative-refinement passes per KKT solve (see
    /// [`SqpSettings::qp_refinement_passes`]).
    pub qp_refinement_passes: u32,
    /// Whether Clarabel equilibrates each subproblem (see
    /// [`SqpSettings::qp_equilibration`]; off by default here).
    pub qp_equilibration: bool,
    /// The subproblems' solver.
    pub qp_solver: QpSolver,
    /// A re-solve starts from the last plan's position and velocity at that time when
    /// every joint of the arm is within this of it, rad; from the measured state when not.
    pub follow_plan_within_rad: f64,
    /// Sensed obstacles up to this speed are predicted at their constant velocity over
    /// the whole horizon, m/s ([`crate::tracking`]; `optimizer.mpc_slow_obstacle_m_s`).
    pub slow_obstacle_m_s: f64,
    /// A faster one only this far on from its last sighting, then held, m
    /// (`optimizer.mpc_fast_obstacle_travel_m`).
    pub fast_obstacle_travel_m: f64,
    /// An obstacle seen faster than `slow_obstacle_m_s` is kept further away by
    /// `(v^2 - slow^2) / (2 braking)`, m/s^2 ([`crate::sensed::SensedObstacles::margins`];
    /// `optimizer.mpc_fast_obstacle_braking_m_s2`; 0: no margin).
    pub fast_obstacle_braking_m_s2: f64,
    /// The largest such margin, m (`optimizer.mpc_fast_obstacle_margin_cap_m`).
    pub fast_obstacle_margin_cap_m: f64,
    /// The time constant over which a speed seen is forgotten, s
    /// (`optimizer.mpc_obstacle_speed_memory_s`).
    pub obstacle_speed_memory_s: f64,
    /// The fastest such a margin grows, m/s
    /// (`optimizer.mpc_fast_obstacle_margin_growth_m_s`).
    pub fast_obstacle_margin_growth_m_s: f64,
}

impl Default for MpcSettings {
    fn default() -> Self {
        Self {
            horizon: 20,
            dt_s: 0.05,
            iterations: 1,
            // The velocity term holds the joints the flange position does not depend on
            // (joint 7; the arm's self-motion) instead of letting them coast into their
            // limits; the acceleration and jerk terms, which reach back to the arm's
            // current velocity and acceleration, keep successive re-plans from changing
            // the acceleration in steps (BENCHMARKS.md, the `mpc` strategy).
            weights: PlanWeights {
                tracking: 1000.0,
                velocity: 0.1,
                acceleration: 0.05,
                jerk: 1e-3,
            },
            safety_distance_m: 0.05,
            limit_scale: 0.6,
            joint_margin_rad: 0.02,
            trust_radius_rad: 0.2,
            qp_tolerance: 1e-6,
            qp_refinement_passes: 1,
            qp_equilibration: false,
            qp_solver: QpSolver::Banded,
            follow_plan_within_rad: 0.005,
            slow_obstacle_m_s: 0.3,
            fast_obstacle_travel_m: 0.25,
            fast_obstacle_braking_m_s2: 4.0,
            fast_obstacle_margin_cap_m: 0.1,
            obstacle_speed_memory_s: 10.0,
            fast_obstacle_margin_growth_m_s: 0.25,
        }
    }
}

/// A plan and where it starts.
#[derive(Debug)]
struct Plan {
    playback: Playback,
    /// The time of its first waypoint, s.
    t0: f64,
    /// The state it starts from at `t0`: position, velocity, acceleration.
    start: (Vec<f64>, Vec<f64>, Vec<f64>),
    /// The obstacles' poses at its waypoints its problem was given, if any.
    obstacle_path: Option<Vec<Vec<Pose>>>,
}

impl Plan {
    /// Whole horizon steps of `dt` from the plan's start to `t` (a nudge of 1e-6 step
    /// keeps a time on a waypoint from rounding down to the one before).
    fn steps_to(&self, t: f64, dt: f64) -> f64 {
        ((t - self.t0) / dt + 1e-6).floor()
    }
}

/// The receding-horizon controller's state between re-solves.
#[derive(Debug)]
pub struct Mpc {
    robot: Robot,
    settings: MpcSettings,
    /// The last plan.
    last: Option<Plan>,
}

impl Mpc {
    /// A controller for `robot`.
    pub fn new(robot: Robot, settings: MpcSettings) -> Self {
        Self {
            robot,
            settings,
            last: None,
        }
    }

    /// The robot it plans for.
    pub fn robot(&self) -> &Robot {
        &self.robot
    }

    /// The parameters.
    pub fn settings(&self) -> &MpcSettings {
        &self.settings
    }

    /// Forgets the last plan (the next solve starts cold).
    pub fn reset(&mut self) {
        self.last = None;
    }

    /// The time of the current plan's first waypoint and the obstacles' poses at its
    /// waypoints as its problem had them (`obstacle_path[k][o]` at `t0 + k dt`), if it
    /// was planned with moving obstacles ([`Mpc::solve_predicted`]).
    pub fn obstacle_path(&self) -> Option<(f64, &[Vec<Pose>])> {
        let plan = self.last.as_ref()?;
        Some((plan.t0, plan.obstacle_path.as_deref()?))
    }

    /// The current plan's target at time `t` (position and velocity), if there is one.
    pub fn sample(&self, t: f64) -> Option<(Vec<f64>, Vec<f64>)> {
        self.last.as_ref().map(|p| p.playback.sample(t - p.t0))
    }

    /// Re-solves at time `t` for the arm measured at `(q, qd)` tracking `task`, the
    /// obstacles held where they are; returns the solver's statistics.
    pub fn solve(
        &mut self,
        t: f64,
        q: &[f64],
        qd: &[f64],
        task: &Task,
        obstacles: Vec<Obstacle>,
    ) -> SolverStats {
        self.solve_predicted(t, q, qd, task, obstacles, |_, _, _| None)
    }

    /// [`Mpc::solve`] with the obstacles moving over the horizon: `path(t_start, dt,
    /// steps)` gives their poses at `t_start + k dt`, `k = 0..=steps`, in `obstacles`
    /// order, as [`Problem::obstacle_path`] takes them (e.g.
    /// [`crate::sensed::SensedObstacles::path`]); `None` holds them at their poses. The
    /// plan's start `t_start` is not `t` while the arm follows the last plan (it is that
    /// plan's latest waypoint time at or before `t`), so the path is asked for once it is
    /// known.
    pub fn solve_predicted(
        &mut self,
        t: f64,
        q: &[f64],
        qd: &[f64],
        task: &Task,
        obstacles: Vec<Obstacle>,
        path: impl FnOnce(f64, f64, usize) -> Option<Vec<Vec<Pose>>>,
    ) -> SolverStats {
        let s = &self.settings;
        let h = s.horizon.max(1);
        // While the arm follows the last plan, the new one starts from that plan's state
        // at the latest of its waypoint times at or before now (its own start when `t`
        // is still in its first step), on the same time grid. Re-planning from the
        // measured state restarted every plan from the drive's lag, which the smoothness
        // terms then resist catching up (4 mm of steady tracking error on the front
        // circle); re-planning from the plan's state between its waypoints fed the
        // spline's acceleration there, which is not the plan's, back into the next plan
        // and made frequent re-plans shake the arm (BENCHMARKS.md). An arm that lags
        // further (a drive at its limits: at 0.05 rad the report's scenario had the drive
        // over its acceleration limits on a third of the ticks), is held, pushed or
        // driven by another source is re-planned from where it is, now.
        let following = self.last.as_ref().filter(|p| {
            // Within the plan's horizon (short of its end, where it is held)...
            if p.steps_to(t, s.dt_s) >= h as f64 {
                return false;
            }
            // ...and the arm within reach of it.
            let (plan_q, _) = p.playback.sample(t - p.t0);
            plan_q
                .iter()
                .zip(q)
                .all(|(a, b)| (a - b).abs() <= s.follow_plan_within_rad)
        });
        let (t_start, q, qd, start_acceleration) = match following {
            Some(plan) => {
                let steps = plan.steps_to(t, s.dt_s).max(0.0);
                if steps == 0.0 {
                    let (q, v, a) = plan.start.clone();
                    (plan.t0, q, v, Some(a))
                } else {
                    // (Never later than now: `since` may round up by the nudge.)
                    let since = (steps * s.dt_s).min(t - plan.t0);
                    let (q, v) = plan.playback.sample(since);
                    let a = plan.playback.acceleration(since);
                    (plan.t0 + since, q, v, Some(a))
                }
            }
            // What the arm is doing now is what the last plan asked of it.
            None => (
                t,
                q.to_vec(),
                qd.to_vec(),
                self.last
                    .as_ref()
                    .map(|p| p.playback.acceleration(t - p.t0)),
            ),
        };
        let t = t_start;
        let (q, qd) = (&q[..], &qd[..]);
        let mut start = q.to_vec();
        self.robot.clamp_to_limits(&mut start);
        let mut limits = self.robot.limits();
        for (l, q0) in limits.iter_mut().zip(&start) {
            l.velocity *= s.limit_scale;
            l.acceleration *= s.limit_scale;
            l.lower = (l.lower + s.joint_margin_rad).min(*q0);
            l.upper = (l.upper - s.joint_margin_rad).max(*q0);
        }
        // Within the velocity limits, and not moving further out at a joint the clamp put
        // on its position limit (a plan could not brake that in its first step).
        let velocity: Vec<f64> = qd
            .iter()
            .zip(&limits)
            .zip(q.iter().zip(&start))
            .map(|((v, l), (measured, clamped))| {
                no_further_out(v.clamp(-l.velocity, l.velocity), *measured, *clamped)
            })
            .collect();
        let problem = Problem {
            start: start.clone(),
            free_start: false,
            targets: (0..=h)
                .map(|k| Vector3::from(task.target(t + k as f64 * s.dt_s)))
                .collect(),
            dt: s.dt_s,
            weights: s.weights,
            safety_distance_m: s.safety_distance_m,
            obstacles,
            objective: PlanObjective::Constrained,
            max_iterations: s.iterations,
            limits: limits.clone(),
            obstacle_path: path(t, s.dt_s, h),
            start_velocity: Some(velocity.clone()),
            start_acceleration: start_acceleration.clone(),
            posture: None,
        };
        // Warm start: the previous plan shifted to now, moved onto a start off it (the
        // measured arm, pushed or knocked away: [`warm_start`]; without it the re-plans
        // failed for 295 ticks of a 1.2 m/s drop onto the elbow,
        // config/scenarios/checks/elbow-drop-fast.toml). Cold: hold the current pose.
        let offset: Option<Vec<f64>> = match following {
            Some(_) => None,
            None => self.sample(t).map(|(q, _)| warm_start::offset(&start, &q)),
        };
        let initial: Vec<Vec<f64>> = (0..=h)
            .map(|k| {
                if k == 0 {
                    return start.clone();
                }
                match self.sample(t + k as f64 * s.dt_s) {
                    Some((mut q, _)) => {
                        if let Some(offset) = &offset {
                            warm_start::move_by_fading(&mut q, offset, k);
                        }
                        for (v, l) in q.iter_mut().zip(&limits) {
                            *v = l.clamp(*v);
                        }
                        q
                    }
                    None => start.clone(),
                }
            })
            .collect();
        let settings = SqpSettings {
            trust_radius_rad: s.trust_radius_rad,
            penalty: 1e4,
            qp_tolerance: s.qp_tolerance,
            qp_refinement_passes: s.qp_refinement_passes,
            qp_equilibration: s.qp_equilibration,
            qp_solver: s.qp_solver,
            ..SqpSettings::default()
        };
        let solution = solve(&self.robot, &problem, Some(&initial), &settings);
        if solution.stats.status == zenarm_messages::SolveStatus::Failed {
            // Keep following the previous plan, if any; the next re-solve tries again.
            return solution.stats;
        }
        let end: Vec<f64> = {
            let w = &solution.waypoints;
            (0..w[h].len())
                .map(|j| (w[h][j] - w[h - 1][j]) / s.dt_s)
                .collect()
        };
        // Played back within the plan's own position bounds (the margin inside the
        // joints' limits, or the start where it began outside it): between waypoints on
        // such a bound the spline bulges past it, by about v dt / 7 from a start moving
        // at v, and the drive carries the arm further; the next re-plan, from that
        // measured start, allowed it there, and so on, until the joint met its hard
        // limit (BENCHMARKS.md, "Session 21"). The velocity limits stay the joints'
        // own: the plan's scaled ones hold at its waypoints, not between them.
        let bounds: Vec<JointLimits> = self
            .robot
            .limits()
            .into_iter()
            .zip(&limits)
            .map(|(joint, plan)| JointLimits {
                lower: plan.lower,
                upper: plan.upper,
                ..joint
            })
            .collect();
        let playback = Playback::with_slopes(
            solution.waypoints,
            s.dt_s,
            bounds,
            Some(&velocity),
            Some(&end),
        );
        let acceleration = start_acceleration.unwrap_or_else(|| vec![0.0; start.len()]);
        self.last = Some(Plan {
            playback,
            t0: t,
            start: (start, velocity, acceleration),
            obstacle_path: problem.obstacle_path,
        });
        solution.stats
    }
}
