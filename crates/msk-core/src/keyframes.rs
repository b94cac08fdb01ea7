//! Step 7: heuristic keyframes at gripper changes, stop entries and the last frame.

use crate::signal::Signal;
use crate::stats::median;

/// Marks every t >= 1 where a gripper column that moves (max - min > 1e-6) crosses its
/// midpoint `(min + max) / 2`.
pub fn gripper_changes(g: &Signal<'_>, out: &mut [bool], col: &mut Vec<f64>) {
    let t_len = g.rows();
    col.resize(t_len, 0.0);
    for c in 0..g.cols() {
        g.column_into(c, col);
        let (lo, hi) = col
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| {
                (lo.min(x), hi.max(x))
            });
        if hi - lo <= 1e-6 || hi.is_nan() || lo.is_nan() {
            continue;
        }
        let mid = f64::midpoint(lo, hi);
        for (o, w) in out[1..].iter_mut().zip(col.windows(2)) {
            *o |= (w[0] > mid) != (w[1] > mid);
        }
    }
}

/// Marks every t >= 2 where the motion enters a stop: `speed[t] <= stop_frac *
/// median(speed[1:])` while `speed[t-1]` was above it. `speed[0]` is ignored.
pub fn stop_entries(speed: &[f64], stop_frac: f64, out: &mut [bool], buf: &mut Vec<f64>) {
    if speed.len() < 3 {
        return;
    }
    let limit = stop_frac * median(&speed[1..], buf);
    for (o, w) in out[2..].iter_mut().zip(speed[1..].windows(2)) {
        // `limit` may be NaN (no speeds): then nothing is slow.
        *o |= w[1] <= limit && w[0] > limit;
    }
}

/// A column whose max - min is at most this is constant, not a gripper (SPEC section 1).
pub const BINARY_RANGE_MIN: f64 = 1e-6;
/// Values within this fraction of the range from the min or the max count as end values.
pub const BINARY_BAND: f64 = 0.05;
/// The share of end values that makes a column binary-like.
pub const BINARY_SHARE: f64 = 0.95;

/// SPEC section 1's binary-like rule for a gripper command column: a range above
/// [`BINARY_RANGE_MIN`] and at least [`BINARY_SHARE`] of the values within
/// [`BINARY_BAND`] of the range from an end. A column holding NaN or Inf is not binary-like
/// (its range is not finite); an empty one neither.
pub fn binary_like(x: &[f64]) -> bool {
    if x.is_empty() {
        return false;
    }
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for &v in x {
        if !v.is_finite() {
            return false;
        }
        lo = lo.min(v);
        hi = hi.max(v);
    }
    let span = hi - lo;
    if !(span > BINARY_RANGE_MIN && span.is_finite()) {
        return false;
    }
    let band = BINARY_BAND * span;
    let near = x
        .iter()
        .filter(|&&v| v - lo <= band || hi - v <= band)
        .count();
    near as f64 / x.len() as f64 >= BINARY_SHARE
}
