//! Dense linear algebra on faer: a Cholesky factorisation that retries with
//! growing jitter and reports what it added, triangular solves, and
//! matrix–vector products whose summation order is fixed (parallel over
//! output entries, never over a reduction), so results do not depend on the
//! number of threads.
//!
//! Convention: [`chol_in_place`] overwrites the matrix with L (strict upper
//! triangle zeroed); it keeps a packed copy of the lower triangle so that a
//! failed attempt can be retried with more jitter.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt;
use faer::{Mat, MatRef, Par};
use rayon::prelude::*;

use super::GpError;

/// Parallelism for faer's blocked routines: the current rayon pool, or
/// `Par::Seq` when that pool has one thread (faer's rayon path then only adds
/// scheduling overhead). faer's results do not depend on this choice (see the
/// test `faer_results_do_not_depend_on_parallelism`).
pub fn par() -> Par {
    if rayon::current_num_threads() <= 1 {
        Par::Seq
    } else {
        Par::rayon(0)
    }
}

/// Defines `pub fn $name` to run its body compiled for AVX where the CPU
/// has it, and `$baseline`, the same body compiled for baseline x86-64
/// (SSE2). The release build targets the baseline so that the binary runs on
/// any x86-64, which leaves these loops two values wide; with AVX they are
/// four wide. Rust never fuses a multiply and an add into an FMA on its own,
/// and AVX alone has no FMA, so both builds do the same floating-point
/// operations in the same order: the same bits (tested), only wider vectors.
macro_rules! avx_dispatch {
    ($(#[$meta:meta])* pub fn $name:ident / $baseline:ident ($($arg:ident: $ty:ty),*) $(-> $ret:ty)? $body:block) => {
        /// The baseline build of the function of the same name without the suffix.
        #[inline(always)]
        pub(crate) fn $baseline($($arg: $ty),*) $(-> $ret)? $body

        $(#[$meta])*
        pub fn $name($($arg: $ty),*) $(-> $ret)? {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx")]
                fn avx($($arg: $ty),*) $(-> $ret)? {
                    $baseline($($arg),*)
                }
                if avx_enabled() {
                    // SAFETY: the CPU has AVX (`avx_enabled` checked it).
                    return unsafe { avx($($arg),*) };
                }
            }
            $baseline($($arg),*)
        }
    };
}

/// Whether [`avx_dispatch`] functions take their AVX build: the CPU has AVX
/// and `GAITLAB_SIMD` is not `baseline` (the switch for comparing the two
/// builds' speed; their results are the same). Decided once per process.
pub fn avx_enabled() -> bool {
    static ENABLED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ENABLED.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        let has = std::arch::is_x86_feature_detected!("avx");
        #[cfg(not(target_arch = "x86_64"))]
        let has = false;
        has && std::env::var("GAITLAB_SIMD").map_or(true, |v| v != "baseline")
    })
}

/// Jitter steps tried, relative to the mean diagonal: 0, then 1e-10 … 1e-2.
const JITTER: [f64; 10] = [0.0, 1e-10, 1e-9, 1e-8, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2];

/// Factors the symmetric positive definite `a` (full storage; only the lower
/// triangle is read) as L Lᵀ in place, retrying with growing jitter.
/// On success the lower triangle holds L and the strict upper one is zero.
///
/// The lower triangle is saved (n²/2 values) before the first attempt, since
/// a failed attempt leaves it overwritten.
///
/// # Errors
/// [`GpError::NotPositiveDefinite`] when even the largest jitter fails.
/// On success returns the jitter added to the diagonal (absolute).
pub fn chol_in_place(a: &mut Mat<f64>, what: &'static str) -> Result<f64, GpError> {
    let n = a.nrows();
    let scale = if n == 0 { 1.0 } else { (0..n).map(|i| a[(i, i)]).sum::<f64>() / n as f64 };
    if !scale.is_finite() {
        return Err(GpError::NonFinite { what: format!("{what}: matrix diagonal") });
    }
    let p = par();
    let mut mem = MemBuffer::new(llt::factor::cholesky_in_place_scratch::<f64>(n, p, Default::default()));
    let mut saved: Option<Vec<f64>> = None;
    for (attempt, rel) in JITTER.iter().enumerate() {
        let jitter = rel * scale.abs().max(f64::MIN_POSITIVE);
        if attempt == 0 {
            let mut sv = Vec::with_capacity(n * (n + 1) / 2);
            for j in 0..n {
                sv.extend_from_slice(&a.col_as_slice(j)[j..]);
            }
            saved = Some(sv);
        } else if let Some(sv) = &saved {
            let mut off = 0;
            for j in 0..n {
                let len = n - j;
                a.col_as_slice_mut(j)[j..].copy_from_slice(&sv[off..off + len]);
                a[(j, j)] += jitter;
                off += len;
            }
        }
        let stack = MemStack::new(&mut mem);
        if llt::factor::cholesky_in_place(a.as_mut(), Default::default(), p, stack, Default::default()).is_ok()
            && (0..n).all(|i| a[(i, i)].is_finite() && a[(i, i)] > 0.0)
        {
            for j in 1..n {
                a.col_as_slice_mut(j)[..j].fill(0.0);
            }
            return Ok(jitter);
        }
    }
    Err(GpError::NotPositiveDefinite { what, jitter: JITTER[JITTER.len() - 1] * scale })
}

/// Fills `out` with B = I + S K S (S = diag `s`, lower triangle, as
/// [`fill_b_matrix`]) and factors it in place like [`chol_in_place`], but a
/// failed attempt refills B from `k` instead of restoring a saved copy, so no
/// n × n copy or allocation is made. Returns the jitter added (absolute);
/// same arithmetic, hence the same bits, as `chol_in_place(b_matrix(k, s, 0))`.
pub fn chol_b_in_place(out: &mut Mat<f64>, k: &Mat<f64>, s: &[f64], what: &'static str) -> Result<f64, GpError> {
    let n = s.len();
    fill_b_matrix(out, k, s, 0.0);
    let scale = if n == 0 { 1.0 } else { (0..n).map(|i| out[(i, i)]).sum::<f64>() / n as f64 };
    if !scale.is_finite() {
        return Err(GpError::NonFinite { what: format!("{what}: matrix diagonal") });
    }
    let p = par();
    let mut mem = MemBuffer::new(llt::factor::cholesky_in_place_scratch::<f64>(n, p, Default::default()));
    for (attempt, rel) in JITTER.iter().enumerate() {
        let jitter = rel * scale.abs().max(f64::MIN_POSITIVE);
        if attempt > 0 {
            fill_b_matrix(out, k, s, 0.0);
            for j in 0..n {
                out[(j, j)] += jitter;
            }
        }
        let stack = MemStack::new(&mut mem);
        if llt::factor::cholesky_in_place(out.as_mut(), Default::default(), p, stack, Default::default()).is_ok()
            && (0..n).all(|i| out[(i, i)].is_finite() && out[(i, i)] > 0.0)
        {
            for j in 1..n {
                out.col_as_slice_mut(j)[..j].fill(0.0);
            }
            return Ok(jitter);
        }
    }
    Err(GpError::NotPositiveDefinite { what, jitter: JITTER[JITTER.len() - 1] * scale })
}

/// B = I + S K S (S = diag `s`) plus `extra` on the diagonal, into `out`:
/// the lower triangle only, which is all [`chol_in_place`] reads (it zeroes
/// the strict upper triangle itself). `out` may be a reused buffer.
pub fn fill_b_matrix(out: &mut Mat<f64>, k: &Mat<f64>, s: &[f64], extra: f64) {
    let n = s.len();
    debug_assert!(out.nrows() == n && out.ncols() == n && k.nrows() == n);
    for j in 0..n {
        let (kc, sj) = (k.col_as_slice(j), s[j]);
        let oc = out.col_as_slice_mut(j);
        for i in j..n {
            oc[i] = s[i] * kc[i] * sj;
        }
        oc[j] += 1.0 + extra;
    }
}

/// [`fill_b_matrix`] into a new matrix.
pub fn b_matrix(k: &Mat<f64>, s: &[f64], extra: f64) -> Mat<f64> {
    let mut b = Mat::<f64>::zeros(s.len(), s.len());
    fill_b_matrix(&mut b, k, s, extra);
    b
}

/// Σ ln L_ii (half the log-determinant).
pub fn half_log_det(l: &Mat<f64>) -> f64 {
    // From +0.0 (float `sum` starts at −0.0): an empty factor (EP's fresh sites, L = I) gives +0.0.
    (0..l.nrows()).map(|i| l[(i, i)].ln()).fold(0.0, |s, v| s + v)
}

avx_dispatch! {
    /// Solves L x = b in place (L lower, column-major: axpy with contiguous columns).
    pub fn solve_lower / solve_lower_baseline(l: &Mat<f64>, b: &mut [f64]) {
        let n = l.nrows();
        for j in 0..n {
            let col = l.col_as_slice(j);
            b[j] /= col[j];
            let xj = b[j];
            for (bi, ci) in b[j + 1..n].iter_mut().zip(&col[j + 1..n]) {
                *bi -= ci * xj;
            }
        }
    }
}

avx_dispatch! {
    /// Solves L X = B for `m` right-hand sides at once, B stored by rows (row i
    /// holds entry i of every right-hand side, `b.len() = n·m`). Each right-hand
    /// side gets exactly the arithmetic of [`solve_lower`] in the same order, so
    /// the results are bit for bit those of solving one at a time; but L is read
    /// once per batch instead of once per right-hand side (at n = 2000 a solve
    /// alone streams 16 MB of L, more than the cache keeps), and the update of a
    /// row runs over contiguous values.
    pub fn solve_lower_rows / solve_lower_rows_baseline(l: &Mat<f64>, b: &mut [f64], m: usize) {
        let n = l.nrows();
        assert_eq!(b.len(), n * m, "solve_lower_rows: {} values for {n} rows of {m}", b.len());
        match m {
            0 => return,
            // One right-hand side (the supervisor's one-point queries): the same
            // operations in `solve_lower`'s loop, which the row-wise loop below
            // would run one value at a time, several times slower.
            1 => return solve_lower(l, b),
            _ => {}
        }
        for j in 0..n {
            let col = l.col_as_slice(j);
            let (head, tail) = b.split_at_mut((j + 1) * m);
            let xj = &mut head[j * m..];
            for x in xj.iter_mut() {
                *x /= col[j];
            }
            for (row, &lij) in tail.chunks_exact_mut(m).zip(&col[j + 1..]) {
                for (r, x) in row.iter_mut().zip(xj.iter()) {
                    *r -= lij * x;
                }
            }
        }
    }
}

/// Solves Lᵀ x = b in place (dots with contiguous columns).
pub fn solve_lower_t(l: &Mat<f64>, b: &mut [f64]) {
    let n = l.nrows();
    for j in (0..n).rev() {
        let col = l.col_as_slice(j);
        let mut s = b[j];
        for i in j + 1..n {
            s -= col[i] * b[i];
        }
        b[j] = s / col[j];
    }
}

/// Solves (L Lᵀ) x = b in place with faer's blocked triangular solves, for
/// the classification fits' hot loops ([`solve_lower`] and [`solve_lower_t`]
/// stay as they are for prediction and regression).
pub fn solve_llt_vec(l: &Mat<f64>, b: &mut [f64]) {
    use faer::reborrow::ReborrowMut;
    let n = l.nrows();
    let p = par();
    let mut m = faer::MatMut::from_column_major_slice_mut(b, n, 1);
    faer::linalg::triangular_solve::solve_lower_triangular_in_place(l.as_ref(), m.rb_mut(), p);
    faer::linalg::triangular_solve::solve_upper_triangular_in_place(l.as_ref().transpose(), m, p);
}

/// L \ B for a matrix right-hand side, in place (faer's blocked TRSM).
pub fn solve_lower_mat(l: &Mat<f64>, b: &mut Mat<f64>) {
    faer::linalg::triangular_solve::solve_lower_triangular_in_place(l.as_ref(), b.as_mut(), par());
}

/// The lower triangle of (L Lᵀ)⁻¹ (faer: triangular inverse, then Lᵀ⁻¹ L⁻¹),
/// mirrored into the upper triangle.
pub fn inverse_from_chol(l: &Mat<f64>) -> Mat<f64> {
    let n = l.nrows();
    let p = par();
    let mut out = Mat::<f64>::zeros(n, n);
    let mut mem = MemBuffer::new(llt::inverse::inverse_scratch::<f64>(n, p));
    llt::inverse::inverse(out.as_mut(), l.as_ref(), p, MemStack::new(&mut mem));
    symmetrize_from_lower(&mut out);
    out
}

/// The n × n buffers one hyperparameter search reuses from evaluation to
/// evaluation. Each would otherwise be a fresh 8n²-byte allocation per
/// evaluation, page-faulted in and zeroed (at n = 1000 the bench's page
/// faults drop from 189k to 68k, a few per cent of the fit time). The
/// contents of `gram`, `l_inv` and `inverse` do not matter (every user
/// overwrites what it reads); `factor` is a real factor of a nearby B, which
/// large-n Newton steps use as preconditioner.
#[derive(Debug, Default)]
pub struct Scratch {
    /// The previous evaluation's factor of B (the next one factors into it).
    pub factor: Option<Mat<f64>>,
    /// The Gram matrix (every entry is rewritten).
    pub gram: Option<Mat<f64>>,
    /// L⁻¹ of a Cholesky factor (see [`lower_buffer`]).
    pub l_inv: Option<Mat<f64>>,
    /// (L Lᵀ)⁻¹ or a scaled copy of it, possibly only its lower triangle (the part read is zeroed before use).
    pub inverse: Option<Mat<f64>>,
    /// Squared distances of the inputs (isotropic kernels; see
    /// `Kernel::gram_from_sq_dist`): the same for every evaluation of a
    /// search, so computed once. When set, the gradients read r² from it.
    pub sq_dist: Option<Mat<f64>>,
}

/// `m` if it is an n × n matrix (contents as they are), else a new zero matrix.
pub fn square_buffer(m: Option<Mat<f64>>, n: usize) -> Mat<f64> {
    match m {
        Some(m) if m.nrows() == n && m.ncols() == n => m,
        _ => Mat::<f64>::zeros(n, n),
    }
}

/// A buffer for a lower triangular result (an n × n `m`, else a new zero
/// matrix) with its strict upper triangle zeroed: whatever it held before,
/// it then reads as the lower triangular matrix written into it.
pub fn lower_buffer(m: Option<Mat<f64>>, n: usize) -> Mat<f64> {
    match m {
        Some(mut m) if m.nrows() == n && m.ncols() == n => {
            for j in 1..n {
                m.col_as_slice_mut(j)[..j].fill(0.0);
            }
            m
        }
        _ => Mat::<f64>::zeros(n, n),
    }
}

/// (L Lᵀ)⁻¹ as [`inverse_from_chol`] (full storage), faster: faer's
/// triangular inverse, then [`inverse_from_chol_inverse`].
pub fn inverse_from_chol_fast(l: &Mat<f64>) -> Mat<f64> {
    inverse_from_chol_fast_in(l, &mut Scratch::default())
}

/// [`inverse_from_chol_fast`] in `scratch`'s buffers (same bits): L⁻¹ is
/// left in `scratch.l_inv`, the result is `scratch.inverse`'s buffer (give
/// it back when done with it).
pub fn inverse_from_chol_fast_in(l: &Mat<f64>, scratch: &mut Scratch) -> Mat<f64> {
    let mut out = inverse_lower_from_chol_in(l, scratch);
    symmetrize_from_lower(&mut out);
    out
}

/// The lower triangle of (L Lᵀ)⁻¹, as [`inverse_from_chol_fast_in`] without
/// filling the upper one (its strict upper triangle keeps whatever the buffer
/// held): enough for readers of the lower triangle only (the gradient
/// contractions, [`sym_lower_mul`], the diagonal), and a copy of n²/2
/// strided entries cheaper.
pub fn inverse_lower_from_chol_in(l: &Mat<f64>, scratch: &mut Scratch) -> Mat<f64> {
    let n = l.nrows();
    let mut l_inv = lower_buffer(scratch.l_inv.take(), n);
    faer::linalg::triangular_inverse::invert_lower_triangular(l_inv.as_mut(), l.as_ref(), par());
    let out = inverse_lower_from_chol_inverse_into(&l_inv, square_buffer(scratch.inverse.take(), n));
    scratch.l_inv = Some(l_inv);
    out
}

/// (L Lᵀ)⁻¹ = L⁻ᵀ L⁻¹ from an already computed L⁻¹ (lower triangular, strict
/// upper triangle zero, as faer's triangular inverse into a zeroed matrix leaves it);
/// full storage. Summed over row blocks X_b of X = L⁻¹ as XᵀX = Σ_b X_bᵀX_b,
/// each a symmetric rank-128 update of the leading block that X_b's nonzero
/// columns span (the kernel of faer's own Cholesky update), which runs about
/// twice as fast as faer's triangular × triangular product.
pub fn inverse_from_chol_inverse(l_inv: &Mat<f64>) -> Mat<f64> {
    let n = l_inv.nrows();
    inverse_from_chol_inverse_into(l_inv, Mat::<f64>::zeros(n, n))
}

/// [`inverse_from_chol_inverse`] into the n × n buffer `out` (overwritten).
pub fn inverse_from_chol_inverse_into(l_inv: &Mat<f64>, out: Mat<f64>) -> Mat<f64> {
    let mut out = inverse_lower_from_chol_inverse_into(l_inv, out);
    symmetrize_from_lower(&mut out);
    out
}

/// The lower triangle of [`inverse_from_chol_inverse`] (the same bits) into
/// the n × n buffer `out`, whose strict upper triangle is left as it was.
pub fn inverse_lower_from_chol_inverse_into(l_inv: &Mat<f64>, mut out: Mat<f64>) -> Mat<f64> {
    use faer::linalg::matmul::triangular::{matmul, BlockStructure};
    const NB: usize = 128;
    let n = l_inv.nrows();
    assert!(out.nrows() == n && out.ncols() == n, "inverse buffer must be n × n");
    let p = par();
    // The updates below accumulate into the lower triangle only.
    for j in 0..n {
        out.col_as_slice_mut(j)[j..].fill(0.0);
    }
    let mut r0 = 0;
    while r0 < n {
        let r1 = (r0 + NB).min(n);
        let xb = l_inv.as_ref().submatrix(r0, 0, r1 - r0, r1);
        matmul(
            out.as_mut().submatrix_mut(0, 0, r1, r1),
            BlockStructure::TriangularLower,
            faer::Accum::Add,
            xb.transpose(),
            BlockStructure::Rectangular,
            xb,
            BlockStructure::Rectangular,
            1.0,
            p,
        );
        r0 = r1;
    }
    out
}

/// M ← S M S for S = diag(`s`): entry (i, j) times s_i·s_j, columns in
/// parallel (the same bits as the entry-by-entry loop, without its index checks).
pub fn scale_rows_and_cols(m: &mut Mat<f64>, s: &[f64]) {
    assert!(m.nrows() == s.len() && m.ncols() == s.len(), "scale_rows_and_cols: m must be n × n");
    par_columns_mut(m, |j, col| {
        let sj = s[j];
        for (v, si) in col.iter_mut().zip(s) {
            *v *= si * sj;
        }
    });
}

/// [`scale_rows_and_cols`] on the lower triangle only (the strict upper one is left as it was).
pub fn scale_lower_rows_and_cols(m: &mut Mat<f64>, s: &[f64]) {
    assert!(m.nrows() == s.len() && m.ncols() == s.len(), "scale_lower_rows_and_cols: m must be n × n");
    par_columns_mut(m, |j, col| {
        let sj = s[j];
        for (v, si) in col[j..].iter_mut().zip(&s[j..]) {
            *v *= si * sj;
        }
    });
}

/// A B for a symmetric A of which only the lower triangle is read (its
/// strict upper one may hold anything): the lower triangle times B, plus the
/// strict lower triangle transposed times B, each by faer's blocked
/// triangular product (whose bits do not depend on the parallelism).
pub fn sym_lower_mul(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> Mat<f64> {
    use faer::linalg::matmul::triangular::{matmul, BlockStructure};
    assert!(a.nrows() == a.ncols() && a.ncols() == b.nrows(), "sym_lower_mul: A must be n × n and B n × k");
    let mut out = Mat::<f64>::zeros(b.nrows(), b.ncols());
    let p = par();
    let rect = BlockStructure::Rectangular;
    matmul(out.as_mut(), rect, faer::Accum::Replace, a, BlockStructure::TriangularLower, b, rect, 1.0, p);
    matmul(out.as_mut(), rect, faer::Accum::Add, a.transpose(), BlockStructure::StrictTriangularUpper, b, rect, 1.0, p);
    out
}

/// `f(j, column j)` for every column of an owned (column-major) matrix, in parallel.
pub fn par_columns_mut(m: &mut Mat<f64>, f: impl Fn(usize, &mut [f64]) + Sync) {
    m.par_col_iter_mut()
        .enumerate()
        .for_each(|(j, col)| f(j, col.try_as_col_major_mut().expect("owned matrices are column-major").as_slice_mut()));
}

/// Copies the strict lower triangle onto the upper one, in square tiles so
/// that both the reads and the strided writes stay in cache.
pub fn symmetrize_from_lower(a: &mut Mat<f64>) {
    const T: usize = 64;
    let n = a.nrows();
    for jb in (0..n).step_by(T) {
        for ib in (jb..n).step_by(T) {
            for j in jb..(jb + T).min(n) {
                for i in ib.max(j + 1)..(ib + T).min(n) {
                    a[(j, i)] = a[(i, j)];
                }
            }
        }
    }
}

/// y = Aᵀ x, i.e. y_j = (column j)·x; parallel over j. For symmetric A this is A x.
/// Each dot product is summed in [`dot_lanes`]' fixed order.
pub fn mat_t_vec(a: MatRef<'_, f64>, x: &[f64]) -> Vec<f64> {
    (0..a.ncols())
        .into_par_iter()
        .map(|j| dot_lanes(a.col(j).try_as_col_major().expect("column-major matrix").as_slice(), x))
        .collect()
}

avx_dispatch! {
    /// a·b summed in eight interleaved partial sums (element i into sum i mod 8,
    /// the sums then added pairwise, the tail last): a fixed order, so the
    /// result does not depend on the thread count, but one the compiler can
    /// vectorise, unlike [`dot`]'s single running sum (about a tenth of a
    /// Laplace fit at n = 1000 went to the matrix–vector products).
    pub fn dot_lanes / dot_lanes_baseline(a: &[f64], b: &[f64]) -> f64 {
        let n = a.len().min(b.len());
        let (ha, ta) = a[..n].split_at(n - n % 8);
        let (hb, tb) = b[..n].split_at(n - n % 8);
        let mut acc = [0.0f64; 8];
        for (ca, cb) in ha.chunks_exact(8).zip(hb.chunks_exact(8)) {
            for l in 0..8 {
                acc[l] += ca[l] * cb[l];
            }
        }
        let s = ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
        s + ta.iter().zip(tb).map(|(x, y)| x * y).sum::<f64>()
    }
}

/// y = A x with rows in parallel blocks, each summing over columns in order.
pub fn mat_vec(a: MatRef<'_, f64>, x: &[f64]) -> Vec<f64> {
    const BLOCK: usize = 256;
    let m = a.nrows();
    let blocks: Vec<Vec<f64>> = (0..m.div_ceil(BLOCK))
        .into_par_iter()
        .map(|b| {
            let r0 = b * BLOCK;
            let r1 = (r0 + BLOCK).min(m);
            let mut y = vec![0.0; r1 - r0];
            for (k, xk) in x.iter().enumerate() {
                let c = &a.col(k).try_as_col_major().expect("column-major matrix").as_slice()[r0..r1];
                for (yi, ci) in y.iter_mut().zip(c) {
                    *yi += ci * xk;
                }
            }
            y
        })
        .collect();
    blocks.concat()
}

pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn avx_and_baseline_builds_give_the_same_bits() {
        // On a CPU without AVX (or with GAITLAB_SIMD=baseline) both sides are
        // the baseline build and this holds trivially.
        #[cfg(target_arch = "x86_64")]
        if std::env::var_os("GAITLAB_SIMD").is_none() {
            assert_eq!(
                avx_enabled(),
                std::arch::is_x86_feature_detected!("avx"),
                "the AVX build is taken where it can be"
            );
        }
        let n = 301;
        let mut l = random_spd(n, 11);
        chol_in_place(&mut l, "test").unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
        let b: Vec<f64> = (0..n * 3).map(|_| rng.random::<f64>() - 0.5).collect();
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<u64>>();
        let (mut x, mut y) = (b[..n].to_vec(), b[..n].to_vec());
        solve_lower(&l, &mut x);
        solve_lower_baseline(&l, &mut y);
        assert_eq!(bits(&x), bits(&y));
        // 9 right-hand sides: two full 4-wide vectors and a tail per row.
        let b9: Vec<f64> = (0..n * 9).map(|_| rng.random::<f64>() - 0.5).collect();
        let (mut x, mut y) = (b9.clone(), b9);
        solve_lower_rows(&l, &mut x, 9);
        solve_lower_rows_baseline(&l, &mut y, 9);
        assert_eq!(bits(&x), bits(&y));
        for len in [0, 7, 8, 9, 301] {
            assert_eq!(
                dot_lanes(&b[..len], &b[n..n + len]).to_bits(),
                dot_lanes_baseline(&b[..len], &b[n..n + len]).to_bits()
            );
        }
    }

    #[test]
    fn batched_lower_solves_equal_single_solves_bit_for_bit() {
        let a = random_spd(37, 5);
        let mut l = a.clone();
        chol_in_place(&mut l, "test").unwrap();
        // m = 1 is `solve_lower` itself; 2 and 5 take the row-wise loop.
        for m in [2, 5] {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
            let rhs: Vec<Vec<f64>> = (0..m).map(|_| (0..37).map(|_| rng.random::<f64>() - 0.5).collect()).collect();
            let mut rows = vec![0.0; 37 * m];
            for (k, r) in rhs.iter().enumerate() {
                for i in 0..37 {
                    rows[i * m + k] = r[i];
                }
            }
            solve_lower_rows(&l, &mut rows, m);
            for (k, r) in rhs.iter().enumerate() {
                let mut x = r.clone();
                solve_lower(&l, &mut x);
                let batched: Vec<f64> = (0..37).map(|i| rows[i * m + k]).collect();
                assert_eq!(batched, x, "right-hand side {k}");
                // And it is a solution: L x = b.
                let lx = &l * faer::Mat::from_fn(37, 1, |i, _| x[i]);
                assert!((0..37).all(|i| (lx[(i, 0)] - r[i]).abs() < 1e-9));
            }
        }
    }

    pub(crate) fn random_spd(n: usize, seed: u64) -> Mat<f64> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let g = Mat::<f64>::from_fn(n, n, |_, _| rng.random::<f64>() - 0.5);
        let mut a = &g * g.transpose();
        for i in 0..n {
            a[(i, i)] += 0.1;
        }
        a
    }

    #[test]
    fn dot_lanes_is_the_dot_product_in_a_fixed_order() {
        // Small integers: every partial sum is exact, so any order gives the
        // same value; lengths around the lane width cover the tail.
        for n in [0, 1, 7, 8, 9, 16, 31, 1000] {
            let a: Vec<f64> = (0..n).map(|i| ((i * 7) % 11) as f64 - 5.0).collect();
            let b: Vec<f64> = (0..n).map(|i| ((i * 3) % 13) as f64 - 6.0).collect();
            assert_eq!(dot_lanes(&a, &b), dot(&a, &b), "n = {n}");
        }
        // Random values: the running sum's value up to rounding, and the
        // same bits when reached through mat_t_vec.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let a: Vec<f64> = (0..1003).map(|_| rng.random::<f64>() - 0.5).collect();
        let b: Vec<f64> = (0..1003).map(|_| rng.random::<f64>() - 0.5).collect();
        let (x, y) = (dot_lanes(&a, &b), dot(&a, &b));
        assert!((x - y).abs() < 1e-12 * a.iter().zip(&b).map(|(p, q)| (p * q).abs()).sum::<f64>());
        let m = mat_t_vec(Mat::from_fn(1003, 1, |i, _| a[i]).as_ref(), &b);
        assert_eq!(m[0].to_bits(), x.to_bits());
    }

    #[test]
    fn cholesky_solves_and_inverse() {
        for (n, seed) in [(1, 1), (5, 2), (40, 3), (130, 4)] {
            let a = random_spd(n, seed);
            let mut l = a.clone();
            let jitter = chol_in_place(&mut l, "test").unwrap();
            assert_eq!(jitter, 0.0);
            let b: Vec<f64> = (0..n).map(|i| (i as f64).cos()).collect();
            let mut x = b.clone();
            solve_lower(&l, &mut x);
            solve_lower_t(&l, &mut x);
            let ax = mat_vec(a.as_ref(), &x);
            let tol = 1e-10 * n as f64;
            for i in 0..n {
                assert!((ax[i] - b[i]).abs() < tol, "n={n}");
            }
            let inv = inverse_from_chol(&l);
            let prod = &inv * &a;
            for i in 0..n {
                for j in 0..n {
                    let want = if i == j { 1.0 } else { 0.0 };
                    assert!((prod[(i, j)] - want).abs() < 1e-8 * n as f64);
                }
            }
            let (y1, y2) = (mat_vec(a.as_ref(), &b), mat_t_vec(a.as_ref(), &b));
            for i in 0..n {
                assert!((y1[i] - y2[i]).abs() < 1e-12 * n as f64, "symmetric A: A x = Aᵀ x");
            }
        }
    }

    #[test]
    fn faer_results_do_not_depend_on_parallelism() {
        // Large enough for faer's blocked, parallel code paths (block 128, recursion 64).
        let n = 300;
        let a = random_spd(n, 9);
        let run = |p: Par| {
            let mut l = a.clone();
            let mut mem = MemBuffer::new(llt::factor::cholesky_in_place_scratch::<f64>(n, p, Default::default()));
            llt::factor::cholesky_in_place(
                l.as_mut(),
                Default::default(),
                p,
                MemStack::new(&mut mem),
                Default::default(),
            )
            .unwrap();
            let mut li = Mat::<f64>::zeros(n, n);
            faer::linalg::triangular_inverse::invert_lower_triangular(li.as_mut(), l.as_ref(), p);
            let mut inv = Mat::<f64>::zeros(n, n);
            let mut mem = MemBuffer::new(llt::inverse::inverse_scratch::<f64>(n, p));
            llt::inverse::inverse(inv.as_mut(), l.as_ref(), p, MemStack::new(&mut mem));
            let mut b = Mat::<f64>::from_fn(n, 7, |i, j| ((i * 7 + j) as f64).sin());
            faer::linalg::triangular_solve::solve_lower_triangular_in_place(l.as_ref(), b.as_mut(), p);
            let bits = |m: &Mat<f64>| {
                (0..m.ncols()).flat_map(|j| m.col_as_slice(j).to_vec()).map(f64::to_bits).collect::<Vec<_>>()
            };
            (bits(&l), bits(&li), bits(&inv), bits(&b))
        };
        let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        assert!(run(Par::Seq) == pool.install(|| run(Par::rayon(0))), "faer differs between Par::Seq and rayon");
    }

    #[test]
    fn lower_triangle_products_ignore_the_upper_triangle() {
        let n = 300;
        let a = random_spd(n, 4);
        let mut l = a.clone();
        chol_in_place(&mut l, "a").unwrap();
        // The lower inverse: the same bits as the full one below the diagonal, the upper left alone.
        let full = inverse_from_chol_fast(&l);
        const UNTOUCHED: f64 = 1234.5;
        let mut scratch = Scratch { inverse: Some(Mat::from_fn(n, n, |_, _| UNTOUCHED)), ..Default::default() };
        let low = inverse_lower_from_chol_in(&l, &mut scratch);
        for j in 0..n {
            for i in 0..n {
                if i >= j {
                    assert_eq!(low[(i, j)].to_bits(), full[(i, j)].to_bits(), "({i}, {j})");
                } else {
                    assert_eq!(low[(i, j)], UNTOUCHED, "({i}, {j}) was written");
                }
            }
        }
        // A B from A's lower triangle, NaN above it, against the dense product; and the same
        // bits with one thread and with two.
        let b = Mat::<f64>::from_fn(n, 3, |i, j| ((i * 3 + j) as f64).cos());
        let mut lower = a.clone();
        for j in 1..n {
            lower.col_as_slice_mut(j)[..j].fill(f64::NAN);
        }
        let run = || sym_lower_mul(lower.as_ref(), b.as_ref());
        let got = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap().install(run);
        let want = &a * &b;
        for j in 0..3 {
            for i in 0..n {
                assert!((got[(i, j)] - want[(i, j)]).abs() < 1e-12 * (1.0 + want[(i, j)].abs()), "({i}, {j})");
            }
        }
        let two = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap().install(run);
        assert!((0..3).all(|j| (0..n).all(|i| got[(i, j)].to_bits() == two[(i, j)].to_bits())));
        // Scaling the lower triangle: S M S there, the upper untouched.
        let s: Vec<f64> = (0..n).map(|i| 0.5 + 0.001 * i as f64).collect();
        let mut m = Mat::from_fn(n, n, |i, j| if i >= j { a[(i, j)] } else { UNTOUCHED });
        let mut m_full = a.clone();
        scale_lower_rows_and_cols(&mut m, &s);
        scale_rows_and_cols(&mut m_full, &s);
        for j in 0..n {
            for i in 0..n {
                if i >= j {
                    assert_eq!(m[(i, j)].to_bits(), m_full[(i, j)].to_bits());
                } else {
                    assert_eq!(m[(i, j)], UNTOUCHED);
                }
            }
        }
    }

    #[test]
    fn chol_b_matches_chol_of_b_matrix_bit_for_bit() {
        for (n, seed, sval) in [(50, 5, 0.4), (200, 6, 0.5)] {
            let k = random_spd(n, seed);
            let s: Vec<f64> = (0..n).map(|i| sval + 0.01 * (i % 5) as f64).collect();
            let mut want = b_matrix(&k, &s, 0.0);
            let jw = chol_in_place(&mut want, "b").unwrap();
            let mut got = Mat::<f64>::from_fn(n, n, |_, _| f64::NAN);
            let jg = chol_b_in_place(&mut got, &k, &s, "b").unwrap();
            assert_eq!(jw.to_bits(), jg.to_bits());
            for j in 0..n {
                for i in 0..n {
                    assert_eq!(want[(i, j)].to_bits(), got[(i, j)].to_bits(), "({i}, {j})");
                }
            }
        }
        // B = I − (1 + 1e-9)·xxᵀ/‖x‖² has one eigenvalue −1e-9: the first attempts
        // fail and both retry with the same growing jitter (K need not be SPD here).
        let n = 6;
        let k = Mat::<f64>::from_fn(n, n, |i, j| -(1.0 + 1e-9) * ((i + 1) as f64 * (j + 1) as f64) / 91.0);
        let s = vec![1.0; n];
        let mut want = b_matrix(&k, &s, 0.0);
        let jw = chol_in_place(&mut want, "b");
        let mut got = Mat::<f64>::zeros(n, n);
        let jg = chol_b_in_place(&mut got, &k, &s, "b");
        match (jw, jg) {
            (Ok(a), Ok(b)) => {
                assert!(a > 0.0, "this B is indefinite and needs jitter");
                assert_eq!(a.to_bits(), b.to_bits());
                for j in 0..n {
                    for i in 0..n {
                        assert_eq!(want[(i, j)].to_bits(), got[(i, j)].to_bits());
                    }
                }
            }
            (a, b) => panic!("{a:?} vs {b:?}"),
        }
    }

    #[test]
    fn llt_solve_matches_the_scalar_solves() {
        for (n, seed) in [(1, 1), (7, 2), (300, 3)] {
            let a = random_spd(n, seed);
            let mut l = a.clone();
            chol_in_place(&mut l, "t").unwrap();
            let b: Vec<f64> = (0..n).map(|i| (i as f64 * 0.3).sin()).collect();
            let mut x1 = b.clone();
            solve_lower(&l, &mut x1);
            solve_lower_t(&l, &mut x1);
            let mut x2 = b.clone();
            solve_llt_vec(&l, &mut x2);
            let scale = x1.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            for i in 0..n {
                assert!((x1[i] - x2[i]).abs() <= 1e-10 * scale, "n={n} i={i}: {} vs {}", x1[i], x2[i]);
            }
        }
    }

    #[test]
    fn fast_inverse_matches_faer_inverse() {
        for (n, seed) in [(1, 1), (3, 2), (128, 3), (129, 4), (333, 6)] {
            let a = random_spd(n, seed);
            let mut l = a.clone();
            chol_in_place(&mut l, "t").unwrap();
            let (r1, r2) = (inverse_from_chol(&l), inverse_from_chol_fast(&l));
            let scale = (0..n).map(|i| r1[(i, i)].abs()).fold(0.0, f64::max);
            for j in 0..n {
                for i in 0..n {
                    assert!((r1[(i, j)] - r2[(i, j)]).abs() < 1e-11 * scale, "n={n} ({i}, {j})");
                    assert_eq!(r2[(i, j)], r2[(j, i)]);
                }
            }
        }
    }

    #[test]
    fn symmetrize_copies_lower_to_upper() {
        let n = 130;
        let mut a = Mat::<f64>::from_fn(n, n, |i, j| if i >= j { (i * n + j) as f64 } else { -1.0 });
        symmetrize_from_lower(&mut a);
        for j in 0..n {
            for i in 0..n {
                assert_eq!(a[(i, j)], (i.max(j) * n + i.min(j)) as f64);
            }
        }
    }

    #[test]
    fn singular_matrix_gets_reported_jitter() {
        // Rank one: x xᵀ.
        let n = 6;
        let a = Mat::<f64>::from_fn(n, n, |i, j| (i + 1) as f64 * (j + 1) as f64);
        let mut l = a.clone();
        let jitter = chol_in_place(&mut l, "rank one").unwrap();
        assert!(jitter > 0.0);
        // L Lᵀ reproduces A + jitter I.
        let mut lo = l.clone();
        for j in 0..n {
            for i in 0..j {
                lo[(i, j)] = 0.0;
            }
        }
        let r = &lo * lo.transpose();
        for i in 0..n {
            for j in 0..n {
                let want = a[(i, j)] + if i == j { jitter } else { 0.0 };
                assert!(
                    (r[(i, j)] - want).abs() < 1e-9 * 100.0,
                    "({i}, {j}): {} vs {want}, jitter {jitter}",
                    r[(i, j)]
                );
            }
        }
        // Not positive definite at all: an error, not a panic.
        let mut neg = Mat::<f64>::from_fn(3, 3, |i, j| if i == j { -1.0 } else { 0.0 });
        assert!(matches!(chol_in_place(&mut neg, "negative"), Err(GpError::NotPositiveDefinite { .. })));
    }
}
