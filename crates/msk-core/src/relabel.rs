//! SPEC section 4: chunk targets and masks from `t_star`.

use crate::error::{MskError, Result};
use crate::signal::Signal;
use crate::stop::{stopped, Stop};

/// Chunks of `horizon` actions starting at `t_star[t]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Chunks {
    /// (T, H, d) row-major: `targets[(t * H + h) * d + c]`; zero where the mask is 0.
    pub targets: Vec<f64>,
    /// (T, H) row-major: `k_h = t_star[t] + h <= T - 1`.
    pub mask: Vec<bool>,
}

/// `target[t, h] = a_full[t_star[t] + h]` where that frame exists, else zero with mask 0.
pub fn relabel_chunks(actions: &Signal<'_>, t_star: &[i64], horizon: usize) -> Result<Chunks> {
    relabel_chunks_until(actions, t_star, horizon, None)
}

/// Whether a [`relabel_chunks`] of `values` target values is long work (a tenth of a second
/// or more), worth a [`Stop`].
pub fn long_relabel(values: usize) -> bool {
    values >= 1 << 24
}

/// Values zeroed, or frames filled, between two looks at the stop.
const STOP_EVERY: usize = 1 << 20;

/// [`relabel_chunks`] that gives up with [`MskError::Stopped`] once `stop` is set (the
/// output of a long episode at a long horizon runs to gigabytes).
pub fn relabel_chunks_until(
    actions: &Signal<'_>,
    t_star: &[i64],
    horizon: usize,
    stop: Option<&Stop>,
) -> Result<Chunks> {
    let t_len = actions.rows();
    let d = actions.cols();
    if t_star.len() != t_len {
        return Err(MskError::LengthMismatch {
            name: "t_star",
            got: t_star.len(),
            expected: t_len,
        });
    }
    if let Some((frame, &value)) = t_star.iter().enumerate().find(|(_, &s)| s < 0) {
        return Err(MskError::TStar { frame, value });
    }
    let too_large = || MskError::ChunksTooLarge {
        frames: t_len,
        horizon,
        dims: d,
    };
    let cells = t_len.checked_mul(horizon).ok_or_else(too_large)?;
    let values = cells.checked_mul(d).ok_or_else(too_large)?;
    let mut targets = Vec::new();
    targets.try_reserve_exact(values).map_err(|_| too_large())?;
    while targets.len() < values {
        if stopped(stop) {
            return Err(MskError::Stopped);
        }
        targets.resize(values.min(targets.len() + STOP_EVERY), 0.0);
    }
    let mut mask = Vec::new();
    mask.try_reserve_exact(cells).map_err(|_| too_large())?;
    mask.resize(cells, false);
    let mut row = vec![0.0; d];
    let chunk = horizon * d;
    let rows_per_look = (STOP_EVERY / chunk.max(1)).max(1);
    for (t, ((&start, tgt), m)) in t_star
        .iter()
        .zip(targets.chunks_exact_mut(chunk.max(1)))
        .zip(mask.chunks_exact_mut(horizon.max(1)))
        .enumerate()
    {
        if t % rows_per_look == 0 && stopped(stop) {
            return Err(MskError::Stopped);
        }
        for h in 0..horizon {
            let k = start as usize + h;
            if k >= t_len {
                break;
            }
            for (c, x) in row.iter_mut().enumerate() {
                *x = actions.get(k, c);
            }
            tgt[h * d..(h + 1) * d].copy_from_slice(&row);
            m[h] = true;
        }
    }
    Ok(Chunks { targets, mask })
}
