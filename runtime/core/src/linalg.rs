//! Fixed-capacity vectors and matrices of the parameter space (dimension m <= [`MAX_BASIS`]), and
//! the Cholesky solve of the implicit adaptation step. Hand-written because the dimension is
//! chosen at run time inside a fixed capacity and nothing here may allocate.

/// The largest number of basis functions m a robot can carry.
pub const MAX_BASIS: usize = 32;

/// A vector of the parameter space: the first `len` entries are used, the rest are zero.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParamVector {
    len: usize,
    values: [f64; MAX_BASIS],
}

impl ParamVector {
    /// The zero vector of dimension `len`.
    ///
    /// # Panics
    /// If `len > MAX_BASIS`.
    pub fn zeros(len: usize) -> Self {
        assert!(len <= MAX_BASIS, "dimension {len} exceeds MAX_BASIS = {MAX_BASIS}");
        ParamVector { len, values: [0.0; MAX_BASIS] }
    }

    /// The vector with every entry `value`.
    pub fn filled(len: usize, value: f64) -> Self {
        let mut v = Self::zeros(len);
        v.as_mut_slice().fill(value);
        v
    }

    /// A copy of `values`.
    ///
    /// # Panics
    /// If `values.len() > MAX_BASIS`.
    pub fn from_slice(values: &[f64]) -> Self {
        let mut v = Self::zeros(values.len());
        v.as_mut_slice().copy_from_slice(values);
        v
    }

    #[inline]
    pub fn len(&self) -> usize {
        self.len
    }

    #[inline]
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    #[inline]
    pub fn as_slice(&self) -> &[f64] {
        &self.values[..self.len]
    }

    #[inline]
    pub fn as_mut_slice(&mut self) -> &mut [f64] {
        &mut self.values[..self.len]
    }

    pub fn dot(&self, other: &ParamVector) -> f64 {
        self.as_slice().iter().zip(other.as_slice()).map(|(a, b)| a * b).sum()
    }

    pub fn norm(&self) -> f64 {
        crate::math::sqrt(self.dot(self))
    }

    /// `self - other`.
    pub fn sub(&self, other: &ParamVector) -> ParamVector {
        let mut out = *self;
        for (o, b) in out.as_mut_slice().iter_mut().zip(other.as_slice()) {
            *o -= b;
        }
        out
    }

    /// Whether every used entry is finite.
    pub fn is_finite(&self) -> bool {
        self.as_slice().iter().all(|v| v.is_finite())
    }
}

/// A square m x m matrix (row-major in the first m*m entries of a fixed array).
#[derive(Clone, Debug, PartialEq)]
pub struct SquareMatrix {
    dim: usize,
    data: [f64; MAX_BASIS * MAX_BASIS],
}

impl SquareMatrix {
    /// The zero matrix of dimension `dim`.
    ///
    /// # Panics
    /// If `dim > MAX_BASIS`.
    pub fn zeros(dim: usize) -> Self {
        assert!(dim <= MAX_BASIS, "dimension {dim} exceeds MAX_BASIS = {MAX_BASIS}");
        SquareMatrix { dim, data: [0.0; MAX_BASIS * MAX_BASIS] }
    }

    #[inline]
    pub fn dim(&self) -> usize {
        self.dim
    }

    #[inline]
    pub fn get(&self, r: usize, c: usize) -> f64 {
        self.data[r * self.dim + c]
    }

    #[inline]
    pub fn set(&mut self, r: usize, c: usize, v: f64) {
        self.data[r * self.dim + c] = v;
    }

    /// The used entries, row-major.
    #[inline]
    pub fn as_slice(&self) -> &[f64] {
        &self.data[..self.dim * self.dim]
    }

    #[inline]
    pub fn as_mut_slice(&mut self) -> &mut [f64] {
        &mut self.data[..self.dim * self.dim]
    }

    /// Makes `self` the principal block of `source` on `indices` (in that order), of dimension
    /// `indices.len()`, reusing this matrix's storage (no 8 KiB copy or fill).
    ///
    /// # Panics
    /// If an index is not below `source.dim()`.
    pub fn load_block(&mut self, source: &SquareMatrix, indices: &[usize]) {
        let n = indices.len();
        self.dim = n;
        for (a, &r) in indices.iter().enumerate() {
            let row = &source.data[r * source.dim..(r + 1) * source.dim];
            for (b, &c) in indices.iter().enumerate() {
                self.data[a * n + b] = row[c];
            }
        }
    }

    /// `self = decay * self + scale * v v^T`.
    pub fn decay_add_outer(&mut self, decay: f64, scale: f64, v: &ParamVector) {
        let m = self.dim;
        let vs = v.as_slice();
        for r in 0..m {
            let row = &mut self.data[r * m..(r + 1) * m];
            let s = scale * vs[r];
            for (c, e) in row.iter_mut().enumerate() {
                *e = decay * *e + s * vs[c];
            }
        }
    }

    /// `self * v`.
    pub fn mul_vec(&self, v: &ParamVector) -> ParamVector {
        let m = self.dim;
        let mut out = ParamVector::zeros(m);
        for (r, o) in out.as_mut_slice().iter_mut().enumerate() {
            *o = self.data[r * m..(r + 1) * m].iter().zip(v.as_slice()).map(|(a, b)| a * b).sum();
        }
        out
    }

    /// Solves `self * x = b` in place of `b` for a symmetric positive-definite matrix, destroying
    /// `self` (it holds the Cholesky factor afterwards). Returns `false` if the matrix is not
    /// positive definite (a pivot is not positive or not finite).
    pub fn cholesky_solve_in_place(&mut self, b: &mut ParamVector) -> bool {
        let m = self.dim;
        if m == 0 {
            return true;
        }
        let a = &mut self.data[..m * m];
        // Factor: lower triangle holds L with A = L L^T. Rows are taken as slices (no index
        // checks in the inner loops); every sum runs in ascending k as the textbook loop does.
        for j in 0..m {
            let (done, rest) = a.split_at_mut((j + 1) * m);
            let row_j = &mut done[j * m..];
            let mut d = row_j[j];
            for &l in &row_j[..j] {
                d -= l * l;
            }
            if !(d > 0.0 && d.is_finite()) {
                return false;
            }
            let l = crate::math::sqrt(d);
            row_j[j] = l;
            let row_j = &row_j[..j];
            for row_i in rest.chunks_exact_mut(m) {
                let mut s = row_i[j];
                for (x, y) in row_i[..j].iter().zip(row_j) {
                    s -= x * y;
                }
                row_i[j] = s / l;
            }
        }
        let x = b.as_mut_slice();
        // Forward: L y = b.
        for (i, row) in a.chunks_exact(m).enumerate() {
            let mut s = x[i];
            for (l, y) in row[..i].iter().zip(&x[..i]) {
                s -= l * y;
            }
            x[i] = s / row[i];
        }
        // Backward: L^T x = y.
        for i in (0..m).rev() {
            let mut s = x[i];
            for (k, xk) in x.iter().enumerate().skip(i + 1) {
                s -= a[k * m + i] * xk;
            }
            x[i] = s / a[i * m + i];
        }
        true
    }
}
