//! Order statistics exactly as NumPy computes them.

/// NumPy's `_lerp`: `a + (b - a) t`, taken from the `b` end where `t >= 0.5`.
fn lerp(a: f64, b: f64, t: f64) -> f64 {
    let diff = b - a;
    if t >= 0.5 {
        b - diff * (1.0 - t)
    } else {
        a + diff * t
    }
}

/// `numpy.quantile(x, q)` with the default (linear) method; NaN for an empty `x`.
/// `buf` is scratch space; `x` is left as it is.
pub fn quantile(x: &[f64], q: f64, buf: &mut Vec<f64>) -> f64 {
    let n = x.len();
    if n == 0 {
        return f64::NAN;
    }
    buf.clear();
    buf.extend_from_slice(x);
    let virtual_index = (n - 1) as f64 * q;
    if virtual_index >= (n - 1) as f64 {
        return buf.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    }
    let prev = virtual_index.floor().max(0.0) as usize;
    let gamma = virtual_index - prev as f64;
    let (_, &mut lo, rest) = buf.select_nth_unstable_by(prev, f64::total_cmp);
    let hi = rest.iter().copied().fold(f64::INFINITY, f64::min);
    lerp(lo, hi, gamma)
}

/// `numpy.median(x)`: the middle value, or the mean of the two middle values; NaN when empty.
pub fn median(x: &[f64], buf: &mut Vec<f64>) -> f64 {
    let n = x.len();
    if n == 0 {
        return f64::NAN;
    }
    buf.clear();
    buf.extend_from_slice(x);
    let (lower, &mut mid, _) = buf.select_nth_unstable_by(n / 2, f64::total_cmp);
    if n % 2 == 1 {
        mid
    } else {
        // Everything left of the partition point is <= mid: its maximum is the lower middle.
        let below = lower.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        f64::midpoint(below, mid)
    }
}
