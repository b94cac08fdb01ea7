//! Run-length filtering, dilation, segments and the skip targets of SPEC sections 2 and 4.

/// Clears every maximal run of `true` shorter than `min_len` frames.
pub fn drop_short_runs(mask: &mut [bool], min_len: usize) {
    let mut t = 0;
    while t < mask.len() {
        if !mask[t] {
            t += 1;
            continue;
        }
        let end = mask[t..]
            .iter()
            .position(|&m| !m)
            .map_or(mask.len(), |n| t + n);
        if end - t < min_len {
            mask[t..end].fill(false);
        }
        t = end;
    }
}

/// ORs into `out` every `true` of `mask` widened by `radius` frames each side, in O(T)
/// whatever the radius (each frame is set at most once from behind).
pub fn dilate_into(mask: &[bool], radius: usize, out: &mut [bool]) {
    let t_len = mask.len();
    // Frames within reach of the last positive seen, scanning forward.
    let mut reach_until: Option<usize> = None;
    // The last positive: the frames within `radius` before it are set, so a later one's
    // backward reach starts here at the earliest.
    let mut set_until = 0;
    for t in 0..t_len {
        if mask[t] {
            let lo = t.saturating_sub(radius).max(set_until);
            if lo < t {
                out[lo..t].fill(true);
            }
            set_until = t;
            reach_until = Some(t.saturating_add(radius));
        }
        if reach_until.is_some_and(|u| t <= u) {
            out[t] = true;
        }
    }
}

/// The maximal runs of `key` as inclusive `[start, end]` pairs, in order.
pub fn segments(key: &[bool]) -> Vec<[i64; 2]> {
    let mut out = Vec::new();
    let mut start = None;
    for (t, &k) in key.iter().enumerate() {
        match (k, start) {
            (true, None) => start = Some(t),
            (false, Some(s)) => {
                out.push([s as i64, t as i64 - 1]);
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        out.push([s as i64, key.len() as i64 - 1]);
    }
    out
}

/// `next_key_start[t]`: the first segment start after t, or -1.
pub fn next_key_start(segments: &[[i64; 2]], t_len: usize) -> Vec<i64> {
    let mut out = vec![-1; t_len];
    let mut next = -1;
    let mut starts = segments.iter().rev().map(|s| s[0]).peekable();
    for t in (0..t_len).rev() {
        while let Some(&s) = starts.peek() {
            if s > t as i64 {
                next = s;
                starts.next();
            } else {
                break;
            }
        }
        out[t] = next;
    }
    out
}

/// `t_star[t]`: t + 1 inside key segments and where no segment follows, else the next
/// segment's start.
pub fn t_star(key: &[bool], next_key_start: &[i64]) -> Vec<i64> {
    key.iter()
        .zip(next_key_start)
        .enumerate()
        .map(|(t, (&k, &n))| if k || n < 0 { t as i64 + 1 } else { n })
        .collect()
}

/// `t_star[t] = t + 1`: the dense baseline.
pub fn dense_t_star(t_len: usize) -> Vec<i64> {
    (1..=t_len as i64).collect()
}
