//! Sequential convex programming on Clarabel, TrajOpt's recipe (Schulman et al. 2014,
//! section IV): linearise, solve a QP in a trust region, accept by a merit function.
//!
//! Each iteration, around the current waypoints `X`:
//! - the flange positions are linearised (`p(q_k + d_k) ~ p_k + J_k d_k`), so the
//!   tracking term `w_t |p - p*|^2` becomes a Gauss-Newton quadratic;
//! - the smoothness terms (squared joint velocity, acceleration, jerk by finite
//!   differences over `dt`) are quadratic in `q` already, kept exact;
//! - every capsule-obstacle pair closer than `safety + active_margin` at a waypoint gets
//!   a linearised clearance row `d + g^T d_k + s >= safety` (`g = -J_w^T n` at the
//!   witness point `w`, `n` the normal towards the obstacle) with a slack `s >= 0` costing
//!   `mu s` (an exact l1 penalty: an infeasible start still moves towards feasibility);
//! - joint position bounds, velocity `|q_k - q_(k-1)| <= v dt` and acceleration
//!   `|q_(k+1) - 2 q_k + q_(k-1)| <= a dt^2` rows are linear and exact (a fixed start is
//!   at rest: `|q_1 - q_0| <= a dt^2`), and the step is boxed by the trust radius.
//!
//! The step is accepted when the merit `cost + mu * sum(max(0, safety - d))`, with exact
//! distances, falls by at least a tenth of what the QP predicted; the trust radius grows
//! after good steps and shrinks after rejected ones. When the iterate is stationary but a
//! clearance is still violated, `mu` grows tenfold (up to a cap). The final feasibility
//! is checked with exact distances, never with the linearisation.
//!
//! The report's objective ([`PlanObjective::Report`]: `20 |p_k - p*_k|^2 +
//! |q_k - q_(k-1)|^2 + 300 / (d_k + 1e-3)` inside the penalty radius, `d_k` the flange's
//! distance to the sphere's centre, bounds only) goes to [`crate::newton`], a projected
//! Newton method with exact second-order kinematics: with nothing but bounds, a QP per
//! iteration is more than the problem needs.

use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus};
use nalgebra::{Matrix3xX, Matrix6xX, Vector3};
use zenarm_geometry::capsule_distance;
use zenarm_messages::{IterationRecord, PlanObjective, SolveStatus, SolverStats};
use zenarm_model::{Frame, PosedCapsule, Robot};

use crate::problem::Problem;
use crate::report;
use crate::sparse::Triplets;

/// Solver settings (units in the names).
#[derive(Debug, Clone, PartialEq)]
pub struct SqpSettings {
    /// Initial trust radius, rad.
    pub trust_radius_rad: f64,
    /// Stop when the trust radius falls below this, rad.
    pub min_trust_radius_rad: f64,
    /// Largest trust radius, rad.
    pub max_trust_radius_rad: f64,
    /// Initial Levenberg-Marquardt damping lambda (the subproblem adds `lambda |d|^2`;
    /// it falls after good steps and rises after rejected ones), per rad^2.
    pub damping: f64,
    /// Initial clearance penalty mu, per metre of violation.
    pub penalty: f64,
    /// Largest penalty.
    pub max_penalty: f64,
    /// Pairs within the safety distance plus this get a linearised row, m.
    pub active_margin_m: f64,
    /// Converged when the predicted merit decrease is below this (relative).
    pub tolerance: f64,
    /// Clearance violations up to this count as feasible, m.
    pub feasibility_tolerance_m: f64,
    /// Clarabel's tolerance.
    pub qp_tolerance: f64,
    /// Most iterative-refinement passes per KKT solve inside Clarabel (its default is
    /// 10; the MPC takes 1: each pass is a triangular solve of the whole KKT system).
    pub qp_refinement_passes: u32,
    /// Whether Clarabel equilibrates (rescales) the QP before solving (its default; the
    /// MPC turns it off: its subproblems are scaled alike every re-plan, and without it
    /// Clarabel's setup is shorter and it took fewer interior-point iterations along the
    /// benchmark's circle; BENCHMARKS.md).
    pub qp_equilibration: bool,
    /// Which solver takes the convex subproblems.
    pub qp_solver: QpSolver,
    /// A waypoint whose final tracking error exceeds this is reported as missed, m.
    pub reach_tolerance_m: f64,
}

/// The solver of the convex subproblems.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QpSolver {
    /// Clarabel, the general sparse interior-point solver.
    Clarabel,
    /// The banded interior-point method of [`crate::ipm`], with Clarabel taking any
    /// subproblem it refuses or fails (the MPC's default: a re-solve must fit a tick).
    Banded,
}

impl Default for SqpSettings {
    fn default() -> Self {
        Self {
            trust_radius_rad: 0.5,
            damping: 1e-3,
            min_trust_radius_rad: 1e-6,
            max_trust_radius_rad: 2.0,
            penalty: 100.0,
            max_penalty: 1e6,
            active_margin_m: 0.1,
            tolerance: 1e-7,
            feasibility_tolerance_m: 1e-4,
            qp_tolerance: 1e-8,
            qp_refinement_passes: 10,
            qp_equilibration: true,
            qp_solver: QpSolver::Clarabel,
            reach_tolerance_m: 0.005,
        }
    }
}

/// A solved (or best-effort) plan.
#[derive(Debug, Clone, PartialEq)]
pub struct Solution {
    /// `q_0..q_T`.
    pub waypoints: Vec<Vec<f64>>,
    /// How it went (`solve_time_s` is left 0: the caller times the call).
    pub stats: SolverStats,
    /// Flange tracking error of every waypoint, m.
    pub tracking_errors_m: Vec<f64>,
}

/// The cost of a trajectory, term by term.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CostTerms {
    /// Tracking.
    pub tracking: f64,
    /// Smoothness terms together.
    pub smoothness: f64,
    /// The report's obstacle penalty (0 for the constrained objective).
    pub clearance: f64,
}

impl CostTerms {
    /// The sum.
    pub fn total(&self) -> f64 {
        self.tracking + self.smoothness + self.clearance
    }
}

/// Distances of one waypoint: every capsule against every obstacle.
#[derive(Debug, Clone)]
struct PairDistance {
    link: usize,
    distance: f64,
    witness: Vector3<f64>,
    normal: Vector3<f64>,
}

/// Evaluates waypoints exactly: flange positions, Jacobians and distances.
struct Evaluator<'a> {
    robot: &'a Robot,
    problem: &'a Problem,
    frames: Vec<Frame>,
    capsules: Vec<PosedCapsule>,
    jacobian: Matrix6xX<f64>,
}

impl<'a> Evaluator<'a> {
    fn new(robot: &'a Robot, problem: &'a Problem) -> Self {
        Self {
            robot,
            problem,
            frames: Vec::new(),
            capsules: Vec::new(),
            jacobian: Matrix6xX::zeros(robot.dof()),
        }
    }

    /// Flange position and its 3xN Jacobian at `q`.
    fn flange(&mut self, q: &[f64]) -> (Vector3<f64>, Matrix3xX<f64>) {
        self.fk(q);
        let ee = self.robot.end_effector();
        let _ = self
            .robot
            .jacobian_into(&self.frames, ee, &Vector3::zeros(), &mut self.jacobian);
        (
            self.frames[ee].translation,
            self.jacobian.fixed_rows::<3>(0).into_owned(),
        )
    }

    /// Flange position at `q` (no Jacobian).
    fn flange_position(&mut self, q: &[f64]) -> Vector3<f64> {
        self.fk(q);
        self.frames
            .get(self.robot.end_effector())
            .map_or(Vector3::repeat(f64::NAN), |f| f.translation)
    }

    fn fk(&mut self, q: &[f64]) {
        if self
            .robot
            .forward_kinematics_into(q, &mut self.frames)
            .is_err()
        {
            // Only reachable with a wrong-length q, which `Problem` rules out.
            self.frames.clear();
        }
    }

    /// Every capsule-obstacle distance at `q`, waypoint `k` (obstacles posed for `k`).
    fn pairs(&mut self, k: usize, q: &[f64]) -> Vec<PairDistance> {
        self.fk(q);
        self.robot
            .posed_capsules_into(&self.frames, &mut self.capsules);
        let mut out = Vec::new();
        for (o, obstacle) in self.problem.obstacles.iter().enumerate() {
            let pose = self.problem.obstacle_pose(o, k);
            for (i, capsule) in self.capsules.iter().enumerate() {
                let d = capsule_distance(capsule, i as u16, &pose, &obstacle.geometry.parts);
                out.push(PairDistance {
                    link: capsule.link_index,
                    distance: d.distance_m,
                    witness: Vector3::from(d.point_on_robot),
                    normal: Vector3::from(d.normal),
                });
            }
        }
        out
    }

    /// `d(distance)/dq` of a pair at `q` (frames of `q` current).
    fn distance_gradient(&mut self, pair: &PairDistance) -> Vec<f64> {
        let frame = &self.frames[pair.link];
        let local = frame.rotation.transpose() * (pair.witness - frame.translation);
        let _ = self
            .robot
            .jacobian_into(&self.frames, pair.link, &local, &mut self.jacobian);
        (0..self.robot.dof())
            .map(|j| {
                -pair
                    .normal
                    .dot(&self.jacobian.fixed_view::<3, 1>(0, j).into_owned())
            })
            .collect()
    }
}

/// A finite-difference smoothness term: `weight * sum_j (sum_(k, c) c q_k[j])^2`.
/// Indices below 0 are the fixed start's past ([`start_history`]), constants.
struct Stencil {
    terms: Vec<(isize, f64)>,
    weight: f64,
}

/// `q_-1` and `q_-2` before a fixed start, from its velocity and acceleration (zero
/// when not given): `q_-1 = q_0 - v_0 dt`, `q_-2 = 2 q_-1 - q_0 + a_0 dt^2`, so the
/// backward differences at `q_0` are the start's velocity and acceleration. With them
/// the acceleration (and jerk) of the first steps costs what any other step's does: a
/// receding-horizon re-plan cannot change the arm's acceleration for free.
fn start_history(problem: &Problem) -> [Vec<f64>; 2] {
    let dt = problem.dt;
    let n = problem.start.len();
    let of =
        |v: &Option<Vec<f64>>, j: usize| v.as_ref().and_then(|v| v.get(j)).copied().unwrap_or(0.0);
    let q1: Vec<f64> = (0..n)
        .map(|j| problem.start[j] - of(&problem.start_velocity, j) * dt)
        .collect();
    let q2 = (0..n)
        .map(|j| 2.0 * q1[j] - problem.start[j] + of(&problem.start_acceleration, j) * dt * dt)
        .collect();
    [q1, q2]
}

/// Joint `j` of waypoint `k` of `x`, or of the start's past for `k < 0`.
fn point(x: &[Vec<f64>], history: &[Vec<f64>; 2], k: isize, j: usize) -> f64 {
    match usize::try_from(k) {
        Ok(k) => x[k][j],
        Err(_) => history[(-k - 1) as usize][j],
    }
}

/// The smoothness terms of `problem` over `q_0..q_T` (and, with a fixed start, the
/// differences that reach back before it).
fn smoothness_stencils(problem: &Problem) -> Vec<Stencil> {
    let t = problem.steps() as isize;
    let dt = problem.dt;
    let mut out = Vec::new();
    let mut push = |terms: Vec<(isize, f64)>, weight: f64| out.push(Stencil { terms, weight });
    match problem.objective {
        PlanObjective::Report => {
            for k in 1..=t {
                push(vec![(k, 1.0), (k - 1, -1.0)], 1.0);
            }
        }
        _ => {
            let w = &problem.weights;
            // A start with a given velocity (a re-plan from a moving arm) has a past the
            // differences reach back into. A plan from rest has only its acceleration
            // row: with the rest start's differences in the cost too, the offline plans
            // of the scenarios stopped converging within 100 iterations (the free
            // circle's took 35 without them).
            let back = if problem.free_start || problem.start_velocity.is_none() {
                0
            } else {
                2
            };
            if w.velocity > 0.0 {
                for k in 1..=t {
                    push(vec![(k, 1.0 / dt), (k - 1, -1.0 / dt)], w.velocity);
                }
            }
            if w.acceleration > 0.0 {
                let c = 1.0 / (dt * dt);
                for k in (1 - back.min(1))..t {
                    push(vec![(k + 1, c), (k, -2.0 * c), (k - 1, c)], w.acceleration);
                }
            }
            if w.jerk > 0.0 {
                let c = 1.0 / (dt * dt * dt);
                for k in (1 - back)..t - 1 {
                    push(
                        vec![(k + 2, c), (k + 1, -3.0 * c), (k, 3.0 * c), (k - 1, -c)],
                        w.jerk,
                    );
                }
            }
        }
    }
    out
}

/// The exact cost of `waypoints` for `problem`.
#[allow(clippy::needless_range_loop)] // joint j of several waypoints at once
pub fn cost_terms(robot: &Robot, problem: &Problem, waypoints: &[Vec<f64>]) -> CostTerms {
    let mut eval = Evaluator::new(robot, problem);
    let first = problem.first_free();
    let mut terms = CostTerms::default();
    let report = problem.objective == PlanObjective::Report;
    let w_track = if report {
        report::TRACKING_WEIGHT
    } else {
        problem.weights.tracking
    };
    for (k, q) in waypoints.iter().enumerate().skip(first) {
        let p = eval.flange_position(q);
        terms.tracking += w_track * (p - problem.targets[k]).norm_squared();
        if report {
            terms.clearance += report::penalty_at(problem, &p);
        }
    }
    let history = start_history(problem);
    for stencil in smoothness_stencils(problem) {
        for j in 0..robot.dof() {
            let v: f64 = stencil
                .terms
                .iter()
                .map(|&(k, c)| c * point(waypoints, &history, k, j))
                .sum();
            terms.smoothness += stencil.weight * v * v;
        }
    }
    terms
}

/// Every capsule-obstacle distance at `q` (waypoint `k`) with its gradient in `q`
/// (`-J_w^T n` at the witness point): what the subproblem linearises (exposed for
/// gradient checks).
pub fn distances_and_gradients(
    robot: &Robot,
    problem: &Problem,
    k: usize,
    q: &[f64],
) -> Vec<(f64, Vec<f64>)> {
    let mut eval = Evaluator::new(robot, problem);
    let pairs = eval.pairs(k, q);
    pairs
        .iter()
        .map(|p| (p.distance, eval.distance_gradient(p)))
        .collect()
}

/// Largest clearance violation `max(0, safety - d)` over every waypoint, capsule and
/// obstacle, exact; and the smallest distance.
pub fn clearance(robot: &Robot, problem: &Problem, waypoints: &[Vec<f64>]) -> (f64, f64) {
    let mut eval = Evaluator::new(robot, problem);
    let mut worst: f64 = 0.0;
    let mut min = zenarm_geometry::FAR_M;
    for (k, q) in waypoints.iter().enumerate() {
        for pair in eval.pairs(k, q) {
            worst = worst.max(problem.safety_distance_m - pair.distance);
            min = min.min(pair.distance);
        }
    }
    (worst.max(0.0), min)
}

fn violation_sum(robot: &Robot, problem: &Problem, waypoints: &[Vec<f64>]) -> f64 {
    if problem.objective == PlanObjective::Report {
        return 0.0;
    }
    let mut eval = Evaluator::new(robot, problem);
    let mut sum = 0.0;
    for (k, q) in waypoints.iter().enumerate().skip(problem.first_free()) {
        for p in eval.pairs(k, q) {
            sum += (problem.safety_distance_m - p.distance).max(0.0);
        }
    }
    sum
}

/// `initial` if it fits the problem, else the start repeated; the start pinned unless
/// free, every free waypoint clamped into the limits.
fn initial_waypoints(
    robot: &Robot,
    problem: &Problem,
    initial: Option<&[Vec<f64>]>,
) -> Vec<Vec<f64>> {
    let n = robot.dof();
    let t = problem.steps();
    let mut x: Vec<Vec<f64>> = match initial {
        Some(init) if init.len() == t + 1 && init.iter().all(|q| q.len() == n) => init.to_vec(),
        _ => vec![problem.start.clone(); t + 1],
    };
    if !problem.free_start {
        x[0] = problem.start.clone();
    }
    for q in x.iter_mut().skip(problem.first_free()) {
        robot.clamp_to_limits(q);
    }
    x
}

/// Solves `problem` from `initial` (`q_0..q_T`; default: the start repeated, clamped into
/// the limits).
pub fn solve(
    robot: &Robot,
    problem: &Problem,
    initial: Option<&[Vec<f64>]>,
    settings: &SqpSettings,
) -> Solution {
    let x = initial_waypoints(robot, problem, initial);
    if problem.objective == PlanObjective::Report {
        // Bounds only and a smooth cost: projected Newton, no QP needed.
        return crate::newton::solve(robot, problem, x, settings);
    }
    sqp_from(robot, problem, x, settings)
}

/// The SQP loop on Clarabel for any objective, the report's included (for comparison
/// with [`crate::newton`], which [`solve`] uses for it); `initial` as for [`solve`].
pub fn solve_sqp(
    robot: &Robot,
    problem: &Problem,
    initial: Option<&[Vec<f64>]>,
    settings: &SqpSettings,
) -> Solution {
    sqp_from(
        robot,
        problem,
        initial_waypoints(robot, problem, initial),
        settings,
    )
}

fn sqp_from(
    robot: &Robot,
    problem: &Problem,
    x: Vec<Vec<f64>>,
    settings: &SqpSettings,
) -> Solution {
    let limits = &problem.limits;
    let first = problem.first_free();
    let mut x = x;
    let report_mode = problem.objective == PlanObjective::Report;
    let mut mu = settings.penalty;
    let mut radius = settings.trust_radius_rad;
    let mut lambda = settings.damping;
    let mut history = Vec::new();
    let mut terms = cost_terms(robot, problem, &x);
    let mut violation = violation_sum(robot, problem, &x);
    let mut iterations = 0u32;
    let mut status = SolveStatus::IterationLimit;
    let mut detail = String::new();
    let merit = |terms: &CostTerms, violation: f64, mu: f64| terms.total() + mu * violation;
    while iterations < problem.max_iterations {
        iterations += 1;
        let qp = build_qp(robot, problem, &x, radius, lambda, mu, settings);
        let Some((step, slack_cost, model)) = solve_qp(&qp, settings) else {
            if history.is_empty() && iterations >= problem.max_iterations {
                // Not one subproblem solved: the iterate is the initial guess, not a plan.
                status = SolveStatus::Failed;
                detail = "the convex subproblem could not be solved".into();
                break;
            }
            radius *= 0.25;
            lambda = (lambda * 4.0).max(1e-6);
            if radius < settings.min_trust_radius_rad {
                status = SolveStatus::Failed;
                detail = "the convex subproblem could not be solved".into();
                break;
            }
            continue;
        };
        // The model's prediction without the damping term, which is not part of the cost.
        let damping_cost: f64 = lambda * step.iter().map(|v| v * v).sum::<f64>();
        let predicted =
            merit(&terms, violation, mu) - (terms.total() + model - damping_cost + slack_cost);
        let candidate = stepped(&x, &step, first, limits);
        let step_norm = step.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let new_terms = cost_terms(robot, problem, &candidate);
        let new_violation = violation_sum(robot, problem, &candidate);
        let actual = merit(&terms, violation, mu) - merit(&new_terms, new_violation, mu);
        let scale = 1.0 + merit(&terms, violation, mu).abs();
        if predicted <= settings.tolerance * scale {
            // Stationary for this penalty: done, or push harder on a violation.
            if violation > settings.feasibility_tolerance_m && mu < settings.max_penalty {
                mu *= 10.0;
                continue;
            }
            status = SolveStatus::Converged;
            break;
        }
        let ratio = actual / predicted;
        if ratio > 0.1 {
            x = candidate;
            terms = new_terms;
            violation = new_violation;
            if ratio > 0.75 {
                lambda /= 3.0;
                if ratio > 0.9 && step_norm > 0.9 * radius {
                    radius = (radius * 2.0).min(settings.max_trust_radius_rad);
                }
            }
        } else {
            radius *= 0.7;
            lambda = (lambda * 4.0).max(1e-6);
        }
        let (max_violation, _) = if report_mode {
            (0.0, 0.0)
        } else {
            clearance(robot, problem, &x)
        };
        history.push(IterationRecord {
            cost: terms.total(),
            tracking_cost: terms.tracking,
            smoothness_cost: terms.smoothness,
            clearance_cost: terms.clearance,
            max_violation,
            step_norm: if ratio > 0.1 { step_norm } else { 0.0 },
            trust_radius: radius,
        });
        if radius < settings.min_trust_radius_rad {
            status = SolveStatus::Converged;
            break;
        }
    }
    finish(
        robot,
        problem,
        x,
        Outcome {
            status,
            iterations,
            history,
            final_cost: terms.total(),
            detail,
        },
        settings,
    )
}

/// How a solve ended, before the final checks.
pub(crate) struct Outcome {
    pub status: SolveStatus,
    pub iterations: u32,
    pub history: Vec<IterationRecord>,
    pub final_cost: f64,
    /// Empty, or what the solver itself has to say (it takes precedence).
    pub detail: String,
}

/// The solution of a solve that ended at `x`: the clearance checked with exact distances
/// (a constrained plan that violates it is `Infeasible`), every waypoint's tracking error,
/// and the waypoints missed by more than the reach tolerance in the detail (saying when
/// the velocity and acceleration limits are what keeps the flange away).
pub(crate) fn finish(
    robot: &Robot,
    problem: &Problem,
    x: Vec<Vec<f64>>,
    outcome: Outcome,
    settings: &SqpSettings,
) -> Solution {
    let Outcome {
        mut status,
        iterations,
        history,
        final_cost,
        mut detail,
    } = outcome;
    let report_mode = problem.objective == PlanObjective::Report;
    let first = problem.first_free();
    let (max_violation, min_clearance) = clearance(robot, problem, &x);
    if !report_mode && max_violation > settings.feasibility_tolerance_m {
        status = SolveStatus::Infeasible;
        detail = format!(
            "a capsule stays {max_violation:.4} m inside the safety distance: no feasible plan found"
        );
    }
    let mut eval = Evaluator::new(robot, problem);
    let tracking_errors_m: Vec<f64> = x
        .iter()
        .enumerate()
        .map(|(k, q)| (eval.flange_position(q) - problem.targets[k]).norm())
        .collect();
    let missed: Vec<usize> = tracking_errors_m
        .iter()
        .enumerate()
        .skip(first)
        .filter(|(_, e)| **e > settings.reach_tolerance_m)
        .map(|(k, _)| k)
        .collect();
    if !missed.is_empty() && detail.is_empty() {
        let worst = missed
            .iter()
            .map(|&k| tracking_errors_m[k])
            .fold(0.0, f64::max);
        let timing = !report_mode && timing_bound(problem, &x, &missed);
        detail = format!(
            "{} of {} waypoints missed by more than {} m (worst {worst:.3} m){}",
            missed.len(),
            x.len() - first,
            settings.reach_tolerance_m,
            if timing {
                "; the requested timing is infeasible within the joint velocity and \
                 acceleration limits: this is the best feasible plan"
            } else {
                ""
            }
        );
    }
    Solution {
        waypoints: x,
        stats: SolverStats {
            status,
            iterations,
            banded_fallbacks: 0,
            solve_time_s: 0.0,
            final_cost,
            min_clearance_m: min_clearance,
            history,
            detail,
        },
        tracking_errors_m,
    }
}

/// `x` moved by `step` (the free waypoints' joint steps, `n` per waypoint from `first`),
/// clamped into the joint position limits.
pub(crate) fn stepped(
    x: &[Vec<f64>],
    step: &[f64],
    first: usize,
    limits: &[zenarm_model::JointLimits],
) -> Vec<Vec<f64>> {
    let n = limits.len();
    x.iter()
        .enumerate()
        .map(|(k, q)| {
            if k < first {
                q.clone()
            } else {
                q.iter()
                    .enumerate()
                    .map(|(j, v)| limits[j].clamp(v + step[(k - first) * n + j]))
                    .collect()
            }
        })
        .collect()
}

/// Whether a velocity or acceleration row is (nearly) tight at or before a missed
/// waypoint: then the limits, not the geometry, are what keeps the flange away.
fn timing_bound(problem: &Problem, x: &[Vec<f64>], missed: &[usize]) -> bool {
    let dt = problem.dt;
    let last = missed.iter().copied().max().unwrap_or(0);
    for k in 1..=last.min(problem.steps()) {
        for (j, l) in problem.limits.iter().enumerate() {
            let v = (x[k][j] - x[k - 1][j]).abs();
            if v >= l.velocity * dt * 0.999 {
                return true;
            }
            let previous = if k >= 2 {
                x[k - 1][j] - x[k - 2][j]
            } else if !problem.free_start {
                problem
                    .start_velocity
                    .as_ref()
                    .and_then(|v| v.get(j))
                    .map_or(0.0, |v| v * dt)
            } else {
                continue;
            };
            let a = (x[k][j] - x[k - 1][j] - previous).abs();
            if a >= l.acceleration * dt * dt * 0.999 {
                return true;
            }
        }
    }
    false
}

/// One convex subproblem in Clarabel's form: minimise `1/2 z^T P z + c^T z` subject to
/// `A z <= b`, with `z = (steps, slacks)`.
pub struct Qp {
    /// Variables: `steps` joint steps then the slacks.
    pub variables: usize,
    /// Number of joint-step variables (`n` per free waypoint).
    pub steps: usize,
    /// Upper triangle of P.
    pub p: Triplets,
    /// Linear cost.
    pub c: Vec<f64>,
    /// Constraint rows.
    pub a: Triplets,
    /// Right-hand sides.
    pub b: Vec<f64>,
}

/// Assembles the subproblem around `x` (see the module docs).
#[allow(clippy::needless_range_loop)] // (waypoint, joint) index pairs address variables
pub fn build_qp(
    robot: &Robot,
    problem: &Problem,
    x: &[Vec<f64>],
    radius: f64,
    damping: f64,
    mu: f64,
    settings: &SqpSettings,
) -> Qp {
    let n = robot.dof();
    let t = problem.steps();
    let first = problem.first_free();
    let free = t + 1 - first;
    let steps = n * free;
    let var = |k: usize, j: usize| (k - first) * n + j;
    let report_mode = problem.objective == PlanObjective::Report;
    let mut p = Triplets::new();
    let mut c = vec![0.0; steps];
    let mut eval = Evaluator::new(robot, problem);
    let w_track = if report_mode {
        report::TRACKING_WEIGHT
    } else {
        problem.weights.tracking
    };
    let mut clearance_rows: Vec<(usize, Vec<f64>, f64)> = Vec::new();
    for k in first..=t {
        let (pos, jac) = eval.flange(&x[k]);
        let r = pos - problem.targets[k];
        // w |r + J d|^2 = const + 2 w r^T J d + d^T (w J^T J) d; P holds twice the
        // quadratic form's matrix.
        let jtj = jac.transpose() * &jac;
        let jtr = jac.transpose() * r;
        for a in 0..n {
            c[var(k, a)] += 2.0 * w_track * jtr[a];
            for b in a..n {
                p.push_symmetric(var(k, a), var(k, b), 2.0 * w_track * jtj[(a, b)]);
            }
        }
        if report_mode {
            for (g, d) in report::penalty_gradients(problem, &pos, &jac) {
                let (d1, d2) = report::penalty_derivatives(d);
                for a in 0..n {
                    c[var(k, a)] += d1 * g[a];
                    for b in a..n {
                        p.push_symmetric(var(k, a), var(k, b), d2 * g[a] * g[b]);
                    }
                }
            }
        } else {
            let pairs = eval.pairs(k, &x[k]);
            for pair in pairs
                .iter()
                .filter(|p| p.distance < problem.safety_distance_m + settings.active_margin_m)
            {
                let g = eval.distance_gradient(pair);
                clearance_rows.push((k, g, pair.distance));
            }
        }
    }
    let history = start_history(problem);
    for stencil in smoothness_stencils(problem) {
        let w = stencil.weight;
        for j in 0..n {
            let value: f64 = stencil
                .terms
                .iter()
                .map(|&(k, coef)| coef * point(x, &history, k, j))
                .sum();
            let free_terms: Vec<(usize, f64)> = stencil
                .terms
                .iter()
                .filter_map(|&(k, coef)| {
                    let k = usize::try_from(k).ok().filter(|&k| k >= first)?;
                    Some((var(k, j), coef))
                })
                .collect();
            for &(va, ca) in &free_terms {
                c[va] += 2.0 * w * value * ca;
                for &(vb, cb) in &free_terms {
                    if va <= vb {
                        p.push_symmetric(va, vb, 2.0 * w * ca * cb);
                    }
                }
            }
        }
    }
    // A tiny proximal term keeps P positive definite where the cost is flat (a joint the
    // flange does not depend on), so every subproblem has a unique solution.
    // `damping` is the Levenberg-Marquardt term lambda |d|^2 (P holds 2 lambda).
    for v in 0..steps {
        p.push(v, v, 1e-9 + 2.0 * damping);
    }

    let slacks = clearance_rows.len();
    let variables = steps + slacks;
    c.extend(std::iter::repeat_n(mu, slacks));
    let mut a = Triplets::new();
    let mut b = Vec::new();
    let mut row = 0;
    let mut push_row = |a: &mut Triplets, b: &mut Vec<f64>, entries: &[(usize, f64)], rhs: f64| {
        for &(v, coef) in entries {
            a.push(row, v, coef);
        }
        b.push(rhs);
        row += 1;
    };
    // Box: trust region and joint position limits.
    for k in first..=t {
        for j in 0..n {
            let l = &problem.limits[j];
            let hi = radius.min(l.upper - x[k][j]);
            let lo = (-radius).max(l.lower - x[k][j]);
            push_row(&mut a, &mut b, &[(var(k, j), 1.0)], hi.max(lo));
            push_row(&mut a, &mut b, &[(var(k, j), -1.0)], -lo.min(hi));
        }
    }
    if !report_mode {
        let dt = problem.dt;
        // Velocity rows, k = 1..T.
        for k in 1..=t {
            for j in 0..n {
                let v_max = problem.limits[j].velocity * dt;
                let now = x[k][j] - x[k - 1][j];
                let mut e = vec![(var(k, j), 1.0)];
                if k > first {
                    e.push((var(k - 1, j), -1.0));
                }
                let neg: Vec<(usize, f64)> = e.iter().map(|&(v, c)| (v, -c)).collect();
                push_row(&mut a, &mut b, &e, v_max - now);
                push_row(&mut a, &mut b, &neg, v_max + now);
            }
        }
        // Acceleration rows (and a fixed start at rest).
        for k in 0..t {
            for j in 0..n {
                let a_max = problem.limits[j].acceleration * dt * dt;
                let (now, e): (f64, Vec<(usize, f64)>) = if k == 0 {
                    if problem.free_start {
                        continue;
                    }
                    let v0 = problem
                        .start_velocity
                        .as_ref()
                        .and_then(|v| v.get(j))
                        .copied()
                        .unwrap_or(0.0);
                    (x[1][j] - x[0][j] - v0 * dt, vec![(var(1, j), 1.0)])
                } else {
                    let now = x[k + 1][j] - 2.0 * x[k][j] + x[k - 1][j];
                    let e = [(k + 1, 1.0), (k, -2.0), (k - 1, 1.0)]
                        .into_iter()
                        .filter(|&(kk, _)| kk >= first)
                        .map(|(kk, coef)| (var(kk, j), coef))
                        .collect();
                    (now, e)
                };
                let neg: Vec<(usize, f64)> = e.iter().map(|&(v, c)| (v, -c)).collect();
                push_row(&mut a, &mut b, &e, a_max - now);
                push_row(&mut a, &mut b, &neg, a_max + now);
            }
        }
        // Clearance: d + g^T d_k + s >= safety  <=>  -g^T d_k - s <= d - safety.
        for (i, (k, g, d)) in clearance_rows.iter().enumerate() {
            let mut e: Vec<(usize, f64)> = g
                .iter()
                .enumerate()
                .map(|(j, gj)| (var(*k, j), -gj))
                .collect();
            e.push((steps + i, -1.0));
            push_row(&mut a, &mut b, &e, d - problem.safety_distance_m);
            push_row(&mut a, &mut b, &[(steps + i, -1.0)], 0.0);
        }
    }
    Qp {
        variables,
        steps,
        p,
        c,
        a,
        b,
    }
}

/// Interior-point iterations the banded solver may take before Clarabel takes over.
const IPM_MAX_ITERATIONS: u32 = 50;

/// Solves a subproblem; returns the joint steps, the slack cost and the model's change
/// of the smooth cost (`1/2 z^T P z + c^T z` without the slack part), or `None`.
/// The private `solve_qp`, for benchmarks, tests and profiling.
pub fn solve_qp_public(qp: &Qp, settings: &SqpSettings) -> Option<(Vec<f64>, f64, f64)> {
    solve_qp(qp, settings)
}

/// Subproblems the banded solver refused or failed and Clarabel took, since the process
/// started (for benchmarks and diagnostics).
static BANDED_FALLBACKS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// How many subproblems [`QpSolver::Banded`] has handed to Clarabel in this process.
pub fn banded_fallbacks() -> u64 {
    BANDED_FALLBACKS.load(std::sync::atomic::Ordering::Relaxed)
}

fn solve_qp(qp: &Qp, settings: &SqpSettings) -> Option<(Vec<f64>, f64, f64)> {
    if settings.qp_solver == QpSolver::Banded {
        if let Some(solution) = crate::ipm::solve(qp, settings.qp_tolerance, IPM_MAX_ITERATIONS) {
            return Some(split_solution(qp, &solution.x, solution.objective));
        }
        BANDED_FALLBACKS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        tracing::debug!(
            rows = qp.b.len(),
            variables = qp.variables,
            "the banded solver refused or failed a subproblem; Clarabel takes it"
        );
    }
    let m = qp.b.len();
    let p = qp.p.to_csc(qp.variables, qp.variables);
    let a = qp.a.to_csc(m, qp.variables);
    let solver_settings = DefaultSettings {
        verbose: false,
        tol_gap_abs: settings.qp_tolerance,
        tol_gap_rel: settings.qp_tolerance,
        tol_feas: settings.qp_tolerance,
        presolve_enable: false,
        equilibrate_enable: settings.qp_equilibration,
        iterative_refinement_max_iter: settings.qp_refinement_passes,
        ..DefaultSettings::default()
    };
    let cones = [NonnegativeConeT(m)];
    let mut solver = DefaultSolver::new(&p, &qp.c, &a, &qp.b, &cones, solver_settings).ok()?;
    solver.solve();
    let s = &solver.solution;
    if !matches!(s.status, SolverStatus::Solved | SolverStatus::AlmostSolved) {
        return None;
    }
    Some(split_solution(qp, &s.x, s.obj_val))
}

/// A subproblem's solution `z` with objective `1/2 z'Pz + c'z` (over everything) as the
/// joint steps, the slack cost and the model's change of the smooth cost (the objective
/// without the slack part).
fn split_solution(qp: &Qp, z: &[f64], objective: f64) -> (Vec<f64>, f64, f64) {
    let slack_cost: f64 = (qp.steps..qp.variables).map(|i| qp.c[i] * z[i]).sum();
    (z[..qp.steps].to_vec(), slack_cost, objective - slack_cost)
}
