//! Sequential convex programming on Clarabel, TrajOpt's recipe (Schulman et al. 2014,
//! section IV): linearise, solve a QP in a trust region, accept by a merit function.
//!
//! Each iteration, around the current waypoints `X`:
//! - the flange positions are linearised (`p(q_k + d_k) ~ p_k + J_k d_k`), so the
//!   tracking term `w_t |p - p*|^2` becomes a Gauss-Newton quadratic (with the
//!   residual's curvature where the flange is far from its target, and its convex part
//!   where an obstacle holds it off: [`SqpSettings::exact_curvature_residual_m`],
//!   [`SqpSettings::obstacle_curvature_residual_m`]);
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
//! after good steps and shrinks after rejected ones. The clearance rows ask for a
//! micrometre-scale buffer beyond the safety distance, and a step whose exact clearance
//! falls short of its linearisation is retried once with the rows re-targeted at the
//! exact distances (a second-order correction): with `mu` large, the rows' curvature
//! error otherwise ate half of every predicted decrease (the Maratos effect) and the
//! damping never fell. When the iterate is stationary but a
//! clearance is still violated, `mu` grows tenfold (up to a cap). The final feasibility
//! is checked with exact distances, never with the linearisation.
//!
//! The report's objective ([`PlanObjective::Report`]: `20 |p_k - p*_k|^2 +
//! |q_k - q_(k-1)|^2 + 300 / (d_k + 1e-3)` inside the penalty radius, `d_k` the flange's
//! distance to the sphere's centre, bounds only) goes to [`crate::newton`], a projected
//! Newton method with exact second-order kinematics: with nothing but bounds, a QP per
//! iteration is more than the problem needs.
//!
//! This file holds the loop and its settings; the pieces are beside it: exact
//! evaluation ([`crate::evaluate`]), the cost ([`crate::cost`]), the subproblem's
//! assembly ([`crate::qp_build`]) and its solve and solver choice ([`crate::qp_solve`]).

use zenarm_messages::{IterationRecord, PlanObjective, SolveStatus, SolverStats};
use zenarm_model::Robot;

use crate::evaluate::{Evaluator, PairDistance, violation_sum};
use crate::problem::Problem;
use crate::qp_build::{ClearanceRow, build_qp_with_rows};

pub use crate::cost::{CostTerms, cost_terms};
pub use crate::evaluate::{clearance, distances_and_gradients};
pub use crate::qp_build::{Qp, build_qp};
use crate::qp_solve::solve_qp;
pub use crate::qp_solve::{QpSolver, solve_qp_public};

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
    /// The linearised clearance rows ask for the safety distance plus this, m. A step
    /// of a few centimetres of joint motion along the obstacle misses its linearised
    /// clearance by about a micrometre (the rows' curvature), and the exact merit charges
    /// `mu` (1e4 for the scenario plans) for every metre of it: without the buffer, half
    /// of every predicted decrease was such a violation and the steps shrank
    /// (BENCHMARKS.md, the `sqp` strategy). Final clearance is still checked against the
    /// safety distance itself.
    pub clearance_buffer_m: f64,
    /// Whether a step whose exact clearance violation exceeds its linearised one, and
    /// whose merit decrease falls short of the prediction, is retried once with the
    /// clearance rows re-targeted at the candidate's exact distances (a second-order
    /// correction, Nocedal & Wright, *Numerical Optimization*, 2nd ed., section 15.4):
    /// one more subproblem solve with the same matrices. Not within a single-iteration
    /// solve (the MPC's), where there is no time for it.
    pub second_order_correction: bool,
    /// The tracking term keeps its residual-times-curvature part (clipped to convex) at a
    /// waypoint whose flange is farther than this from its target, m; nearer, the
    /// Gauss-Newton term alone (which took fewer iterations on the reachable circles).
    pub exact_curvature_residual_m: f64,
    /// At a waypoint with an obstacle near (a pair within the safety distance plus the
    /// active margin) whose flange is farther than this from its target, m, the tracking
    /// term adds the positive semi-definite part of the residual-times-curvature term to
    /// the Gauss-Newton one (below `exact_curvature_residual_m`: above it the clipped
    /// exact term is taken, obstacle or not); infinite: never (the MPC's and the hybrid
    /// planner's default). The test is any pair near, whatever holds the flange off. The
    /// served plans take 0.02: on the static sphere the plan's cost at the iteration cap
    /// fell from 417.9 to 365.4 and the pinch converged in 33 iterations, where it
    /// stopped at the cap (BENCHMARKS.md, "Session 16").
    pub obstacle_curvature_residual_m: f64,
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
            qp_solver: QpSolver::Banded,
            reach_tolerance_m: 0.005,
            clearance_buffer_m: 1e-5,
            second_order_correction: true,
            exact_curvature_residual_m: 0.5,
            obstacle_curvature_residual_m: f64::INFINITY,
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
    solve_until(robot, problem, initial, settings, &mut || false)
}

/// The detail of a solve that [`solve_until`]'s `stop` ended.
pub const BUDGET_DETAIL: &str = "the solve-time budget ran out";

/// [`solve`], asking `stop` after every iteration whether to end there (a solve-time
/// budget: `stop` reads the caller's clock, the solver reads none). Stopped, the plan is
/// the last iterate, checked like any other, with the status
/// [`SolveStatus::IterationLimit`] (the solve ran out of the iterations it could take,
/// as with `max_iterations`; not `Failed`: the iterate is a plan, the best so far) and a
/// detail that starts with [`BUDGET_DETAIL`]. At least one iteration always runs.
pub fn solve_until(
    robot: &Robot,
    problem: &Problem,
    initial: Option<&[Vec<f64>]>,
    settings: &SqpSettings,
    stop: &mut dyn FnMut() -> bool,
) -> Solution {
    let x = initial_waypoints(robot, problem, initial);
    if problem.objective == PlanObjective::Report {
        // Bounds only and a smooth cost: projected Newton, no QP needed.
        return crate::newton::solve_until(robot, problem, x, settings, stop);
    }
    sqp_from(robot, problem, x, settings, stop)
}

/// The detail of a solve `stop` ended after `iterations` of `max`.
pub(crate) fn budget_detail(iterations: u32, max: u32) -> String {
    format!("{BUDGET_DETAIL} after {iterations} of {max} iterations: the plan is the last iterate")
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
        &mut || false,
    )
}

fn sqp_from(
    robot: &Robot,
    problem: &Problem,
    x: Vec<Vec<f64>>,
    settings: &SqpSettings,
    stop: &mut dyn FnMut() -> bool,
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
    let mut banded_fallbacks = 0u32;
    let mut status = SolveStatus::IterationLimit;
    let mut detail = String::new();
    let merit = |terms: &CostTerms, violation: f64, mu: f64| terms.total() + mu * violation;
    while iterations < problem.max_iterations {
        if iterations > 0 && stop() {
            status = SolveStatus::IterationLimit;
            detail = budget_detail(iterations, problem.max_iterations);
            break;
        }
        iterations += 1;
        let (mut qp, rows) = build_qp_with_rows(robot, problem, &x, radius, lambda, mu, settings);
        let Some((step, slack_cost, model)) = solve_qp(&qp, settings, &mut banded_fallbacks) else {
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
        let target = problem.safety_distance_m + settings.clearance_buffer_m;
        // What the subproblem predicts for the merit (the clearance violation of the
        // linearised rows measured against the safety distance, as the merit measures
        // it) and for its own objective (against the buffered target the rows ask for;
        // never negative: no step is a feasible choice). With a buffer the two differ
        // where the iterate lies within the buffer: pushing out costs a little.
        let change = model - damping_cost;
        let modelled_violation = linear_violation(&rows, &step, first, problem.safety_distance_m);
        let predicted =
            merit(&terms, violation, mu) - (terms.total() + change + mu * modelled_violation);
        let subproblem_decrease =
            mu * linear_violation(&rows, &[], first, target) - (change + slack_cost);
        let mut candidate = stepped(&x, &step, first, limits);
        let mut step_norm = step.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let mut new_terms = cost_terms(robot, problem, &candidate);
        let mut new_violation = violation_sum(robot, problem, &candidate);
        let mut actual = merit(&terms, violation, mu) - merit(&new_terms, new_violation, mu);
        let scale = 1.0 + merit(&terms, violation, mu).abs();
        let stationary = subproblem_decrease <= settings.tolerance * scale;
        if !stationary
            && settings.second_order_correction
            && problem.max_iterations > 1
            && actual < 0.75 * predicted
            && new_violation > modelled_violation + 1e-12
            && !rows.is_empty()
        {
            // The linearised rows missed: re-target them at the candidate's exact
            // distances, keep whichever step the merit likes better.
            retarget(robot, problem, &mut qp, &rows, &candidate, &step, settings);
            if let Some((corrected, _, _)) = solve_qp(&qp, settings, &mut banded_fallbacks) {
                let retried = stepped(&x, &corrected, first, limits);
                let retried_terms = cost_terms(robot, problem, &retried);
                let retried_violation = violation_sum(robot, problem, &retried);
                let retried_actual =
                    merit(&terms, violation, mu) - merit(&retried_terms, retried_violation, mu);
                if retried_actual > actual {
                    candidate = retried;
                    step_norm = corrected.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                    new_terms = retried_terms;
                    new_violation = retried_violation;
                    actual = retried_actual;
                }
            }
        }
        if stationary {
            // Stationary for this penalty: done, or push harder on a violation.
            if violation > settings.feasibility_tolerance_m && mu < settings.max_penalty {
                mu *= 10.0;
                continue;
            }
            status = SolveStatus::Converged;
            break;
        }
        let ratio = if predicted > 0.0 {
            actual / predicted
        } else if actual >= predicted {
            // A push out into the buffer, which the merit does not reward: as modelled.
            0.5
        } else {
            0.0
        };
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
            banded_fallbacks,
            history,
            final_cost: terms.total(),
            detail,
        },
        settings,
    )
}

/// The clearance violation `sum max(0, threshold - (d + g^T s))` of the linearised rows
/// at `step` (an empty `step`: at the linearisation point).
fn linear_violation(rows: &[ClearanceRow], step: &[f64], first: usize, threshold: f64) -> f64 {
    rows.iter()
        .map(|row| {
            let n = row.gradient.len();
            let base = (row.waypoint - first) * n;
            let linear: f64 = step.get(base..base + n).map_or(0.0, |s| {
                row.gradient.iter().zip(s).map(|(g, s)| g * s).sum()
            });
            (threshold - row.distance - linear).max(0.0)
        })
        .sum()
}

/// The clearance rows of `qp` (built around `x`) re-targeted for a second-order
/// correction of `step`: row `d + g^T s >= target` becomes `d(x + step) - g^T step +
/// g^T s >= target`, its linearisation error at the step moved to the right-hand side.
fn retarget(
    robot: &Robot,
    problem: &Problem,
    qp: &mut Qp,
    rows: &[ClearanceRow],
    candidate: &[Vec<f64>],
    step: &[f64],
    settings: &SqpSettings,
) {
    let n = robot.dof();
    let first = problem.first_free();
    let target = problem.safety_distance_m + settings.clearance_buffer_m;
    let mut eval = Evaluator::new(robot, problem);
    let mut pairs: Option<(usize, Vec<PairDistance>)> = None;
    for row in rows {
        let k = row.waypoint;
        if pairs.as_ref().is_none_or(|(at, _)| *at != k) {
            pairs = Some((k, eval.pairs(k, &candidate[k])));
        }
        let Some(distance) = pairs
            .as_ref()
            .and_then(|(_, list)| list.get(row.pair))
            .map(|p| p.distance)
        else {
            continue;
        };
        let base = (k - first) * n;
        let linear: f64 = row
            .gradient
            .iter()
            .zip(&step[base..base + n])
            .map(|(g, s)| g * s)
            .sum();
        qp.b[row.row] = distance - linear - target;
    }
}

/// How a solve ended, before the final checks.
pub(crate) struct Outcome {
    pub status: SolveStatus,
    pub iterations: u32,
    /// Subproblems the banded solver handed to Clarabel.
    pub banded_fallbacks: u32,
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
        banded_fallbacks,
        history,
        final_cost,
        mut detail,
    } = outcome;
    let report_mode = problem.objective == PlanObjective::Report;
    let first = problem.first_free();
    let (max_violation, min_clearance) = clearance(robot, problem, &x);
    if !report_mode && max_violation > settings.feasibility_tolerance_m {
        status = SolveStatus::Infeasible;
        let margins = problem.obstacles.iter().any(|o| o.margin_m > 0.0);
        let infeasible = format!(
            "a capsule stays {max_violation:.4} m inside the safety distance{}: no feasible plan found",
            if margins {
                " and a fast obstacle's margin"
            } else {
                ""
            }
        );
        // What the solver said (a budget that ran out, say) stays beside it.
        detail = if detail.is_empty() {
            infeasible
        } else {
            format!("{infeasible} ({detail})")
        };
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
            banded_fallbacks,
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
