//! The parameters of SPEC sections 2-3, with their defaults and checks.

use std::fmt;
use std::str::FromStr;

use crate::error::{MskError, Result};

/// Where the key mask comes from (SPEC section 3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Labeler {
    /// Motion Spectrum Keying, section 2.
    #[default]
    Msk,
    /// Heuristic keyframes only (KF-only).
    Keyframes,
    /// Fast frames: speed above its 0.75 quantile (VO).
    Velocity,
    /// Slow frames: speed below its 0.25 quantile (LV).
    LowVelocity,
    /// `(t mod 32) < 8` (RS).
    RandomStride,
    /// A 0/1 mask the user supplies.
    External,
}

impl Labeler {
    /// Every labeler, in the spec's order.
    pub const ALL: [Labeler; 6] = [
        Self::Msk,
        Self::Keyframes,
        Self::Velocity,
        Self::LowVelocity,
        Self::RandomStride,
        Self::External,
    ];

    /// The name used on the command line and in the labels' attributes.
    pub fn name(self) -> &'static str {
        match self {
            Self::Msk => "msk",
            Self::Keyframes => "keyframes",
            Self::Velocity => "velocity",
            Self::LowVelocity => "low-velocity",
            Self::RandomStride => "random-stride",
            Self::External => "external",
        }
    }
}

impl fmt::Display for Labeler {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Labeler {
    type Err = MskError;

    fn from_str(s: &str) -> Result<Self> {
        Self::ALL
            .into_iter()
            .find(|l| l.name() == s)
            .ok_or_else(|| MskError::UnknownLabeler(s.to_owned()))
    }
}

/// The resolved parameters of one annotation run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Params {
    /// Window size W (>= 2).
    pub window: usize,
    /// Quantile level of the spectral threshold.
    pub q: f64,
    /// Shortest run of spectral (or velocity) positives kept.
    pub min_len: usize,
    /// Floor of the bend threshold.
    pub bend_cutoff: f64,
    /// Quantile level of the bend threshold.
    pub bend_q: f64,
    /// Dilation of bend positives, frames each side.
    pub bend_expand: usize,
    /// Dilation of keyframes, frames each side.
    pub keyframe_radius: usize,
    /// Fraction of the episode's head that is never key.
    pub exclude_head: f64,
    /// A frame is slow below this fraction of the median speed.
    pub stop_frac: f64,
    /// Add the bend term (msk only).
    pub use_bend: bool,
    /// Add the keyframe term (msk only).
    pub use_keyframes: bool,
    /// The label source.
    pub labeler: Labeler,
}

impl Default for Params {
    fn default() -> Self {
        Self {
            window: 16,
            q: 0.75,
            min_len: 3,
            bend_cutoff: 0.30,
            bend_q: 0.90,
            bend_expand: 2,
            keyframe_radius: 5,
            exclude_head: 0.20,
            stop_frac: 0.1,
            use_bend: true,
            use_keyframes: true,
            labeler: Labeler::Msk,
        }
    }
}

impl Params {
    /// Whether the labels read the end-effector positions: the bend term and the stop
    /// keyframes (SPEC section 2, steps 6 and 7), and the keyframes labeler. A NaN in a
    /// signal the labels do not read is no error (section 6: "NaN or Inf in used signals").
    pub fn uses_positions(&self) -> bool {
        match self.labeler {
            Labeler::Keyframes => true,
            Labeler::Msk => self.use_bend || self.use_keyframes,
            _ => false,
        }
    }

    /// Whether the labels read the gripper signal: the keyframe term (gripper changes) and
    /// the keyframes labeler.
    pub fn uses_gripper(&self) -> bool {
        match self.labeler {
            Labeler::Keyframes => true,
            Labeler::Msk => self.use_keyframes,
            _ => false,
        }
    }
}

/// A count from a signed caller value (Python ints), refusing negatives.
pub fn count(name: &'static str, value: i64) -> Result<usize> {
    usize::try_from(value).map_err(|_| MskError::Negative { name, value })
}

/// A window size from a signed caller value, refusing W < 2 (SPEC section 2: any W >= 2 is
/// valid; windows past [`crate::dct::TABLE_MAX_WINDOW`] take the unfolded kernels).
pub fn window(value: i64) -> Result<usize> {
    match usize::try_from(value) {
        Ok(w) if w >= 2 => Ok(w),
        _ => Err(MskError::Window(value)),
    }
}

/// [`window`]'s rule for a window already held as a size.
pub fn check_window(w: usize) -> Result<()> {
    window(i64::try_from(w).unwrap_or(i64::MAX)).map(|_| ())
}

fn level(name: &'static str, value: f64) -> Result<()> {
    if (0.0..=1.0).contains(&value) {
        Ok(())
    } else {
        Err(MskError::Quantile { name, value })
    }
}

fn non_negative(name: &'static str, value: f64) -> Result<()> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(MskError::BadReal { name, value })
    }
}

impl Params {
    /// Checks every parameter; `Ok` means the pipeline cannot fail on them.
    pub fn validate(&self) -> Result<()> {
        check_window(self.window)?;
        level("q", self.q)?;
        level("bend_q", self.bend_q)?;
        non_negative("bend_cutoff", self.bend_cutoff)?;
        non_negative("stop_frac", self.stop_frac)?;
        if !(0.0..1.0).contains(&self.exclude_head) {
            return Err(MskError::ExcludeHead(self.exclude_head));
        }
        Ok(())
    }
}
