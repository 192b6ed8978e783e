//! One matrix product's operands, C = alpha·A·B + beta·C, as every GEMM kernel here takes them:
//! strided views of A (m × k), B (k × n) and C (m × n) — the contract of `matrixmultiply::sgemm`,
//! in one value instead of fifteen arguments.

/// A read-only strided matrix: `rows × cols`, element (i, j) at `ptr + i·rs + j·cs`.
#[derive(Debug, Clone, Copy)]
pub struct MatRef<T> {
    pub ptr: *const T,
    pub rows: usize,
    pub cols: usize,
    /// Row stride, in elements.
    pub rs: isize,
    /// Column stride, in elements.
    pub cs: isize,
}

/// A writable strided matrix, as [`MatRef`].
#[derive(Debug, Clone, Copy)]
pub struct MatMut<T> {
    pub ptr: *mut T,
    pub rows: usize,
    pub cols: usize,
    pub rs: isize,
    pub cs: isize,
}

impl<T> MatRef<T> {
    /// `m` rows of `cols` read from a row-major slice with row stride `ld` (the transposed view
    /// is [`MatRef::t`]).
    pub fn row_major(s: &[T], rows: usize, cols: usize, ld: usize) -> MatRef<T> {
        assert!(
            rows == 0 || (rows - 1) * ld + cols <= s.len(),
            "a {rows} × {cols} view with row stride {ld} runs past {} elements",
            s.len()
        );
        MatRef {
            ptr: s.as_ptr(),
            rows,
            cols,
            rs: ld as isize,
            cs: 1,
        }
    }

    /// The transpose: the same elements, rows and columns swapped.
    pub fn t(self) -> MatRef<T> {
        MatRef {
            ptr: self.ptr,
            rows: self.cols,
            cols: self.rows,
            rs: self.cs,
            cs: self.rs,
        }
    }
}

impl<T> MatMut<T> {
    /// A row-major slice as `rows × cols`, row stride `cols`.
    pub fn row_major(s: &mut [T], rows: usize, cols: usize) -> MatMut<T> {
        assert!(
            rows * cols <= s.len(),
            "a {rows} × {cols} view runs past {} elements",
            s.len()
        );
        MatMut {
            ptr: s.as_mut_ptr(),
            rows,
            cols,
            rs: cols as isize,
            cs: 1,
        }
    }
}

/// C = alpha·A·B + beta·C; beta = 0 means C is not read.
#[derive(Debug, Clone, Copy)]
pub struct Product<T> {
    pub alpha: T,
    pub a: MatRef<T>,
    pub b: MatRef<T>,
    pub beta: T,
    pub c: MatMut<T>,
}

impl<T> Product<T> {
    /// The product's operands; their shapes must agree (A m × k, B k × n, C m × n).
    pub fn new(alpha: T, a: MatRef<T>, b: MatRef<T>, beta: T, c: MatMut<T>) -> Product<T> {
        assert!(
            a.cols == b.rows && a.rows == c.rows && b.cols == c.cols,
            "A {} × {}, B {} × {}, C {} × {}: shapes that do not multiply",
            a.rows,
            a.cols,
            b.rows,
            b.cols,
            c.rows,
            c.cols
        );
        Product {
            alpha,
            a,
            b,
            beta,
            c,
        }
    }

    /// (m, k, n).
    pub fn dims(&self) -> (usize, usize, usize) {
        (self.a.rows, self.a.cols, self.b.cols)
    }
}
