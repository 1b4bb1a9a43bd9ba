//! Symmetric banded matrices and their Cholesky factorisation: the Newton systems of a
//! trajectory are banded in time (a waypoint couples to its neighbours through the
//! finite-difference terms only), so they factor in `O(N b^2)` instead of `O(N^3)`.

/// A symmetric banded matrix, lower band stored row by row: `band[i * (b + 1) + d]` is
/// entry `(i, i - d)`.
#[derive(Debug, Clone)]
pub(crate) struct Banded {
    n: usize,
    b: usize,
    band: Vec<f64>,
}

/// The Cholesky factor `L` (lower, banded) of a [`Banded`] matrix, `A = L L^T`.
#[derive(Debug, Clone)]
pub(crate) struct BandedCholesky {
    n: usize,
    b: usize,
    l: Vec<f64>,
}

impl Banded {
    /// The `n` x `n` zero matrix of half-bandwidth `b`.
    pub(crate) fn zeros(n: usize, b: usize) -> Self {
        Self {
            n,
            b,
            band: vec![0.0; n * (b + 1)],
        }
    }

    /// Order.
    pub(crate) fn n(&self) -> usize {
        self.n
    }

    /// Half-bandwidth.
    pub(crate) fn bandwidth(&self) -> usize {
        self.b
    }

    /// Copies `other`'s entries (same shape).
    pub(crate) fn copy_from(&mut self, other: &Self) {
        self.band.copy_from_slice(&other.band);
    }

    /// Adds `v` to entry `(i, j)` (and, implicitly, `(j, i)`); `|i - j| <= b`.
    pub(crate) fn add(&mut self, i: usize, j: usize, v: f64) {
        let (i, j) = if i >= j { (i, j) } else { (j, i) };
        debug_assert!(i - j <= self.b);
        self.band[i * (self.b + 1) + (i - j)] += v;
    }

    /// Entry `(i, j)`.
    pub(crate) fn get(&self, i: usize, j: usize) -> f64 {
        let (i, j) = if i >= j { (i, j) } else { (j, i) };
        if i - j > self.b {
            0.0
        } else {
            self.band[i * (self.b + 1) + (i - j)]
        }
    }

    /// `y = A x`.
    pub(crate) fn mul(&self, x: &[f64]) -> Vec<f64> {
        let mut y = vec![0.0; self.n];
        for i in 0..self.n {
            for d in 0..=self.b.min(i) {
                let a = self.band[i * (self.b + 1) + d];
                let j = i - d;
                y[i] += a * x[j];
                if d > 0 {
                    y[j] += a * x[i];
                }
            }
        }
        y
    }

    /// The Cholesky factor, or `None` if the matrix is not (numerically) positive
    /// definite.
    pub(crate) fn cholesky(&self) -> Option<BandedCholesky> {
        let (n, b) = (self.n, self.b);
        let w = b + 1;
        let mut l = self.band.clone();
        for i in 0..n {
            let lo = i.saturating_sub(b);
            // Row i (being computed) and the rows before it (done): L(i, k) is
            // `row[i - k]`, L(j, k) is `done[j * w + (j - k)]`. The sums run over
            // k = lo..j in increasing k, as the textbook loop does (same rounding).
            let (done, rest) = l.split_at_mut(i * w);
            let row = &mut rest[..w];
            for j in lo..=i {
                let len = j - lo;
                let mut sum = row[i - j];
                if j < i {
                    let above = &done[j * w..j * w + w];
                    // k = lo..j: row[i - k] runs from row[i - lo] down to row[i - j + 1],
                    // above[j - k] from above[j - lo] down to above[1].
                    for (a, c) in row[i - j + 1..=i - lo]
                        .iter()
                        .rev()
                        .zip(above[1..=len].iter().rev())
                    {
                        sum -= a * c;
                    }
                    row[i - j] = sum / above[0];
                } else {
                    for a in row[1..=len].iter().rev() {
                        sum -= a * a;
                    }
                    // A pivot lost to rounding against its own diagonal entry counts as
                    // zero: not positive definite.
                    if sum <= 1e-14 * self.band[i * w].abs() || !sum.is_finite() {
                        return None;
                    }
                    row[0] = sum.sqrt();
                }
            }
        }
        Some(BandedCholesky { n, b, l })
    }

    /// Solves `(A + lambda I) s = rhs` with the variables in `fixed` held at zero; `None`
    /// if the matrix is not positive definite.
    pub(crate) fn solve_damped(
        &self,
        lambda: f64,
        fixed: &[bool],
        rhs: &[f64],
    ) -> Option<Vec<f64>> {
        let w = self.b + 1;
        let mut a = self.clone();
        for i in 0..self.n {
            if fixed[i] {
                for d in 0..w {
                    a.band[i * w + d] = 0.0;
                }
                a.band[i * w] = 1.0;
            } else {
                a.band[i * w] += lambda;
                for d in 1..=self.b.min(i) {
                    if fixed[i - d] {
                        a.band[i * w + d] = 0.0;
                    }
                }
            }
        }
        let rhs: Vec<f64> = rhs
            .iter()
            .zip(fixed)
            .map(|(r, f)| if *f { 0.0 } else { *r })
            .collect();
        Some(a.cholesky()?.solve(&rhs))
    }
}

impl BandedCholesky {
    /// Solves `A x = rhs` by forward and back substitution.
    pub(crate) fn solve(&self, rhs: &[f64]) -> Vec<f64> {
        let (n, b) = (self.n, self.b);
        let w = b + 1;
        let l = &self.l;
        let mut y = rhs.to_vec();
        for i in 0..n {
            let lo = i.saturating_sub(b);
            let row = &l[i * w..i * w + w];
            let mut sum = y[i];
            // k = lo..i in increasing k: L(i, k) = row[i - k].
            for (a, yk) in row[1..=i - lo].iter().rev().zip(&y[lo..i]) {
                sum -= a * yk;
            }
            y[i] = sum / row[0];
        }
        for i in (0..n).rev() {
            let mut sum = y[i];
            for k in (i + 1)..=(i + b).min(n.saturating_sub(1)) {
                sum -= l[k * w + (k - i)] * y[k];
            }
            y[i] = sum / l[i * w];
        }
        y
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_banded_solver_matches_a_dense_solve() {
        // A 6x6 SPD matrix of half-bandwidth 2, one variable fixed.
        let n = 6;
        let mut a = Banded::zeros(n, 2);
        for i in 0..n {
            a.add(i, i, 4.0 + i as f64);
            if i >= 1 {
                a.add(i, i - 1, -1.0);
            }
            if i >= 2 {
                a.add(i, i - 2, 0.5);
            }
        }
        let rhs = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let fixed = [false, false, true, false, false, false];
        let s = a.solve_damped(0.1, &fixed, &rhs).expect("SPD");
        assert_eq!(s[2], 0.0);
        // Residual of (A + 0.1 I) s = rhs on the free rows.
        let mut dense = nalgebra::DMatrix::<f64>::zeros(n, n);
        for i in 0..n {
            for j in 0..n {
                dense[(i, j)] = a.get(i, j) + if i == j { 0.1 } else { 0.0 };
            }
        }
        let r = &dense * nalgebra::DVector::from_column_slice(&s);
        for i in (0..n).filter(|&i| !fixed[i]) {
            assert!(
                (r[i] - rhs[i]).abs() < 1e-12,
                "row {i}: {} vs {}",
                r[i],
                rhs[i]
            );
        }
        // Not positive definite: refused.
        let mut b = Banded::zeros(2, 1);
        b.add(0, 0, 1.0);
        b.add(1, 1, 1.0);
        b.add(1, 0, 2.0);
        assert!(b.solve_damped(0.0, &[false, false], &[1.0, 1.0]).is_none());
    }
}
