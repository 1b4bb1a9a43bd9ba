//! The optimizer's plan queryable (`optimizer/plan`): the request, the trajectory it
//! returns and the solver statistics that come with it.

use serde::{Deserialize, Serialize};

use super::control::ObstacleState;
use super::geometry::Pose;

/// A flange position the plan should pass through at a given time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TimedWaypoint {
    /// Time from the plan start, seconds.
    pub time_s: f64,
    /// Flange position, world frame, metres.
    pub position: [f64; 3],
}

/// What a plan should track.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum PlanTask {
    /// Timed flange waypoints.
    Waypoints(Vec<TimedWaypoint>),
    /// The report's circle: `centre + radius (cos(w t + phase), sin(w t + phase), 0)` in
    /// the plane with the given normal.
    Circle {
        /// Circle centre, metres.
        centre: [f64; 3],
        /// Radius, metres (> 0).
        radius_m: f64,
        /// Angular speed, rad/s.
        angular_speed_rad_s: f64,
        /// Plane normal (non-zero).
        normal: [f64; 3],
        /// Phase at t = 0, rad.
        phase_rad: f64,
    },
}

/// Weights of the plan's cost terms.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlanWeights {
    /// Flange position tracking, per m^2.
    pub tracking: f64,
    /// Squared joint velocity.
    pub velocity: f64,
    /// Squared joint acceleration.
    pub acceleration: f64,
    /// Squared joint jerk (0 disables the term).
    pub jerk: f64,
}

/// Which problem the optimizer solves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum PlanObjective {
    /// zenarm's problem: hard limits and whole-arm clearance, solved by SQP.
    Constrained,
    /// The report's own penalty cost with bounds only (for comparison).
    Report,
}

/// Where the optimizer takes obstacles from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum PlanObstacles {
    /// Ask the sim for its current world.
    FromSim,
    /// Use exactly these.
    Given(Vec<ObstacleState>),
}

/// Request to the optimizer's `zenarm/<robot>/optimizer/plan` queryable.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanRequest {
    /// Start configuration q_0.
    pub start: Vec<f64>,
    /// Let the solver move q_0 too (the report's setting).
    pub free_start: bool,
    /// What to track.
    pub task: PlanTask,
    /// Number of waypoints after the start, T (> 0).
    pub steps: u32,
    /// Time between waypoints, seconds (> 0).
    pub dt_s: f64,
    /// Cost weights.
    pub weights: PlanWeights,
    /// Minimum distance between every robot capsule and every obstacle, metres (>= 0).
    pub safety_distance_m: f64,
    /// Obstacles to avoid.
    pub obstacles: PlanObstacles,
    /// The problem to solve.
    pub objective: PlanObjective,
    /// Iteration cap (> 0).
    pub max_iterations: u32,
    /// The obstacles' motion over the plan, for an offline planner that is told it (the
    /// `sqp` strategy): at most one track per obstacle of the request, by id. An obstacle
    /// without a track stays at its pose. Empty: every obstacle stays where it is.
    pub obstacle_tracks: Vec<ObstacleTrack>,
    /// Fraction of the robot's joint velocity and acceleration limits the plan may use,
    /// in (0, 1]: headroom for whatever plays the plan (the optimizer's own playback
    /// through the sim's PD drive lags a little and needs some; the scenario runner's
    /// `sqp` asks for 0.6). 1 uses the full limits.
    pub limit_scale: f64,
    /// The plan stays this far inside the joint position limits, rad (>= 0); never so
    /// far that a fixed start is outside.
    pub joint_margin_rad: f64,
    /// The longest the solve may take, seconds of the server's wall time (>= 0): the
    /// solver stops at its last iterate when it runs out, with the status
    /// [`SolveStatus::IterationLimit`]. 0 asks for the server's own cap
    /// (`optimizer.max_solve_s`); a longer one is cut to that cap.
    pub max_solve_s: f64,
}

/// An obstacle pose at a time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TimedPose {
    /// Time from the plan start, seconds.
    pub time_s: f64,
    /// The obstacle's pose then.
    pub pose: Pose,
}

/// How one obstacle moves over a plan: poses at increasing times. Between two samples the
/// position is interpolated linearly (the orientation is the earlier sample's); before the
/// first sample and after the last the pose is held.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObstacleTrack {
    /// The obstacle's id (one of the request's obstacles).
    pub obstacle_id: String,
    /// Samples in strictly increasing time (at least one).
    pub samples: Vec<TimedPose>,
}

impl ObstacleTrack {
    /// The pose at `time_s` (from the plan start), by the rule above.
    pub fn pose_at(&self, time_s: f64) -> Pose {
        let samples = &self.samples;
        let Some(first) = samples.first() else {
            return Pose::default();
        };
        if time_s <= first.time_s {
            return first.pose;
        }
        // The last sample at or before `time_s`.
        let i = samples.partition_point(|s| s.time_s <= time_s) - 1;
        let a = samples[i];
        let Some(b) = samples.get(i + 1) else {
            return a.pose;
        };
        let w = (time_s - a.time_s) / (b.time_s - a.time_s);
        let mut pose = a.pose;
        for (p, (pa, pb)) in pose
            .position
            .iter_mut()
            .zip(a.pose.position.iter().zip(&b.pose.position))
        {
            *p = pa + w * (pb - pa);
        }
        pose
    }
}

/// How a solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum SolveStatus {
    /// Converged to a feasible plan (verified with exact distances).
    Converged,
    /// No feasible plan found; the returned one is the least infeasible.
    Infeasible,
    /// Stopped at the iteration cap.
    IterationLimit,
    /// The request could not be solved at all (see `detail`).
    Failed,
}

/// One solver iteration, the way the report plotted its convergence.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IterationRecord {
    /// Total cost.
    pub cost: f64,
    /// Tracking term.
    pub tracking_cost: f64,
    /// Smoothness terms together.
    pub smoothness_cost: f64,
    /// Clearance/penalty term (the report's objective) or 0.
    pub clearance_cost: f64,
    /// Largest constraint violation, in the constraint's unit.
    pub max_violation: f64,
    /// Step size (infinity norm of the accepted step, rad).
    pub step_norm: f64,
    /// Trust-region radius, rad.
    pub trust_radius: f64,
}

/// Statistics of a solve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SolverStats {
    /// How it ended.
    pub status: SolveStatus,
    /// Iterations done.
    pub iterations: u32,
    /// QP subproblems of this solve that the banded interior-point solver refused or
    /// failed and that were handed to Clarabel instead (0 when the banded solver is not
    /// used).
    pub banded_fallbacks: u32,
    /// Wall time of the solve, seconds.
    pub solve_time_s: f64,
    /// Final cost.
    pub final_cost: f64,
    /// Smallest exact capsule-obstacle distance over the plan, metres.
    pub min_clearance_m: f64,
    /// Per-iteration history.
    pub history: Vec<IterationRecord>,
    /// Human-readable remark (empty when none).
    pub detail: String,
}

/// Reply of the optimizer: the plan and how it was found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    /// Time between waypoints, seconds.
    pub dt_s: f64,
    /// Waypoints q_0..q_T, each one joint vector.
    pub waypoints: Vec<Vec<f64>>,
    /// Solver statistics.
    pub stats: SolverStats,
}

/// The hybrid planner's current plan, published on `zenarm/<robot>/optimizer/trajectory`:
/// a timed joint trajectory in the sim's time. Knot `k` is at `start_time_s + k dt_s`;
/// between two knots the trajectory is the cubic Hermite segment through both knots'
/// positions and velocities (the optimizer's C2 playback spline, when the velocities are
/// sampled from it). A plan with a higher `sequence` replaces an older one from its
/// `start_time_s` on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlannedTrajectory {
    /// 1 for the first plan a planner run publishes, then one more for each.
    pub sequence: u64,
    /// The tick of the JointState the plan was made from.
    pub planned_at_tick: u64,
    /// Sim time of knot 0, seconds.
    pub start_time_s: f64,
    /// Time between knots, seconds (> 0).
    pub dt_s: f64,
    /// Joint positions at the knots, rad (at least 2 knots, every one the same length).
    pub positions: Vec<Vec<f64>>,
    /// Joint velocities at the knots, rad/s (the same shape as `positions`).
    pub velocities: Vec<Vec<f64>>,
    /// How the solve that made it ended.
    pub status: SolveStatus,
    /// Smallest exact capsule-obstacle distance over the knots, metres (with the obstacles
    /// as predicted); a large value when there is no obstacle.
    pub min_clearance_m: f64,
}

impl PlannedTrajectory {
    /// Sim time of the last knot, seconds.
    pub fn end_time_s(&self) -> f64 {
        self.start_time_s + self.positions.len().saturating_sub(1) as f64 * self.dt_s
    }

    /// Position and velocity at sim time `t` (cubic Hermite between the knots around it);
    /// `None` before the first knot or after the last (beyond rounding), or for a plan
    /// of fewer than 2 knots.
    pub fn sample(&self, t: f64) -> Option<(Vec<f64>, Vec<f64>)> {
        let knots = self.positions.len();
        if knots < 2 || self.velocities.len() != knots || self.dt_s.is_nan() || self.dt_s <= 0.0 {
            return None;
        }
        let h = self.dt_s;
        let s = (t - self.start_time_s) / h;
        let last = (knots - 1) as f64;
        if !(-1e-9..=last + 1e-9).contains(&s) {
            return None;
        }
        let s = s.clamp(0.0, last);
        let k = (s.floor() as usize).min(knots - 2);
        let u = s - k as f64;
        // Hermite basis on [0, 1]; the velocity terms scale with the interval length.
        let (u2, u3) = (u * u, u * u * u);
        let h00 = 2.0 * u3 - 3.0 * u2 + 1.0;
        let h10 = u3 - 2.0 * u2 + u;
        let h01 = -2.0 * u3 + 3.0 * u2;
        let h11 = u3 - u2;
        let d00 = (6.0 * u2 - 6.0 * u) / h;
        let d10 = 3.0 * u2 - 4.0 * u + 1.0;
        let d01 = (-6.0 * u2 + 6.0 * u) / h;
        let d11 = 3.0 * u2 - 2.0 * u;
        let (p0, p1) = (&self.positions[k], &self.positions[k + 1]);
        let (v0, v1) = (&self.velocities[k], &self.velocities[k + 1]);
        let q = (0..p0.len())
            .map(|j| h00 * p0[j] + h10 * h * v0[j] + h01 * p1[j] + h11 * h * v1[j])
            .collect();
        let qd = (0..p0.len())
            .map(|j| d00 * p0[j] + d10 * v0[j] + d01 * p1[j] + d11 * v1[j])
            .collect();
        Some((q, qd))
    }
}
