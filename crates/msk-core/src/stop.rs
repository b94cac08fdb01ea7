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
/// let child = stop.child();
/// child.set();
/// assert!(child.is_set() && !stop.is_set()); // a child's stop is its own
/// stop.set();
/// assert!(seen_by_a_worker.is_set());
/// ```
#[derive(Debug, Clone, Default)]
pub struct Stop(Arc<Inner>);

#[derive(Debug, Default)]
struct Inner {
    flag: AtomicBool,
    parent: Option<Stop>,
}

impl Stop {
    /// A flag not yet set.
    pub fn new() -> Self {
        Self::default()
    }

    /// A flag set by its own [`Stop::set`] or by this one's: what a call stops for, beside
    /// its caller's reasons (a Ctrl-C it takes, a refused episode), without setting the
    /// caller's flag.
    #[must_use]
    pub fn child(&self) -> Self {
        Self(Arc::new(Inner {
            flag: AtomicBool::new(false),
            parent: Some(self.clone()),
        }))
    }

    /// Ask every holder to stop.
    pub fn set(&self) {
        self.0.flag.store(true, Ordering::Relaxed);
    }

    /// Whether [`Stop::set`] was called, on this flag or on a parent's.
    pub fn is_set(&self) -> bool {
        self.0.flag.load(Ordering::Relaxed) || self.0.parent.as_ref().is_some_and(Self::is_set)
    }
}

/// True where `stop` is given and set.
pub(crate) fn stopped(stop: Option<&Stop>) -> bool {
    stop.is_some_and(Stop::is_set)
}
