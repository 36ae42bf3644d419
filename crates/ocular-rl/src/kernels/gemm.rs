//! f32 matrix products over the `gemm` crate, and the ReLU mask.

use super::view::View;

/// Products smaller than this (multiply-adds) stay on one thread: splitting
/// them costs more than it saves.
const PARALLEL_MACS: usize = 1 << 20;

/// `dst[m × n] (row-major) = a·b`, or `+= a·b` with `accumulate`, on
/// `threads` threads of the current rayon pool. gemm splits the output, not
/// the sums, so the result is the same for any thread count.
pub(crate) fn matmul(dst: &mut [f32], a: View<'_>, b: View<'_>, accumulate: bool, threads: usize) {
    let n = b.cols;
    assert!(dst.len() == a.rows * n, "matmul shapes");
    matmul_strided(dst, n, a, b, accumulate, threads);
}

/// [`matmul`] into a destination whose rows are `dst_rs` elements apart;
/// elements past column n of each row are left as they are.
#[allow(unsafe_code)]
pub(crate) fn matmul_strided(
    dst: &mut [f32],
    dst_rs: usize,
    a: View<'_>,
    b: View<'_>,
    accumulate: bool,
    threads: usize,
) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    if m == 0 || n == 0 {
        return;
    }
    // Sizes come from the network's own shapes; a mismatch is a bug here.
    assert!(a.fits_product(&b, dst, dst_rs), "matmul shapes");
    if k == 0 {
        if !accumulate {
            for row in dst.chunks_mut(dst_rs).take(m) {
                row[..n].fill(0.0);
            }
        }
        return;
    }
    // SAFETY: the assertion above keeps every element gemm reads inside `a`
    // and `b` and every element it writes inside `dst` (m rows of n, dst_rs apart);
    // `dst` is borrowed mutably, so it aliases neither operand.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            dst_rs as isize,
            accumulate,
            a.data.as_ptr(),
            a.cs as isize,
            a.rs as isize,
            b.data.as_ptr(),
            b.cs as isize,
            b.rs as isize,
            if accumulate { 1.0 } else { 0.0 },
            1.0,
            false,
            false,
            false,
            if threads > 1 && m * n * k >= PARALLEL_MACS {
                gemm::Parallelism::Rayon(threads)
            } else {
                gemm::Parallelism::None
            },
        );
    }
}

/// `dst = a·b` (rows `dst_rs` apart) with the rows of `dst` split evenly
/// over `threads` threads of the current rayon pool, each running
/// single-threaded gemm. For the weight gradients (inner dimension = the
/// batch) this beats gemm's own split (a fifth less time at the critic's
/// shapes). Each element is still one
/// single-threaded sum over the batch, so the bits do not change.
pub(crate) fn matmul_split_rows(
    dst: &mut [f32],
    dst_rs: usize,
    a: View<'_>,
    b: View<'_>,
    threads: usize,
) {
    let (m, n) = (a.rows, b.cols);
    if threads < 2 || m < 2 || m * n * a.cols < PARALLEL_MACS {
        matmul_strided(dst, dst_rs, a, b, false, 1);
        return;
    }
    let parts = threads.min(m);
    let rows = m.div_ceil(parts);
    rayon::scope(|s| {
        for (p, chunk) in dst.chunks_mut(rows * dst_rs).enumerate() {
            let r0 = p * rows;
            let sub = View {
                data: &a.data[r0 * a.rs..],
                rows: chunk.len().div_ceil(dst_rs),
                ..a
            };
            s.spawn(move |_| matmul_strided(chunk, dst_rs, sub, b, false, 1));
        }
    });
}

/// Row stride of a weight with `inputs` columns. Rows whose length is a
/// multiple of 2 KiB alias in the L1 cache when gemm walks down a column of
/// the weight (the input-gradient product Wᵀ·δ): one cache line of padding
/// cuts that product's time by about 40 % at the critic's shapes.
pub(crate) fn row_stride(inputs: usize) -> usize {
    if inputs > 0 && inputs.is_multiple_of(512) {
        inputs + 16
    } else {
        inputs
    }
}

/// Zeroes the gradient `d` where the ReLU output `x` is 0 (x > 0 exactly
/// where the pre-activation was positive). A select, not a branch: half the
/// units are off at random, and the mispredicted branch made this pass cost
/// a quarter of a critic backward pass.
pub(crate) fn relu_mask(d: &mut [f32], x: &[f32]) {
    for (g, &x) in d.iter_mut().zip(x) {
        *g = if x > 0.0 { *g } else { 0.0 };
    }
}
