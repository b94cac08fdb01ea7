//! `skip_cli._msk`: thin pyo3 wrappers over `msk-core`. Arrays come in without copying, the
//! GIL is released around the work, and every core error is mapped once onto the exception
//! hierarchy that `skip_cli.exceptions` re-exports.

// pyo3 hands #[pyfunction] arguments over by value.
#![allow(clippy::needless_pass_by_value)]

use std::sync::mpsc::{self, RecvTimeoutError};
use std::time::Duration;

use msk_core::{EpisodeLabels, Labeler, MskError, Params, Signal};
use numpy::ndarray::Array3;
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray1,
    PyReadonlyArrayDyn, PyUntypedArrayMethods,
};
use pyo3::create_exception;
use pyo3::exceptions::{PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyTuple;

create_exception!(
    _msk,
    SkipError,
    PyValueError,
    "Base of every error skip-cli raises for bad parameters or bad data."
);
create_exception!(
    _msk,
    ParameterError,
    SkipError,
    "A parameter outside its range (window < 2, q outside [0, 1], ...)."
);
create_exception!(
    _msk,
    DataError,
    SkipError,
    "Signals that cannot be labeled: NaN or Inf, mismatched lengths, zero width, ..."
);

create_exception!(
    _msk,
    Stopped,
    PyRuntimeError,
    "A batch given up because its Stop was set: it returns no labels."
);

/// The core error, carried to the one place that turns it into a Python exception.
struct PyMskError(MskError);

impl From<MskError> for PyMskError {
    fn from(e: MskError) -> Self {
        Self(e)
    }
}

impl From<PyMskError> for PyErr {
    fn from(e: PyMskError) -> Self {
        let msg = e.0.to_string();
        if e.0 == MskError::Stopped {
            Stopped::new_err(msg)
        } else if e.0.is_parameter_error() {
            ParameterError::new_err(msg)
        } else {
            DataError::new_err(msg)
        }
    }
}

type MskResult<T> = Result<T, PyMskError>;

create_exception!(
    _msk,
    NotNative,
    PyTypeError,
    "An input the fast path of annotate_many does not take as it is (not a 3-tuple, or not a \
     C-contiguous native float32/float64 array of 1 or 2 dims); the Python layer converts it \
     and calls again."
);

/// Whether `a`'s data pointer is aligned for `T`: NumPy makes unaligned arrays (a view at an
/// odd byte offset of a buffer or a memory map), and a Rust slice of them would be undefined
/// behaviour; the Python layer copies those first.
fn aligned<T: numpy::Element, D: numpy::ndarray::Dimension>(
    a: &numpy::PyReadonlyArray<'_, T, D>,
) -> bool {
    a.data()
        .cast::<u8>()
        .align_offset(std::mem::align_of::<T>())
        == 0
}

/// A 1-D array as a slice: C-contiguous and aligned, else a `DataError` naming it.
fn slice1<'a, T: numpy::Element>(name: &str, a: &'a PyReadonlyArray1<'_, T>) -> PyResult<&'a [T]> {
    let not_slice = || DataError::new_err(format!("{name} must be a C-contiguous, aligned array"));
    if !aligned(a) {
        return Err(not_slice());
    }
    a.as_slice().map_err(|_| not_slice())
}

/// A (T, d) or (T,) array of f32 or f64, C-contiguous, aligned and native-endian, borrowed
/// read-only.
enum Array<'py> {
    F32(PyReadonlyArrayDyn<'py, f32>),
    F64(PyReadonlyArrayDyn<'py, f64>),
}

impl<'py> Array<'py> {
    /// `obj` as it is, or None where it is not such an array.
    fn native(obj: &Bound<'py, PyAny>) -> Option<Self> {
        let a = if let Ok(a) = obj.extract::<PyReadonlyArrayDyn<'py, f64>>() {
            Self::F64(a)
        } else {
            Self::F32(obj.extract::<PyReadonlyArrayDyn<'py, f32>>().ok()?)
        };
        let (ndim, c_order) = match &a {
            Self::F32(x) => (x.ndim(), x.is_c_contiguous() && aligned(x)),
            Self::F64(x) => (x.ndim(), x.is_c_contiguous() && aligned(x)),
        };
        ((1..=2).contains(&ndim) && c_order).then_some(a)
    }

    fn extract(name: &str, obj: &Bound<'py, PyAny>) -> PyResult<Self> {
        Self::native(obj).ok_or_else(|| {
            DataError::new_err(format!(
                "{name} must be a C-contiguous, aligned, native-endian float32 or float64 \
                 array of shape (T,) or (T, d)"
            ))
        })
    }

    fn signal(&self, name: &'static str) -> PyResult<Signal<'_>> {
        fn parts<'a, T: numpy::Element>(
            name: &str,
            a: &'a PyReadonlyArrayDyn<'_, T>,
        ) -> PyResult<(&'a [T], usize, usize)> {
            let shape = a.shape();
            let rows = shape.first().copied().unwrap_or(0);
            let cols = shape.get(1).copied().unwrap_or(1);
            let not_slice =
                || DataError::new_err(format!("{name} must be a C-contiguous, aligned array"));
            if !aligned(a) {
                return Err(not_slice());
            }
            let data = a.as_slice().map_err(|_| not_slice())?;
            Ok((data, rows, cols))
        }
        let (data, rows, cols) = match self {
            Self::F32(a) => {
                let (x, r, c) = parts(name, a)?;
                (msk_core::Data::F32(x), r, c)
            }
            Self::F64(a) => {
                let (x, r, c) = parts(name, a)?;
                (msk_core::Data::F64(x), r, c)
            }
        };
        Ok(Signal::new(name, data, rows, cols).map_err(PyMskError)?)
    }
}

fn optional<'py>(name: &str, obj: Option<&Bound<'py, PyAny>>) -> PyResult<Option<Array<'py>>> {
    match obj {
        Some(o) if !o.is_none() => Array::extract(name, o).map(Some),
        _ => Ok(None),
    }
}

/// The parameters as the Python layer passes them: a mapping of the API's keyword names.
#[derive(FromPyObject)]
#[pyo3(from_item_all)]
struct RawParams {
    window: i64,
    q: f64,
    min_len: i64,
    bend_cutoff: f64,
    bend_q: f64,
    bend_expand: i64,
    keyframe_radius: i64,
    exclude_head: f64,
    stop_frac: f64,
    use_bend: bool,
    use_keyframes: bool,
    labeler: String,
}

impl RawParams {
    fn resolve(&self) -> MskResult<Params> {
        let p = Params {
            window: msk_core::params::window(self.window)?,
            q: self.q,
            min_len: msk_core::params::count("min_len", self.min_len)?,
            bend_cutoff: self.bend_cutoff,
            bend_q: self.bend_q,
            bend_expand: msk_core::params::count("bend_expand", self.bend_expand)?,
            keyframe_radius: msk_core::params::count("keyframe_radius", self.keyframe_radius)?,
            exclude_head: self.exclude_head,
            stop_frac: self.stop_frac,
            use_bend: self.use_bend,
            use_keyframes: self.use_keyframes,
            labeler: self.labeler.parse::<Labeler>()?,
        };
        p.validate()?;
        Ok(p)
    }
}

type LabelsTuple<'py> = (
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray1<i64>>,
    Bound<'py, PyArray1<i64>>,
    Bound<'py, PyArray2<i64>>,
    f64,
);

/// Segments as an (M, 2) int64 array.
fn segments_to_py(py: Python<'_>, segments: Vec<[i64; 2]>) -> PyResult<Bound<'_, PyArray2<i64>>> {
    let m = segments.len();
    segments
        .into_iter()
        .flatten()
        .collect::<Vec<i64>>()
        .into_pyarray(py)
        .reshape([m, 2])
}

fn labels_to_py(py: Python<'_>, l: EpisodeLabels) -> PyResult<LabelsTuple<'_>> {
    let segments = segments_to_py(py, l.segments)?;
    Ok((
        l.ratio.into_pyarray(py),
        l.bend.into_pyarray(py),
        l.keyframe.into_pyarray(py),
        l.key.into_pyarray(py),
        l.next_key_start.into_pyarray(py),
        l.t_star.into_pyarray(py),
        segments,
        l.threshold,
    ))
}

type Arrays<'py> = (Array<'py>, Option<Array<'py>>, Option<Array<'py>>);

/// The actions, positions and gripper arrays of one episode.
fn arrays<'py>(
    actions: &Bound<'py, PyAny>,
    positions: Option<&Bound<'py, PyAny>>,
    gripper: Option<&Bound<'py, PyAny>>,
) -> PyResult<Arrays<'py>> {
    Ok((
        Array::extract("actions", actions)?,
        optional("positions", positions)?,
        optional("gripper", gripper)?,
    ))
}

/// The core's episode over the arrays of [`arrays`] and an external mask.
fn episode_of<'a>(
    a: &'a Array<'_>,
    p: Option<&'a Array<'_>>,
    g: Option<&'a Array<'_>>,
    external: Option<&'a PyReadonlyArray1<'_, f64>>,
) -> PyResult<msk_core::Episode<'a>> {
    Ok(msk_core::Episode {
        actions: a.signal("actions")?,
        positions: p.map(|x| x.signal("positions")).transpose()?,
        gripper: g.map(|x| x.signal("gripper")).transpose()?,
        external: external.map(|m| slice1("external mask", m)).transpose()?,
    })
}

/// Labels one episode; returns (ratio, bend, keyframe, key, next_key_start, t_star,
/// segments, threshold).
#[pyfunction]
#[pyo3(signature = (actions, positions, gripper, params, external=None))]
fn annotate<'py>(
    py: Python<'py>,
    actions: &Bound<'py, PyAny>,
    positions: Option<&Bound<'py, PyAny>>,
    gripper: Option<&Bound<'py, PyAny>>,
    params: RawParams,
    external: Option<PyReadonlyArray1<'py, f64>>,
) -> PyResult<LabelsTuple<'py>> {
    let params = params.resolve()?;
    let (a, p, g) = arrays(actions, positions, gripper)?;
    let ep = episode_of(&a, p.as_ref(), g.as_ref(), external.as_ref())?;
    let labels = if msk_core::labelers::long_work(ep.actions.rows(), params.window) {
        interruptible(py, None, |stop| {
            msk_core::annotate_until(&ep, &params, stop)
        })?
    } else {
        py.detach(|| msk_core::annotate(&ep, &params))
    }
    .map_err(PyMskError)?;
    labels_to_py(py, labels)
}

/// A flag that stops a batch (`annotate_many`, `annotate_block`) from another thread: once
/// set, the batch starts no further episode, its kernels whose time grows with the window
/// leave off between blocks of frames, and it raises `Stopped`.
#[pyclass(module = "skip_cli._msk", name = "Stop", frozen)]
struct PyStop(msk_core::Stop);

#[pymethods]
impl PyStop {
    #[new]
    fn new() -> Self {
        Self(msk_core::Stop::new())
    }

    /// Ask the batches that hold this flag to stop.
    fn set(&self) {
        self.0.set();
    }

    /// Whether `set` was called.
    fn is_set(&self) -> bool {
        self.0.is_set()
    }
}

/// The name of the thread that runs a batch (as `top -H` and `/proc/<pid>/task/*/comm`
/// show it; Rayon's threads, when this thread starts them, inherit it).
const BATCH_THREAD: &str = "msk-batch";

/// How often a batch run from Python looks at the interpreter's signals.
const SIGNAL_POLL: Duration = Duration::from_millis(50);

/// Runs a batch without the GIL, under a stop flag that it hands to `work`.
///
/// The batch runs on a thread of its own (named [`BATCH_THREAD`]) under a child of the
/// caller's `stop` (`Stopped` once that is set). On the main thread (the only one whose
/// Python signal handlers run) this thread looks at the interpreter's signals every
/// [`SIGNAL_POLL`]: where a handler raises (Ctrl-C), the child is set, the batch gives up,
/// and that exception is raised, the caller's `stop` left as it was. Without it a Ctrl-C
/// waited for the whole batch. On any other thread this one waits without taking the GIL
/// again (a daemon thread's batch may outlive the interpreter).
fn interruptible<T: Send>(
    py: Python<'_>,
    stop: Option<&Bound<'_, PyStop>>,
    work: impl FnOnce(&msk_core::Stop) -> T + Send,
) -> PyResult<T> {
    let main = on_main_thread(py)?;
    // Set by the caller's flag too; a Ctrl-C sets this one alone.
    let own = stop.map_or_else(msk_core::Stop::new, |s| s.get().0.child());
    py.detach(|| {
        std::thread::scope(|scope| {
            let (done, result) = mpsc::channel();
            let flag = &own;
            std::thread::Builder::new()
                .name(BATCH_THREAD.to_owned())
                .spawn_scoped(scope, move || done.send(work(flag)))
                .map_err(|e| PyRuntimeError::new_err(format!("cannot start a thread: {e}")))?;
            if !main {
                return result
                    .recv()
                    .map_err(|_| PyRuntimeError::new_err("the labeling thread failed"));
            }
            loop {
                match result.recv_timeout(SIGNAL_POLL) {
                    Ok(out) => return Ok(out),
                    Err(RecvTimeoutError::Timeout) => {
                        #[allow(clippy::redundant_closure_for_method_calls)] // lifetimes
                        let signals = Python::attach(|py| py.check_signals());
                        if let Err(e) = signals {
                            own.set();
                            drop(result.recv());
                            return Err(e);
                        }
                    }
                    // The batch thread died; the scope raises its panic on leaving.
                    Err(RecvTimeoutError::Disconnected) => {
                        return Err(PyRuntimeError::new_err("the labeling thread failed"));
                    }
                }
            }
        })
    })
}

/// Whether this is the interpreter's main thread, the one that runs signal handlers.
fn on_main_thread(py: Python<'_>) -> PyResult<bool> {
    let threading = py.import("threading")?;
    Ok(threading
        .call_method0("current_thread")?
        .is(&threading.call_method0("main_thread")?))
}

/// Raises the error `annotate` would raise for this episode's signals and mask, without
/// labeling it (the checks come before any work; the work can take hours at a huge window).
#[pyfunction]
#[pyo3(signature = (actions, positions, gripper, params, external=None))]
fn check_episode<'py>(
    actions: &Bound<'py, PyAny>,
    positions: Option<&Bound<'py, PyAny>>,
    gripper: Option<&Bound<'py, PyAny>>,
    params: RawParams,
    external: Option<PyReadonlyArray1<'py, f64>>,
) -> PyResult<()> {
    let params = params.resolve()?;
    params.validate().map_err(PyMskError)?;
    let (a, p, g) = arrays(actions, positions, gripper)?;
    let ep = episode_of(&a, p.as_ref(), g.as_ref(), external.as_ref())?;
    msk_core::labelers::validate_episode(&ep, &params).map_err(PyMskError)?;
    Ok(())
}

/// Labels many `(actions, positions | None, gripper | None)` episodes on all cores; results
/// in input order. Raises `NotNative` where an episode is not such a tuple of arrays that
/// [`Array::native`] takes as they are.
#[pyfunction]
#[pyo3(signature = (episodes, params, external=None, stop=None))]
fn annotate_many<'py>(
    py: Python<'py>,
    episodes: Vec<Bound<'py, PyAny>>,
    params: RawParams,
    external: Option<Vec<PyReadonlyArray1<'py, f64>>>,
    stop: Option<&Bound<'py, PyStop>>,
) -> PyResult<Vec<LabelsTuple<'py>>> {
    let params = params.resolve()?;
    if let Some(masks) = &external {
        if masks.len() != episodes.len() {
            return Err(PyMskError(MskError::ExternalCount {
                got: masks.len(),
                expected: episodes.len(),
            })
            .into());
        }
    }
    let not_native = || NotNative::new_err("episode not taken as it is");
    let native = |obj: Bound<'py, PyAny>| -> PyResult<Option<Array<'py>>> {
        if obj.is_none() {
            Ok(None)
        } else {
            Array::native(&obj).map(Some).ok_or_else(not_native)
        }
    };
    let mut arrays = Vec::with_capacity(episodes.len());
    for ep in &episodes {
        let ep = ep
            .cast::<PyTuple>()
            .ok()
            .filter(|t| t.len() == 3)
            .ok_or_else(not_native)?;
        let a = native(ep.get_item(0)?)?.ok_or_else(not_native)?;
        arrays.push((a, native(ep.get_item(1)?)?, native(ep.get_item(2)?)?));
    }
    let mut eps = Vec::with_capacity(arrays.len());
    for (i, (a, p, g)) in arrays.iter().enumerate() {
        let mask = match &external {
            Some(m) => Some(slice1("external mask", &m[i])?),
            None => None,
        };
        // The checks of each signal (zero columns, say) name the episode, as the core's do.
        let episode = || -> PyResult<msk_core::Episode<'_>> {
            Ok(msk_core::Episode {
                actions: a.signal("actions")?,
                positions: p.as_ref().map(|x| x.signal("positions")).transpose()?,
                gripper: g.as_ref().map(|x| x.signal("gripper")).transpose()?,
                external: mask,
            })
        };
        match episode() {
            Ok(ep) => eps.push(ep),
            Err(e) => {
                // The first episode refused, in input order, is the one reported: an earlier
                // one the core refuses (a NaN, say) comes before this one's shape.
                params.validate().map_err(PyMskError)?;
                let earlier = eps.iter().enumerate().find_map(|(index, ep)| {
                    msk_core::labelers::validate_episode(ep, &params)
                        .err()
                        .map(|error| MskError::InEpisode {
                            index,
                            error: Box::new(error),
                        })
                });
                return Err(earlier.map_or_else(|| in_episode(py, i, &e), |m| PyMskError(m).into()));
            }
        }
    }
    let labels = interruptible(py, stop, |stop| {
        msk_core::annotate_many_until(&eps, &params, Some(stop))
    })?
    .map_err(PyMskError)?;
    labels.into_iter().map(|l| labels_to_py(py, l)).collect()
}

/// `e` with its message prefixed by `episode {index}: `, of the same exception type.
fn in_episode(py: Python<'_>, index: usize, e: &PyErr) -> PyErr {
    let message = e
        .value(py)
        .str()
        .map_or_else(|_| String::new(), |m| m.to_string());
    PyErr::from_type(e.get_type(py), format!("episode {index}: {message}"))
}

type BlockTuple<'py> = (
    Bound<'py, PyArray1<f32>>,
    Bound<'py, PyArray1<f32>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray1<i64>>,
    Bound<'py, PyArray1<i64>>,
    Bound<'py, PyArray2<i64>>,
    Bound<'py, PyArray1<i64>>,
    Bound<'py, PyArray1<f64>>,
);

/// Labels consecutive episodes stored end to end (episode e spans rows
/// `[ends[e-1], ends[e])` of every signal) on all cores; returns the concatenated (ratio f32,
/// bend f32, keyframe, key, next_key_start, t_star), the segments (M, 2), the segment counts
/// and the thresholds per episode. `gripper_episodes` marks the episodes whose `g` is
/// `gripper` (all when None).
#[pyfunction]
#[pyo3(signature = (actions, positions, gripper, ends, params, gripper_episodes=None, stop=None))]
fn annotate_block<'py>(
    py: Python<'py>,
    actions: &Bound<'py, PyAny>,
    positions: Option<&Bound<'py, PyAny>>,
    gripper: Option<&Bound<'py, PyAny>>,
    ends: PyReadonlyArray1<'py, i64>,
    params: RawParams,
    gripper_episodes: Option<PyReadonlyArray1<'py, bool>>,
    stop: Option<&Bound<'py, PyStop>>,
) -> PyResult<BlockTuple<'py>> {
    let params = params.resolve()?;
    let a = Array::extract("actions", actions)?;
    let p = optional("positions", positions)?;
    let g = optional("gripper", gripper)?;
    let actions = a.signal("actions")?;
    let ends = slice1("ends", &ends)?
        .iter()
        .map(|&e| usize::try_from(e))
        .collect::<Result<Vec<usize>, _>>()
        .map_err(|_| {
            PyMskError(MskError::BlockEnds {
                frames: actions.rows(),
                detail: "a negative end".to_owned(),
            })
        })?;
    let mask = gripper_episodes
        .as_ref()
        .map(|m| slice1("gripper_episodes", m))
        .transpose()?;
    let block = msk_core::Block {
        actions,
        positions: p.as_ref().map(|x| x.signal("positions")).transpose()?,
        gripper: g.as_ref().map(|x| x.signal("gripper")).transpose()?,
        gripper_episodes: mask,
        ends: &ends,
    };
    let l = interruptible(py, stop, |stop| {
        msk_core::annotate_block_until(&block, &params, Some(stop))
    })?
    .map_err(PyMskError)?;
    let segments = segments_to_py(py, l.segments)?;
    Ok((
        l.ratio.into_pyarray(py),
        l.bend.into_pyarray(py),
        l.keyframe.into_pyarray(py),
        l.key.into_pyarray(py),
        l.next_key_start.into_pyarray(py),
        l.t_star.into_pyarray(py),
        segments,
        l.segment_counts.into_pyarray(py),
        l.threshold.into_pyarray(py),
    ))
}

/// SPEC section 1's binary-like rule for each part `column[starts[i]..starts[i+1]]` of a
/// column (the last part runs to the end).
#[pyfunction]
#[pyo3(signature = (column, starts))]
fn binary_like_many<'py>(
    py: Python<'py>,
    column: PyReadonlyArray1<'py, f64>,
    starts: PyReadonlyArray1<'py, i64>,
) -> PyResult<Bound<'py, PyArray1<bool>>> {
    let x = slice1("column", &column)?;
    let starts = slice1("starts", &starts)?;
    let mut bounds = Vec::with_capacity(starts.len() + 1);
    for &s in starts {
        let s = usize::try_from(s).ok().filter(|&s| s <= x.len());
        match (s, bounds.last()) {
            (Some(s), Some(&prev)) if s >= prev => bounds.push(s),
            (Some(s), None) => bounds.push(s),
            _ => {
                return Err(DataError::new_err(format!(
                    "part starts must be non-decreasing and within the column's {} values",
                    x.len()
                )))
            }
        }
    }
    bounds.push(x.len());
    let out: Vec<bool> = py.detach(|| {
        bounds
            .windows(2)
            .map(|w| {
                x.get(w[0]..w[1])
                    .is_some_and(msk_core::keyframes::binary_like)
            })
            .collect()
    });
    Ok(out.into_pyarray(py))
}

type PerFrame = fn(&Signal<'_>, usize) -> msk_core::Result<Vec<f64>>;
type PerFrameUntil = fn(&Signal<'_>, usize, &msk_core::Stop) -> msk_core::Result<Vec<f64>>;

/// One per-frame signal of `x` (named `name`) by `f` over windows of `window` frames (by
/// `until`, Ctrl-C taken, where it is `msk_core::labelers::long_work`).
fn per_frame<'py>(
    py: Python<'py>,
    name: &'static str,
    x: &Bound<'py, PyAny>,
    window: i64,
    (f, until): (PerFrame, PerFrameUntil),
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let w = msk_core::params::window(window).map_err(PyMskError)?;
    let a = Array::extract(name, x)?;
    let s = a.signal(name)?;
    // A thread of its own costs as much as a short episode's labels: long work only.
    let out = if msk_core::labelers::long_work(s.rows(), w) {
        interruptible(py, None, |stop| until(&s, w, stop))?
    } else {
        py.detach(|| f(&s, w))
    }
    .map_err(PyMskError)?;
    Ok(out.into_pyarray(py))
}

/// The high-frequency ratio r of every frame (SPEC section 2, step 4).
#[pyfunction]
#[pyo3(signature = (actions, window))]
fn high_ratio<'py>(
    py: Python<'py>,
    actions: &Bound<'py, PyAny>,
    window: i64,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let f = (
        msk_core::high_ratio as PerFrame,
        msk_core::high_ratio_until as PerFrameUntil,
    );
    per_frame(py, "actions", actions, window, f)
}

/// The bend score b of every frame (SPEC section 2, step 6).
#[pyfunction]
#[pyo3(signature = (positions, window))]
fn bend_score<'py>(
    py: Python<'py>,
    positions: &Bound<'py, PyAny>,
    window: i64,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let f = (
        msk_core::bend as PerFrame,
        msk_core::bend_until as PerFrameUntil,
    );
    per_frame(py, "positions", positions, window, f)
}

/// Raises the core's `ParameterError` for parameters it refuses, as any labeling call would
/// before it looks at data (and without labeling anything, whatever the window).
#[pyfunction]
#[pyo3(signature = (params))]
fn check_params(params: RawParams) -> PyResult<()> {
    params.resolve()?.validate().map_err(PyMskError)?;
    Ok(())
}

/// Whether labels of `params` read the end-effector positions and the gripper signal
/// (`Params::uses_positions`, `uses_gripper`): what skip-annotate reads of a source.
#[pyfunction]
#[pyo3(signature = (params))]
fn signals_used(params: RawParams) -> PyResult<(bool, bool)> {
    let params = params.resolve()?;
    Ok((params.uses_positions(), params.uses_gripper()))
}

type ChunksTuple<'py> = (Bound<'py, PyArray3<f64>>, Bound<'py, PyArray2<bool>>);

/// Chunk targets (T, H, d) and masks (T, H) from `t_star` (SPEC section 4).
#[pyfunction]
#[pyo3(signature = (actions, t_star, horizon))]
fn relabel_chunks<'py>(
    py: Python<'py>,
    actions: &Bound<'py, PyAny>,
    t_star: PyReadonlyArray1<'py, i64>,
    horizon: i64,
) -> PyResult<ChunksTuple<'py>> {
    let h = msk_core::params::count("horizon", horizon).map_err(PyMskError)?;
    let a = Array::extract("actions", actions)?;
    let s = a.signal("actions")?;
    let ts = slice1("t_star", &t_star)?;
    let values = s.rows().saturating_mul(h).saturating_mul(s.cols());
    let chunks = if msk_core::relabel::long_relabel(values) {
        // Gigabytes to write: Ctrl-C (and the memory refusal) must not wait for them.
        interruptible(py, None, |stop| {
            msk_core::relabel_chunks_until(&s, ts, h, Some(stop))
        })?
    } else {
        py.detach(|| msk_core::relabel_chunks(&s, ts, h))
    }
    .map_err(PyMskError)?;
    let (t, d) = (s.rows(), s.cols());
    let targets = Array3::from_shape_vec((t, h, d), chunks.targets)
        .map_err(|e| DataError::new_err(e.to_string()))?
        .into_pyarray(py);
    let mask = chunks.mask.into_pyarray(py).reshape([t, h])?;
    Ok((targets, mask))
}

#[pymodule]
fn _msk(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("SkipError", m.py().get_type::<SkipError>())?;
    m.add("ParameterError", m.py().get_type::<ParameterError>())?;
    m.add("DataError", m.py().get_type::<DataError>())?;
    m.add("NotNative", m.py().get_type::<NotNative>())?;
    m.add("Stopped", m.py().get_type::<Stopped>())?;
    m.add_class::<PyStop>()?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_function(wrap_pyfunction!(annotate, m)?)?;
    m.add_function(wrap_pyfunction!(annotate_many, m)?)?;
    m.add_function(wrap_pyfunction!(annotate_block, m)?)?;
    m.add_function(wrap_pyfunction!(binary_like_many, m)?)?;
    m.add_function(wrap_pyfunction!(check_episode, m)?)?;
    m.add_function(wrap_pyfunction!(check_params, m)?)?;
    m.add_function(wrap_pyfunction!(high_ratio, m)?)?;
    m.add_function(wrap_pyfunction!(bend_score, m)?)?;
    m.add_function(wrap_pyfunction!(relabel_chunks, m)?)?;
    m.add_function(wrap_pyfunction!(signals_used, m)?)?;
    Ok(())
}
