//! A primal-dual interior-point method for the SQP's convex subproblems that keeps their
//! banded structure: Mehrotra's predictor-corrector (Nocedal & Wright, *Numerical
//! Optimization*, 2nd ed., algorithm 16.4 with the inequality-only QP of section 16.6;
//! the starting point of CVXOPT's `coneqp`), on
//!
//! ```text
//! minimise 1/2 x^T P x + c^T x   subject to   G x <= h
//! ```
//!
//! (the [`Qp`] the SQP builds for Clarabel: `G` is its `A`, `h` its `b`).
//!
//! Each iteration solves two Newton systems with one matrix, `P + G^T W G` (`W` the
//! diagonal of the duals over the slacks). For a trajectory that matrix is banded in
//! time over the joint steps: the smoothness stencils, the tracking blocks and the box,
//! velocity, acceleration and clearance rows couple a waypoint only to its neighbours.
//! The clearance slacks, one per clearance row, are eliminated first (each is coupled to
//! the joint steps of its row's waypoint only), so the system left is banded and is
//! factored by a banded Cholesky in `O(N b^2)`: for the MPC's 140 joint steps and
//! half-bandwidth 21 that is about 30,000 multiplications, where a general sparse
//! solver (Clarabel, the SQP's default) factors the whole 1,100-row KKT system.
//!
//! [`solve`] checks the structure first and returns `None` for a QP that does not have
//! it, for one it cannot solve (infeasible, or not converged within the iteration cap),
//! and on numerical failure: the caller then hands the same QP to Clarabel.

use crate::banded::Banded;
use crate::sqp::Qp;

/// The largest half-bandwidth the banded path accepts (wider is not worth it).
const MAX_BANDWIDTH: usize = 64;

/// Clarabel's reduced tolerances (its `reduced_tol_feas` and `reduced_tol_gap_abs` /
/// `reduced_tol_gap_rel` defaults): a solve that stalls or reaches its cap within them
/// is returned, as Clarabel returns AlmostSolved (which the SQP accepts).
const REDUCED_TOL_FEAS: f64 = 1e-4;
/// See [`REDUCED_TOL_FEAS`].
const REDUCED_TOL_GAP: f64 = 5e-5;
/// Iterations with the primal residual and the gap converged but the dual residual not
/// halving, after which the solve counts as stalled.
const STALL_ITERATIONS: u32 = 5;

/// A solved subproblem.
#[derive(Debug, Clone, PartialEq)]
pub struct IpmSolution {
    /// The minimiser, every variable.
    pub x: Vec<f64>,
    /// `1/2 x^T P x + c^T x`.
    pub objective: f64,
    /// Interior-point iterations taken.
    pub iterations: u32,
}

/// No slack in a row.
const NONE: usize = usize::MAX;

/// The QP split into banded variables (`0..nb`, the joint steps) and slack variables
/// (`nb..`), checked for the structure the solver relies on. The rows' entries on the
/// banded variables are stored compressed by row.
struct Structure {
    nb: usize,
    ns: usize,
    p: Banded,
    row_start: Vec<usize>,
    cols: Vec<usize>,
    vals: Vec<f64>,
    /// Each row's slack variable (index among the slacks, [`NONE`] if none) and its
    /// coefficient.
    row_slack: Vec<usize>,
    row_slack_coef: Vec<f64>,
    /// For each slack, the one row that couples it to the banded variables
    /// ([`NONE`] if none).
    coupling_row: Vec<usize>,
    c: Vec<f64>,
    h: Vec<f64>,
}

impl Structure {
    /// `None` when `P` touches a slack, a row has two slacks, a slack is coupled to the
    /// banded variables through two rows or appears in no row, or the band is too wide.
    fn of(qp: &Qp) -> Option<Self> {
        let nb = qp.steps;
        let nv = qp.variables;
        let ns = nv.checked_sub(nb)?;
        let m = qp.b.len();
        if qp.c.len() != nv {
            return None;
        }
        let mut bandwidth = 0;
        for &(r, c, _) in qp.p.entries() {
            // The upper triangle, as Clarabel reads it; nothing on the slacks.
            if r > c || c >= nb {
                return None;
            }
            bandwidth = bandwidth.max(r.abs_diff(c));
        }
        // The SQP pushes its rows in order; sort only if someone did not.
        let pushed = qp.a.entries();
        let sorted;
        let entries = if pushed.is_sorted_by_key(|&(r, c, _)| (r, c)) {
            pushed
        } else {
            let mut copy = pushed.to_vec();
            copy.sort_by_key(|&(r, c, _)| (r, c));
            sorted = copy;
            &sorted[..]
        };
        let mut row_start = Vec::with_capacity(m + 1);
        let mut cols = Vec::with_capacity(entries.len());
        let mut vals = Vec::with_capacity(entries.len());
        let mut row_slack = vec![NONE; m];
        let mut row_slack_coef = vec![0.0; m];
        let mut at = 0;
        for row in 0..m {
            row_start.push(cols.len());
            while let Some(&(r, c, v)) = entries.get(at) {
                if r != row {
                    break;
                }
                at += 1;
                if c < nb {
                    if cols.len() > row_start[row] && cols.last() == Some(&c) {
                        if let Some(last) = vals.last_mut() {
                            *last += v;
                        }
                    } else {
                        cols.push(c);
                        vals.push(v);
                    }
                } else if c < nv {
                    let slack = c - nb;
                    if row_slack[row] == NONE {
                        row_slack[row] = slack;
                    } else if row_slack[row] != slack {
                        return None;
                    }
                    row_slack_coef[row] += v;
                } else {
                    return None;
                }
            }
        }
        row_start.push(cols.len());
        if at != entries.len() {
            // Entries past the last row.
            return None;
        }
        let mut coupling_row = vec![NONE; ns];
        let mut appears = vec![false; ns];
        for row in 0..m {
            let (from, to) = (row_start[row], row_start[row + 1]);
            if to > from {
                bandwidth = bandwidth.max(cols[to - 1] - cols[from]);
            }
            let slack = row_slack[row];
            if slack != NONE {
                appears[slack] = true;
                if to > from {
                    if coupling_row[slack] != NONE {
                        return None;
                    }
                    coupling_row[slack] = row;
                }
            }
        }
        let zero_slack = row_slack
            .iter()
            .zip(&row_slack_coef)
            .any(|(&slack, &coef)| slack != NONE && coef == 0.0);
        if zero_slack || appears.iter().any(|a| !a) || bandwidth > MAX_BANDWIDTH {
            return None;
        }
        let mut p = Banded::zeros(nb, bandwidth);
        for &(r, c, v) in qp.p.entries() {
            p.add(r, c, v);
        }
        Some(Self {
            nb,
            ns,
            p,
            row_start,
            cols,
            vals,
            row_slack,
            row_slack_coef,
            coupling_row,
            c: qp.c.clone(),
            h: qp.b.clone(),
        })
    }

    fn rows(&self) -> usize {
        self.row_slack.len()
    }

    /// Row `i`'s entries on the banded variables.
    fn band(&self, i: usize) -> (&[usize], &[f64]) {
        let (from, to) = (self.row_start[i], self.row_start[i + 1]);
        (&self.cols[from..to], &self.vals[from..to])
    }

    /// `out = G x`.
    fn g_mul(&self, x: &[f64], out: &mut [f64]) {
        for (i, o) in out.iter_mut().enumerate() {
            let (cols, vals) = self.band(i);
            let mut sum: f64 = cols.iter().zip(vals).map(|(&j, v)| v * x[j]).sum();
            if self.row_slack[i] != NONE {
                sum += self.row_slack_coef[i] * x[self.nb + self.row_slack[i]];
            }
            *o = sum;
        }
    }

    /// `out = G^T y`.
    fn gt_mul(&self, y: &[f64], out: &mut [f64]) {
        out.fill(0.0);
        for (i, yi) in y.iter().enumerate() {
            let (cols, vals) = self.band(i);
            for (&j, v) in cols.iter().zip(vals) {
                out[j] += v * yi;
            }
            if self.row_slack[i] != NONE {
                out[self.nb + self.row_slack[i]] += self.row_slack_coef[i] * yi;
            }
        }
    }

    /// `P x` (`P` is zero on the slacks).
    fn p_mul(&self, x: &[f64]) -> Vec<f64> {
        let mut out = self.p.mul(&x[..self.nb]);
        out.resize(self.nb + self.ns, 0.0);
        out
    }
}

/// `P + G^T W G`, factored with the slacks eliminated.
struct Newton {
    factor: crate::banded::BandedCholesky,
    /// `M_ss`, the diagonal of the slack block.
    slack_diagonal: Vec<f64>,
    /// `W_i a_is` of each slack's coupling row (`M_sb = that times the row's band`).
    coupling: Vec<f64>,
}

impl Newton {
    fn new(st: &Structure, w: &[f64], scratch: &mut Banded) -> Option<Self> {
        scratch.copy_from(&st.p);
        // M_ss of each slack, split into its coupling row's part and the others'.
        let mut own = vec![0.0; st.ns];
        let mut others = vec![0.0; st.ns];
        for (i, wi) in w.iter().enumerate() {
            let slack = st.row_slack[i];
            if slack != NONE {
                let a = st.row_slack_coef[i];
                if st.coupling_row[slack] == i {
                    own[slack] += wi * a * a;
                } else {
                    others[slack] += wi * a * a;
                }
            }
        }
        let slack_diagonal: Vec<f64> = own.iter().zip(&others).map(|(a, b)| a + b).collect();
        let mut coupling = vec![0.0; st.ns];
        for (i, wi) in w.iter().enumerate() {
            let slack = st.row_slack[i];
            // The row's weight in the banded block after the slack's elimination:
            // W_i - (W_i a)^2 / M_ss = W_i * others / M_ss, with `others` summed on its
            // own so that nothing cancels.
            let weight = if slack != NONE && st.coupling_row[slack] == i {
                coupling[slack] = wi * st.row_slack_coef[i];
                wi * others[slack] / slack_diagonal[slack]
            } else {
                *wi
            };
            if weight == 0.0 {
                continue;
            }
            let (cols, vals) = st.band(i);
            for x in 0..cols.len() {
                let wg = weight * vals[x];
                for y in 0..=x {
                    scratch.add(cols[x], cols[y], wg * vals[y]);
                }
            }
        }
        let factor = scratch.cholesky().or_else(|| {
            // Regularise a (numerically) singular system slightly and try once more.
            let scale = (0..scratch.n())
                .map(|i| scratch.get(i, i).abs())
                .fold(1.0, f64::max);
            for i in 0..scratch.n() {
                scratch.add(i, i, 1e-12 * scale);
            }
            scratch.cholesky()
        })?;
        Some(Self {
            factor,
            slack_diagonal,
            coupling,
        })
    }

    /// Solves `(P + G^T W G) dx = r`.
    fn solve(&self, st: &Structure, r: &[f64]) -> Vec<f64> {
        let nb = st.nb;
        // Reduced right-hand side: r_b - M_bs M_ss^-1 r_s.
        let mut rb = r[..nb].to_vec();
        for s in 0..st.ns {
            let i = st.coupling_row[s];
            if i != NONE {
                let f = self.coupling[s] * r[nb + s] / self.slack_diagonal[s];
                let (cols, vals) = st.band(i);
                for (&j, g) in cols.iter().zip(vals) {
                    rb[j] -= f * g;
                }
            }
        }
        let mut dx = self.factor.solve(&rb);
        dx.resize(nb + st.ns, 0.0);
        for s in 0..st.ns {
            let i = st.coupling_row[s];
            let coupled = if i == NONE {
                0.0
            } else {
                let (cols, vals) = st.band(i);
                let gx: f64 = cols.iter().zip(vals).map(|(&j, g)| g * dx[j]).sum();
                self.coupling[s] * gx
            };
            dx[nb + s] = (r[nb + s] - coupled) / self.slack_diagonal[s];
        }
        dx
    }
}

/// The largest magnitude; infinite if any entry is not finite (so that a NaN never
/// passes for converged).
fn norm_inf(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| {
        if x.is_finite() {
            m.max(x.abs())
        } else {
            f64::INFINITY
        }
    })
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Largest step in `(0, 1]` keeping `v + alpha dv >= 0`; NaN if a direction is not
/// finite.
fn max_step(v: &[f64], dv: &[f64]) -> f64 {
    if dv.iter().any(|d| !d.is_finite()) {
        return f64::NAN;
    }
    v.iter()
        .zip(dv)
        .filter(|&(_, d)| *d < 0.0)
        .map(|(x, d)| -x / d)
        .fold(1.0, f64::min)
}

/// Solves `qp` to `tolerance` (relative primal and dual residuals and duality gap, as
/// Clarabel's `tol_feas` and `tol_gap_*`), within `max_iterations`; `None` when it does
/// not have the banded structure, is infeasible or does not converge.
pub fn solve(qp: &Qp, tolerance: f64, max_iterations: u32) -> Option<IpmSolution> {
    let st = Structure::of(qp)?;
    let m = st.rows();
    let nv = st.nb + st.ns;
    let mut scratch = Banded::zeros(st.nb, st.p.bandwidth());
    if m == 0 {
        // Unconstrained: P x = -c (P is zero on the slacks, so there are none).
        if st.ns > 0 {
            return None;
        }
        let newton = Newton::new(&st, &[], &mut scratch)?;
        let x = newton.solve(&st, &st.c.iter().map(|c| -c).collect::<Vec<_>>());
        let objective = 0.5 * dot(&x, &st.p_mul(&x)) + dot(&st.c, &x);
        return Some(IpmSolution {
            x,
            objective,
            iterations: 0,
        });
    }
    // Start (CVXOPT's coneqp): the least-squares point of (P + G^T G) x = -c + G^T h,
    // s = h - G x and z = -s, both shifted into the interior.
    let ones = vec![1.0; m];
    let newton = Newton::new(&st, &ones, &mut scratch)?;
    let mut gt = vec![0.0; nv];
    let mut gm = vec![0.0; m];
    st.gt_mul(&st.h, &mut gt);
    let rhs: Vec<f64> = gt.iter().zip(&st.c).map(|(g, c)| g - c).collect();
    let mut x = newton.solve(&st, &rhs);
    st.g_mul(&x, &mut gm);
    let mut s: Vec<f64> = st.h.iter().zip(&gm).map(|(h, g)| h - g).collect();
    let mut z: Vec<f64> = s.iter().map(|v| -v).collect();
    for v in [&mut s, &mut z] {
        let lowest = v.iter().copied().fold(f64::INFINITY, f64::min);
        let size = v.iter().map(|x| x * x).sum::<f64>().sqrt().max(1.0);
        if lowest <= 1e-8 * size {
            let shift = 1.0 - lowest;
            v.iter_mut().for_each(|x| *x += shift);
        }
    }
    let scale_c = 1.0 + norm_inf(&st.c);
    let scale_h = 1.0 + norm_inf(&st.h);
    let mut best_dual = f64::INFINITY;
    let mut stalled_for = 0;
    for iteration in 0..=max_iterations {
        // Residuals: dual r_x = P x + c + G^T z, primal r_s = G x + s - h.
        let px = st.p_mul(&x);
        st.gt_mul(&z, &mut gt);
        let rx: Vec<f64> = (0..nv).map(|i| px[i] + st.c[i] + gt[i]).collect();
        st.g_mul(&x, &mut gm);
        let rs: Vec<f64> = (0..m).map(|i| gm[i] + s[i] - st.h[i]).collect();
        let gap = dot(&s, &z);
        let primal = 0.5 * dot(&x, &px) + dot(&st.c, &x);
        let relative_gap = gap / primal.abs().max(1.0);
        let (dual, primal_residual) = (norm_inf(&rx) / scale_c, norm_inf(&rs) / scale_h);
        let gap_within = |tol: f64| gap <= tol || relative_gap <= tol;
        if dual <= tolerance && primal_residual <= tolerance && gap_within(tolerance) {
            return Some(IpmSolution {
                x,
                objective: primal,
                iterations: iteration,
            });
        }
        // Within Clarabel's reduced tolerances: what it reports as AlmostSolved.
        let almost = dual <= REDUCED_TOL_FEAS.max(tolerance)
            && primal_residual <= REDUCED_TOL_FEAS.max(tolerance)
            && gap_within(REDUCED_TOL_GAP.max(tolerance));
        // The primal residual and the gap converged but the dual residual stopped
        // falling (the Newton systems' rounding as W = z / s spreads): stalled.
        if primal_residual <= tolerance && gap_within(tolerance) {
            if dual < 0.5 * best_dual {
                best_dual = dual;
                stalled_for = 0;
            } else {
                stalled_for += 1;
            }
        }
        let stalled = stalled_for >= STALL_ITERATIONS;
        if iteration == max_iterations || stalled || !gap.is_finite() {
            return (almost && gap.is_finite()).then_some(IpmSolution {
                x,
                objective: primal,
                iterations: iteration,
            });
        }
        let w: Vec<f64> = z.iter().zip(&s).map(|(z, s)| z / s).collect();
        let newton = Newton::new(&st, &w, &mut scratch)?;
        // One direction for a complementarity target r_c (s o z + r_c -> 0).
        let direction = |rc: &[f64], gt: &mut [f64], gdx: &mut [f64]| {
            // (P + G^T W G) dx = -r_x - G^T (W r_s - r_c / s)
            let inner: Vec<f64> = (0..m).map(|i| w[i] * rs[i] - rc[i] / s[i]).collect();
            st.gt_mul(&inner, gt);
            let r: Vec<f64> = (0..nv).map(|i| -rx[i] - gt[i]).collect();
            let dx = newton.solve(&st, &r);
            st.g_mul(&dx, gdx);
            let dz: Vec<f64> = (0..m)
                .map(|i| w[i] * (gdx[i] + rs[i]) - rc[i] / s[i])
                .collect();
            let ds: Vec<f64> = (0..m).map(|i| -(rc[i] + s[i] * dz[i]) / z[i]).collect();
            (dx, ds, dz)
        };
        let mu = gap / m as f64;
        // Predictor: the affine-scaling direction.
        let rc_affine: Vec<f64> = (0..m).map(|i| s[i] * z[i]).collect();
        let (_, ds_a, dz_a) = direction(&rc_affine, &mut gt, &mut gm);
        let (alpha_s, alpha_z) = (max_step(&s, &ds_a), max_step(&z, &dz_a));
        // (`f64::min` passes over a NaN, so each is checked.)
        if alpha_s.is_nan() || alpha_z.is_nan() {
            return None;
        }
        let alpha_a = alpha_s.min(alpha_z);
        let mu_affine = (0..m)
            .map(|i| (s[i] + alpha_a * ds_a[i]) * (z[i] + alpha_a * dz_a[i]))
            .sum::<f64>()
            / m as f64;
        let sigma = (mu_affine / mu).clamp(0.0, 1.0).powi(3);
        // Corrector: centring plus the second-order term.
        let rc: Vec<f64> = (0..m)
            .map(|i| s[i] * z[i] + ds_a[i] * dz_a[i] - sigma * mu)
            .collect();
        let (dx, ds, dz) = direction(&rc, &mut gt, &mut gm);
        let (alpha_s, alpha_z) = (max_step(&s, &ds), max_step(&z, &dz));
        if alpha_s.is_nan() || alpha_z.is_nan() || dx.iter().any(|d| !d.is_finite()) {
            return None;
        }
        let alpha = 0.99 * alpha_s.min(alpha_z);
        if alpha <= 1e-12 {
            return almost.then_some(IpmSolution {
                x,
                objective: primal,
                iterations: iteration,
            });
        }
        for i in 0..nv {
            x[i] += alpha * dx[i];
        }
        for i in 0..m {
            s[i] += alpha * ds[i];
            z[i] += alpha * dz[i];
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sparse::Triplets;

    /// `min (x - 1)^2 + (y - 2)^2` s.t. `x + y <= 2`, `x >= 0`: `(0.5, 1.5)`, objective
    /// `0.5 - 5 + ...` (without the constant 5: 2 * 0.25 - 5 = -4.5).
    #[test]
    fn a_hand_solved_qp() {
        let mut p = Triplets::new();
        p.push(0, 0, 2.0);
        p.push(1, 1, 2.0);
        let mut a = Triplets::new();
        a.push(0, 0, 1.0);
        a.push(0, 1, 1.0);
        a.push(1, 0, -1.0);
        let qp = Qp {
            variables: 2,
            steps: 2,
            p,
            c: vec![-2.0, -4.0],
            a,
            b: vec![2.0, 0.0],
        };
        let sol = solve(&qp, 1e-9, 50).expect("solved");
        assert!((sol.x[0] - 0.5).abs() < 1e-7, "{:?}", sol.x);
        assert!((sol.x[1] - 1.5).abs() < 1e-7, "{:?}", sol.x);
        assert!((sol.objective + 4.5).abs() < 1e-7, "{}", sol.objective);
    }

    /// An exact penalty, the shape of a clearance row: `min (x - 1)^2 + mu s` s.t.
    /// `x - s <= 0`, `s >= 0`, i.e. `(x - 1)^2 + mu max(x, 0)`: with mu = 10 the
    /// constraint `x <= 0` holds (x = s = 0); with mu = 1 it pays to violate it
    /// (`x^2 - x`, x = s = 0.5).
    #[test]
    fn a_slack_with_an_exact_penalty_is_eliminated_and_recovered() {
        let mut p = Triplets::new();
        p.push(0, 0, 2.0);
        let mut a = Triplets::new();
        a.push(0, 0, 1.0);
        a.push(0, 1, -1.0);
        a.push(1, 1, -1.0);
        let qp = Qp {
            variables: 2,
            steps: 1,
            p,
            c: vec![-2.0, 10.0],
            a,
            b: vec![0.0, 0.0],
        };
        let sol = solve(&qp, 1e-9, 50).expect("solved");
        assert!(
            sol.x[0].abs() < 1e-7 && sol.x[1].abs() < 1e-7,
            "{:?}",
            sol.x
        );
        // With a penalty of 1 the slack pays: x = s minimises (t - 1)^2 + t at t = 0.5.
        let qp = Qp {
            c: vec![-2.0, 1.0],
            ..qp
        };
        let sol = solve(&qp, 1e-9, 50).expect("solved");
        assert!((sol.x[0] - 0.5).abs() < 1e-7, "{:?}", sol.x);
        assert!((sol.x[1] - 0.5).abs() < 1e-7, "{:?}", sol.x);
    }

    #[test]
    fn infeasible_or_unsupported_problems_are_refused() {
        // x <= -1 and -x <= -1 (x >= 1).
        let mut p = Triplets::new();
        p.push(0, 0, 1.0);
        let mut a = Triplets::new();
        a.push(0, 0, 1.0);
        a.push(1, 0, -1.0);
        let qp = Qp {
            variables: 1,
            steps: 1,
            p,
            c: vec![0.0],
            a,
            b: vec![-1.0, -1.0],
        };
        assert!(solve(&qp, 1e-8, 50).is_none());
        // A row with two slacks.
        let mut a = Triplets::new();
        a.push(0, 0, 1.0);
        a.push(0, 1, -1.0);
        a.push(0, 2, -1.0);
        a.push(1, 1, -1.0);
        a.push(2, 2, -1.0);
        let mut p = Triplets::new();
        p.push(0, 0, 1.0);
        let qp = Qp {
            variables: 3,
            steps: 1,
            p,
            c: vec![0.0, 1.0, 1.0],
            a,
            b: vec![0.0, 0.0, 0.0],
        };
        assert!(solve(&qp, 1e-8, 50).is_none());
    }
}
