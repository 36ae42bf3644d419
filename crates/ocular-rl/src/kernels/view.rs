//! Strided matrix operands.

/// A matrix operand: `rows × cols`, element (r, c) at `data[r·rs + c·cs]`.
#[derive(Clone, Copy)]
pub(crate) struct View<'a> {
    pub(crate) data: &'a [f32],
    pub(crate) rows: usize,
    pub(crate) cols: usize,
    pub(crate) rs: usize,
    pub(crate) cs: usize,
}

impl<'a> View<'a> {
    pub(crate) fn row_major(data: &'a [f32], rows: usize, cols: usize) -> Self {
        Self {
            data,
            rows,
            cols,
            rs: cols,
            cs: 1,
        }
    }

    /// `rows × cols` with rows `rs` elements apart (`rs ≥ cols`).
    pub(crate) fn strided(data: &'a [f32], rows: usize, cols: usize, rs: usize) -> Self {
        Self {
            data,
            rows,
            cols,
            rs,
            cs: 1,
        }
    }

    pub(crate) fn transposed(self) -> Self {
        Self {
            rows: self.cols,
            cols: self.rows,
            rs: self.cs,
            cs: self.rs,
            ..self
        }
    }

    /// Whether `dst` (rows `dst_rs` apart) has room for the product
    /// `self · b` and both operands are in bounds and conform.
    pub(crate) fn fits_product(&self, b: &View<'_>, dst: &[f32], dst_rs: usize) -> bool {
        let (m, n) = (self.rows, b.cols);
        b.rows == self.cols
            && dst_rs >= n
            && (m == 0 || (m - 1) * dst_rs + n <= dst.len())
            && self.in_bounds()
            && b.in_bounds()
    }

    pub(crate) fn in_bounds(&self) -> bool {
        self.rows == 0
            || self.cols == 0
            || (self.rows - 1) * self.rs + (self.cols - 1) * self.cs < self.data.len()
    }
}
