//! The orthonormal DCT-II (SPEC section 2, step 3) and the high-frequency ratio (step 4).
//!
//! [`dct2_naive`] is the obviously correct sum over a window held as an `nalgebra` matrix;
//! [`high_ratio`] computes the same energies for a whole episode with the basis folded on its
//! symmetry and run as FIR filters along time over the padded velocity columns, and is tested
//! against the naive one.

use std::f64::consts::PI;

use nalgebra::{DMatrix, DMatrixView, DMatrixViewMut};

use crate::simd::{dispatch, MulAdd};
use crate::stop::{stopped, Stop};

/// `alpha_k` of the orthonormal DCT-II of length `w`.
fn alpha(k: usize, w: usize) -> f64 {
    if k == 0 {
        (1.0 / w as f64).sqrt()
    } else {
        (2.0 / w as f64).sqrt()
    }
}

/// Basis entry `alpha_k cos(pi (2n + 1) k / (2W))`.
pub fn basis(k: usize, n: usize, w: usize) -> f64 {
    alpha(k, w) * (PI * (2 * n + 1) as f64 * k as f64 / (2 * w) as f64).cos()
}

/// The W x W orthonormal DCT-II matrix: row k is basis vector k, so `dct2_matrix(w) * x`
/// transforms every column of a W x d window at once.
pub fn dct2_matrix(w: usize) -> DMatrix<f64> {
    DMatrix::from_fn(w, w, |k, n| basis(k, n, w))
}

/// The orthonormal DCT-II of every column of a W x d window, summed term by term.
///
/// Matches `scipy.fft.dct(x, type=2, norm="ortho", axis=0)`:
///
/// ```
/// use msk_core::dct::dct2_naive;
/// use nalgebra::DMatrix;
/// let x = DMatrix::from_column_slice(4, 1, &[1.0, 1.0, 1.0, 1.0]);
/// let c = dct2_naive(&x);
/// assert!((c[(0, 0)] - 2.0).abs() < 1e-12); // all energy in k = 0
/// assert!(c.rows(1, 3).iter().all(|v| v.abs() < 1e-12));
/// ```
pub fn dct2_naive(x: &DMatrix<f64>) -> DMatrix<f64> {
    let w = x.nrows();
    DMatrix::from_fn(w, x.ncols(), |k, c| {
        (0..w).map(|n| basis(k, n, w) * x[(n, c)]).sum::<f64>()
    })
}

/// First high-frequency index: `ceil(W / 2)`.
pub fn first_high(w: usize) -> usize {
    w.div_ceil(2)
}

/// The high half of the basis, folded on its symmetry: `cos` at `W-1-n` is `(-1)^k` times
/// `cos` at `n`, so coefficient k is a sum over `x_n + x_{W-1-n}` (k even) or
/// `x_n - x_{W-1-n}` (k odd), n < W/2, plus the middle sample for odd W and even k.
pub struct HighBasis {
    w: usize,
    /// True for windows past [`TABLE_MAX_WINDOW`]: no table, [`energies_unfolded`] instead.
    unfolded: bool,
    /// Row per high k, `fold` entries each: the basis at n = 0..fold.
    taps: Vec<f64>,
    /// The high k, in order.
    ks: Vec<usize>,
    /// Entries of the middle sample (odd W) per high k; zero for odd k.
    middle: Vec<f64>,
    /// Where [`uses_gemm`] (then `taps` and `middle` are empty): the taps of the even high k (a column each; the rows
    /// are n < W/2, then the middle sample for odd W) and of the odd high k (rows n < W/2),
    /// for the matrix-product kernel.
    even: DMatrix<f64>,
    odd: DMatrix<f64>,
}

impl HighBasis {
    /// The folded high half of the length-`w` basis (`w >= 2`); past
    /// [`TABLE_MAX_WINDOW`] no table, the unfolded path.
    pub fn new(w: usize) -> Self {
        if w > TABLE_MAX_WINDOW {
            return Self::unfolded(w);
        }
        let fold = w / 2;
        let ks: Vec<usize> = (first_high(w)..w).collect();
        if uses_gemm(w) {
            let pick = |parity: usize, rows: usize| {
                let cols: Vec<usize> = ks.iter().copied().filter(|k| k % 2 == parity).collect();
                DMatrix::from_fn(rows, cols.len(), |n, j| basis(cols[j], n, w))
            };
            return Self {
                w,
                unfolded: false,
                taps: Vec::new(),
                middle: Vec::new(),
                even: pick(0, fold + w % 2),
                odd: pick(1, fold),
                ks,
            };
        }
        let taps = ks
            .iter()
            .flat_map(|&k| (0..fold).map(move |n| basis(k, n, w)))
            .collect();
        let middle = ks
            .iter()
            .map(|&k| {
                if w % 2 == 1 && k % 2 == 0 {
                    basis(k, fold, w)
                } else {
                    0.0
                }
            })
            .collect();
        Self {
            w,
            unfolded: false,
            taps,
            ks,
            middle,
            even: DMatrix::zeros(0, 0),
            odd: DMatrix::zeros(0, 0),
        }
    }

    /// The length-`w` basis without its table: [`energies_unfolded`], whatever the window
    /// (what windows past [`TABLE_MAX_WINDOW`] get; public so that tests can run it on
    /// short windows too).
    pub fn unfolded(w: usize) -> Self {
        Self {
            w,
            unfolded: true,
            taps: Vec::new(),
            ks: Vec::new(),
            middle: Vec::new(),
            even: DMatrix::zeros(0, 0),
            odd: DMatrix::zeros(0, 0),
        }
    }

    /// Window size.
    pub fn window(&self) -> usize {
        self.w
    }

    /// Values the tables hold.
    pub fn values(&self) -> usize {
        self.taps.len() + self.middle.len() + self.even.len() + self.odd.len()
    }
}

/// The longest window whose folded basis is tabulated: (W/2)^2 values, 32 MiB here. Longer
/// windows take [`energies_unfolded`], whose memory does not grow with W.
pub const TABLE_MAX_WINDOW: usize = 4096;

/// `cos(pi * num / den)`, the argument reduced exactly (mod 2 den) first.
fn cos_pi(num: u128, den: u128) -> f64 {
    (PI * (num % (2 * den)) as f64 / den as f64).cos()
}

/// `sin(pi * num / den)`, the argument reduced exactly (mod 2 den) first.
fn sin_pi(num: u128, den: u128) -> f64 {
    (PI * (num % (2 * den)) as f64 / den as f64).sin()
}

/// Frames between two looks of [`energies_unfolded`]'s sums of squares at the stop flag
/// (each frame sums up to T values).
const STOP_FRAMES: usize = 256;

/// Values per matrix of [`energies_unfolded`]: its basis table and its blocks of samples
/// hold about this many values each.
pub const UNFOLDED_BUDGET: usize = 1 << 20;

/// High-band and total energy of every window, for any W, in memory that does not grow
/// with W. The window of t holds at most T distinct samples: clamping repeats `v[0] = 0`
/// (adding nothing) at the front and `v[T-1]` at the back, so `c_k(t)` is a sum over the
/// samples `v[j]`, `0 < j < T-1`, inside the window, plus `v[T-1]` times the sum of the
/// basis over the back block, `sum_{n=p}^{W-1} cos((2n+1) pi k / 2W) =
/// -sin(pi k p / W) / (2 sin(pi k / 2W))` (as `sin(pi k) = 0`). The sums over the samples
/// are matrix products: per block of frames, the samples each frame's window holds, by n
/// (a b x L matrix), times the basis at those n for a block of k (L x kb), the basis taken
/// only at the at most 2T - 3 n that any window gives a middle sample. Time
/// O(T min(T, W) W d).
pub fn energies_unfolded(
    w: usize,
    vel: &[f64],
    t_len: usize,
    high: &mut [f64],
    total: &mut [f64],
    s: &mut Scratch,
) {
    energies_unfolded_in(w, vel, t_len, high, total, s, UNFOLDED_BUDGET);
}

/// [`energies_unfolded`] with matrices of about `budget` values (tests take small ones, to
/// run many blocks).
#[doc(hidden)]
pub fn energies_unfolded_in(
    w: usize,
    vel: &[f64],
    t_len: usize,
    high: &mut [f64],
    total: &mut [f64],
    s: &mut Scratch,
    budget: usize,
) {
    high.fill(0.0);
    total.fill(0.0);
    if t_len == 0 {
        return;
    }
    let front = w / 2;
    let last = t_len - 1;
    // Window t: middle samples j in lo(t)..=hi(t); sample T-1 first at n = p(t), if < W.
    let lo = |t: usize| t.saturating_sub(front).max(1);
    let hi = |t: usize| (t + (w - 1 - front)).min(last.saturating_sub(1));
    let p = |t: usize| last - t + front;
    let stop = s.stop.clone();
    for col in vel.chunks_exact(t_len) {
        let end = col[last] * col[last];
        for (t, e) in total.iter_mut().enumerate() {
            if t % STOP_FRAMES == 0 && stopped(stop.as_ref()) {
                return;
            }
            let mut sum = 0.0;
            for &x in col.get(lo(t)..=hi(t)).unwrap_or(&[]) {
                sum += x * x;
            }
            if p(t) < w {
                sum += (w - p(t)) as f64 * end;
            }
            *e += sum;
        }
    }
    let first = first_high(w);
    let nk = w - first;
    // The n at which some window holds a middle sample j = n + t - front, 0 < j < T-1.
    let middle = last >= 2;
    let n_min = (front + 1).saturating_sub(last);
    let n_max = (front + last - 1).min(w - 1);
    let rows = if middle { n_max + 1 - n_min } else { 0 };
    let kb = (budget / rows.max(1)).clamp(1, nk);
    let span = rows.min(t_len + 64).max(1);
    let block = (budget / span.max(kb)).clamp(16, GENERAL_BLOCK);
    let mut table = DMatrix::<f64>::zeros(rows, kb);
    let back = &mut s.diff;
    let samples = &mut s.pad;
    let coefficients = &mut s.acc;
    let (w2, w1) = (2 * w as u128, w as u128);
    let mut k0 = first;
    while k0 < w {
        let group = k0..(k0 + kb).min(w);
        let cols = group.len();
        for (c, k) in group.clone().enumerate() {
            let (a, kk) = (alpha(k, w), k as u128);
            for r in 0..rows {
                table[(r, c)] = a * cos_pi((2 * (n_min + r) as u128 + 1) * kk, w2);
            }
        }
        let mut t0 = 0;
        while t0 < t_len {
            if stopped(stop.as_ref()) {
                return;
            }
            let b = (t_len - t0).min(block);
            // The back block's sum of the basis, per k of the group and frame of the block.
            back.clear();
            back.resize(b * cols, 0.0);
            for (k, out) in group.clone().zip(back.chunks_exact_mut(b)) {
                let (a, kk) = (alpha(k, w), k as u128);
                let half = 2.0 * sin_pi(kk, w2);
                for (t, x) in (t0..t0 + b).zip(out.iter_mut()) {
                    if p(t) < w {
                        *x = -a * sin_pi(kk * p(t) as u128, w1) / half;
                    }
                }
            }
            // The n of this block's windows' middle samples: n_lo..=n_hi.
            let n_lo = (front + 1).saturating_sub(t0 + b - 1).max(n_min);
            let n_hi = (front + last - 1).saturating_sub(t0).min(n_max);
            for col in vel.chunks_exact(t_len) {
                let end = col[last];
                coefficients.clear();
                coefficients.resize(b * cols, 0.0);
                for (o, &x) in coefficients.iter_mut().zip(back.iter()) {
                    *o = end * x;
                }
                if middle && n_lo <= n_hi {
                    let len = n_hi + 1 - n_lo;
                    samples.clear();
                    samples.resize(b * len, 0.0);
                    for (m, y) in samples.chunks_exact_mut(b).enumerate() {
                        // Row t holds v[j], j = n_lo + m + t0 + t - front, where 0 < j < T-1.
                        let j0 = (n_lo + m + t0) as isize - front as isize;
                        for (t, v) in y.iter_mut().enumerate() {
                            let j = j0 + t as isize;
                            if j >= 1 && j < last as isize {
                                *v = col[j as usize];
                            }
                        }
                    }
                    let y = DMatrixView::from_slice(&samples[..b * len], b, len);
                    let basis = table.view((n_lo - n_min, 0), (len, cols));
                    DMatrixViewMut::from_slice(&mut coefficients[..b * cols], b, cols)
                        .gemm(1.0, &y, &basis, 1.0);
                }
                for c in coefficients.chunks_exact(b) {
                    for (h, &x) in high[t0..t0 + b].iter_mut().zip(c) {
                        *h += x * x;
                    }
                }
            }
            t0 += b;
        }
        k0 = group.end;
    }
}

/// Reusable buffers of one worker, so that an episode allocates nothing once warm.
#[derive(Default)]
pub struct Scratch {
    pub(crate) pad: Vec<f64>,
    pub(crate) sum: Vec<f64>,
    pub(crate) diff: Vec<f64>,
    pub(crate) acc: Vec<f64>,
    pub(crate) sq: Vec<f64>,
    pub(crate) col: Vec<f64>,
    /// The batch's stop flag, which the kernels whose time grows with W look at between
    /// blocks of frames (what they leave in their outputs then is never returned).
    pub(crate) stop: Option<Stop>,
}

impl Scratch {
    /// Buffers whose kernels leave off once `stop` is set (see [`Stop`]).
    pub fn stopping(stop: Stop) -> Self {
        Self {
            stop: Some(stop),
            ..Self::default()
        }
    }
}

/// `out[i] = x[clamp(i - front, 0, T-1)]` for i in 0..T+W-1: the windows of step 2 become
/// the contiguous slices `out[t..t+W]`.
pub(crate) fn pad_clamped(x: &[f64], w: usize, out: &mut Vec<f64>) {
    let front = w / 2;
    let back = w - 1 - front;
    out.clear();
    if let (Some(&first), Some(&last)) = (x.first(), x.last()) {
        out.extend(std::iter::repeat_n(first, front));
        out.extend_from_slice(x);
        out.extend(std::iter::repeat_n(last, back));
    }
}

/// Frames per pass of the general kernel: its coefficients of every high k for this many
/// frames are held at once, so memory stays bounded however long the episode.
const GENERAL_BLOCK: usize = 1024;

/// Adds the high-band energy of one padded column to `high` (length T), in blocks of
/// [`GENERAL_BLOCK`] frames (each frame's operations, and so its bits, do not depend on the
/// block).
#[inline(always)]
fn add_high_energy<M: MulAdd>(
    hb: &HighBasis,
    pad: &[f64],
    high: &mut [f64],
    sum: &mut Vec<f64>,
    diff: &mut Vec<f64>,
    acc: &mut Vec<f64>,
) {
    let w = hb.w;
    let mut t0 = 0;
    while t0 < high.len() {
        let t1 = (t0 + GENERAL_BLOCK).min(high.len());
        add_high_energy_block::<M>(hb, &pad[t0..t1 + w - 1], &mut high[t0..t1], sum, diff, acc);
        t0 = t1;
    }
}

/// The folded pair at `n` of every frame's window (as many frames as `sum` is long):
/// `sum[t] = pad[t + n] + pad[t + W-1-n]`, `diff[t] = pad[t + n] - pad[t + W-1-n]`.
#[inline(always)]
fn fold_pair(pad: &[f64], w: usize, n: usize, sum: &mut [f64], diff: &mut [f64]) {
    let lo = &pad[n..n + sum.len()];
    let hi = &pad[w - 1 - n..w - 1 - n + sum.len()];
    for ((s, d), (&a, &b)) in sum.iter_mut().zip(diff.iter_mut()).zip(lo.iter().zip(hi)) {
        *s = a + b;
        *d = a - b;
    }
}

/// [`add_high_energy`] of one block: `pad` holds the block's frames and the W - 1 after.
#[inline(always)]
fn add_high_energy_block<M: MulAdd>(
    hb: &HighBasis,
    pad: &[f64],
    high: &mut [f64],
    sum: &mut Vec<f64>,
    diff: &mut Vec<f64>,
    acc: &mut Vec<f64>,
) {
    let t_len = high.len();
    let w = hb.w;
    let fold = w / 2;
    let nk = hb.ks.len();
    acc.clear();
    acc.resize(nk * t_len, 0.0);
    sum.resize(t_len, 0.0);
    diff.resize(t_len, 0.0);
    for n in 0..fold {
        fold_pair(pad, w, n, sum, diff);
        for (j, (&k, row)) in hb.ks.iter().zip(acc.chunks_exact_mut(t_len)).enumerate() {
            let tap = hb.taps[j * fold + n];
            let src = if k % 2 == 0 { &sum[..] } else { &diff[..] };
            for (a, &x) in row.iter_mut().zip(src) {
                *a = M::madd(tap, x, *a);
            }
        }
    }
    if w % 2 == 1 {
        let mid = &pad[fold..fold + t_len];
        for (&m, row) in hb.middle.iter().zip(acc.chunks_exact_mut(t_len)) {
            if m != 0.0 {
                for (a, &x) in row.iter_mut().zip(mid) {
                    *a = M::madd(m, x, *a);
                }
            }
        }
    }
    for row in acc.chunks_exact(t_len) {
        for (h, &c) in high.iter_mut().zip(row) {
            *h = M::madd(c, c, *h);
        }
    }
}

/// The shortest window whose energies are found by matrix
/// products (`matrixmultiply`'s kernels, through nalgebra): shorter ones take the FIR loop.
pub const GEMM_MIN_WINDOW: usize = 20;

/// True where the tabulated windows take [`add_high_energy_gemm`]: from
/// [`GEMM_MIN_WINDOW`] on (a register-blocked loop at W = 32 spilled its 16 coefficient
/// rows and ran 3x slower than the products).
fn uses_gemm(w: usize) -> bool {
    w >= GEMM_MIN_WINDOW
}

/// Frames per block of the matrix-product kernel: at most about 2^20 values per matrix.
fn gemm_block(w: usize) -> usize {
    ((1 << 21) / w).clamp(64, GENERAL_BLOCK)
}

/// [`add_high_energy`] by matrix products, for windows from [`GEMM_MIN_WINDOW`] on: per
/// block of frames, the folded sums (and the middle sample) times the even taps and the
/// folded differences times the odd taps give every high coefficient of every frame.
#[inline(always)]
fn add_high_energy_gemm<M: MulAdd>(
    hb: &HighBasis,
    pad: &[f64],
    high: &mut [f64],
    sum: &mut Vec<f64>,
    diff: &mut Vec<f64>,
    acc: &mut Vec<f64>,
    stop: Option<&Stop>,
) {
    let w = hb.w;
    let fold = w / 2;
    let (rows, n_even, n_odd) = (hb.even.nrows(), hb.even.ncols(), hb.odd.ncols());
    let block = gemm_block(w);
    let mut t0 = 0;
    while t0 < high.len() && !stopped(stop) {
        let b = (high.len() - t0).min(block);
        sum.resize(b * rows, 0.0);
        diff.resize(b * fold, 0.0);
        acc.resize(b * (n_even + n_odd), 0.0);
        for n in 0..fold {
            let (s, d) = (&mut sum[n * b..(n + 1) * b], &mut diff[n * b..(n + 1) * b]);
            fold_pair(&pad[t0..], w, n, s, d);
        }
        if rows > fold {
            sum[fold * b..(fold + 1) * b].copy_from_slice(&pad[t0 + fold..t0 + fold + b]);
        }
        let (even, odd) = acc[..b * (n_even + n_odd)].split_at_mut(b * n_even);
        let sums = DMatrixView::from_slice(&sum[..b * rows], b, rows);
        DMatrixViewMut::from_slice(even, b, n_even).gemm(1.0, &sums, &hb.even, 0.0);
        let diffs = DMatrixView::from_slice(&diff[..b * fold], b, fold);
        DMatrixViewMut::from_slice(odd, b, n_odd).gemm(1.0, &diffs, &hb.odd, 0.0);
        let out = &mut high[t0..t0 + b];
        for coefficients in acc[..b * (n_even + n_odd)].chunks_exact(b) {
            for (h, &c) in out.iter_mut().zip(coefficients) {
                *h = M::madd(c, c, *h);
            }
        }
        t0 += b;
    }
}

/// Frames per register block of the fixed-window kernels: one AVX2 register of f64.
const LANES: usize = 4;

/// Adds the high-band energy of frames `t0..t0+L` for an even window of `2 * FOLD` frames,
/// keeping the `FOLD` coefficients of each frame in registers across the folds.
#[inline(always)]
fn high_block<M: MulAdd, const FOLD: usize, const L: usize>(
    taps: &[[f64; FOLD]; FOLD],
    pad: &[f64],
    t0: usize,
    high: &mut [f64],
) {
    let w = 2 * FOLD;
    let mut acc = [[0.0_f64; L]; FOLD];
    for n in 0..FOLD {
        let lo = &pad[t0 + n..t0 + n + L];
        let hi = &pad[t0 + w - 1 - n..t0 + w - 1 - n + L];
        let mut sum = [0.0_f64; L];
        let mut diff = [0.0_f64; L];
        for l in 0..L {
            sum[l] = lo[l] + hi[l];
            diff[l] = lo[l] - hi[l];
        }
        for (j, a) in acc.iter_mut().enumerate() {
            let tap = taps[j][n];
            // High k = FOLD + j: even k takes the sums, odd k the differences.
            let src = if (FOLD + j).is_multiple_of(2) {
                &sum
            } else {
                &diff
            };
            for l in 0..L {
                a[l] = M::madd(tap, src[l], a[l]);
            }
        }
    }
    // The squares summed in pairs, then as a tree: a short dependency chain.
    let out = &mut high[t0..t0 + L];
    for l in 0..L {
        let mut part = [0.0_f64; FOLD];
        for (p, pair) in part.iter_mut().zip(acc.chunks(2)) {
            *p = match pair {
                [a, b] => M::madd(b[l], b[l], a[l] * a[l]),
                [a] => a[l] * a[l],
                _ => 0.0,
            };
        }
        let mut n = FOLD.div_ceil(2);
        while n > 1 {
            let half = n.div_ceil(2);
            for i in 0..n / 2 {
                part[i] += part[i + half];
            }
            n = half;
        }
        out[l] += part[0];
    }
}

/// [`add_high_energy`] for an even window of `2 * FOLD` frames, register-blocked.
#[inline(always)]
fn add_high_energy_fixed<M: MulAdd, const FOLD: usize>(
    taps: &[[f64; FOLD]; FOLD],
    pad: &[f64],
    high: &mut [f64],
) {
    let t_len = high.len();
    let mut t0 = 0;
    if M::WIDE {
        while t0 + 2 * LANES <= t_len {
            high_block::<M, FOLD, { 2 * LANES }>(taps, pad, t0, high);
            t0 += 2 * LANES;
        }
    }
    while t0 + LANES <= t_len {
        high_block::<M, FOLD, LANES>(taps, pad, t0, high);
        t0 += LANES;
    }
    for t in t0..t_len {
        high_block::<M, FOLD, 1>(taps, pad, t, high);
    }
}

/// The taps of the W = 16 kernel, folded twice (see [`high_block16`]).
struct Taps16 {
    /// k = 9, 11, 13, 15 over the differences `d_n`, n < 8.
    odd: [[f64; 8]; 4],
    /// k = 12 over `u_n`, k = 10 and 14 over `w_n`, n < 4.
    k12: [f64; 4],
    twice: [[f64; 4]; 2],
    /// k = 8 at n = 0: its taps over `u_n` are this times +1, -1, -1, +1 (cos(pi/4) times
    /// the signs of cos(pi (2n+1) / 4)).
    k8: f64,
}

impl Taps16 {
    fn new() -> Self {
        let b = |k: usize, n: usize| basis(k, n, 16);
        Self {
            odd: [9, 11, 13, 15].map(|k| std::array::from_fn(|n| b(k, n))),
            k12: std::array::from_fn(|n| b(12, n)),
            twice: [10, 14].map(|k| std::array::from_fn(|n| b(k, n))),
            k8: b(8, 0),
        }
    }
}

/// The high-band energy of frames `t0..t0+L` for W = 16, added to `high`. The basis is
/// folded on its symmetries twice: `s_n, d_n = v_n +- v_{15-n}` (odd k take `d`, even k
/// `s`), then `u_n, w_n = s_n +- s_{7-n}`, n < 4 (k = 8 and 12 take `u`, k = 10 and 14 `w`),
/// and k = 8, whose taps are one value up to sign, is a sum times one product: 53 products
/// for the 8 high coefficients and their squares, against 72 folded once.
#[inline(always)]
fn high_block16<M: MulAdd, const L: usize>(
    taps: &Taps16,
    pad: &[f64],
    t0: usize,
    high: &mut [f64],
) {
    let x = &pad[t0..t0 + 15 + L];
    let mut odd = [[0.0_f64; L]; 4];
    let mut twice = [[0.0_f64; L]; 2];
    let mut k12 = [0.0_f64; L];
    let mut k8 = [0.0_f64; L];
    for n in 0..4 {
        let (v0, v15) = (&x[n..n + L], &x[15 - n..15 - n + L]);
        let (v7, v8) = (&x[7 - n..7 - n + L], &x[8 + n..8 + n + L]);
        let mut u = [0.0_f64; L];
        let mut w = [0.0_f64; L];
        let mut d = [0.0_f64; L];
        let mut d7 = [0.0_f64; L];
        for l in 0..L {
            let (s, s7) = (v0[l] + v15[l], v7[l] + v8[l]);
            d[l] = v0[l] - v15[l];
            d7[l] = v7[l] - v8[l];
            u[l] = s + s7;
            w[l] = s - s7;
        }
        for (a, row) in odd.iter_mut().zip(&taps.odd) {
            for l in 0..L {
                a[l] = M::madd(d7[l], row[7 - n], M::madd(d[l], row[n], a[l]));
            }
        }
        for (a, row) in twice.iter_mut().zip(&taps.twice) {
            for l in 0..L {
                a[l] = M::madd(w[l], row[n], a[l]);
            }
        }
        for l in 0..L {
            k12[l] = M::madd(u[l], taps.k12[n], k12[l]);
            k8[l] = if n == 0 || n == 3 {
                k8[l] + u[l]
            } else {
                k8[l] - u[l]
            };
        }
    }
    let out = &mut high[t0..t0 + L];
    for l in 0..L {
        let x8 = taps.k8 * k8[l];
        // The squares in k order, summed in pairs, then as a tree: a short dependency chain.
        let p0 = M::madd(odd[0][l], odd[0][l], x8 * x8);
        let p1 = M::madd(odd[1][l], odd[1][l], twice[0][l] * twice[0][l]);
        let p2 = M::madd(odd[2][l], odd[2][l], k12[l] * k12[l]);
        let p3 = M::madd(odd[3][l], odd[3][l], twice[1][l] * twice[1][l]);
        out[l] += (p0 + p2) + (p1 + p3);
    }
}

/// [`high_block16`] over every frame of one padded column.
#[inline(always)]
fn add_high_energy16<M: MulAdd>(taps: &Taps16, pad: &[f64], high: &mut [f64]) {
    let t_len = high.len();
    let mut t0 = 0;
    if M::WIDE {
        while t0 + 2 * LANES <= t_len {
            high_block16::<M, { 2 * LANES }>(taps, pad, t0, high);
            t0 += 2 * LANES;
        }
    }
    while t0 + LANES <= t_len {
        high_block16::<M, LANES>(taps, pad, t0, high);
        t0 += LANES;
    }
    for t in t0..t_len {
        high_block16::<M, 1>(taps, pad, t, high);
    }
}

/// The folded taps of an even window of `2 * FOLD` frames as a fixed-size table: row j is
/// high k = FOLD + j at n < FOLD. Built where it is used, from constants the compiler folds
/// (as [`Taps16`]).
#[inline(always)]
fn fixed_taps<const FOLD: usize>() -> [[f64; FOLD]; FOLD] {
    std::array::from_fn(|j| std::array::from_fn(|n| basis(FOLD + j, n, 2 * FOLD)))
}

/// The high-band energy of every column: the register-blocked kernel for the common even
/// windows, the general loop for the rest.
#[inline(always)]
fn add_high_energy_columns<M: MulAdd>(
    hb: &HighBasis,
    vel: &[f64],
    t_len: usize,
    high: &mut [f64],
    s: &mut Scratch,
) {
    macro_rules! fixed {
        ($fold:literal) => {{
            let taps = fixed_taps::<$fold>();
            for col in vel.chunks_exact(t_len) {
                pad_clamped(col, hb.w, &mut s.pad);
                add_sq::<M>(&s.pad, &mut s.sq);
                add_high_energy_fixed::<M, $fold>(&taps, &s.pad, high);
            }
        }};
    }
    match hb.w {
        8 => fixed!(4),
        16 => {
            // Built here rather than kept in `hb`: its entries are cosines of constants, which
            // the compiler folds, so the kernel multiplies by constants (7% faster than taps
            // read through `hb`).
            let taps = Taps16::new();
            for col in vel.chunks_exact(t_len) {
                pad_clamped(col, hb.w, &mut s.pad);
                add_sq::<M>(&s.pad, &mut s.sq);
                add_high_energy16::<M>(&taps, &s.pad, high);
            }
        }
        _ => {
            for col in vel.chunks_exact(t_len) {
                pad_clamped(col, hb.w, &mut s.pad);
                add_sq::<M>(&s.pad, &mut s.sq);
                if uses_gemm(hb.w) {
                    add_high_energy_gemm::<M>(
                        hb,
                        &s.pad,
                        high,
                        &mut s.sum,
                        &mut s.diff,
                        &mut s.acc,
                        s.stop.as_ref(),
                    );
                } else {
                    add_high_energy::<M>(hb, &s.pad, high, &mut s.sum, &mut s.diff, &mut s.acc);
                }
            }
        }
    }
}

/// `sq[i] += pad[i]^2`.
#[inline(always)]
fn add_sq<M: MulAdd>(pad: &[f64], sq: &mut [f64]) {
    for (q, &x) in sq.iter_mut().zip(pad) {
        *q = M::madd(x, x, *q);
    }
}

/// The window sums of `sq` (length T+W-1): `total[t] = sum_{n<W} sq[t+n]`.
#[inline(always)]
fn window_sums<M: MulAdd>(sq: &[f64], w: usize, total: &mut [f64]) {
    let t_len = total.len();
    total.fill(0.0);
    for n in 0..w {
        for (o, &x) in total.iter_mut().zip(&sq[n..n + t_len]) {
            *o += x;
        }
    }
}

/// High-band energy and total energy of every window of an episode, from its velocity
/// columns (`cols` columns of `t_len` frames each, column-major).
#[inline(always)]
fn energies<M: MulAdd>(
    hb: &HighBasis,
    vel: &[f64],
    t_len: usize,
    high: &mut [f64],
    total: &mut [f64],
    s: &mut Scratch,
) {
    high.fill(0.0);
    s.sq.clear();
    s.sq.resize(t_len + hb.w - 1, 0.0);
    add_high_energy_columns::<M>(hb, vel, t_len, high, s);
    window_sums::<M>(&s.sq, hb.w, total);
}

dispatch!(fn energies_dispatch(
    hb: &HighBasis,
    vel: &[f64],
    t_len: usize,
    high: &mut [f64],
    total: &mut [f64],
    s: &mut Scratch,
) => energies);

/// `r[t] = high[t] / total[t]` of step 4 from velocity columns (column-major, `t_len` frames
/// each), written into `ratio` (length `t_len`), with the spec's two zero rules.
pub fn high_ratio_from_velocity(
    hb: &HighBasis,
    vel: &[f64],
    t_len: usize,
    ratio: &mut [f64],
    s: &mut Scratch,
) {
    if t_len == 0 {
        return;
    }
    if vel.iter().all(|&x| x == 0.0) {
        // Every window's energy is 0, so r = 0 everywhere (step 4): no DCT to run, however
        // long the window (T = 1 at W = 10^9 took seconds of sums of zeros).
        ratio.fill(0.0);
        return;
    }
    let mut total = std::mem::take(&mut s.col);
    total.resize(t_len, 0.0);
    if hb.unfolded {
        energies_unfolded(hb.w, vel, t_len, ratio, &mut total, s);
    } else {
        energies_dispatch(hb, vel, t_len, ratio, &mut total, s);
    }
    ratio_of_energies_dispatch(ratio, &total);
    s.col = total;
}

/// `ratio[t] = high[t] / total[t]` in place (`ratio` holds `high`), with step 4's two zero
/// rules.
#[inline(always)]
fn ratio_of_energies<M: MulAdd>(ratio: &mut [f64], total: &[f64]) {
    let max_total = total.iter().copied().fold(0.0_f64, f64::max);
    let floor = 1e-12 * max_total;
    for (r, &tot) in ratio.iter_mut().zip(total) {
        let v = if max_total > 0.0 && tot > floor {
            *r / tot
        } else {
            0.0
        };
        *r = if v <= 1e-12 { 0.0 } else { v };
    }
}

dispatch!(fn ratio_of_energies_dispatch(ratio: &mut [f64], total: &[f64]) => ratio_of_energies);

/// The same ratio summed window by window with [`dct2_naive`]; slow, for tests.
pub fn high_ratio_naive(vel_rows: &DMatrix<f64>, w: usize) -> Vec<f64> {
    // `vel_rows` is T x d (one frame a row).
    let t_len = vel_rows.nrows();
    if t_len == 0 {
        return Vec::new();
    }
    let half = first_high(w);
    let mut high = vec![0.0; t_len];
    let mut total = vec![0.0; t_len];
    for t in 0..t_len {
        let window = DMatrix::from_fn(w, vel_rows.ncols(), |n, c| {
            let j = (t + n).saturating_sub(w / 2).min(t_len - 1);
            vel_rows[(j, c)]
        });
        let coef = dct2_naive(&window);
        for k in 0..w {
            let e = coef.row(k).norm_squared();
            total[t] += e;
            if k >= half {
                high[t] += e;
            }
        }
    }
    let max_total = total.iter().copied().fold(0.0_f64, f64::max);
    high.iter()
        .zip(&total)
        .map(|(&h, &tot)| {
            let v = if max_total > 0.0 && tot > 1e-12 * max_total {
                h / tot
            } else {
                0.0
            };
            if v <= 1e-12 {
                0.0
            } else {
                v
            }
        })
        .collect()
}
