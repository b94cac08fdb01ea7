//! The whole pipeline of one episode: SPEC section 2 (msk), the labelers of section 3,
//! segments (step 9) and the skip targets of section 4.

use rayon::prelude::*;

use crate::dct::{high_ratio_from_velocity, HighBasis, Scratch, TABLE_MAX_WINDOW};
use crate::error::{MskError, Result};
use crate::keyframes::{gripper_changes, stop_entries};
use crate::params::{Labeler, Params};
use crate::segments::{dilate_into, drop_short_runs, next_key_start, segments, t_star};
use crate::signal::{Shift, Signal};
use crate::signals::{bend_score, speeds, velocities};
use crate::stats::quantile;
use crate::stop::{stopped, Stop};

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

/// A signal's length against the actions', and, where the labels read it (`used`), its
/// finiteness and its [`Shift`] (none where unused).
fn check_rows(name: &'static str, s: &Signal<'_>, t_len: usize, used: bool) -> Result<Shift> {
    if s.rows() == t_len {
        if used {
            s.check(name)
        } else {
            Ok(Shift::NONE)
        }
    } else {
        Err(MskError::LengthMismatch {
            name,
            got: s.rows(),
            expected: t_len,
        })
    }
}

/// What [`validate_episode`] found besides errors: the powers of two the actions and the
/// positions are labeled at ([`Shift`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Checked {
    /// The actions' shift.
    pub actions: Shift,
    /// The positions' shift (none where the labels do not read them).
    pub positions: Shift,
}

/// Checks one episode against the parameters: lengths, the finiteness of the signals the
/// labels read, the external mask.
pub fn validate_episode(ep: &Episode<'_>, params: &Params) -> Result<Checked> {
    let t_len = ep.actions.rows();
    let actions = ep.actions.check("actions")?;
    let positions = match &ep.positions {
        Some(p) => check_rows("positions", p, t_len, params.uses_positions())?,
        None => Shift::NONE,
    };
    if let Some(g) = &ep.gripper {
        check_rows("gripper", g, t_len, params.uses_gripper())?;
    }
    if params.labeler == Labeler::External {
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
    Ok(Checked { actions, positions })
}

/// Buffers and the folded basis one worker reuses across episodes.
pub struct Workspace {
    basis: HighBasis,
    scratch: Scratch,
    vel: Vec<f64>,
    buf: Vec<f64>,
    speed: Vec<f64>,
    mask: Vec<bool>,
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
            mask: Vec::new(),
        }
    }

    /// A workspace for windows of `w` frames whose long kernels leave off once `stop` is
    /// set (see [`Stop`]).
    fn stopping(w: usize, stop: Option<&Stop>) -> Self {
        let mut ws = Self::new(w);
        ws.scratch.stop = stop.cloned();
        ws
    }

    /// Step 4 over velocity columns already in `self.vel`, into `ratio` (length T).
    fn ratio_into(&mut self, ratio: &mut [f64]) {
        let t_len = ratio.len();
        high_ratio_from_velocity(&self.basis, &self.vel, t_len, ratio, &mut self.scratch);
    }

    /// Step 7 before dilation, ORed into `kf` (length T, all false); uses positions for
    /// speed where given, else the velocities in `self.vel`.
    fn keyframes_into(&mut self, ep: &Episode<'_>, params: &Params, kf: &mut [bool]) {
        let t_len = kf.len();
        if let Some(g) = &ep.gripper {
            gripper_changes(g, kf, &mut self.scratch.col);
        }
        if let Some(p) = &ep.positions {
            let mut diffs = std::mem::take(&mut self.buf);
            velocities(p, &mut diffs);
            speeds(&diffs, t_len, &mut self.speed);
            self.buf = diffs;
        } else {
            speeds(&self.vel, t_len, &mut self.speed);
        }
        stop_entries(&self.speed, params.stop_frac, kf, &mut self.buf);
        if let Some(last) = kf.last_mut() {
            *last = true;
        }
    }

    /// Labels one episode; `params` must have been validated with this workspace's window.
    /// Allocates only the vectors it returns.
    pub fn annotate(&mut self, ep: &Episode<'_>, params: &Params) -> Result<EpisodeLabels> {
        let checked = validate_episode(ep, params)?;
        Ok(self.label(ep, params, checked))
    }

    /// [`Workspace::annotate`] of an episode that [`validate_episode`] accepted (`checked`).
    fn label(&mut self, ep: &Episode<'_>, params: &Params, checked: Checked) -> EpisodeLabels {
        if checked == Checked::default() {
            return self.label_in_range(ep, params);
        }
        let (mut a, mut p) = (Vec::new(), Vec::new());
        let scaled = Episode {
            actions: ep.actions.scaled(checked.actions, &mut a),
            positions: ep
                .positions
                .map(|pos| pos.scaled(checked.positions, &mut p)),
            ..*ep
        };
        self.label_in_range(&scaled, params)
    }

    /// [`Workspace::label`] of the episode at its shifts.
    fn label_in_range(&mut self, ep: &Episode<'_>, params: &Params) -> EpisodeLabels {
        let t_len = ep.actions.rows();
        velocities(&ep.actions, &mut self.vel);
        let mut out = EpisodeLabels {
            ratio: vec![0.0; t_len],
            bend: vec![0.0; t_len],
            keyframe: vec![false; t_len],
            key: vec![false; t_len],
            threshold: f64::NAN,
            ..EpisodeLabels::default()
        };
        if t_len == 0 {
            return out;
        }
        let mut key = std::mem::take(&mut out.key);
        match params.labeler {
            Labeler::Msk => {
                self.ratio_into(&mut out.ratio);
                out.threshold = quantile(&out.ratio, params.q, &mut self.buf);
                for (k, &r) in key.iter_mut().zip(&out.ratio) {
                    *k = r > out.threshold;
                }
                drop_short_runs(&mut key, params.min_len);
                if params.use_bend {
                    if let Some(p) = &ep.positions {
                        bend_score(p, params.window, &mut out.bend, &mut self.scratch);
                        let cut = quantile(&out.bend, params.bend_q, &mut self.buf)
                            .max(params.bend_cutoff);
                        self.mask.clear();
                        self.mask.extend(out.bend.iter().map(|&b| b > cut));
                        dilate_into(&self.mask, params.bend_expand, &mut key);
                    }
                }
                if params.use_keyframes {
                    self.keyframes_into(ep, params, &mut out.keyframe);
                    dilate_into(&out.keyframe, params.keyframe_radius, &mut key);
                }
            }
            Labeler::Keyframes => {
                self.keyframes_into(ep, params, &mut out.keyframe);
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
        out
    }
}

/// A workspace whose buffers hold more than this many values is not kept for the next call.
const KEEP_VALUES: usize = 1 << 19;

impl Workspace {
    /// Values the basis and the buffers hold room for.
    fn capacity(&self) -> usize {
        let s = &self.scratch;
        self.basis.values()
            + [
                &s.pad,
                &s.sum,
                &s.diff,
                &s.acc,
                &s.sq,
                &s.col,
                &self.vel,
                &self.buf,
                &self.speed,
            ]
            .iter()
            .map(|v| v.capacity())
            .sum::<usize>()
    }
}

thread_local! {
    /// The last workspace of this thread, so that a call per episode neither recomputes the
    /// basis nor grows the buffers again.
    static WORKSPACE: std::cell::RefCell<Option<Workspace>> =
        const { std::cell::RefCell::new(None) };
}

/// Runs `f` with this thread's workspace for windows of `w` frames (a fresh one the first
/// time, after another window, or after one that grew past [`KEEP_VALUES`]).
fn with_workspace<R>(w: usize, f: impl FnOnce(&mut Workspace) -> R) -> R {
    WORKSPACE.with(|cell| {
        let Ok(mut slot) = cell.try_borrow_mut() else {
            return f(&mut Workspace::new(w));
        };
        if slot.as_ref().is_some_and(|ws| ws.basis.window() != w) {
            *slot = None;
        }
        let ws = slot.get_or_insert_with(|| Workspace::new(w));
        let out = f(ws);
        if ws.capacity() > KEEP_VALUES {
            *slot = None;
        }
        out
    })
}

/// Labels one episode (SPEC sections 2-4).
pub fn annotate(ep: &Episode<'_>, params: &Params) -> Result<EpisodeLabels> {
    params.validate()?;
    with_workspace(params.window, |ws| ws.annotate(ep, params))
}

/// Labels many episodes on all of Rayon's threads; results in input order. The first
/// failing episode (in input order) is reported with its index.
pub fn annotate_many(episodes: &[Episode<'_>], params: &Params) -> Result<Vec<EpisodeLabels>> {
    annotate_many_until(episodes, params, None)
}

/// [`annotate_many`] that gives up with [`MskError::Stopped`] once `stop` is set.
pub fn annotate_many_until(
    episodes: &[Episode<'_>],
    params: &Params,
    stop: Option<&Stop>,
) -> Result<Vec<EpisodeLabels>> {
    params.validate()?;
    if episodes
        .iter()
        .any(|ep| long_work(ep.actions.rows(), params.window))
    {
        first_refused(episodes.iter().map(|ep| validate_episode(ep, params)))?;
    }
    let local = batch_stop(stop);
    let labels: Vec<EpisodeLabels> = episodes
        .par_iter()
        .map_init(
            || Workspace::stopping(params.window, Some(&local)),
            |ws, ep| {
                if local.is_set() {
                    EpisodeLabels::default()
                } else if let Ok(checked) = validate_episode(ep, params) {
                    ws.label(ep, params, checked)
                } else {
                    local.set();
                    EpisodeLabels::default()
                }
            },
        )
        .collect();
    batch_end(stop, &local, || {
        episodes.iter().map(|ep| validate_episode(ep, params))
    })?;
    Ok(labels)
}

/// Whether one episode of `frames` frames at `window` is long work (a tenth of a second or
/// more): a window past [`TABLE_MAX_WINDOW`], or frames x window past 2^24.
pub fn long_work(frames: usize, window: usize) -> bool {
    window > TABLE_MAX_WINDOW || frames.saturating_mul(window) >= 1 << 24
}

/// The flag a batch's workers run under: set by the caller's `stop`, or by a worker whose
/// episode the checks refuse, so that the other episodes stop at once rather than finish
/// (hours each at a huge window). Each episode is checked where it is labeled: a pass of
/// checks before the labeling read every episode twice (12% slower at W = 16). Only where
/// an episode is [`long_work`] do the checks of every episode come first, as a refused
/// episode waiting behind long ones would be found only after them.
fn batch_stop(stop: Option<&Stop>) -> Stop {
    stop.map_or_else(Stop::new, Stop::child)
}

/// A batch's outcome once its workers are done: [`MskError::Stopped`] where the caller's
/// `stop` was set, else, where an episode was refused (`local` set), the first refused in
/// episode order (found by running the checks again, in order), else Ok.
fn batch_end<T, I: Iterator<Item = Result<T>>>(
    stop: Option<&Stop>,
    local: &Stop,
    checks: impl FnOnce() -> I,
) -> Result<()> {
    if stopped(stop) {
        return Err(MskError::Stopped);
    }
    if local.is_set() {
        first_refused(checks())?;
        return Err(MskError::Stopped); // none refused: stopped all the same
    }
    Ok(())
}

/// The first error of `checks` (one per episode, in order), as the episode's.
fn first_refused<T>(checks: impl Iterator<Item = Result<T>>) -> Result<()> {
    for (index, r) in checks.enumerate() {
        r.map_err(|error| MskError::InEpisode {
            index,
            error: Box::new(error),
        })?;
    }
    Ok(())
}

/// [`annotate`] that gives up with [`MskError::Stopped`] once `stop` is set (in a
/// workspace of its own: for the long calls a stop is worth having for).
pub fn annotate_until(ep: &Episode<'_>, params: &Params, stop: &Stop) -> Result<EpisodeLabels> {
    params.validate()?;
    let checked = validate_episode(ep, params)?;
    let labels = Workspace::stopping(params.window, Some(stop)).label(ep, params, checked);
    if stop.is_set() {
        return Err(MskError::Stopped);
    }
    Ok(labels)
}

/// Step 4 alone: the high-frequency ratio of every frame.
pub fn high_ratio(actions: &Signal<'_>, window: usize) -> Result<Vec<f64>> {
    crate::params::check_window(window)?;
    let shift = actions.check("actions")?;
    Ok(with_workspace(window, |ws| ratio_of(ws, actions, shift)))
}

/// `r` of `actions` in `ws`.
fn ratio_of(ws: &mut Workspace, actions: &Signal<'_>, shift: Shift) -> Vec<f64> {
    let mut buf = Vec::new();
    velocities(&actions.scaled(shift, &mut buf), &mut ws.vel);
    let mut ratio = vec![0.0; actions.rows()];
    ws.ratio_into(&mut ratio);
    ratio
}

/// [`high_ratio`] that gives up with [`MskError::Stopped`] once `stop` is set.
pub fn high_ratio_until(actions: &Signal<'_>, window: usize, stop: &Stop) -> Result<Vec<f64>> {
    crate::params::check_window(window)?;
    let shift = actions.check("actions")?;
    let ratio = ratio_of(&mut Workspace::stopping(window, Some(stop)), actions, shift);
    if stop.is_set() {
        return Err(MskError::Stopped);
    }
    Ok(ratio)
}

/// Step 6 alone: the bend score of every frame.
pub fn bend(positions: &Signal<'_>, window: usize) -> Result<Vec<f64>> {
    bend_with(positions, window, Scratch::default())
}

/// [`bend`] that gives up with [`MskError::Stopped`] once `stop` is set.
pub fn bend_until(positions: &Signal<'_>, window: usize, stop: &Stop) -> Result<Vec<f64>> {
    let out = bend_with(positions, window, Scratch::stopping(stop.clone()))?;
    if stop.is_set() {
        return Err(MskError::Stopped);
    }
    Ok(out)
}

fn bend_with(positions: &Signal<'_>, window: usize, mut s: Scratch) -> Result<Vec<f64>> {
    crate::params::check_window(window)?;
    let shift = positions.check("positions")?;
    let mut buf = Vec::new();
    let positions = positions.scaled(shift, &mut buf);
    let mut out = Vec::new();
    bend_score(&positions, window, &mut out, &mut s);
    Ok(out)
}

/// Consecutive episodes stored end to end, as a ReplayBuffer (or a batch read as one block)
/// holds them: episode `e` spans frames `[ends[e-1], ends[e])` of every signal.
#[derive(Debug, Clone, Copy)]
pub struct Block<'a> {
    /// `a` of every episode, (N, d).
    pub actions: Signal<'a>,
    /// `p` of every episode, (N, m), if any.
    pub positions: Option<Signal<'a>>,
    /// `g` of every episode, (N, k), if any.
    pub gripper: Option<Signal<'a>>,
    /// Per episode, whether `gripper` is that episode's `g` (None: every episode's).
    pub gripper_episodes: Option<&'a [bool]>,
    /// Cumulative frame ends, one per episode; the last is N.
    pub ends: &'a [usize],
}

/// The labels of a [`Block`], concatenated as the labels store holds them (SPEC section 5):
/// per-frame vectors of N entries, in the store's dtypes.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct BlockLabels {
    /// r, as f32.
    pub ratio: Vec<f32>,
    /// b, as f32.
    pub bend: Vec<f32>,
    pub keyframe: Vec<bool>,
    pub key: Vec<bool>,
    /// Episode-local.
    pub next_key_start: Vec<i64>,
    /// Episode-local.
    pub t_star: Vec<i64>,
    /// Every episode's segments, in order (episode-local).
    pub segments: Vec<[i64; 2]>,
    /// Segments per episode.
    pub segment_counts: Vec<i64>,
    /// tau per episode (NaN where the labeler has none).
    pub threshold: Vec<f64>,
}

impl Block<'_> {
    fn check(&self) -> Result<()> {
        let frames = self.actions.rows();
        let bad = |detail: String| Err(MskError::BlockEnds { frames, detail });
        let mut last = 0;
        for &end in self.ends {
            if end < last {
                return bad(format!("{end} after {last}"));
            }
            last = end;
        }
        if last != frames {
            return bad(format!("a last end of {last}"));
        }
        if let Some(mask) = self.gripper_episodes {
            if mask.len() != self.ends.len() {
                return Err(MskError::BlockCount {
                    name: "gripper_episodes",
                    got: mask.len(),
                    expected: self.ends.len(),
                });
            }
        }
        Ok(())
    }

    /// Episode `e` as the per-episode pipeline takes it.
    fn episode(&self, e: usize, lo: usize, hi: usize) -> Episode<'_> {
        let uses_gripper = self
            .gripper_episodes
            .is_none_or(|m| m.get(e).copied().unwrap_or(false));
        Episode {
            actions: self.actions.slice_rows(lo, hi),
            positions: self.positions.map(|p| p.slice_rows(lo, hi)),
            gripper: self
                .gripper
                .filter(|_| uses_gripper)
                .map(|g| g.slice_rows(lo, hi)),
            external: None,
        }
    }
}

/// One episode's share of the block's per-frame outputs.
struct Part<'o> {
    index: usize,
    lo: usize,
    ratio: &'o mut [f32],
    bend: &'o mut [f32],
    keyframe: &'o mut [bool],
    key: &'o mut [bool],
    next_key_start: &'o mut [i64],
    t_star: &'o mut [i64],
}

/// Labels every episode of a block on all of Rayon's threads (the labels of
/// [`annotate`] on each episode, concatenated). The first failing episode (in order) is
/// reported with its index.
pub fn annotate_block(block: &Block<'_>, params: &Params) -> Result<BlockLabels> {
    annotate_block_until(block, params, None)
}

/// [`annotate_block`] that gives up with [`MskError::Stopped`] once `stop` is set.
pub fn annotate_block_until(
    block: &Block<'_>,
    params: &Params,
    stop: Option<&Stop>,
) -> Result<BlockLabels> {
    params.validate()?;
    if params.labeler == Labeler::External {
        return Err(MskError::ExternalMissing);
    }
    if let Some(p) = &block.positions {
        check_rows(
            "positions",
            p,
            block.actions.rows(),
            params.uses_positions(),
        )?;
    }
    if let Some(g) = &block.gripper {
        check_rows("gripper", g, block.actions.rows(), params.uses_gripper())?;
    }
    block.check()?;
    let episodes = || {
        let mut lo = 0;
        block.ends.iter().enumerate().map(move |(e, &hi)| {
            let ep = block.episode(e, std::mem::replace(&mut lo, hi), hi);
            validate_episode(&ep, params)
        })
    };
    let longest = block
        .ends
        .iter()
        .scan(0, |lo, &hi| Some(hi - std::mem::replace(lo, hi)));
    if longest.max().is_some_and(|t| long_work(t, params.window)) {
        first_refused(episodes())?;
    }
    let n = block.actions.rows();
    let mut out = BlockLabels {
        ratio: vec![0.0; n],
        bend: vec![0.0; n],
        keyframe: vec![false; n],
        key: vec![false; n],
        next_key_start: vec![0; n],
        t_star: vec![0; n],
        ..BlockLabels::default()
    };
    let mut parts = Vec::with_capacity(block.ends.len());
    {
        let mut ratio = &mut out.ratio[..];
        let mut bend = &mut out.bend[..];
        let mut keyframe = &mut out.keyframe[..];
        let mut key = &mut out.key[..];
        let mut next = &mut out.next_key_start[..];
        let mut star = &mut out.t_star[..];
        let mut lo = 0;
        for (index, &hi) in block.ends.iter().enumerate() {
            let len = hi - lo;
            let (r, rest) = std::mem::take(&mut ratio).split_at_mut(len);
            ratio = rest;
            let (b, rest) = std::mem::take(&mut bend).split_at_mut(len);
            bend = rest;
            let (kf, rest) = std::mem::take(&mut keyframe).split_at_mut(len);
            keyframe = rest;
            let (k, rest) = std::mem::take(&mut key).split_at_mut(len);
            key = rest;
            let (ns, rest) = std::mem::take(&mut next).split_at_mut(len);
            next = rest;
            let (ts, rest) = std::mem::take(&mut star).split_at_mut(len);
            star = rest;
            parts.push(Part {
                index,
                lo,
                ratio: r,
                bend: b,
                keyframe: kf,
                key: k,
                next_key_start: ns,
                t_star: ts,
            });
            lo = hi;
        }
    }
    let local = batch_stop(stop);
    let results: Vec<(Vec<[i64; 2]>, f64)> = parts
        .into_par_iter()
        .map_init(
            || Workspace::stopping(params.window, Some(&local)),
            |ws, part| {
                let ep = block.episode(part.index, part.lo, part.lo + part.key.len());
                if local.is_set() {
                    return (Vec::new(), f64::NAN);
                }
                let Ok(checked) = validate_episode(&ep, params) else {
                    local.set();
                    return (Vec::new(), f64::NAN);
                };
                let labels = ws.label(&ep, params, checked);
                for (o, &v) in part.ratio.iter_mut().zip(&labels.ratio) {
                    *o = v as f32;
                }
                for (o, &v) in part.bend.iter_mut().zip(&labels.bend) {
                    *o = v as f32;
                }
                part.keyframe.copy_from_slice(&labels.keyframe);
                part.key.copy_from_slice(&labels.key);
                part.next_key_start.copy_from_slice(&labels.next_key_start);
                part.t_star.copy_from_slice(&labels.t_star);
                (labels.segments, labels.threshold)
            },
        )
        .collect();
    batch_end(stop, &local, episodes)?;
    out.segment_counts.reserve(results.len());
    out.threshold.reserve(results.len());
    for (segments, threshold) in results {
        out.segment_counts.push(segments.len() as i64);
        out.segments.extend_from_slice(&segments);
        out.threshold.push(threshold);
    }
    Ok(out)
}
