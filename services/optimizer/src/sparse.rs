//! Sparse matrices assembled from (row, column, value) triplets into Clarabel's CSC.

use clarabel::algebra::CscMatrix;

/// A growing list of matrix entries; duplicates are summed on conversion.
#[derive(Debug, Clone, Default)]
pub struct Triplets {
    entries: Vec<(usize, usize, f64)>,
}

impl Triplets {
    /// An empty list.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds `value` at (`row`, `col`); zeros are skipped.
    pub fn push(&mut self, row: usize, col: usize, value: f64) {
        if value != 0.0 {
            self.entries.push((row, col, value));
        }
    }

    /// Adds `value` at (`row`, `col`) of a symmetric matrix, keeping the upper triangle
    /// only (what Clarabel reads of `P`).
    pub fn push_symmetric(&mut self, row: usize, col: usize, value: f64) {
        if row <= col {
            self.push(row, col, value);
        }
    }

    /// The entries as pushed (row, column, value), duplicates not yet summed.
    pub fn entries(&self) -> &[(usize, usize, f64)] {
        &self.entries
    }

    /// The `rows` x `cols` CSC matrix, duplicates summed, rows sorted within columns.
    pub fn to_csc(&self, rows: usize, cols: usize) -> CscMatrix<f64> {
        let mut entries = self.entries.clone();
        entries.sort_by_key(|&(r, c, _)| (c, r));
        let mut colptr = vec![0usize; cols + 1];
        let mut rowval = Vec::with_capacity(entries.len());
        let mut nzval: Vec<f64> = Vec::with_capacity(entries.len());
        let mut last: Option<(usize, usize)> = None;
        for (r, c, v) in entries {
            if last == Some((r, c)) {
                if let Some(x) = nzval.last_mut() {
                    *x += v;
                }
                continue;
            }
            last = Some((r, c));
            rowval.push(r);
            nzval.push(v);
            colptr[c + 1] += 1;
        }
        for c in 0..cols {
            colptr[c + 1] += colptr[c];
        }
        CscMatrix::new(rows, cols, colptr, rowval, nzval)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn duplicates_are_summed_and_columns_sorted() {
        let mut t = Triplets::new();
        t.push(1, 1, 2.0);
        t.push(0, 0, 1.0);
        t.push(1, 1, 3.0);
        t.push(0, 1, 0.0); // skipped
        t.push(2, 0, -1.0);
        let m = t.to_csc(3, 2);
        assert_eq!(m.colptr, vec![0, 2, 3]);
        assert_eq!(m.rowval, vec![0, 2, 1]);
        assert_eq!(m.nzval, vec![1.0, -1.0, 5.0]);
        assert!(m.check_format().is_ok());
    }
}
