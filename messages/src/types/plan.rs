//! The optimizer's plan queryable (`optimizer/plan`): the request, the trajectory it
//! returns and the solver statistics that come with it.

use serde::{Deserialize, Serialize};

use super::control::ObstacleState;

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
