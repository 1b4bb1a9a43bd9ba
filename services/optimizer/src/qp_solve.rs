//! Solving one convex subproblem, and the choice of solver: Clarabel, or the banded
//! interior-point method ([`crate::ipm`]) with Clarabel taking any subproblem it refuses
//! or fails (counted per solve, [`zenarm_messages::SolverStats::banded_fallbacks`]).

use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus};

use crate::qp_build::Qp;
use crate::sqp::SqpSettings;

/// The solver of the convex subproblems.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QpSolver {
    /// Clarabel, the general sparse interior-point solver.
    Clarabel,
    /// The banded interior-point method of [`crate::ipm`], with Clarabel taking any
    /// subproblem it refuses or fails (the default: about three times faster than
    /// Clarabel on a scenario plan's subproblems, and a MPC re-solve must fit a tick).
    Banded,
}

/// Interior-point iterations the banded solver may take before Clarabel takes over.
const IPM_MAX_ITERATIONS: u32 = 50;

/// Solves a subproblem; returns the joint steps, the slack cost and the model's change
/// of the smooth cost (`1/2 z^T P z + c^T z` without the slack part), or `None`.
/// The SQP's own subproblem solve, for benchmarks, tests and profiling (a hand-over to
/// Clarabel is not counted here).
pub fn solve_qp_public(qp: &Qp, settings: &SqpSettings) -> Option<(Vec<f64>, f64, f64)> {
    solve_qp(qp, settings, &mut 0)
}

/// Solves a subproblem with the solver `settings` choose; the same as
/// [`solve_qp_public`], and a subproblem [`QpSolver::Banded`] hands to Clarabel adds one
/// to `fallbacks` (the solve's [`zenarm_messages::SolverStats::banded_fallbacks`]).
pub(crate) fn solve_qp(
    qp: &Qp,
    settings: &SqpSettings,
    fallbacks: &mut u32,
) -> Option<(Vec<f64>, f64, f64)> {
    if settings.qp_solver == QpSolver::Banded {
        if let Some(solution) = crate::ipm::solve(qp, settings.qp_tolerance, IPM_MAX_ITERATIONS) {
            return Some(split_solution(qp, &solution.x, solution.objective));
        }
        *fallbacks += 1;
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sparse::Triplets;

    /// `min sum (x_i^2 - x_i)` over 80 variables with `x_i <= 10`, plus `coupling x_0
    /// x_79` (a P entry 79 columns off the diagonal: beyond the banded solver's
    /// bandwidth of 64 when not 0).
    fn qp(coupling: f64) -> Qp {
        let n = 80;
        let mut p = Triplets::new();
        let mut a = Triplets::new();
        for i in 0..n {
            p.push(i, i, 2.0);
            a.push(i, i, 1.0);
        }
        if coupling != 0.0 {
            p.push(0, n - 1, coupling);
        }
        Qp {
            variables: n,
            steps: n,
            p,
            c: vec![-1.0; n],
            a,
            b: vec![10.0; n],
        }
    }

    fn settings(qp_solver: QpSolver) -> SqpSettings {
        SqpSettings {
            qp_solver,
            ..SqpSettings::default()
        }
    }

    /// A subproblem the banded solver refuses (too wide) is solved by Clarabel and
    /// counted once; one it takes is not counted, and Clarabel's own solves never are.
    #[test]
    fn a_subproblem_handed_to_clarabel_is_counted() {
        let mut fallbacks = 0;
        let wide = solve_qp(&qp(0.1), &settings(QpSolver::Banded), &mut fallbacks);
        assert_eq!(fallbacks, 1);
        let (steps, _, _) = wide.expect("Clarabel solves it");
        // Stationarity: 2 x_0 + 0.1 x_39 = 1 and alike: x_0 = x_79 = 1 / 2.1.
        assert!((steps[0] - 1.0 / 2.1).abs() < 1e-6, "{}", steps[0]);
        let banded = solve_qp(&qp(0.0), &settings(QpSolver::Banded), &mut fallbacks);
        assert_eq!(fallbacks, 1, "the banded solver took the narrow one");
        let (steps, _, _) = banded.expect("banded solve");
        assert!((steps[0] - 0.5).abs() < 1e-6, "{}", steps[0]);
        solve_qp(&qp(0.1), &settings(QpSolver::Clarabel), &mut fallbacks).expect("Clarabel");
        assert_eq!(fallbacks, 1);
    }
}
