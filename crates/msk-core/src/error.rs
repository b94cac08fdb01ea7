//! The one error type of the core: bad parameters and bad data.

/// Everything the core can refuse, with enough context for one clear line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MskError {
    /// A window shorter than two frames has no spectrum.
    #[error("window must be at least 2, got {0}")]
    Window(i64),
    /// Chunk targets of T x H x d values that cannot be allocated.
    #[error(
        "chunk targets of {frames} frames x horizon {horizon} x {dims} dims do not fit in memory"
    )]
    ChunksTooLarge {
        frames: usize,
        horizon: usize,
        dims: usize,
    },
    /// A quantile level outside [0, 1].
    #[error("{name} must lie in [0, 1], got {value}")]
    Quantile { name: &'static str, value: f64 },
    /// A count (length, radius, horizon) below zero.
    #[error("{name} must be non-negative, got {value}")]
    Negative { name: &'static str, value: i64 },
    /// A real parameter that is NaN, infinite or negative where it may not be.
    #[error("{name} must be a finite non-negative number, got {value}")]
    BadReal { name: &'static str, value: f64 },
    /// The head fraction must leave some frames.
    #[error("exclude_head must lie in [0, 1), got {0}")]
    ExcludeHead(f64),
    /// A labeler name the spec does not know.
    #[error(
        "unknown labeler {0:?} (expected one of msk, keyframes, velocity, low-velocity, random-stride, external)"
    )]
    UnknownLabeler(String),
    /// NaN or Inf in a signal that is used.
    #[error("{name} holds a non-finite value (NaN or Inf) at frame {frame}, column {column}")]
    NonFinite {
        name: &'static str,
        frame: usize,
        column: usize,
    },
    /// Signals of one episode with different frame counts.
    #[error("{name} has {got} frames but actions have {expected}")]
    LengthMismatch {
        name: &'static str,
        got: usize,
        expected: usize,
    },
    /// A signal with no columns.
    #[error("{name} has zero columns")]
    ZeroWidth { name: &'static str },
    /// A buffer whose length is not rows x columns.
    #[error("{name} holds {len} values, which is not {rows} frames x {cols} columns")]
    Shape {
        name: &'static str,
        len: usize,
        rows: usize,
        cols: usize,
    },
    /// The external labeler without its mask.
    #[error("the external labeler needs a mask (one 0/1 entry per frame)")]
    ExternalMissing,
    /// An external mask of another length than the episode.
    #[error("external mask has {got} entries, the episode has {expected} frames")]
    ExternalLength { got: usize, expected: usize },
    /// An external mask entry that is not 0 or 1.
    #[error("external mask holds {value} at frame {frame}; only 0 and 1 are allowed")]
    ExternalValue { frame: usize, value: f64 },
    /// A skip target before the episode.
    #[error("t_star[{frame}] = {value} is negative")]
    TStar { frame: usize, value: i64 },
    /// The per-episode masks of `annotate_many` do not match the episodes.
    #[error("external holds {got} masks for {expected} episodes")]
    ExternalCount { got: usize, expected: usize },
    /// Episode ends of a block that do not cut its frames into consecutive episodes.
    #[error(
        "episode ends must be non-decreasing and end at the block's {frames} frames, got {detail}"
    )]
    BlockEnds { frames: usize, detail: String },
    /// A per-episode vector of a block with another length than its episodes.
    #[error("{name} has {got} entries for {expected} episodes")]
    BlockCount {
        name: &'static str,
        got: usize,
        expected: usize,
    },
    /// A batch whose [`crate::Stop`] was set before it finished.
    #[error("stopped before the labels were finished")]
    Stopped,
    /// An error inside one episode of a batch.
    #[error("episode {index}: {error}")]
    InEpisode { index: usize, error: Box<MskError> },
}

impl MskError {
    /// True for errors in the parameters rather than in the data.
    pub fn is_parameter_error(&self) -> bool {
        match self {
            Self::Window(_)
            | Self::ChunksTooLarge { .. }
            | Self::Quantile { .. }
            | Self::Negative { .. }
            | Self::BadReal { .. }
            | Self::ExcludeHead(_)
            | Self::UnknownLabeler(_) => true,
            Self::InEpisode { error, .. } => error.is_parameter_error(),
            _ => false,
        }
    }
}

/// The core's result type.
pub type Result<T> = std::result::Result<T, MskError>;
