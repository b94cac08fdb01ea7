//! Per-frame signals of SPEC section 2: velocities (step 1), speeds, the bend score (step 6).

use crate::dct::{pad_clamped, Scratch};
use crate::signal::Signal;
use crate::simd::{dispatch, MulAdd};

/// Step 1 as columns: `v[0] = 0`, `v[t] = a[t] - a[t-1]`, column c at `[c*T, (c+1)*T)`.
pub fn velocities(a: &Signal<'_>, out: &mut Vec<f64>, col: &mut Vec<f64>) {
    let t_len = a.rows();
    out.clear();
    out.resize(t_len * a.cols(), 0.0);
    col.resize(t_len, 0.0);
    if t_len == 0 {
        return;
    }
    for (c, v) in out.chunks_exact_mut(t_len).enumerate() {
        a.column_into(c, col);
        v[0] = 0.0;
        for ((o, &x1), &x0) in v[1..].iter_mut().zip(&col[1..]).zip(col.iter()) {
            *o = x1 - x0;
        }
    }
}

/// `speed[t] = ||x[t] - x[t-1]||` for t >= 1 and `speed[0] = 0`, from difference columns
/// (the velocities of x, column-major, `t_len` frames each).
pub fn speeds(diffs: &[f64], t_len: usize, out: &mut Vec<f64>) {
    out.clear();
    out.resize(t_len, 0.0);
    if t_len == 0 {
        return;
    }
    for col in diffs.chunks_exact(t_len) {
        for (o, &d) in out.iter_mut().zip(col) {
            *o += d * d;
        }
    }
    for o in out.iter_mut() {
        *o = o.sqrt();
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
    dev.fill(0.0);
    path.fill(0.0);
    sq.clear();
    sq.resize(plen, 0.0);
    let last = (w - 1) as f64;
    for n in 0..w {
        let f = n as f64 / last;
        sq[..t_len].fill(0.0);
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
    // Step lengths between consecutive padded frames; clamped repeats step by 0.
    sq.fill(0.0);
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
    let t_len = p.rows();
    out.clear();
    out.resize(t_len, 0.0);
    if t_len == 0 {
        return;
    }
    let mut pads = std::mem::take(&mut s.acc);
    pads.clear();
    s.col.resize(t_len, 0.0);
    for c in 0..p.cols() {
        p.column_into(c, &mut s.col);
        pad_clamped(&s.col, w, &mut s.pad);
        pads.extend_from_slice(&s.pad);
    }
    let mut path = std::mem::take(&mut s.sum);
    path.resize(t_len, 0.0);
    bend_sums_dispatch(&pads, t_len, w, out, &mut path, &mut s.sq);
    let max_path = path.iter().copied().fold(0.0_f64, f64::max);
    let floor = 1e-12 * (max_path / (w - 1) as f64);
    for (b, &l) in out.iter_mut().zip(&path) {
        let mean_step = l / (w - 1) as f64;
        *b = if max_path > 0.0 && mean_step > floor {
            (*b / w as f64) / mean_step
        } else {
            0.0
        };
    }
    s.acc = pads;
    s.sum = path;
}
