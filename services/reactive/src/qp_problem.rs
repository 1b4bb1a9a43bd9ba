//! The QP of one tick and its solve: the joint velocity bounds and damper rows the
//! controller builds ([`Problem`]), solved by Clarabel as it is, and, when that has no
//! solution, relaxed (the least total damper violation first, then the tick's cost within
//! it). See the module docs of [`crate::qp`] for the formulation.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus};
use nalgebra::{DMatrix, DVector};
use zenarm_config::QpConfig;

/// One velocity damper row: `normal_jacobian . x <= rhs`.
#[derive(Debug, Clone, PartialEq)]
pub struct DamperRow {
    /// `n^T J`, one entry per joint.
    pub normal_jacobian: Vec<f64>,
    /// Right-hand side, m/s.
    pub rhs: f64,
    /// The pair's distance, m.
    pub distance_m: f64,
}

/// The problem of the last tick, for inspection (tests, diagnostics), and its solution's
/// damper figures.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Problem {
    /// The cost's Hessian `H` (the objective is `x^T H x / 2 + f^T x`).
    pub hessian: DMatrix<f64>,
    /// The cost's linear term `f`.
    pub linear: DVector<f64>,
    /// Lower joint velocity bounds, rad/s.
    pub lower: Vec<f64>,
    /// Upper joint velocity bounds, rad/s.
    pub upper: Vec<f64>,
    /// Damper rows.
    pub dampers: Vec<DamperRow>,
    /// Per damper row, by how much the tick's solution exceeds its right-hand side, m/s:
    /// all 0 when the hard problem was solved, the slack when it was relaxed.
    pub slack: Vec<f64>,
    /// Per damper row, its Lagrange multiplier in the solution (cost per m/s of
    /// right-hand side); empty when no solution was found.
    pub multipliers: Vec<f64>,
}

/// A solution of [`Problem::solve`].
#[derive(Debug, Clone, PartialEq)]
pub struct Solution {
    /// The joint velocities, rad/s.
    pub x: Vec<f64>,
    /// Per damper row, `max(0, n^T J x - rhs)`, m/s (0 for the hard problem).
    pub slack: Vec<f64>,
    /// Per damper row, its Lagrange multiplier (Clarabel's dual), cost per m/s.
    pub multipliers: Vec<f64>,
    /// Solver iterations.
    pub iterations: u32,
}

/// Why [`Problem::solve`] returned no solution.
#[derive(Debug, Clone, PartialEq)]
pub struct SolveFailure {
    /// Clarabel's status, or the constraint the returned point misses.
    pub why: String,
    /// Solver iterations spent.
    pub iterations: u32,
}

impl Problem {
    /// The largest amount by which `x` violates a bound or a damper row relaxed by its
    /// [`slack`](Self::slack) (0 if none).
    pub fn violation(&self, x: &[f64]) -> f64 {
        let mut worst: f64 = self.box_violation(x);
        for (r, row) in self.dampers.iter().enumerate() {
            let slack = self.slack.get(r).copied().unwrap_or(0.0);
            worst = worst.max(row.excess(x) - slack);
        }
        worst
    }

    /// The largest amount by which `x` leaves the joint velocity bounds (0 if none).
    pub fn box_violation(&self, x: &[f64]) -> f64 {
        let mut worst: f64 = 0.0;
        for ((v, lo), hi) in x.iter().zip(&self.lower).zip(&self.upper) {
            worst = worst.max(lo - v).max(v - hi);
        }
        worst
    }

    /// Solves the hard QP with Clarabel: every damper row a constraint. A point that
    /// misses a joint bound or a damper row by more than 1e-6 is not a solution.
    pub fn solve(&self, c: &QpConfig) -> Result<Solution, SolveFailure> {
        self.solve_stage(c, Stage::Hard)
    }

    /// Solves the relaxation, always feasible (the joint bounds are never empty): the
    /// least total damper violation `s*` first, then the best cost with the total
    /// violation at most `s* + min(eta (s_mid - s*), s*)` (`eta` =
    /// `relaxation_allowance`, `s_mid` the violation at the middle of the joint band:
    /// see the module docs). On a feasible problem the first stage finds no violation
    /// and the second is the hard problem within the solver's tolerance.
    pub fn solve_relaxed(&self, c: &QpConfig) -> Result<Solution, SolveFailure> {
        let least = self.solve_stage(c, Stage::LeastViolation)?;
        let total: f64 = least.slack.iter().sum();
        let middle: Vec<f64> = self
            .lower
            .iter()
            .zip(&self.upper)
            .map(|(lo, hi)| 0.5 * (lo + hi))
            .collect();
        let at_middle: f64 = self
            .dampers
            .iter()
            .map(|r| r.excess(&middle).max(0.0))
            .sum();
        let allowance = (c.relaxation_allowance * (at_middle - total).max(0.0)).min(total);
        // The first stage's total is exact to the solver's tolerance; the second may use
        // that much more so that it is never infeasible by a rounding.
        let budget = total + allowance + c.tolerance * (1.0 + total);
        let mut best = self.solve_stage(c, Stage::WithinViolation(budget))?;
        best.iterations += least.iterations;
        Ok(best)
    }

    /// One Clarabel solve. Variables `x` (the joints) and, when relaxed, one slack `s_r`
    /// per damper row; rows: `x <= hi`, `-x <= -lo`, `n^T J x [- s_r] <= rhs`, then
    /// (relaxed) `-s_r <= 0` and (within a violation) `sum s_r <= budget`.
    fn solve_stage(&self, c: &QpConfig, stage: Stage) -> Result<Solution, SolveFailure> {
        let n = self.lower.len();
        let rows = self.dampers.len();
        let (slacks, budget) = match stage {
            Stage::Hard => (0, None),
            Stage::LeastViolation => (rows, None),
            Stage::WithinViolation(b) => (rows, Some(b)),
        };
        // The first stage minimises the violation alone; the others, the tick's cost.
        let cost = !matches!(stage, Stage::LeastViolation);
        let vars = n + slacks;
        let m = 2 * n + rows + slacks + usize::from(budget.is_some());
        let fail = |why: String, iterations| Err(SolveFailure { why, iterations });
        if self.hessian.nrows() != n || self.hessian.ncols() != n || self.linear.len() != n {
            return fail(format!("the cost does not have {n} variables"), 0);
        }
        // P: upper triangle, column by column; the slacks have no quadratic cost.
        let mut colptr = Vec::with_capacity(vars + 1);
        let mut rowval = Vec::with_capacity(n * (n + 1) / 2);
        let mut nzval = Vec::with_capacity(n * (n + 1) / 2);
        colptr.push(0);
        for j in 0..n {
            if cost {
                for i in 0..=j {
                    rowval.push(i);
                    nzval.push(self.hessian[(i, j)]);
                }
            }
            colptr.push(rowval.len());
        }
        colptr.extend(std::iter::repeat_n(rowval.len(), slacks));
        let p = CscMatrix::new(vars, vars, colptr, rowval, nzval);
        let mut q: Vec<f64> = if cost {
            self.linear.iter().copied().collect()
        } else {
            vec![0.0; n]
        };
        q.extend(std::iter::repeat_n(if cost { 0.0 } else { 1.0 }, slacks));
        let mut colptr = Vec::with_capacity(vars + 1);
        let mut rowval = Vec::with_capacity(n * (2 + rows) + 3 * slacks);
        let mut nzval = Vec::with_capacity(n * (2 + rows) + 3 * slacks);
        colptr.push(0);
        for j in 0..n {
            rowval.push(j);
            nzval.push(1.0);
            rowval.push(n + j);
            nzval.push(-1.0);
            for (r, row) in self.dampers.iter().enumerate() {
                rowval.push(2 * n + r);
                nzval.push(row.normal_jacobian[j]);
            }
            colptr.push(rowval.len());
        }
        for r in 0..slacks {
            rowval.push(2 * n + r);
            nzval.push(-1.0);
            rowval.push(2 * n + rows + r);
            nzval.push(-1.0);
            if budget.is_some() {
                rowval.push(2 * n + 2 * rows);
                nzval.push(1.0);
            }
            colptr.push(rowval.len());
        }
        let a = CscMatrix::new(m, vars, colptr, rowval, nzval);
        let mut b = Vec::with_capacity(m);
        b.extend_from_slice(&self.upper);
        b.extend(self.lower.iter().map(|v| -v));
        b.extend(self.dampers.iter().map(|r| r.rhs));
        b.extend(std::iter::repeat_n(0.0, slacks));
        b.extend(budget);
        let cones = [NonnegativeConeT(m)];
        let settings = DefaultSettings {
            verbose: false,
            max_iter: c.max_iterations,
            tol_gap_abs: c.tolerance,
            tol_gap_rel: c.tolerance,
            tol_feas: c.tolerance,
            presolve_enable: false,
            ..DefaultSettings::default()
        };
        let mut solver = match DefaultSolver::new(&p, &q, &a, &b, &cones, settings) {
            Ok(solver) => solver,
            Err(e) => return fail(format!("solver setup failed: {e}"), 0),
        };
        solver.solve();
        let solution = &solver.solution;
        let iterations = solution.iterations;
        match solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {
                let x = solution.x[..n].to_vec();
                let s = &solution.x[n..];
                let mut violation = self.box_violation(&x);
                for (r, row) in self.dampers.iter().enumerate() {
                    let slack = s.get(r).copied().unwrap_or(0.0);
                    violation = violation.max(row.excess(&x) - slack).max(-slack);
                }
                if let Some(budget) = budget {
                    violation = violation.max(s.iter().sum::<f64>() - budget);
                }
                // An interior-point solution may sit a hair outside; more than that is
                // not a solution.
                if x.iter().all(|v| v.is_finite()) && violation <= 1e-6 {
                    let slack = if slacks > 0 {
                        self.dampers.iter().map(|r| r.excess(&x).max(0.0)).collect()
                    } else {
                        vec![0.0; rows]
                    };
                    let multipliers = solution.z[2 * n..2 * n + rows].to_vec();
                    Ok(Solution {
                        x,
                        slack,
                        multipliers,
                        iterations,
                    })
                } else {
                    fail(
                        format!("solution violates the constraints by {violation:.3e}"),
                        iterations,
                    )
                }
            }
            status => fail(format!("{status:?}"), iterations),
        }
    }
}

/// Which problem [`Problem::solve_stage`] solves.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Stage {
    /// Every damper row a constraint, the tick's cost.
    Hard,
    /// Each damper row relaxed by a slack `s_r >= 0`; minimise `sum s_r` alone.
    LeastViolation,
    /// Each damper row relaxed, `sum s_r <= budget`; the tick's cost.
    WithinViolation(f64),
}

impl DamperRow {
    /// `n^T J x - rhs`: by how much `x` exceeds the row (negative inside), m/s.
    pub fn excess(&self, x: &[f64]) -> f64 {
        let lhs: f64 = self.normal_jacobian.iter().zip(x).map(|(a, b)| a * b).sum();
        lhs - self.rhs
    }
}
