//! The SQP's convex subproblem around the current waypoints, assembled in Clarabel's
//! form (see [`crate::sqp`] for what each term and row is): the Gauss-Newton tracking
//! term (with the residual-times-curvature term where the flange is far from its target,
//! and that term's convex part where an obstacle holds the flange off its target),
//! the exact smoothness terms, the trust-region box and joint limits, the velocity and
//! acceleration rows and the linearised clearance rows with their slacks.

use nalgebra::{DMatrix, Matrix6xX, SymmetricEigen, Vector3};
use zenarm_messages::PlanObjective;
use zenarm_model::Robot;

use crate::cost::{smoothness_stencils, start_history};
use crate::evaluate::{Evaluator, PairDistance};
use crate::problem::Problem;
use crate::report;
use crate::sparse::Triplets;
use crate::sqp::SqpSettings;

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
pub fn build_qp(
    robot: &Robot,
    problem: &Problem,
    x: &[Vec<f64>],
    radius: f64,
    damping: f64,
    mu: f64,
    settings: &SqpSettings,
) -> Qp {
    build_qp_with_rows(robot, problem, x, radius, damping, mu, settings).0
}

/// One linearised clearance row of a subproblem: the pair it linearises, its row and
/// its gradient (what a second-order correction re-targets, [`crate::sqp`]).
#[derive(Debug, Clone)]
pub(crate) struct ClearanceRow {
    /// The waypoint.
    pub(crate) waypoint: usize,
    /// The pair's index in the waypoint's [`Evaluator::pairs`].
    pub(crate) pair: usize,
    /// Its row in `A` and `b`.
    pub(crate) row: usize,
    /// The distance at the linearisation point, m.
    pub(crate) distance: f64,
    /// `d(distance)/dq` of the waypoint's joints at the linearisation point.
    pub(crate) gradient: Vec<f64>,
}

/// The waypoint's tracking Hessian `J^T J + sum_i r_i d^2 p_i / dq^2` (`r = p - p*`), its
/// negative eigenvalues clipped to zero so that the subproblem stays convex. The second
/// derivatives of the flange position are `w_min(i,j) x v_max(i,j)` from the linear (`v`)
/// and angular (`w`) Jacobian columns, as in [`crate::newton`].
fn tracking_hessian(jacobian: &Matrix6xX<f64>, r: &Vector3<f64>) -> DMatrix<f64> {
    positive_part(exact_tracking_hessian(jacobian, r))
}

/// The symmetric `m` with its negative eigenvalues clipped to zero.
fn positive_part(m: DMatrix<f64>) -> DMatrix<f64> {
    let mut eigen = SymmetricEigen::new(m);
    eigen.eigenvalues.iter_mut().for_each(|e| *e = e.max(0.0));
    eigen.recompose()
}

/// `J^T J` plus the positive semi-definite part of `sum_i r_i d^2 p_i / dq^2`: the
/// Gauss-Newton term with the curvature the residual adds where it adds some, none taken
/// away; taken at waypoints near an obstacle (`SqpSettings::obstacle_curvature_residual_m`).
/// Where an obstacle holds the flange centimetres off its target, the Gauss-Newton term
/// alone has no curvature along the arm's self-motion (`J^T J` has rank 3), which moves
/// the flange at second order, about the residual times the curvature: the model took
/// such steps for free and the cost rose (BENCHMARKS.md, "Session 16").
fn gauss_newton_with_convex_residual_term(
    jacobian: &Matrix6xX<f64>,
    r: &Vector3<f64>,
) -> DMatrix<f64> {
    let linear = jacobian.fixed_rows::<3>(0).into_owned();
    let gauss_newton = DMatrix::from_fn(linear.ncols(), linear.ncols(), |i, j| {
        linear.column(i).dot(&linear.column(j))
    });
    let residual = positive_part(exact_tracking_hessian(jacobian, r) - &gauss_newton);
    gauss_newton + residual
}

/// `J^T J + sum_i r_i d^2 p_i / dq^2`, unclipped: half the Hessian of `|p(q) - p*|^2`.
fn exact_tracking_hessian(jacobian: &Matrix6xX<f64>, r: &Vector3<f64>) -> DMatrix<f64> {
    let n = jacobian.ncols();
    let v = |i: usize| Vector3::new(jacobian[(0, i)], jacobian[(1, i)], jacobian[(2, i)]);
    let w = |i: usize| Vector3::new(jacobian[(3, i)], jacobian[(4, i)], jacobian[(5, i)]);
    let mut h = DMatrix::<f64>::zeros(n, n);
    for i in 0..n {
        for j in 0..=i {
            let value = v(i).dot(&v(j)) + r.dot(&w(j).cross(&v(i)));
            h[(i, j)] = value;
            h[(j, i)] = value;
        }
    }
    h
}

/// [`build_qp`], and the clearance rows of the subproblem.
#[allow(clippy::needless_range_loop)] // (waypoint, joint) index pairs address variables
pub(crate) fn build_qp_with_rows(
    robot: &Robot,
    problem: &Problem,
    x: &[Vec<f64>],
    radius: f64,
    damping: f64,
    mu: f64,
    settings: &SqpSettings,
) -> (Qp, Vec<ClearanceRow>) {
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
    let mut clearance_rows: Vec<(usize, usize, Vec<f64>, f64)> = Vec::new();
    for k in first..=t {
        // The waypoint's distances first (the flange's Jacobian below is borrowed from
        // the evaluator, and the tracking term asks whether an obstacle is near).
        let pairs = if report_mode {
            Vec::new()
        } else {
            eval.pairs(k, &x[k])
        };
        let near =
            |p: &PairDistance| p.distance < problem.safety_distance_m + settings.active_margin_m;
        let (pos, jac6) = eval.flange(&x[k]);
        let jac = jac6.fixed_rows::<3>(0).into_owned();
        let r = pos - problem.targets[k];
        // w |r + J d|^2 = const + 2 w r^T J d + d^T (w J^T J) d; P holds twice the
        // quadratic form's matrix. Far from the target the residual-times-curvature
        // term the Gauss-Newton model omits is as large as J^T J (a residual of the
        // order of the links' lengths): there it is kept (BENCHMARKS.md, the `sqp`
        // strategy: the report's helicopter circle, out of reach). Held off its target
        // by an obstacle, its convex part is added (see
        // `SqpSettings::obstacle_curvature_residual_m`).
        let jtj = if !report_mode && r.norm() > settings.exact_curvature_residual_m {
            tracking_hessian(jac6, &r)
        } else if !report_mode
            && r.norm() > settings.obstacle_curvature_residual_m
            && pairs.iter().any(near)
        {
            gauss_newton_with_convex_residual_term(jac6, &r)
        } else {
            jac.transpose() * &jac
        };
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
            for (i, pair) in pairs.iter().enumerate().filter(|(_, p)| near(p)) {
                let g = eval.distance_gradient(pair);
                clearance_rows.push((k, i, g, pair.distance));
            }
        }
    }
    let history = start_history(problem);
    for stencil in smoothness_stencils(problem) {
        let w = stencil.weight;
        for j in 0..n {
            let value = stencil.residual(x, &history, j);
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
    let mut rows = Vec::with_capacity(slacks);
    let push_row = |a: &mut Triplets, b: &mut Vec<f64>, entries: &[(usize, f64)], rhs: f64| {
        let row = b.len();
        for &(v, coef) in entries {
            a.push(row, v, coef);
        }
        b.push(rhs);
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
        // Clearance: d + g^T d_k + s >= safety + buffer  <=>
        // -g^T d_k - s <= d - safety - buffer (the buffer: see SqpSettings).
        let target = problem.safety_distance_m + settings.clearance_buffer_m;
        for (i, (k, pair, gradient, d)) in clearance_rows.into_iter().enumerate() {
            let mut e: Vec<(usize, f64)> = gradient
                .iter()
                .enumerate()
                .map(|(j, gj)| (var(k, j), -gj))
                .collect();
            e.push((steps + i, -1.0));
            rows.push(ClearanceRow {
                waypoint: k,
                pair,
                row: b.len(),
                distance: d,
                gradient,
            });
            push_row(&mut a, &mut b, &e, d - target);
            push_row(&mut a, &mut b, &[(steps + i, -1.0)], 0.0);
        }
    }
    (
        Qp {
            variables,
            steps,
            p,
            c,
            a,
            b,
        },
        rows,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evaluate::Evaluator;

    /// The exact tracking Hessian against central differences of the gradient `J^T r`,
    /// with the flange 0.6 m from its target (the far-residual case it is used for);
    /// the clipped one is positive semi-definite.
    #[test]
    fn the_tracking_hessian_matches_finite_differences_of_the_gradient() {
        let robot = Robot::panda();
        let request = crate::report::request(false, PlanObjective::Constrained, 0.05);
        let problem = Problem::from_request(&robot, &request, None).expect("problem");
        let mut eval = Evaluator::new(&robot, &problem);
        let q = vec![0.3, -0.4, 0.2, -2.0, 0.1, 1.7, 0.6];
        let target = eval.flange(&q).0 + Vector3::new(0.3, -0.4, 0.35);
        let mut gradient = |q: &[f64]| {
            let (p, jac) = eval.flange(q);
            let jac = jac.fixed_rows::<3>(0).into_owned();
            jac.transpose() * (p - target)
        };
        let (p, jac) = {
            let mut e = Evaluator::new(&robot, &problem);
            let (p, jac) = e.flange(&q);
            (p, jac.clone())
        };
        let r = p - target;
        assert!(r.norm() > 0.5);
        let h = exact_tracking_hessian(&jac, &r);
        let eps = 1e-6;
        for j in 0..q.len() {
            let mut plus = q.clone();
            let mut minus = q.clone();
            plus[j] += eps;
            minus[j] -= eps;
            let column = (gradient(&plus) - gradient(&minus)) / (2.0 * eps);
            for i in 0..q.len() {
                assert!(
                    (column[i] - h[(i, j)]).abs() < 1e-6,
                    "({i}, {j}): {} vs {}",
                    column[i],
                    h[(i, j)]
                );
            }
        }
        let clipped = tracking_hessian(&jac, &r);
        let lowest = SymmetricEigen::new(clipped).eigenvalues.min();
        assert!(lowest > -1e-12, "{lowest}");
        // The Gauss-Newton term with the residual's convex part: positive
        // semi-definite, never below the Gauss-Newton term, and not the clipped exact
        // Hessian (which also lowers the Gauss-Newton term's curvature where the
        // residual's is negative).
        let linear = jac.fixed_rows::<3>(0).into_owned();
        let gauss_newton = linear.transpose() * &linear;
        let convex = gauss_newton_with_convex_residual_term(&jac, &r);
        let lowest = SymmetricEigen::new(convex.clone()).eigenvalues.min();
        assert!(lowest > -1e-12, "{lowest}");
        let added = SymmetricEigen::new(&convex - &gauss_newton)
            .eigenvalues
            .min();
        assert!(added > -1e-12, "{added}");
        assert!((&convex - tracking_hessian(&jac, &r)).norm() > 1e-3);
        assert!(
            SymmetricEigen::new(h).eigenvalues.min() < -1e-3,
            "the test has negative curvature to clip"
        );
    }
}
