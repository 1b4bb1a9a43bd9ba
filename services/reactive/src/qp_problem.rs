//! The QP of one tick and its solve: the joint velocity bounds and damper rows the
//! controller builds ([`Problem`]), solved by Clarabel as it is, and, when that has no
//! solution, relaxed (with two obstacles or more the least worst damper violation first;
//! the least total damper violation, then the tick's cost within it). See the module
//! docs of [`crate::qp`] for the formulation.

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
    /// The index of the pair's obstacle in the tick's `Distances`: with rows of two
    /// obstacles or more the relaxation bounds the worst row first.
    pub obstacle: usize,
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
    /// least total damper violation `s*`, then the best cost with the total violation at
    /// most `s* + min(eta (s_mid - s*), s*)` (`eta` = `relaxation_allowance`, `s_mid` the
    /// violation at the middle of the joint band: see the module docs). With rows of two
    /// obstacles or more, first the least worst row's violation `w*`, so that no pair is
    /// given up for the others: pinched between two obstacles from opposite sides, every
    /// motion along the line between them leaves the total the same, and the worst pair
    /// decides how close either comes; then both stages above with no row's violation
    /// above `w* + min(eta (w_mid - w*), w*)` (`w_mid`: the worst at the band's middle).
    /// On a feasible problem the first stages find no violation and the last is the
    /// hard problem within the solver's tolerance. When the last stage fails, the least
    /// violation's point is the answer (an error only when a violation stage fails).
    pub fn solve_relaxed(&self, c: &QpConfig) -> Result<Solution, SolveFailure> {
        let middle: Vec<f64> = self
            .lower
            .iter()
            .zip(&self.upper)
            .map(|(lo, hi)| 0.5 * (lo + hi))
            .collect();
        let at_middle: Vec<f64> = self
            .dampers
            .iter()
            .map(|r| r.excess(&middle).max(0.0))
            .collect();
        // The cost's share of what this tick could reduce (`eta`).
        let allowance = |least: f64, at_middle: f64| {
            (c.relaxation_allowance * (at_middle - least).max(0.0)).min(least)
        };
        let mut iterations = 0;
        let cap = if self.of_several_obstacles() {
            let least_worst = self.solve_stage(c, Stage::LeastWorst)?;
            iterations += least_worst.iterations;
            let worst = least_worst.slack.iter().copied().fold(0.0, f64::max);
            let worst_at_middle = at_middle.iter().copied().fold(0.0, f64::max);
            // Each stage's optimum is exact to the solver's tolerance; the next may use
            // a little more (1e-6, relative above 1 m/s), so that it is never infeasible
            // by a rounding and keeps an interior for Clarabel: bounded by both the
            // worst and the total within the solver's tolerance alone, the last stage hit
            // its iteration cap on some ticks.
            Some(worst + allowance(worst, worst_at_middle) + 1e-6 * (1.0 + worst))
        } else {
            None
        };
        let least = self.solve_stage(c, Stage::LeastViolation { cap })?;
        let total: f64 = least.slack.iter().sum();
        let allowance = allowance(total, at_middle.iter().sum());
        // The first stage's total is exact to the solver's tolerance; the second may use
        // that much more so that it is never infeasible by a rounding (1e-6 when the rows
        // are bounded too, for the interior, as above).
        let rounding = if cap.is_some() { 1e-6 } else { c.tolerance };
        let budget = total + allowance + rounding * (1.0 + total);
        // A last stage that fails (Clarabel at its iteration cap: bounded by the rows and
        // the total, its feasible set can be thin) leaves the least violation found: a
        // command that reduces the violation as fast as the bounds allow, only not the
        // best for the cost, rather than a brake.
        iterations += least.iterations;
        let mut best = match self.solve_stage(c, Stage::WithinViolation { budget, cap }) {
            Ok(best) => best,
            Err(failure) => Solution {
                iterations: failure.iterations,
                ..least
            },
        };
        best.iterations += iterations;
        Ok(best)
    }

    /// Whether the damper rows are of two obstacles or more.
    fn of_several_obstacles(&self) -> bool {
        let mut obstacles = self.dampers.iter().map(|r| r.obstacle);
        obstacles
            .next()
            .is_some_and(|first| obstacles.any(|o| o != first))
    }

    /// One Clarabel solve. Variables `x` (the joints), when relaxed one slack `s_r` per
    /// damper row, and for the least worst violation its bound `w`; rows: `x <= hi`,
    /// `-x <= -lo`, `n^T J x [- s_r] <= rhs`, then (relaxed) `-s_r <= 0`, (with a cap, or
    /// for the least worst violation) `s_r <= cap` (`s_r - w <= 0`), and (within a
    /// violation) `sum s_r <= budget`.
    fn solve_stage(&self, c: &QpConfig, stage: Stage) -> Result<Solution, SolveFailure> {
        let n = self.lower.len();
        let rows = self.dampers.len();
        let (slacks, worst, cap, budget) = match stage {
            Stage::Hard => (0, 0, None, None),
            Stage::LeastWorst => (rows, 1, None, None),
            Stage::LeastViolation { cap } => (rows, 0, cap, None),
            Stage::WithinViolation { budget, cap } => (rows, 0, cap, Some(budget)),
        };
        // A bound on each row's slack (by `cap`, or by `w`).
        let bounded = if worst > 0 || cap.is_some() { rows } else { 0 };
        // The violation stages minimise the violation alone; the others, the tick's cost.
        let cost = matches!(stage, Stage::Hard | Stage::WithinViolation { .. });
        let vars = n + slacks + worst;
        let m = 2 * n + rows + slacks + bounded + usize::from(budget.is_some());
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
        colptr.extend(std::iter::repeat_n(rowval.len(), slacks + worst));
        let p = CscMatrix::new(vars, vars, colptr, rowval, nzval);
        let mut q: Vec<f64> = if cost {
            self.linear.iter().copied().collect()
        } else {
            vec![0.0; n]
        };
        let per_slack = if matches!(stage, Stage::LeastViolation { .. }) {
            1.0
        } else {
            0.0
        };
        q.extend(std::iter::repeat_n(per_slack, slacks));
        q.extend(std::iter::repeat_n(1.0, worst));
        let mut colptr = Vec::with_capacity(vars + 1);
        let mut rowval = Vec::with_capacity(n * (2 + rows) + 4 * slacks + bounded);
        let mut nzval = Vec::with_capacity(n * (2 + rows) + 4 * slacks + bounded);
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
            if bounded > 0 {
                rowval.push(2 * n + 2 * rows + r);
                nzval.push(1.0);
            }
            if budget.is_some() {
                rowval.push(2 * n + 2 * rows + bounded);
                nzval.push(1.0);
            }
            colptr.push(rowval.len());
        }
        if worst > 0 {
            for g in 0..bounded {
                rowval.push(2 * n + 2 * rows + g);
                nzval.push(-1.0);
            }
            colptr.push(rowval.len());
        }
        let a = CscMatrix::new(m, vars, colptr, rowval, nzval);
        let mut b = Vec::with_capacity(m);
        b.extend_from_slice(&self.upper);
        b.extend(self.lower.iter().map(|v| -v));
        b.extend(self.dampers.iter().map(|r| r.rhs));
        b.extend(std::iter::repeat_n(0.0, slacks));
        b.extend(std::iter::repeat_n(cap.unwrap_or(0.0), bounded));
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
                let s = &s[..slacks];
                if let Some(cap) = cap {
                    violation = violation.max(s.iter().fold(0.0, |w, v| w.max(v - cap)));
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
    /// Each damper row relaxed by a slack `s_r >= 0`; minimise the largest slack alone.
    LeastWorst,
    /// Each damper row relaxed, each slack at most `cap`; minimise `sum s_r` alone.
    LeastViolation {
        /// The largest slack a row may take (none: no bound).
        cap: Option<f64>,
    },
    /// Each damper row relaxed, each slack at most `cap` and `sum s_r <= budget`; the
    /// tick's cost.
    WithinViolation {
        /// The largest total slack.
        budget: f64,
        /// The largest slack a row may take (none: no bound).
        cap: Option<f64>,
    },
}

impl DamperRow {
    /// `n^T J x - rhs`: by how much `x` exceeds the row (negative inside), m/s.
    pub fn excess(&self, x: &[f64]) -> f64 {
        let lhs: f64 = self.normal_jacobian.iter().zip(x).map(|(a, b)| a * b).sum();
        lhs - self.rhs
    }
}
