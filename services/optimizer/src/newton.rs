//! Projected Newton for the report's objective ([`PlanObjective::Report`]): a smooth cost
//! under joint position bounds only, where a general SQP subproblem (a Clarabel QP per
//! iteration) is far more machinery than needed.
//!
//! Each iteration, at the waypoints `x`:
//! - the exact gradient and Hessian of the cost. The tracking term's Hessian keeps the
//!   second-order kinematics: with `v_i`, `w_i` the linear and angular columns of the
//!   flange Jacobian, `d^2 p / dq_i dq_j = w_min(i,j) x v_max(i,j)` (a revolute joint
//!   turns every joint after it; Haviland and Corke 2023, "Manipulator differential
//!   kinematics, part I", eq. 24). The Gauss-Newton model alone misses the
//!   residual-times-curvature term, and with residuals of several centimetres it is what
//!   makes the redundant arm drift slowly along its null space under an SQP;
//! - the obstacle penalty `300 / (d + 1e-3)` with its exact second derivative in `q`;
//! - the smoothness term `|q_k - q_(k-1)|^2`, exact.
//!
//! The variables pressed against a bound by the gradient are fixed for the iteration
//! (Bertsekas 1982, projected Newton); the others take the Levenberg-Marquardt step
//! `(H + lambda I) s = -g`, solved by a banded Cholesky factorisation (the Hessian is
//! block tridiagonal: half-bandwidth `n`, the smoothness term coupling each joint with
//! itself at the neighbouring waypoints), projected onto the bounds and accepted
//! when the cost falls by at least a tenth of the quadratic model's prediction; `lambda`
//! falls after good steps and rises after rejected ones or a failed factorisation (an
//! indefinite Hessian). It stops when the projected gradient vanishes or the cost stops
//! moving.

use nalgebra::{Matrix6xX, Vector3};
use zenarm_messages::{IterationRecord, PlanObjective, SolveStatus};
use zenarm_model::{Frame, Robot};

use crate::banded::Banded;
use crate::problem::Problem;
use crate::report;
use crate::sqp::{CostTerms, Solution, SqpSettings};

/// Stop when the largest projected gradient component is below this.
const GRADIENT_TOLERANCE: f64 = 1e-7;
/// Stop when an accepted step changes the cost by less than this (relative).
const COST_TOLERANCE: f64 = 1e-12;
/// A variable this close to a bound counts as on it, rad.
const BOUND_EPS: f64 = 1e-10;

/// Cost, gradient and Hessian of the report's objective over the free waypoints.
struct Model {
    terms: CostTerms,
    gradient: Vec<f64>,
    hessian: Banded,
}

struct Evaluator<'a> {
    robot: &'a Robot,
    problem: &'a Problem,
    frames: Vec<Frame>,
    jacobian: Matrix6xX<f64>,
}

impl<'a> Evaluator<'a> {
    fn new(robot: &'a Robot, problem: &'a Problem) -> Self {
        Self {
            robot,
            problem,
            frames: Vec::new(),
            jacobian: Matrix6xX::zeros(robot.dof()),
        }
    }

    fn flange(&mut self, q: &[f64]) -> Vector3<f64> {
        if self
            .robot
            .forward_kinematics_into(q, &mut self.frames)
            .is_err()
        {
            // Only a wrong-length q, which `Problem` rules out.
            return Vector3::repeat(f64::NAN);
        }
        let ee = self.robot.end_effector();
        let _ = self
            .robot
            .jacobian_into(&self.frames, ee, &Vector3::zeros(), &mut self.jacobian);
        self.frames[ee].translation
    }

    /// Cost, gradient and Hessian at `x`.
    #[allow(clippy::needless_range_loop)] // i, j index Jacobian columns and blocks alike
    fn model(&mut self, x: &[Vec<f64>]) -> Model {
        let n = self.robot.dof();
        let first = self.problem.first_free();
        let vars = (x.len() - first) * n;
        let mut gradient = vec![0.0; vars];
        let mut hessian = Banded::zeros(vars, n);
        let mut terms = CostTerms::default();
        let w = report::TRACKING_WEIGHT;
        for (k, q) in x.iter().enumerate().skip(first) {
            let base = (k - first) * n;
            let p = self.flange(q);
            let jac = &self.jacobian;
            let v = |i: usize| Vector3::new(jac[(0, i)], jac[(1, i)], jac[(2, i)]);
            let a = |i: usize| Vector3::new(jac[(3, i)], jac[(4, i)], jac[(5, i)]);
            // Second derivatives of the flange position: d2p/dqi dqj = w_min x v_max.
            let second = |i: usize, j: usize| {
                let (lo, hi) = if i <= j { (i, j) } else { (j, i) };
                a(lo).cross(&v(hi))
            };
            let r = p - self.problem.targets[k];
            terms.tracking += w * r.norm_squared();
            for i in 0..n {
                gradient[base + i] += 2.0 * w * v(i).dot(&r);
                for j in 0..=i {
                    let h = 2.0 * w * (v(i).dot(&v(j)) + r.dot(&second(i, j)));
                    hessian.add(base + i, base + j, h);
                }
            }
            for (c, radius) in self.problem.obstacles.iter().filter_map(|o| o.sphere) {
                let e = p - c;
                let d = e.norm();
                if d >= radius + report::PENALTY_MARGIN_M || d <= 1e-12 {
                    continue;
                }
                terms.clearance += report::PENALTY_GAIN / (d + report::PENALTY_EPS_M);
                let (d1, d2) = report::penalty_derivatives(d);
                let u = e / d;
                let grad_d: Vec<f64> = (0..n).map(|i| u.dot(&v(i))).collect();
                for i in 0..n {
                    gradient[base + i] += d1 * grad_d[i];
                    for j in 0..=i {
                        // d2d/dqi dqj = (vi . vj - (u . vi)(u . vj)) / d + u . d2p/dqi dqj.
                        let hess_d =
                            (v(i).dot(&v(j)) - grad_d[i] * grad_d[j]) / d + u.dot(&second(i, j));
                        hessian.add(base + i, base + j, d2 * grad_d[i] * grad_d[j] + d1 * hess_d);
                    }
                }
            }
        }
        for k in 1..x.len() {
            for j in 0..n {
                let diff = x[k][j] - x[k - 1][j];
                terms.smoothness += diff * diff;
                let ik = (k >= first).then(|| (k - first) * n + j);
                let ip = (k > first).then(|| (k - 1 - first) * n + j);
                if let Some(i) = ik {
                    gradient[i] += 2.0 * diff;
                    hessian.add(i, i, 2.0);
                }
                if let Some(i) = ip {
                    gradient[i] -= 2.0 * diff;
                    hessian.add(i, i, 2.0);
                }
                if let (Some(a), Some(b)) = (ik, ip) {
                    hessian.add(a, b, -2.0);
                }
            }
        }
        Model {
            terms,
            gradient,
            hessian,
        }
    }
}

/// Minimises the report's objective of `problem` (bounds only) from `initial` (`q_0..q_T`,
/// already inside the bounds).
pub fn solve(
    robot: &Robot,
    problem: &Problem,
    initial: Vec<Vec<f64>>,
    settings: &SqpSettings,
) -> Solution {
    solve_until(robot, problem, initial, settings, &mut || false)
}

/// [`solve`], asking `stop` after every iteration whether to end there, as
/// [`crate::sqp::solve_until`] does (status `IterationLimit`, the detail saying so).
pub fn solve_until(
    robot: &Robot,
    problem: &Problem,
    initial: Vec<Vec<f64>>,
    settings: &SqpSettings,
    stop: &mut dyn FnMut() -> bool,
) -> Solution {
    debug_assert_eq!(problem.objective, PlanObjective::Report);
    let n = robot.dof();
    let first = problem.first_free();
    let limits = &problem.limits;
    let mut x = initial;
    let mut eval = Evaluator::new(robot, problem);
    let mut lambda = settings.damping.max(1e-9);
    let mut history = Vec::new();
    let mut iterations = 0u32;
    let mut status = SolveStatus::IterationLimit;
    let mut model = eval.model(&x);
    let mut stalled: Option<f64> = None;
    let mut budget = None;
    'outer: while iterations < problem.max_iterations {
        if iterations > 0 && stop() {
            budget = Some(crate::sqp::budget_detail(
                iterations,
                problem.max_iterations,
            ));
            break;
        }
        iterations += 1;
        let vars = model.gradient.len();
        // Fix the variables the gradient presses against a bound.
        let fixed: Vec<bool> = (0..vars)
            .map(|i| {
                let (k, j) = (first + i / n, i % n);
                let g = model.gradient[i];
                (x[k][j] <= limits[j].lower + BOUND_EPS && g > 0.0)
                    || (x[k][j] >= limits[j].upper - BOUND_EPS && g < 0.0)
            })
            .collect();
        let projected = (0..vars)
            .filter(|&i| !fixed[i])
            .fold(0.0f64, |m, i| m.max(model.gradient[i].abs()));
        if projected < GRADIENT_TOLERANCE {
            status = SolveStatus::Converged;
            break;
        }
        let f = model.terms.total();
        let rhs: Vec<f64> = model.gradient.iter().map(|g| -g).collect();
        let mut tries = 0;
        loop {
            tries += 1;
            if tries > 60 {
                // No descent found at any damping: stationary to working precision if
                // the gradient is small, stalled otherwise.
                if projected < 1e-4 {
                    status = SolveStatus::Converged;
                } else {
                    stalled = Some(projected);
                }
                break 'outer;
            }
            let Some(step) = model.hessian.solve_damped(lambda, &fixed, &rhs) else {
                lambda = (lambda * 10.0).max(1e-6);
                continue;
            };
            let candidate = crate::sqp::stepped(&x, &step, first, limits);
            let taken: Vec<f64> = (0..vars)
                .map(|i| candidate[first + i / n][i % n] - x[first + i / n][i % n])
                .collect();
            let h_taken = model.hessian.mul(&taken);
            let predicted = -taken
                .iter()
                .zip(&model.gradient)
                .zip(&h_taken)
                .map(|((s, g), hs)| s * g + 0.5 * s * hs)
                .sum::<f64>();
            let new_terms = crate::sqp::cost_terms(robot, problem, &candidate);
            let actual = f - new_terms.total();
            let ratio = if predicted > 0.0 {
                actual / predicted
            } else {
                -1.0
            };
            if ratio > 0.1 {
                let step_norm = taken.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                x = candidate;
                if ratio > 0.75 {
                    lambda /= 3.0;
                } else if ratio < 0.25 {
                    lambda *= 2.0;
                }
                model = eval.model(&x);
                history.push(IterationRecord {
                    cost: model.terms.total(),
                    tracking_cost: model.terms.tracking,
                    smoothness_cost: model.terms.smoothness,
                    clearance_cost: model.terms.clearance,
                    max_violation: 0.0,
                    step_norm,
                    trust_radius: 0.0,
                });
                if actual.abs() <= COST_TOLERANCE * (1.0 + f.abs()) && lambda < 1.0 {
                    status = SolveStatus::Converged;
                    break 'outer;
                }
                break;
            }
            lambda = (lambda * 4.0).max(1e-6);
        }
    }
    let detail = budget.unwrap_or_else(|| {
        stalled.map_or_else(String::new, |g| {
            format!(
                "no descent step found (projected gradient {g:.2e}): stopped before convergence"
            )
        })
    });
    crate::sqp::finish(
        robot,
        problem,
        x,
        crate::sqp::Outcome {
            status,
            iterations,
            // No QP subproblems here (the Newton system has its own banded Cholesky).
            banded_fallbacks: 0,
            history,
            final_cost: model.terms.total(),
            detail,
        },
        settings,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_model_gradient_and_hessian_match_finite_differences() {
        let robot = Robot::panda();
        let request = report::request(false, PlanObjective::Report, 0.05);
        let problem = Problem::from_request(&robot, &request, None).expect("the report's problem");
        // A configuration where the penalty is active for some waypoints too.
        let x: Vec<Vec<f64>> = (0..problem.targets.len())
            .map(|k| {
                let t = k as f64 * 0.1;
                vec![0.8 + t * 0.1, 0.3, 0.1 * t, -1.2, 0.2, 1.4 - 0.05 * t, 0.3]
            })
            .collect();
        let mut eval = Evaluator::new(&robot, &problem);
        let model = eval.model(&x);
        let n = robot.dof();
        let h = 1e-6;
        let cost = |x: &[Vec<f64>]| crate::sqp::cost_terms(&robot, &problem, x).total();
        assert!((cost(&x) - model.terms.total()).abs() < 1e-12);
        for i in [0, 3, 8, 20, 50, 104] {
            let (k, j) = (i / n, i % n);
            let mut plus = x.clone();
            plus[k][j] += h;
            let mut minus = x.clone();
            minus[k][j] -= h;
            let g = (cost(&plus) - cost(&minus)) / (2.0 * h);
            assert!(
                (g - model.gradient[i]).abs() < 1e-5 * (1.0 + g.abs()),
                "g[{i}] {g} vs {}",
                model.gradient[i]
            );
            let gp = eval.model(&plus).gradient;
            let gm = eval.model(&minus).gradient;
            for m in 0..model.gradient.len() {
                let fd = (gp[m] - gm[m]) / (2.0 * h);
                let exact = model.hessian.get(m, i);
                assert!(
                    (fd - exact).abs() < 1e-4 * (1.0 + fd.abs()),
                    "H[{m},{i}] {fd} vs {exact}"
                );
            }
        }
    }
}
