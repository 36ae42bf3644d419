//! Matrix products on Intel AMX tiles with bfloat16 inputs and f32
//! accumulation, for the critic's passes at `Precision::Bf16`.
//!
//! Why by hand: no crate on crates.io drives AMX from stable Rust (its
//! intrinsics are unstable), and at the critic's shapes one AMX tile product
//! does the work of 256 AVX-512 FMAs (3–5× f32 gemm: docs/decisions.md,
//! Learner). The kernel is a few
//! tile instructions in `asm!`; everything around it (packing, edges,
//! threads) is plain Rust.
//!
//! Each output element is one f32 sum over k in a fixed order of 32-wide
//! tile steps, whatever the thread count, so results do not depend on it.

use super::view::View;

/// Tile edge: rows per tile and output columns per tile (16 f32 = 64 bytes).
const T: usize = 16;
/// Output block: 2 × 2 tiles.
const B: usize = 2 * T;
/// k per tile step (32 bf16 = 64 bytes per tile row).
const K: usize = 32;

/// True where the CPU has AMX-BF16 and the OS lets this process use its
/// tile registers (Linux asks for them with `arch_prctl`, once).
pub fn available() -> bool {
    static AVAILABLE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *AVAILABLE.get_or_init(detect)
}

#[cfg(all(target_arch = "x86_64", target_os = "linux"))]
#[allow(unsafe_code, unused_unsafe)]
fn detect() -> bool {
    use std::arch::x86_64::__cpuid_count;
    // SAFETY: CPUID exists on every x86-64 CPU; leaf 7 is read only when
    // leaf 0 says it exists.
    let max = unsafe { __cpuid_count(0, 0) }.eax;
    if max < 7 {
        return false;
    }
    // SAFETY: as above.
    let edx = unsafe { __cpuid_count(7, 0) }.edx;
    let (amx_bf16, amx_tile) = ((edx >> 22) & 1 == 1, (edx >> 24) & 1 == 1);
    if !(amx_bf16 && amx_tile) {
        return false;
    }
    const ARCH_REQ_XCOMP_PERM: libc::c_long = 0x1023;
    const XFEATURE_XTILEDATA: libc::c_long = 18;
    // SAFETY: this request only asks the kernel for permission to use the
    // tile-data state; it reads and writes no memory of ours.
    let r = unsafe {
        libc::syscall(
            libc::SYS_arch_prctl,
            ARCH_REQ_XCOMP_PERM,
            XFEATURE_XTILEDATA,
        )
    };
    r == 0
}

#[cfg(not(all(target_arch = "x86_64", target_os = "linux")))]
fn detect() -> bool {
    false
}

/// f32 → bfloat16 bits, rounding to nearest even (finite inputs; the
/// critic's values are). By hand rather than `half::bf16::from_f32`, whose
/// NaN branch keeps the packing loops below from vectorising: packing is
/// the part of a product the tiles do not do.
#[inline(always)]
pub(crate) fn bf16(x: f32) -> u16 {
    let b = x.to_bits();
    (b.wrapping_add(0x7fff + ((b >> 16) & 1)) >> 16) as u16
}

/// `a` (m × k, rows contiguous: `a.cs == 1`) as row-major bf16,
/// `out.len() / kp` rows of `kp`, zero padded.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512bw"))]
fn pack_a<'a>(a: View<'a>, kp: usize, out: &mut [u16]) {
    let (m, k) = (a.rows, a.cols);
    for (r, row) in out.chunks_exact_mut(kp).enumerate() {
        if r < m {
            let src = &a.data[r * a.rs..r * a.rs + k];
            for (d, &s) in row.iter_mut().zip(src) {
                *d = bf16(s);
            }
            row[k..].fill(0);
        } else {
            row.fill(0);
        }
    }
}

/// Rows of `src` (`len` values each, rows `stride` apart) as bf16 into
/// `dst`, rows `dst_len` apart: a weight's W·X layout, from Adam's pass.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512bw"))]
pub(crate) fn pack_rows(src: &[f32], stride: usize, len: usize, dst_len: usize, dst: &mut [u16]) {
    for (s, d) in src.chunks(stride).zip(dst.chunks_mut(dst_len)) {
        for (d, &x) in d[..len].iter_mut().zip(&s[..len]) {
            *d = bf16(x);
        }
    }
}

/// Row pairs (2q, 2q + 1) of `src` as in [`pack_rows`], interleaved into
/// rows of `dst` (`dst_len` apart): the transposed layout; a last unpaired
/// row pairs with zeros.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512bw"))]
pub(crate) fn pack_row_pairs(
    src: &[f32],
    stride: usize,
    len: usize,
    dst_len: usize,
    dst: &mut [u16],
) {
    for (s, d) in src.chunks(2 * stride).zip(dst.chunks_mut(dst_len)) {
        let pairs = d[..2 * len].chunks_exact_mut(2).zip(&s[..len]);
        if s.len() > stride {
            for ((d, &x0), &x1) in pairs.zip(&s[stride..stride + len]) {
                d[0] = bf16(x0);
                d[1] = bf16(x1);
            }
        } else {
            for (d, &x0) in pairs {
                d[0] = bf16(x0);
                d[1] = 0;
            }
        }
    }
}

/// `a` (m × k, any strides) as [`pack_a`] does; for small operands.
fn pack_a_strided(a: View<'_>, kp: usize, out: &mut [u16]) {
    out.fill(0);
    if a.rs == 1 {
        // A transposed matrix, in 16 × 16 blocks: row-by-row writes of a
        // whole column would stride by kp (2 KiB at kp = 1024) and alias in L1.
        for c0 in (0..a.cols).step_by(T) {
            let c1 = (c0 + T).min(a.cols);
            for r0 in (0..a.rows).step_by(T) {
                for r in r0..(r0 + T).min(a.rows) {
                    let row = &mut out[r * kp + c0..r * kp + c1];
                    for (c, d) in (c0..c1).zip(row) {
                        *d = bf16(a.data[c * a.cs + r]);
                    }
                }
            }
        }
    } else {
        for r in 0..a.rows {
            for c in 0..a.cols {
                out[r * kp + c] = bf16(a.data[r * a.rs + c * a.cs]);
            }
        }
    }
}

/// `b` (k × n) in AMX's pair-interleaved layout: row p holds, for each
/// column j, (b[2p][j], b[2p + 1][j]); `kp/2 × np` pairs, zero padded.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512bw"))]
fn pack_b<'a>(b: View<'a>, np: usize, out: &mut [u16]) {
    let (k, n) = (b.rows, b.cols);
    if b.cs == 1 {
        // Rows contiguous: interleave two source rows at a time.
        for (p, row) in out.chunks_exact_mut(2 * np).enumerate() {
            let src = |kk: usize| (kk < k).then(|| &b.data[kk * b.rs..kk * b.rs + n]);
            match (src(2 * p), src(2 * p + 1)) {
                (Some(r0), r1) => {
                    let pairs = row[..2 * n].chunks_exact_mut(2).zip(r0);
                    match r1 {
                        Some(r1) => {
                            for ((d, &x0), &x1) in pairs.zip(r1) {
                                d[0] = bf16(x0);
                                d[1] = bf16(x1);
                            }
                        }
                        None => {
                            for (d, &x0) in pairs {
                                d[0] = bf16(x0);
                                d[1] = 0;
                            }
                        }
                    }
                    row[2 * n..].fill(0);
                }
                (None, _) => row.fill(0),
            }
        }
    } else {
        out.fill(0);
        if b.rs == 1 {
            // A transposed matrix: each column is a contiguous source row,
            // its pairs adjacent; in blocks of 16 columns × 16 pairs, so that
            // the writes do not stride through memory (4 KiB apart at n = 1024).
            let pairs = k.div_ceil(2);
            for j0 in (0..n).step_by(T) {
                for p0 in (0..pairs).step_by(T) {
                    for p in p0..(p0 + T).min(pairs) {
                        let row = &mut out[p * 2 * np..(p + 1) * 2 * np];
                        for j in j0..(j0 + T).min(n) {
                            let col = &b.data[j * b.cs..j * b.cs + k];
                            row[2 * j] = bf16(col[2 * p]);
                            row[2 * j + 1] = col.get(2 * p + 1).map_or(0, |&x| bf16(x));
                        }
                    }
                }
            }
        } else {
            for j in 0..n {
                for kk in 0..k {
                    out[(kk / 2) * 2 * np + 2 * j + kk % 2] = bf16(b.data[kk * b.rs + j * b.cs]);
                }
            }
        }
    }
}

#[derive(Default)]
struct Scratch {
    a: Vec<u16>,
    b: Vec<u16>,
    c: Vec<f32>,
}

thread_local! {
    static SCRATCH: std::cell::RefCell<Scratch> = std::cell::RefCell::default();
}

/// `dst[m × n]` (rows `dst_rs` apart) `= a·b`, or `+= a·b` with
/// `accumulate`, with a and b rounded to bfloat16 and f32 sums, on `threads`
/// threads of the current rayon pool. Call only where [`available`] is true.
pub(crate) fn matmul(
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
    assert!(
        available() && a.fits_product(&b, dst, dst_rs),
        "amx matmul shapes"
    );
    // The large operand is a weight, packed fastest from its contiguous
    // rows: as `a` when it is one (W·X, δ·Xᵀ), else as `b` of the transposed
    // product, whose result is written back transposed (Wᵀ·δ = (δᵀ·W)ᵀ).
    if a.cs != 1 {
        let (m, n) = (n, m);
        multiply(
            dst,
            dst_rs,
            Operand::Raw(b.transposed()),
            Operand::Raw(a.transposed()),
            [m, n, k],
            accumulate,
            true,
            threads,
        );
    } else {
        multiply(
            dst,
            dst_rs,
            Operand::Raw(a),
            Operand::Raw(b),
            [m, n, k],
            accumulate,
            false,
            threads,
        );
    }
}

/// A weight W (`out × in`) packed once for the products it enters, so that
/// passes through an unchanged network do not pack it again.
#[derive(Debug, Clone, Default)]
pub(crate) struct PackedWeight {
    out: usize,
    inputs: usize,
    /// W as [`pack_a`] lays out an `a` operand (for W·X).
    pub(crate) rows: Vec<u16>,
    /// W as [`pack_b`] lays out a `b` operand (for Wᵀ·δ = (δᵀ·W)ᵀ); empty
    /// unless asked for.
    pub(crate) pairs: Vec<u16>,
}

impl PackedWeight {
    /// Sizes the buffers for an `out × inputs` weight (with the transposed
    /// layout if `pairs`), for a caller that writes every valid element;
    /// padding is zeroed here.
    pub(crate) fn prepare(&mut self, out: usize, inputs: usize, pairs: bool) {
        let (op, ip, kp) = (
            out.div_ceil(B) * B,
            inputs.div_ceil(B) * B,
            inputs.div_ceil(K) * K,
        );
        let (rows, pair_len) = (op * kp, if pairs { out.div_ceil(K) * K * ip } else { 0 });
        if self.out != out
            || self.inputs != inputs
            || self.rows.len() != rows
            || self.pairs.len() != pair_len
        {
            self.out = out;
            self.inputs = inputs;
            self.rows = vec![0; rows];
            self.pairs = vec![0; pair_len];
        }
    }

    /// Elements per row of the W·X layout (inputs, padded).
    pub(crate) fn row_len(&self) -> usize {
        self.inputs.div_ceil(K) * K
    }

    /// Elements per row of pairs of the transposed layout (2 × inputs, padded).
    pub(crate) fn pair_row_len(&self) -> usize {
        2 * self.inputs.div_ceil(B) * B
    }

    /// Both layouts' buffers.
    pub(crate) fn parts_mut(&mut self) -> (&mut [u16], &mut [u16]) {
        (&mut self.rows, &mut self.pairs)
    }

    /// The W·X layout's buffer.
    pub(crate) fn rows_mut(&mut self) -> &mut [u16] {
        &mut self.rows
    }

    /// Packs `w` (`out × in`, rows contiguous); `pairs` for Wᵀ·δ too.
    pub(crate) fn pack(&mut self, w: View<'_>, pairs: bool) {
        assert!(w.cs == 1 && w.in_bounds(), "packed weight layout");
        let (out, inputs) = (w.rows, w.cols);
        self.out = out;
        self.inputs = inputs;
        let (op, ip) = (out.div_ceil(B) * B, inputs.div_ceil(B) * B);
        self.rows.resize(op * inputs.div_ceil(K) * K, 0);
        pack_a(w, inputs.div_ceil(K) * K, &mut self.rows);
        if pairs {
            self.pairs.resize(out.div_ceil(K) * K * ip, 0);
            pack_b(w, ip, &mut self.pairs);
        } else {
            self.pairs.clear();
        }
    }
}

/// `dst = W·x` with W packed ([`matmul`] otherwise).
pub(crate) fn matmul_weight(
    dst: &mut [f32],
    dst_rs: usize,
    w: &PackedWeight,
    x: View<'_>,
    threads: usize,
) {
    let (m, k, n) = (w.out, w.inputs, x.cols);
    assert!(
        x.rows == k && m > 0 && dst_rs >= n && (m - 1) * dst_rs + n <= dst.len(),
        "amx matmul shapes"
    );
    multiply(
        dst,
        dst_rs,
        Operand::Packed(&w.rows),
        Operand::Raw(x),
        [m, n, k],
        false,
        false,
        threads,
    );
}

/// `dst = Wᵀ·d` with W packed with `pairs` ([`matmul`] otherwise).
pub(crate) fn matmul_weight_t(
    dst: &mut [f32],
    dst_rs: usize,
    w: &PackedWeight,
    d: View<'_>,
    threads: usize,
) {
    let (m, k, n) = (w.inputs, w.out, d.cols);
    assert!(
        !w.pairs.is_empty()
            && d.rows == k
            && m > 0
            && dst_rs >= n
            && (m - 1) * dst_rs + n <= dst.len(),
        "amx matmul shapes"
    );
    multiply(
        dst,
        dst_rs,
        Operand::Raw(d.transposed()),
        Operand::Packed(&w.pairs),
        [n, m, k],
        false,
        true,
        threads,
    );
}

/// An operand as given, or already packed for its side.
#[derive(Clone, Copy)]
enum Operand<'a> {
    Raw(View<'a>),
    Packed(&'a [u16]),
}

/// `c = a·b` (`m × n`, inner `k`) into `dst`, or its transpose with
/// `transposed`; a and b packed here unless given packed.
#[allow(clippy::too_many_arguments)]
fn multiply(
    dst: &mut [f32],
    dst_rs: usize,
    a: Operand<'_>,
    b: Operand<'_>,
    [m, n, k]: [usize; 3],
    accumulate: bool,
    transposed: bool,
    threads: usize,
) {
    let (mp, np, kp) = (m.div_ceil(B) * B, n.div_ceil(B) * B, k.div_ceil(K) * K);
    // Taken out, not borrowed: while this thread waits for the split below,
    // rayon may run another product on it.
    let mut s = SCRATCH.take();
    // Grown, never shrunk: the layers' sizes alternate, and regrowing
    // would zero the whole buffer every time.
    for (buf, len) in [(&mut s.a, mp * kp), (&mut s.b, kp * np)] {
        if buf.len() < len {
            buf.resize(len, 0);
        }
    }
    let pa: &[u16] = match a {
        Operand::Packed(p) => p,
        Operand::Raw(a) => {
            let pa = &mut s.a[..mp * kp];
            if a.cs == 1 {
                pack_a(a, kp, pa);
            } else {
                pack_a_strided(a, kp, pa);
            }
            pa
        }
    };
    let pb: &[u16] = match b {
        Operand::Packed(p) => p,
        Operand::Raw(b) => {
            let pb = &mut s.b[..kp * np];
            pack_b(b, np, pb);
            pb
        }
    };
    assert!(
        pa.len() == mp * kp && pb.len() == kp * np,
        "packed operand sizes"
    );
    let blocks = mp / B;
    let parts = threads.clamp(1, blocks);
    if parts == 1 {
        let out = Out {
            rs: dst_rs,
            n,
            accumulate,
            transposed,
        };
        run_blocks(0..blocks, pa, pb, kp, np, dst, m, out);
    } else if !transposed {
        run_split(pa, pb, kp, np, dst, dst_rs, m, n, accumulate, parts);
    } else {
        // A transposed result's row blocks are column blocks of `dst`, not
        // disjoint slices: split into a row-major buffer, then transpose.
        let mut c = std::mem::take(&mut s.c);
        c.resize(m * n, 0.0);
        run_split(pa, pb, kp, np, &mut c, n, m, n, false, parts);
        for (r, row) in c.chunks_exact(n).enumerate() {
            for (j, &v) in row.iter().enumerate() {
                let d = &mut dst[j * dst_rs + r];
                *d = if accumulate { *d + v } else { v };
            }
        }
        s.c = c;
    }
    SCRATCH.set(s);
}

/// [`run_blocks`] with the row blocks split over `parts` rayon tasks.
#[allow(clippy::too_many_arguments)]
fn run_split(
    pa: &[u16],
    pb: &[u16],
    kp: usize,
    np: usize,
    dst: &mut [f32],
    rs: usize,
    m: usize,
    n: usize,
    accumulate: bool,
    parts: usize,
) {
    let blocks = m.div_ceil(B);
    let per = blocks.div_ceil(parts);
    let out = Out {
        rs,
        n,
        accumulate,
        transposed: false,
    };
    rayon::scope(|sc| {
        for (p, chunk) in dst.chunks_mut(per * B * rs).enumerate() {
            let first = p * per;
            let rows = (m - first * B).min(per * B);
            let range = first..(first + per).min(blocks);
            sc.spawn(move |_| run_blocks(range, pa, pb, kp, np, chunk, rows, out));
        }
    });
}

/// Where results go: `dst` rows `rs` apart, `n` valid columns (of the
/// product as computed), added with `accumulate`, written transposed with
/// `transposed`.
#[derive(Clone, Copy)]
struct Out {
    rs: usize,
    n: usize,
    accumulate: bool,
    transposed: bool,
}

/// Output row blocks `blocks` (of [`B`] rows; `dst` starts at the first),
/// `rows` valid rows from there.
#[allow(clippy::too_many_arguments)]
fn run_blocks(
    blocks: std::ops::Range<usize>,
    pa: &[u16],
    pb: &[u16],
    kp: usize,
    np: usize,
    dst: &mut [f32],
    rows: usize,
    out: Out,
) {
    let first = blocks.start;
    let mut c = [0f32; B * B];
    let _tiles = Tiles::configure();
    for bi in blocks {
        let a_block = &pa[bi * B * kp..(bi + 1) * B * kp];
        for j0 in (0..np).step_by(B) {
            let r0 = (bi - first) * B;
            let cols = B.min(out.n.saturating_sub(j0));
            if !out.transposed && !out.accumulate && cols == B && r0 + B <= rows {
                // A whole block: the tiles store straight into `dst`.
                kernel(
                    a_block,
                    kp,
                    &pb[2 * j0..],
                    2 * np,
                    &mut dst[r0 * out.rs + j0..],
                    out.rs,
                );
                continue;
            }
            kernel(a_block, kp, &pb[2 * j0..], 2 * np, &mut c, B);
            for r in 0..B.min(rows.saturating_sub(r0)) {
                let src = &c[r * B..r * B + cols];
                if out.transposed {
                    for (j, &s) in src.iter().enumerate() {
                        let d = &mut dst[(j0 + j) * out.rs + r0 + r];
                        *d = if out.accumulate { *d + s } else { s };
                    }
                } else {
                    let d = &mut dst[(r0 + r) * out.rs + j0..][..cols];
                    if out.accumulate {
                        for (d, &s) in d.iter_mut().zip(src) {
                            *d += s;
                        }
                    } else {
                        d.copy_from_slice(src);
                    }
                }
            }
        }
    }
}

/// Tile configuration of this thread while alive; released on drop.
struct Tiles;

impl Tiles {
    #[allow(unsafe_code)]
    fn configure() -> Self {
        // Palette 1; eight tiles of 16 rows × 64 bytes.
        #[repr(C, align(64))]
        struct Config([u8; 64]);
        let mut cfg = Config([0; 64]);
        cfg.0[0] = 1;
        for t in 0..8 {
            cfg.0[16 + 2 * t] = 64;
            cfg.0[48 + t] = T as u8;
        }
        // SAFETY: `available()` was checked by the caller (the CPU has AMX
        // and the OS granted the tile state); ldtilecfg reads the 64 bytes
        // of `cfg` only.
        unsafe {
            std::arch::asm!("ldtilecfg [{}]", in(reg) cfg.0.as_ptr(), options(nostack, readonly));
        }
        Tiles
    }
}

impl Drop for Tiles {
    #[allow(unsafe_code)]
    fn drop(&mut self) {
        // SAFETY: tiles were configured by `configure`; release returns them
        // to the init state and touches no memory.
        unsafe {
            std::arch::asm!("tilerelease", options(nostack, nomem));
        }
    }
}

/// `c[32 × 32]` (rows `ldc` apart) `= a[32 × kp] · b`, a row-major bf16 (rows `kp` apart), b
/// pair-interleaved (rows of pairs `ldb` u16 apart, 32 columns from its
/// start): tiles 0–3 accumulate the four 16 × 16 quarters, 4–5 hold a, 6–7 b.
#[allow(unsafe_code)]
fn kernel(a: &[u16], kp: usize, b: &[u16], ldb: usize, c: &mut [f32], ldc: usize) {
    assert!(
        a.len() >= B * kp
            && kp.is_multiple_of(K)
            && b.len() >= (kp / 2 - 1) * ldb + 2 * B
            && ldc >= B
            && c.len() >= (B - 1) * ldc + B
    );
    let (la, lb, lc) = (2 * kp, 2 * ldb, 4 * ldc);
    // SAFETY: the tiles are configured (16 rows × 64 bytes each); every load
    // reads 16 rows of 64 bytes inside `a` (rows 0..32, columns kk..kk+32 of
    // kp) or `b` (pair rows kk/2..kk/2+16, 32 columns), as the assertion
    // above bounds, and the stores write 32 rows of 32 f32, `ldc` apart, inside `c`.
    unsafe {
        std::arch::asm!(
            "tilezero tmm0",
            "tilezero tmm1",
            "tilezero tmm2",
            "tilezero tmm3",
            options(nostack, nomem)
        );
        let (pa, pb) = (a.as_ptr(), b.as_ptr());
        for kk in (0..kp).step_by(K) {
            let a0 = pa.add(kk);
            let a1 = pa.add(T * kp + kk);
            let b0 = pb.add((kk / 2) * ldb);
            let b1 = b0.add(2 * T);
            std::arch::asm!(
                "tileloadd tmm4, [{a0} + {la}*1]",
                "tileloadd tmm5, [{a1} + {la}*1]",
                "tileloadd tmm6, [{b0} + {lb}*1]",
                "tileloadd tmm7, [{b1} + {lb}*1]",
                "tdpbf16ps tmm0, tmm4, tmm6",
                "tdpbf16ps tmm1, tmm4, tmm7",
                "tdpbf16ps tmm2, tmm5, tmm6",
                "tdpbf16ps tmm3, tmm5, tmm7",
                a0 = in(reg) a0,
                a1 = in(reg) a1,
                b0 = in(reg) b0,
                b1 = in(reg) b1,
                la = in(reg) la,
                lb = in(reg) lb,
                options(nostack, readonly)
            );
        }
        let pc = c.as_mut_ptr();
        std::arch::asm!(
            "tilestored [{c0} + {lc}*1], tmm0",
            "tilestored [{c1} + {lc}*1], tmm1",
            "tilestored [{c2} + {lc}*1], tmm2",
            "tilestored [{c3} + {lc}*1], tmm3",
            c0 = in(reg) pc,
            c1 = in(reg) pc.add(T),
            c2 = in(reg) pc.add(T * ldc),
            c3 = in(reg) pc.add(T * ldc + T),
            lc = in(reg) lc,
            options(nostack)
        );
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    fn reference(m: usize, k: usize, n: usize, a: View<'_>, b: View<'_>) -> Vec<f64> {
        let r = |x: f32| f64::from(half::bf16::from_f32(x).to_f32());
        let mut c = vec![0.0; m * n];
        for i in 0..m {
            for j in 0..n {
                c[i * n + j] = (0..k)
                    .map(|kk| r(a.data[i * a.rs + kk * a.cs]) * r(b.data[kk * b.rs + j * b.cs]))
                    .sum();
            }
        }
        c
    }

    /// Deterministic test values in [−1, 1].
    pub(crate) fn data(len: usize, seed: usize) -> Vec<f32> {
        (0..len)
            .map(|i| (((i * 7919 + seed * 104_729) % 2003) as f32 - 1001.0) * 1e-3)
            .collect()
    }

    /// Odd shapes (edges in every dimension), plain and transposed operands,
    /// one and two threads, overwrite and accumulate, against f64 sums of
    /// the same bf16-rounded inputs.
    #[test]
    fn amx_products_equal_bf16_rounded_sums() {
        if !available() {
            eprintln!("skipped: this CPU or OS has no AMX-BF16");
            return;
        }
        for &(m, k, n) in &[
            (1, 1, 1),
            (39, 70, 64),
            (300, 512, 64),
            (64, 39, 33),
            (100, 64, 1040),
        ] {
            let a_rm = data(m * k, 1);
            let a_cm = data(m * k, 2);
            let b_rm = data(k * n, 3);
            for (a, b) in [
                (View::row_major(&a_rm, m, k), View::row_major(&b_rm, k, n)),
                (
                    View::row_major(&a_cm, k, m).transposed(),
                    View::row_major(&b_rm, n, k).transposed(),
                ),
            ] {
                let want = reference(m, k, n, a, b);
                for threads in [1, 2] {
                    for accumulate in [false, true] {
                        let rs = n + 3;
                        let mut c = vec![0.5f32; m * rs];
                        matmul(&mut c, rs, a, b, accumulate, threads);
                        for i in 0..m {
                            for j in 0..rs {
                                let got = f64::from(c[i * rs + j]);
                                if j >= n {
                                    assert_eq!(got, 0.5, "padding column written");
                                    continue;
                                }
                                let w = want[i * n + j] + if accumulate { 0.5 } else { 0.0 };
                                let tol = 1e-5 * (1.0 + (k as f64).sqrt());
                                assert!(
                                    (got - w).abs() <= tol,
                                    "({m},{k},{n}) [{i},{j}]: {got} vs {w}"
                                );
                            }
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn thread_count_does_not_change_the_bits() {
        if !available() {
            eprintln!("skipped: this CPU or OS has no AMX-BF16");
            return;
        }
        let (m, k, n) = (512, 1024, 64);
        let (a, b) = (data(m * k, 4), data(k * n, 5));
        let mut c1 = vec![0f32; m * n];
        let mut c2 = vec![0f32; m * n];
        matmul(
            &mut c1,
            n,
            View::row_major(&a, m, k),
            View::row_major(&b, k, n),
            false,
            1,
        );
        matmul(
            &mut c2,
            n,
            View::row_major(&a, m, k),
            View::row_major(&b, k, n),
            false,
            2,
        );
        assert_eq!(c1, c2);
    }
}
