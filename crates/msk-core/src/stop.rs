//! A flag that stops a batch early, raised from another thread (a Ctrl-C handler, say).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Shared by the caller and the workers of one batch: once [`Stop::set`], the batch
/// functions start no further episode, the kernels whose time grows with the window leave
/// off between blocks of frames, and the batch returns [`crate::MskError::Stopped`] rather
/// than labels (an episode left off part-way is never returned).
///
/// ```
/// use msk_core::Stop;
/// let stop = Stop::new();
/// let seen_by_a_worker = stop.clone();
/// stop.set();
/// assert!(seen_by_a_worker.is_set());
/// ```
#[derive(Debug, Clone, Default)]
pub struct Stop(Arc<AtomicBool>);

impl Stop {
    /// A flag not yet set.
    pub fn new() -> Self {
        Self::default()
    }

    /// Ask every holder to stop.
    pub fn set(&self) {
        self.0.store(true, Ordering::Relaxed);
    }

    /// Whether [`Stop::set`] was called.
    pub fn is_set(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }
}

/// True where `stop` is given and set.
pub(crate) fn stopped(stop: Option<&Stop>) -> bool {
    stop.is_some_and(Stop::is_set)
}
