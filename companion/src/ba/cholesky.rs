//! Profile (skyline) Cholesky of a symmetric positive-definite matrix, lower triangle stored row by row.
//!
//! Row `i` is zero left of `first[i]`; the factor keeps that envelope, so a reduced camera system whose cameras
//! are ordered along the flight (banded co-visibility) factors in O(n·b²) instead of O(n³), while a dense one
//! (the BAL problems) costs the usual n³/6 multiply-adds with contiguous inner products.

/// A symmetric matrix stored by rows of its lower triangle, row `i` holding columns `first[i] ..= i` only.
#[derive(Debug, Clone, PartialEq)]
pub struct ProfileMatrix {
    n: usize,
    first: Vec<usize>,
    /// Offset in `data` of row i's column `first[i]`.
    row_ptr: Vec<usize>,
    data: Vec<f64>,
}

/// The factorisation hit a non-positive pivot.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("matrix not positive definite at row {row} (pivot {pivot})")]
pub struct NotPositiveDefinite {
    /// Row of the failing pivot.
    pub row: usize,
    /// The pivot value.
    pub pivot: f64,
}

impl ProfileMatrix {
    /// An `n × n` zero matrix whose row `i` starts at column `first[i]` (clamped to `i`).
    pub fn new(n: usize, first: &[usize]) -> Self {
        let first: Vec<usize> = (0..n)
            .map(|i| first.get(i).copied().unwrap_or(0).min(i))
            .collect();
        let mut row_ptr = Vec::with_capacity(n + 1);
        let mut len = 0usize;
        for (i, &f) in first.iter().enumerate() {
            row_ptr.push(len);
            len += i + 1 - f;
        }
        row_ptr.push(len);
        Self {
            n,
            first,
            row_ptr,
            data: vec![0.0; len],
        }
    }

    /// Dimension.
    pub fn dim(&self) -> usize {
        self.n
    }

    /// Stored entries.
    pub fn stored(&self) -> usize {
        self.data.len()
    }

    /// Set every entry to zero, keeping the profile.
    pub fn clear(&mut self) {
        self.data.fill(0.0);
    }

    /// Entry (row, col) of the lower triangle (`col ≤ row`); zero outside the profile.
    pub fn get(&self, row: usize, col: usize) -> f64 {
        if col < self.first[row] || col > row {
            return 0.0;
        }
        self.data[self.row_ptr[row] + col - self.first[row]]
    }

    /// Add `v` to entry (row, col), `first[row] ≤ col ≤ row`.
    #[inline]
    pub fn add(&mut self, row: usize, col: usize, v: f64) {
        let k = self.row_ptr[row] + col - self.first[row];
        self.data[k] += v;
    }

    /// Mutable slice of row `row`, columns `col0 .. col0 + len` (must lie inside the row's profile, clipped at
    /// the diagonal).
    #[inline]
    pub fn row_mut(&mut self, row: usize, col0: usize, len: usize) -> &mut [f64] {
        let s = self.row_ptr[row] + col0 - self.first[row];
        let end = (s + len).min(self.row_ptr[row + 1]);
        &mut self.data[s..end]
    }

    /// In-place Cholesky `A = L Lᵀ` (row-oriented, inside the profile).
    pub fn factor(&mut self) -> Result<(), NotPositiveDefinite> {
        for i in 0..self.n {
            let fi = self.first[i];
            let (before, rest) = self.data.split_at_mut(self.row_ptr[i]);
            let row_i = &mut rest[..i + 1 - fi];
            for j in fi..i {
                let fj = self.first[j];
                let k0 = fi.max(fj);
                let row_j = &before[self.row_ptr[j]..self.row_ptr[j + 1]];
                let d = dot(&row_i[k0 - fi..j - fi], &row_j[k0 - fj..j - fj]);
                row_i[j - fi] = (row_i[j - fi] - d) / row_j[j - fj];
            }
            let d = row_i[i - fi] - dot(&row_i[..i - fi], &row_i[..i - fi]);
            if d.is_nan() || d <= 0.0 || d.is_infinite() {
                return Err(NotPositiveDefinite { row: i, pivot: d });
            }
            row_i[i - fi] = d.sqrt();
        }
        Ok(())
    }

    /// Solve `L Lᵀ x = b` in place after [`ProfileMatrix::factor`].
    pub fn solve_in_place(&self, b: &mut [f64]) {
        let n = self.n;
        for i in 0..n {
            let fi = self.first[i];
            let row = &self.data[self.row_ptr[i]..self.row_ptr[i + 1]];
            let s = b[i] - dot(&row[..i - fi], &b[fi..i]);
            b[i] = s / row[i - fi];
        }
        for i in (0..n).rev() {
            let fi = self.first[i];
            let row = &self.data[self.row_ptr[i]..self.row_ptr[i + 1]];
            let xi = b[i] / row[i - fi];
            b[i] = xi;
            for (bk, lk) in b[fi..i].iter_mut().zip(&row[..i - fi]) {
                *bk -= lk * xi;
            }
        }
    }
}

/// Dot product with four accumulators (lets the compiler vectorise without reassociation flags).
#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f64; 4];
    let chunks = n / 4;
    for c in 0..chunks {
        let k = c * 4;
        acc[0] += a[k] * b[k];
        acc[1] += a[k + 1] * b[k + 1];
        acc[2] += a[k + 2] * b[k + 2];
        acc[3] += a[k + 3] * b[k + 3];
    }
    let mut s = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for k in chunks * 4..n {
        s += a[k] * b[k];
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn banded_solve_matches_dense() {
        // A banded SPD matrix with one dense last row (like a global block).
        let n = 12;
        let mut dense = nalgebra::DMatrix::<f64>::zeros(n, n);
        for i in 0..n {
            for j in 0..n {
                let band = i.abs_diff(j) <= 2 || i == n - 1 || j == n - 1;
                if band {
                    dense[(i, j)] = if i == j {
                        10.0
                    } else {
                        1.0 / (1.0 + (i + j) as f64)
                    };
                }
            }
        }
        let first: Vec<usize> = (0..n)
            .map(|i| if i == n - 1 { 0 } else { i.saturating_sub(2) })
            .collect();
        let mut m = ProfileMatrix::new(n, &first);
        for i in 0..n {
            for j in first[i]..=i {
                m.add(i, j, dense[(i, j)]);
            }
        }
        m.factor().unwrap();
        let b: Vec<f64> = (0..n).map(|i| (i as f64).sin()).collect();
        let mut x = b.clone();
        m.solve_in_place(&mut x);
        let expect = dense
            .clone()
            .cholesky()
            .unwrap()
            .solve(&nalgebra::DVector::from_vec(b));
        for i in 0..n {
            assert!((x[i] - expect[i]).abs() < 1e-12);
        }
    }

    #[test]
    fn indefinite_is_reported() {
        let mut m = ProfileMatrix::new(2, &[0, 0]);
        m.add(0, 0, 1.0);
        m.add(1, 0, 2.0);
        m.add(1, 1, 1.0);
        assert_eq!(m.factor().unwrap_err().row, 1);
    }
}
