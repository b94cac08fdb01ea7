//! Motion Spectrum Keying (MSK v1): key segments and skip targets for robot demonstrations.
//!
//! A pure Rust core: no Python, no I/O. Signals come in as borrowed row-major (T, d) buffers
//! of f32 or f64 ([`Signal`]); everything is computed in f64 (SPEC section 1).
//!
//! ```
//! use msk_core::{annotate, Episode, Params, Signal};
//! let a: Vec<f64> = (0..100).map(|t| (t as f64 * 0.1).sin()).collect();
//! let ep = Episode::new(Signal::new("actions", &a[..], 100, 1).unwrap());
//! let labels = annotate(&ep, &Params::default()).unwrap();
//! assert_eq!(labels.key.len(), 100);
//! assert!(labels.t_star.iter().enumerate().all(|(t, &s)| s > t as i64));
//! ```

pub mod dct;
pub mod error;
pub mod keyframes;
pub mod labelers;
pub mod params;
pub mod relabel;
pub mod segments;
pub mod signal;
pub mod signals;
mod simd;
pub mod stats;
mod stop;

pub use error::{MskError, Result};
pub use labelers::{
    annotate, annotate_block, annotate_block_until, annotate_many, annotate_many_until,
    annotate_until, bend, bend_until, high_ratio, high_ratio_until, Block, BlockLabels, Episode,
    EpisodeLabels, Workspace,
};
pub use params::{Labeler, Params};
pub use relabel::{relabel_chunks, relabel_chunks_until, Chunks};
pub use signal::{Data, Signal};
pub use stop::Stop;
