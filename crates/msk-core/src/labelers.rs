//! The whole pipeline of one episode: SPEC section 2 (msk), the labelers of section 3,
//! segments (step 9) and the skip targets of section 4.

use rayon::prelude::*;

use crate::dct::{high_ratio_from_velocity, HighBasis, Scratch};
use crate::error::{MskError, Result};
use crate::keyframes::{gripper_changes, stop_entries};
use crate::params::{Labeler, Params};
use crate::segments::{dilate_into, drop_short_runs, next_key_start, segments, t_star};
use crate::signal::Signal;
use crate::signals::{bend_score, speeds, velocities};
use crate::stats::quantile;

/// The inputs of one episode (SPEC section 1).
#[derive(Debug, Clone, Copy)]
pub struct Episode<'a> {
    /// `a`, (T, d): the action signal of the spectrum.
    pub actions: Signal<'a>,
    /// `p`, (T, m): end-effector positions, if any.
    pub positions: Option<Signal<'a>>,
    /// `g`, (T, k): gripper commands or widths, if any.
    pub gripper: Option<Signal<'a>>,
    /// The per-frame 0/1 mask of the external labeler.
    pub external: Option<&'a [f64]>,
}

impl<'a> Episode<'a> {
    /// An episode of actions only.
    pub fn new(actions: Signal<'a>) -> Self {
        Self {
            actions,
            positions: None,
            gripper: None,
            external: None,
        }
    }
}

/// The labels of one episode; every per-frame vector has T entries.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct EpisodeLabels {
    /// High-frequency ratio r (msk), else 0.
    pub ratio: Vec<f64>,
    /// Bend score b where the bend term is used, else 0.
    pub bend: Vec<f64>,
    /// Keyframes of step 7 before dilation where that term is used, else false.
    pub keyframe: Vec<bool>,
    /// The key mask.
    pub key: Vec<bool>,
    /// First segment start after t, or -1.
    pub next_key_start: Vec<i64>,
    /// The frame whose chunk frame t is trained on.
    pub t_star: Vec<i64>,
    /// Inclusive `[start, end]` of each key segment, in order.
    pub segments: Vec<[i64; 2]>,
    /// tau of step 5 (msk), else NaN.
    pub threshold: f64,
}

/// Per-episode quantile levels of the velocity labelers (fixed by SPEC section 3).
const VELOCITY_Q: f64 = 0.75;
const LOW_VELOCITY_Q: f64 = 0.25;
/// The random-stride labeler keys the first 8 of every 32 frames.
const STRIDE: usize = 32;
const STRIDE_KEY: usize = 8;

fn check_rows(name: &'static str, s: &Signal<'_>, t_len: usize) -> Result<()> {
    if s.rows() == t_len {
        s.check_finite(name)
    } else {
        Err(MskError::LengthMismatch {
            name,
            got: s.rows(),
            expected: t_len,
        })
    }
}

/// Checks one episode against the labeler: lengths, finiteness, the external mask.
pub fn validate_episode(ep: &Episode<'_>, labeler: Labeler) -> Result<()> {
    let t_len = ep.actions.rows();
    ep.actions.check_finite("actions")?;
    if let Some(p) = &ep.positions {
        check_rows("positions", p, t_len)?;
    }
    if let Some(g) = &ep.gripper {
        check_rows("gripper", g, t_len)?;
    }
    if labeler == Labeler::External {
        let mask = ep.external.ok_or(MskError::ExternalMissing)?;
        if mask.len() != t_len {
            return Err(MskError::ExternalLength {
                got: mask.len(),
                expected: t_len,
            });
        }
        if let Some((frame, &value)) = mask.iter().enumerate().find(|(_, &v)| v != 0.0 && v != 1.0)
        {
            return Err(MskError::ExternalValue { frame, value });
        }
    }
    Ok(())
}

/// Buffers and the folded basis one worker reuses across episodes.
pub struct Workspace {
    basis: HighBasis,
    scratch: Scratch,
    vel: Vec<f64>,
    buf: Vec<f64>,
    speed: Vec<f64>,
}

impl Workspace {
    /// A workspace for windows of `w` frames.
    pub fn new(w: usize) -> Self {
        Self {
            basis: HighBasis::new(w),
            scratch: Scratch::default(),
            vel: Vec::new(),
            buf: Vec::new(),
            speed: Vec::new(),
        }
    }

    /// Step 4 over velocity columns already in `self.vel`.
    fn ratio(&mut self, t_len: usize) -> Vec<f64> {
        let mut ratio = vec![0.0; t_len];
        high_ratio_from_velocity(&self.basis, &self.vel, t_len, &mut ratio, &mut self.scratch);
        ratio
    }

    /// Step 7 before dilation; uses positions for speed where given, else the velocities in
    /// `self.vel`.
    fn keyframes(&mut self, ep: &Episode<'_>, params: &Params, t_len: usize) -> Vec<bool> {
        let mut kf = vec![false; t_len];
        if let Some(g) = &ep.gripper {
            gripper_changes(g, &mut kf, &mut self.scratch.col);
        }
        if let Some(p) = &ep.positions {
            let mut diffs = std::mem::take(&mut self.buf);
            velocities(p, &mut diffs, &mut self.scratch.col);
            speeds(&diffs, t_len, &mut self.speed);
            self.buf = diffs;
        } else {
            speeds(&self.vel, t_len, &mut self.speed);
        }
        stop_entries(&self.speed, params.stop_frac, &mut kf, &mut self.buf);
        if let Some(last) = kf.last_mut() {
            *last = true;
        }
        kf
    }

    /// Labels one episode; `params` must have been validated with this workspace's window.
    pub fn annotate(&mut self, ep: &Episode<'_>, params: &Params) -> Result<EpisodeLabels> {
        validate_episode(ep, params.labeler)?;
        let t_len = ep.actions.rows();
        velocities(&ep.actions, &mut self.vel, &mut self.scratch.col);
        let mut out = EpisodeLabels {
            ratio: vec![0.0; t_len],
            bend: vec![0.0; t_len],
            keyframe: vec![false; t_len],
            key: vec![false; t_len],
            threshold: f64::NAN,
            ..EpisodeLabels::default()
        };
        if t_len == 0 {
            return Ok(out);
        }
        let mut key = vec![false; t_len];
        match params.labeler {
            Labeler::Msk => {
                out.ratio = self.ratio(t_len);
                out.threshold = quantile(&out.ratio, params.q, &mut self.buf);
                let mut spectral: Vec<bool> =
                    out.ratio.iter().map(|&r| r > out.threshold).collect();
                drop_short_runs(&mut spectral, params.min_len);
                key.copy_from_slice(&spectral);
                if params.use_bend {
                    if let Some(p) = &ep.positions {
                        bend_score(p, params.window, &mut out.bend, &mut self.scratch);
                        let cut = quantile(&out.bend, params.bend_q, &mut self.buf)
                            .max(params.bend_cutoff);
                        let bent: Vec<bool> = out.bend.iter().map(|&b| b > cut).collect();
                        dilate_into(&bent, params.bend_expand, &mut key);
                    }
                }
                if params.use_keyframes {
                    out.keyframe = self.keyframes(ep, params, t_len);
                    dilate_into(&out.keyframe, params.keyframe_radius, &mut key);
                }
            }
            Labeler::Keyframes => {
                out.keyframe = self.keyframes(ep, params, t_len);
                dilate_into(&out.keyframe, params.keyframe_radius, &mut key);
            }
            Labeler::Velocity | Labeler::LowVelocity => {
                speeds(&self.vel, t_len, &mut self.speed);
                let fast = params.labeler == Labeler::Velocity;
                let level = if fast { VELOCITY_Q } else { LOW_VELOCITY_Q };
                let tau = quantile(&self.speed, level, &mut self.buf);
                for (k, &s) in key.iter_mut().zip(&self.speed) {
                    *k = if fast { s > tau } else { s < tau };
                }
                drop_short_runs(&mut key, params.min_len);
            }
            Labeler::RandomStride => {
                for (t, k) in key.iter_mut().enumerate() {
                    *k = t % STRIDE < STRIDE_KEY;
                }
            }
            Labeler::External => {
                if let Some(mask) = ep.external {
                    for (k, &m) in key.iter_mut().zip(mask) {
                        *k = m == 1.0;
                    }
                }
            }
        }
        let head = ((params.exclude_head * t_len as f64).floor() as usize).min(t_len);
        key[..head].fill(false);
        out.segments = segments(&key);
        out.next_key_start = next_key_start(&out.segments, t_len);
        out.t_star = t_star(&key, &out.next_key_start);
        out.key = key;
        Ok(out)
    }
}

/// Labels one episode (SPEC sections 2-4).
pub fn annotate(ep: &Episode<'_>, params: &Params) -> Result<EpisodeLabels> {
    params.validate()?;
    Workspace::new(params.window).annotate(ep, params)
}

/// Labels many episodes on all of Rayon's threads; results in input order. The first
/// failing episode (in input order) is reported with its index.
pub fn annotate_many(episodes: &[Episode<'_>], params: &Params) -> Result<Vec<EpisodeLabels>> {
    params.validate()?;
    let results: Vec<Result<EpisodeLabels>> = episodes
        .par_iter()
        .map_init(
            || Workspace::new(params.window),
            |ws, ep| ws.annotate(ep, params),
        )
        .collect();
    results
        .into_iter()
        .enumerate()
        .map(|(index, r)| {
            r.map_err(|error| MskError::InEpisode {
                index,
                error: Box::new(error),
            })
        })
        .collect()
}

/// Step 4 alone: the high-frequency ratio of every frame.
pub fn high_ratio(actions: &Signal<'_>, window: usize) -> Result<Vec<f64>> {
    if window < 2 {
        return Err(MskError::Window(window as i64));
    }
    actions.check_finite("actions")?;
    let mut ws = Workspace::new(window);
    velocities(actions, &mut ws.vel, &mut ws.scratch.col);
    Ok(ws.ratio(actions.rows()))
}

/// Step 6 alone: the bend score of every frame.
pub fn bend(positions: &Signal<'_>, window: usize) -> Result<Vec<f64>> {
    if window < 2 {
        return Err(MskError::Window(window as i64));
    }
    positions.check_finite("positions")?;
    let mut out = Vec::new();
    bend_score(positions, window, &mut out, &mut Scratch::default());
    Ok(out)
}
