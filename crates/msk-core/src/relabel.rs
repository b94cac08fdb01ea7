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

/// Target values written between two looks at the stop.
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
    let mut mask = Vec::new();
    mask.try_reserve_exact(cells).map_err(|_| too_large())?;
    // Row by row, each value written once: the frames that exist, then zeros.
    let rows_per_look = (STOP_EVERY / (horizon * d).max(1)).max(1);
    for (t, &start) in t_star.iter().enumerate() {
        if t % rows_per_look == 0 && stopped(stop) {
            return Err(MskError::Stopped);
        }
        let start = usize::try_from(start).unwrap_or(usize::MAX);
        let have = t_len.saturating_sub(start).min(horizon);
        for k in start..start + have {
            targets.extend((0..d).map(|c| actions.get(k, c)));
        }
        targets.resize(targets.len() + (horizon - have) * d, 0.0);
        mask.resize(mask.len() + have, true);
        mask.resize(mask.len() + horizon - have, false);
    }
    Ok(Chunks { targets, mask })
}
