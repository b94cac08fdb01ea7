//! Per-frame signals of SPEC section 2: velocities (step 1), speeds, the bend score (step 6).

use crate::dct::{Scratch, TABLE_MAX_WINDOW};
use crate::signal::Signal;
use crate::simd::{dispatch, MulAdd};
use crate::stop::{stopped, Stop};

/// Step 1 as columns: `v[0] = 0`, `v[t] = a[t] - a[t-1]`, column c at `[c*T, (c+1)*T)`.
pub fn velocities(a: &Signal<'_>, out: &mut Vec<f64>) {
    out.clear();
    out.resize(a.rows() * a.cols(), 0.0);
    a.velocity_columns_into(out);
}

/// `speed[t] = ||x[t] - x[t-1]||` for t >= 1 and `speed[0] = 0`, from difference columns
/// (the velocities of x, column-major, `t_len` frames each).
pub fn speeds(diffs: &[f64], t_len: usize, out: &mut Vec<f64>) {
    out.clear();
    out.resize(t_len, 0.0);
    if t_len == 0 {
        return;
    }
    speeds_dispatch(diffs, t_len, out);
}

/// [`speeds`] into `out` (T zeros), built for each instruction set (its sums are separate
/// multiplies and adds in every build, as they always were).
#[inline(always)]
fn speeds_of<M: MulAdd>(diffs: &[f64], t_len: usize, out: &mut [f64]) {
    for col in diffs.chunks_exact(t_len) {
        for (o, &d) in out.iter_mut().zip(col) {
            *o += d * d;
        }
    }
    for o in out.iter_mut() {
        *o = o.sqrt();
    }
}

dispatch!(fn speeds_dispatch(diffs: &[f64], t_len: usize, out: &mut [f64]) => speeds_of);

/// Frames per register block of the fixed-width deviation kernel.
const LANES: usize = 4;

/// Deviation sums of frames `t0..t0+L` for positions of `D` columns: the window's first
/// position and chord stay in registers while n runs over the window.
#[inline(always)]
fn deviation_block<M: MulAdd, const D: usize, const L: usize>(
    pad: &[f64],
    plen: usize,
    fracs: &[f64],
    t0: usize,
    dev: &mut [f64],
) {
    let w = fracs.len();
    let mut p0 = [[0.0_f64; L]; D];
    let mut chord = [[0.0_f64; L]; D];
    for (c, col) in pad.chunks_exact(plen).take(D).enumerate() {
        let a = &col[t0..t0 + L];
        let b = &col[t0 + w - 1..t0 + w - 1 + L];
        for l in 0..L {
            p0[c][l] = a[l];
            chord[c][l] = b[l] - a[l];
        }
    }
    let mut acc = [0.0_f64; L];
    // The two ends lie on the chord (SPEC step 6: they deviate by 0).
    for (n, &f) in fracs.iter().enumerate().take(w - 1).skip(1) {
        let mut sq = [0.0_f64; L];
        for (c, col) in pad.chunks_exact(plen).take(D).enumerate() {
            let pn = &col[t0 + n..t0 + n + L];
            for l in 0..L {
                let d = pn[l] - M::madd(f, chord[c][l], p0[c][l]);
                sq[l] = M::madd(d, d, sq[l]);
            }
        }
        for l in 0..L {
            acc[l] += sq[l].sqrt();
        }
    }
    dev[t0..t0 + L].copy_from_slice(&acc);
}

/// `dev[t] = sum_n ||p_n - l_n||` over every window, for positions of `D` columns.
#[inline(always)]
fn deviation_fixed<M: MulAdd, const D: usize>(
    pad: &[f64],
    t_len: usize,
    w: usize,
    dev: &mut [f64],
) {
    let plen = t_len + w - 1;
    // n / (W - 1) of every n, divided once instead of once per block.
    let last = (w - 1) as f64;
    let fracs: Vec<f64> = (0..w).map(|n| n as f64 / last).collect();
    let mut t0 = 0;
    if M::WIDE {
        while t0 + 2 * LANES <= t_len {
            deviation_block::<M, D, { 2 * LANES }>(pad, plen, &fracs, t0, dev);
            t0 += 2 * LANES;
        }
    }
    while t0 + LANES <= t_len {
        deviation_block::<M, D, LANES>(pad, plen, &fracs, t0, dev);
        t0 += LANES;
    }
    for t in t0..t_len {
        deviation_block::<M, D, 1>(pad, plen, &fracs, t, dev);
    }
}

/// The same for any number of columns, one pass over the frames per (n, column).
#[inline(always)]
fn deviation_any<M: MulAdd>(
    pad: &[f64],
    t_len: usize,
    w: usize,
    dev: &mut [f64],
    sq: &mut Vec<f64>,
) {
    let plen = t_len + w - 1;
    let last = (w - 1) as f64;
    dev.fill(0.0);
    sq.clear();
    sq.resize(t_len, 0.0);
    for n in 1..w - 1 {
        let f = n as f64 / last;
        sq.fill(0.0);
        for col in pad.chunks_exact(plen) {
            let p0 = &col[..t_len];
            let p1 = &col[w - 1..w - 1 + t_len];
            let pn = &col[n..n + t_len];
            for (((s, &a), &b), &x) in sq.iter_mut().zip(p0).zip(p1).zip(pn) {
                let d = x - M::madd(f, b - a, a);
                *s = M::madd(d, d, *s);
            }
        }
        for (o, &s) in dev.iter_mut().zip(sq.iter()) {
            *o += s.sqrt();
        }
    }
}

/// Deviation and path-length sums of every window, from padded position columns
/// (`cols` columns of `t_len + w - 1` values each).
#[inline(always)]
fn bend_sums<M: MulAdd>(
    pad: &[f64],
    t_len: usize,
    w: usize,
    dev: &mut [f64],
    path: &mut [f64],
    sq: &mut Vec<f64>,
) {
    let plen = t_len + w - 1;
    match pad.len() / plen {
        1 => deviation_fixed::<M, 1>(pad, t_len, w, dev),
        2 => deviation_fixed::<M, 2>(pad, t_len, w, dev),
        3 => deviation_fixed::<M, 3>(pad, t_len, w, dev),
        _ => deviation_any::<M>(pad, t_len, w, dev, sq),
    }
    // Step lengths between consecutive padded frames; clamped repeats step by 0.
    path.fill(0.0);
    sq.clear();
    sq.resize(plen, 0.0);
    for col in pad.chunks_exact(plen) {
        for (s, (&x1, &x0)) in sq[1..].iter_mut().zip(col[1..].iter().zip(col.iter())) {
            let d = x1 - x0;
            *s = M::madd(d, d, *s);
        }
    }
    for s in sq.iter_mut() {
        *s = s.sqrt();
    }
    for n in 1..w {
        for (o, &s) in path.iter_mut().zip(&sq[n..n + t_len]) {
            *o += s;
        }
    }
}

/// Frames of a window between two looks of [`bend_sums_clamped`] at its stop flag.
const STOP_EVERY: usize = 1 << 14;

/// [`bend_sums`] for windows past [`TABLE_MAX_WINDOW`], from the unpadded position columns
/// (`cols` columns of `t_len` values): the window's frames are found by clamping, so memory
/// does not grow with W, and its path length is the sum of the steps between the distinct
/// frames it holds (the clamped repeats step by 0).
pub fn bend_sums_clamped(
    cols: &[f64],
    t_len: usize,
    w: usize,
    dev: &mut [f64],
    path: &mut [f64],
    step: &mut Vec<f64>,
    stop: Option<&Stop>,
) {
    let front = w / 2;
    let last = (w - 1) as f64;
    let frame = |t: usize, n: usize| (t + n).saturating_sub(front).min(t_len - 1);
    step.clear();
    step.resize(t_len, 0.0);
    for col in cols.chunks_exact(t_len) {
        for (s, x) in step[1..].iter_mut().zip(col.windows(2)) {
            let d = x[1] - x[0];
            *s += d * d;
        }
    }
    for s in step.iter_mut() {
        *s = s.sqrt();
    }
    for t in 0..t_len {
        if stopped(stop) {
            return;
        }
        let (j0, j1) = (frame(t, 0), frame(t, w - 1));
        path[t] = step.get(j0 + 1..=j1).map_or(0.0, |s| s.iter().sum());
        let mut acc = 0.0;
        // The two ends lie on the chord (SPEC step 6: they deviate by 0).
        for n in 1..w - 1 {
            if n % STOP_EVERY == 1 && stopped(stop) {
                return;
            }
            let f = n as f64 / last;
            let jn = frame(t, n);
            let mut sq = 0.0;
            for col in cols.chunks_exact(t_len) {
                let d = col[jn] - (col[j0] + f * (col[j1] - col[j0]));
                sq += d * d;
            }
            acc += sq.sqrt();
        }
        dev[t] = acc;
    }
}

dispatch!(fn bend_sums_dispatch(
    pad: &[f64],
    t_len: usize,
    w: usize,
    dev: &mut [f64],
    path: &mut [f64],
    sq: &mut Vec<f64>,
) => bend_sums);

/// Step 6: `b[t]`, the mean distance of the window's positions from the chord between its
/// ends over the mean step length, 0 where the window barely moves. Written into `out`.
pub fn bend_score(p: &Signal<'_>, w: usize, out: &mut Vec<f64>, s: &mut Scratch) {
    bend_score_as(p, w, out, s, w > TABLE_MAX_WINDOW);
}

/// [`bend_score`] by way of [`bend_sums_clamped`] whatever the window (what windows past
/// [`TABLE_MAX_WINDOW`] get; public so that tests can run it on short windows too).
pub fn bend_score_clamped(p: &Signal<'_>, w: usize, out: &mut Vec<f64>, s: &mut Scratch) {
    bend_score_as(p, w, out, s, true);
}

fn bend_score_as(p: &Signal<'_>, w: usize, out: &mut Vec<f64>, s: &mut Scratch, long: bool) {
    let t_len = p.rows();
    out.clear();
    out.resize(t_len, 0.0);
    if t_len <= 1 {
        // One frame: every step of its windows is 0, so s = 0 and b = 0 (step 6), at any W.
        return;
    }
    let mut pads = std::mem::take(&mut s.acc);
    if long {
        p.padded_columns_into(0, 0, &mut pads);
    } else {
        p.padded_columns_into(w / 2, w - 1 - w / 2, &mut pads);
    }
    let mut path = std::mem::take(&mut s.sum);
    path.resize(t_len, 0.0);
    if long {
        bend_sums_clamped(&pads, t_len, w, out, &mut path, &mut s.sq, s.stop.as_ref());
    } else {
        bend_sums_dispatch(&pads, t_len, w, out, &mut path, &mut s.sq);
    }
    bend_of_sums_dispatch(out, &path, w);
    s.acc = pads;
    s.sum = path;
}

/// `b[t] = (dev[t] / W) / (path[t] / (W - 1))` in place (`bend` holds `dev`), 0 where the
/// window's mean step is at most 1e-12 times the largest.
#[inline(always)]
fn bend_of_sums<M: MulAdd>(bend: &mut [f64], path: &[f64], w: usize) {
    let max_path = path.iter().copied().fold(0.0_f64, f64::max);
    let floor = 1e-12 * (max_path / (w - 1) as f64);
    for (b, &l) in bend.iter_mut().zip(path) {
        let mean_step = l / (w - 1) as f64;
        *b = if max_path > 0.0 && mean_step > floor {
            (*b / w as f64) / mean_step
        } else {
            0.0
        };
    }
}

dispatch!(fn bend_of_sums_dispatch(bend: &mut [f64], path: &[f64], w: usize) => bend_of_sums);
