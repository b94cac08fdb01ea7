//! Borrowed (T, d) signals in f32 or f64, read as f64.

use crate::error::{MskError, Result};
use crate::simd::{dispatch, MulAdd};

/// The samples of a signal, borrowed in the caller's dtype.
#[derive(Debug, Clone, Copy)]
pub enum Data<'a> {
    F32(&'a [f32]),
    F64(&'a [f64]),
}

impl<'a> From<&'a [f32]> for Data<'a> {
    fn from(x: &'a [f32]) -> Self {
        Self::F32(x)
    }
}

impl<'a> From<&'a [f64]> for Data<'a> {
    fn from(x: &'a [f64]) -> Self {
        Self::F64(x)
    }
}

impl Data<'_> {
    fn len(&self) -> usize {
        match self {
            Self::F32(x) => x.len(),
            Self::F64(x) => x.len(),
        }
    }
}

/// A row-major (frames x columns) signal: a C-order NumPy array of shape (T, d).
#[derive(Debug, Clone, Copy)]
pub struct Signal<'a> {
    data: Data<'a>,
    rows: usize,
    cols: usize,
}

impl<'a> Signal<'a> {
    /// Wraps `data` as `rows` frames of `cols` columns; `name` is used in errors.
    pub fn new(
        name: &'static str,
        data: impl Into<Data<'a>>,
        rows: usize,
        cols: usize,
    ) -> Result<Self> {
        let data = data.into();
        if rows.checked_mul(cols) != Some(data.len()) {
            return Err(MskError::Shape {
                name,
                len: data.len(),
                rows,
                cols,
            });
        }
        if cols == 0 && rows > 0 {
            return Err(MskError::ZeroWidth { name });
        }
        Ok(Self { data, rows, cols })
    }

    /// Frames (T).
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Columns (d).
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// The first NaN or Inf, as (frame, column).
    pub fn first_non_finite(&self) -> Option<(usize, usize)> {
        self.scan().err()
    }

    /// Fails with `NonFinite` naming `name` on the first NaN or Inf.
    pub fn check_finite(&self, name: &'static str) -> Result<()> {
        self.check(name).map(|_| ())
    }

    /// Fails with `NonFinite` naming `name` on the first NaN or Inf; else the power of two
    /// the signal is labeled at ([`Shift`]), found in the same pass over the samples.
    pub fn check(&self, name: &'static str) -> Result<Shift> {
        self.scan().map_err(|(frame, column)| MskError::NonFinite {
            name,
            frame,
            column,
        })
    }

    /// [`Signal::check`] without the name: the first NaN or Inf as (frame, column), or the
    /// shift.
    fn scan(&self) -> std::result::Result<Shift, (usize, usize)> {
        fn find<F: Copy + Into<f64>>(x: &[F], cols: usize) -> (usize, usize) {
            let i = x
                .iter()
                .position(|&v| !v.into().is_finite())
                .unwrap_or_default();
            (i / cols.max(1), i % cols.max(1))
        }
        let (bad, largest) = match self.data {
            // f32's whole range lies inside [`IN_RANGE`]: never shifted.
            Data::F32(x) => (sweep_f32_dispatch(x), 0.0),
            Data::F64(x) => sweep_f64_dispatch(x),
        };
        if bad {
            return Err(match self.data {
                Data::F32(x) => find(x, self.cols),
                Data::F64(x) => find(x, self.cols),
            });
        }
        Ok(Shift::for_largest(largest))
    }

    /// This signal times 2^`shift` ([`Signal::check`] finds it), written into `buf`; the
    /// signal itself where the shift is 0.
    pub fn scaled<'b>(&self, shift: Shift, buf: &'b mut Vec<f64>) -> Signal<'b>
    where
        'a: 'b,
    {
        let Data::F64(x) = self.data else {
            return *self;
        };
        if shift == Shift::NONE {
            return *self;
        }
        buf.clear();
        buf.extend(x.iter().map(|&v| times_pow2(v, shift.0)));
        Signal {
            data: Data::F64(buf),
            rows: self.rows,
            cols: self.cols,
        }
    }

    /// Column `c` as f64, written into `out` (length T).
    pub fn column_into(&self, c: usize, out: &mut [f64]) {
        fn copy<F: Copy + Into<f64>>(x: &[F], cols: usize, c: usize, out: &mut [f64]) {
            for (o, v) in out.iter_mut().zip(x.iter().skip(c).step_by(cols)) {
                *o = (*v).into();
            }
        }
        match self.data {
            Data::F32(x) => copy(x, self.cols, c, out),
            Data::F64(x) => copy(x, self.cols, c, out),
        }
    }

    /// The signal as f64 in column-major order: column c occupies `[c*T, (c+1)*T)`.
    pub fn to_columns(&self) -> Vec<f64> {
        let mut out = vec![0.0; self.rows * self.cols];
        self.columns_into(&mut out);
        out
    }

    /// Every column as f64 into `out` (length T x d, column-major), in one pass over the
    /// frames.
    pub fn columns_into(&self, out: &mut [f64]) {
        fn copy<F: Copy + Into<f64>>(x: &[F], rows: usize, cols: usize, out: &mut [f64]) {
            if rows == 0 || cols == 0 {
                return;
            }
            if cols == 1 {
                for (o, &v) in out.iter_mut().zip(x) {
                    *o = v.into();
                }
                return;
            }
            for (t, row) in x.chunks_exact(cols).enumerate().take(rows) {
                for (c, &v) in row.iter().enumerate() {
                    if let Some(o) = out.get_mut(c * rows + t) {
                        *o = v.into();
                    }
                }
            }
        }
        match self.data {
            Data::F32(x) => copy(x, self.rows, self.cols, out),
            Data::F64(x) => copy(x, self.rows, self.cols, out),
        }
    }

    /// Step 1 of SPEC section 2 as columns, in one pass over the samples: column c of `out`
    /// (length T x d, column-major) is `v[0] = 0`, `v[t] = a[t, c] - a[t-1, c]`.
    pub fn velocity_columns_into(&self, out: &mut [f64]) {
        velocity_columns_dispatch(self.data, self.rows, self.cols, out);
    }

    /// Every column as f64, edge-padded: `out` (length `(front + T + back) x d`) holds per
    /// column `front` copies of its first sample, its T samples and `back` copies of its
    /// last, so that the windows of SPEC section 2, step 2 are contiguous slices.
    pub fn padded_columns_into(&self, front: usize, back: usize, out: &mut Vec<f64>) {
        out.clear();
        out.resize((front + self.rows + back) * self.cols, 0.0);
        padded_columns_dispatch(self.data, self.rows, self.cols, front, back, out);
    }

    /// Frames `[lo, hi)` as a signal of their own (clamped to the signal's frames).
    #[must_use]
    pub fn slice_rows(&self, lo: usize, hi: usize) -> Signal<'a> {
        let hi = hi.min(self.rows);
        let lo = lo.min(hi);
        let (a, b) = (lo * self.cols, hi * self.cols);
        let data = match self.data {
            Data::F32(x) => Data::F32(&x[a..b]),
            Data::F64(x) => Data::F64(&x[a..b]),
        };
        Signal {
            data,
            rows: hi - lo,
            cols: self.cols,
        }
    }

    /// Value at (frame, column) as f64; the caller keeps both in range.
    pub fn get(&self, t: usize, c: usize) -> f64 {
        let i = t * self.cols + c;
        match self.data {
            Data::F32(x) => x.get(i).map_or(f64::NAN, |&v| f64::from(v)),
            Data::F64(x) => x.get(i).copied().unwrap_or(f64::NAN),
        }
    }
}

/// The largest magnitudes of a signal labeled as given: from 2^-400 to 2^400 its
/// differences, their squares and sums of a few thousand of them stay normal numbers
/// (2^-904 .. 2^820). See [`Shift`].
pub const IN_RANGE: std::ops::RangeInclusive<f64> =
    3.872_591_914_849_318_3e-121..=2.582_249_878_086_908_6e120;

/// The power of two a signal is labeled at. Outside [`IN_RANGE`] the squares and their sums
/// of SPEC section 2 would overflow to Inf or underflow to 0 (a signal of 1e160 or 1e-170
/// gave ratios and bends of 0 everywhere), while every quantity of the labels is
/// scale-free; such a signal is labeled times 2^-e, e the binary exponent of its largest
/// magnitude, which scales each sample exactly (but for samples under 2^-1022 of the
/// largest, which become subnormal, far below anything the labels' thresholds of 1e-12 of
/// the largest energy tell from 0): the labels are those of exact arithmetic on the signal
/// as given. In range (every f32 signal is) the shift is 0 and the signal is
/// labeled bit for bit as given.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Shift(pub i32);

impl Shift {
    /// No scaling.
    pub const NONE: Self = Self(0);

    /// The shift of a finite signal whose largest magnitude is `largest`.
    pub fn for_largest(largest: f64) -> Self {
        if largest == 0.0 || IN_RANGE.contains(&largest) {
            Self::NONE
        } else {
            Self(-exponent(largest))
        }
    }
}

/// Lanes of the sweeps: independent accumulators, so that the adds of one lane need not
/// wait for the last (16: two AVX-512 registers, four AVX2 ones).
const LANES: usize = 16;

/// Whether `x` holds a NaN or an Inf (`v * 0` is NaN exactly for those, and a NaN survives
/// the sums), and the largest magnitude of its samples (meaningful where none is NaN or
/// Inf), built for each instruction set (`M` only picks it).
#[inline(always)]
fn sweep_f64<M: MulAdd>(x: &[f64]) -> (bool, f64) {
    let mut acc = [0.0_f64; LANES];
    let mut big = [0.0_f64; LANES];
    let mut chunks = x.chunks_exact(LANES);
    for c in &mut chunks {
        for ((a, m), &v) in acc.iter_mut().zip(&mut big).zip(c) {
            *a += v * 0.0;
            let size = v.abs();
            *m = if size > *m { size } else { *m };
        }
    }
    let rest = chunks.remainder();
    let tail: f64 = rest.iter().map(|&v| v * 0.0).sum();
    let largest = rest.iter().map(|v| v.abs()).chain(big).fold(0.0, f64::max);
    ((acc.iter().sum::<f64>() + tail).is_nan(), largest)
}

dispatch!(fn sweep_f64_dispatch(x: &[f64]) -> (bool, f64) => sweep_f64);

/// Whether `x` holds a NaN or an Inf, as [`sweep_f64`] finds it.
#[inline(always)]
fn sweep_f32<M: MulAdd>(x: &[f32]) -> bool {
    let mut acc = [0.0_f32; LANES];
    let mut chunks = x.chunks_exact(LANES);
    for c in &mut chunks {
        for (a, &v) in acc.iter_mut().zip(c) {
            *a += v * 0.0;
        }
    }
    let tail: f32 = chunks.remainder().iter().map(|&v| v * 0.0).sum();
    (acc.iter().sum::<f32>() + tail).is_nan()
}

dispatch!(fn sweep_f32_dispatch(x: &[f32]) -> bool => sweep_f32);

/// The binary exponent e of a positive finite `x`: `2^e <= x < 2^(e+1)`, subnormals too.
fn exponent(x: f64) -> i32 {
    let biased = ((x.to_bits() >> 52) & 0x7ff) as i32;
    if biased == 0 {
        exponent(x * TWO_TO_64) - 64
    } else {
        biased - 1023
    }
}

/// 2^64.
const TWO_TO_64: f64 = 18_446_744_073_709_551_616.0;

/// `x * 2^k`, in steps whose factors are normal numbers (k may reach +-1100).
fn times_pow2(mut x: f64, mut k: i32) -> f64 {
    while k != 0 {
        let step = k.clamp(-1000, 1000);
        x *= f64::from_bits(((step + 1023) as u64) << 52);
        k -= step;
    }
    x
}

/// [`Signal::velocity_columns_into`], built for each instruction set (`M` only picks it).
#[inline(always)]
fn velocity_columns<M: MulAdd>(data: Data<'_>, rows: usize, cols: usize, out: &mut [f64]) {
    #[inline(always)]
    fn run<F: Copy + Into<f64>>(x: &[F], rows: usize, cols: usize, out: &mut [f64]) {
        if rows == 0 || cols == 0 {
            return;
        }
        let later = x.get(cols..).unwrap_or(&[]).chunks_exact(cols);
        for (c, o) in out.chunks_exact_mut(rows).enumerate().take(cols) {
            o[0] = 0.0;
            for (v, (now, before)) in o[1..]
                .iter_mut()
                .zip(later.clone().zip(x.chunks_exact(cols)))
            {
                *v = now[c].into() - before[c].into();
            }
        }
    }
    /// Frames per block of the fixed-width path: each column's 8 differences are one store.
    const BLOCK: usize = 8;
    /// [`run`] for `D` columns, in blocks of [`BLOCK`] frames: the slices of a block have a
    /// length known to the compiler, so the gathers of a column run without bounds checks.
    #[inline(always)]
    fn run_fixed<F: Copy + Into<f64>, const D: usize>(x: &[F], rows: usize, out: &mut [f64]) {
        if rows == 0 {
            return;
        }
        let mut t = 1;
        while t + BLOCK <= rows {
            let now = &x[t * D..(t + BLOCK) * D];
            let before = &x[(t - 1) * D..(t - 1 + BLOCK) * D];
            for (c, col) in out.chunks_exact_mut(rows).enumerate().take(D) {
                let mut v = [0.0_f64; BLOCK];
                for (i, o) in v.iter_mut().enumerate() {
                    *o = now[i * D + c].into() - before[i * D + c].into();
                }
                col[t..t + BLOCK].copy_from_slice(&v);
            }
            t += BLOCK;
        }
        for (c, col) in out.chunks_exact_mut(rows).enumerate().take(D) {
            col[0] = 0.0;
            for (o, i) in col[t..].iter_mut().zip(t..rows) {
                *o = x[i * D + c].into() - x[(i - 1) * D + c].into();
            }
        }
    }
    macro_rules! by_width {
        ($x:expr) => {
            match cols {
                1 => run_fixed::<_, 1>($x, rows, out),
                2 => run_fixed::<_, 2>($x, rows, out),
                3 => run_fixed::<_, 3>($x, rows, out),
                4 => run_fixed::<_, 4>($x, rows, out),
                5 => run_fixed::<_, 5>($x, rows, out),
                6 => run_fixed::<_, 6>($x, rows, out),
                7 => run_fixed::<_, 7>($x, rows, out),
                8 => run_fixed::<_, 8>($x, rows, out),
                _ => run($x, rows, cols, out),
            }
        };
    }
    match data {
        Data::F32(x) => by_width!(x),
        Data::F64(x) => by_width!(x),
    }
}

dispatch!(fn velocity_columns_dispatch(
    data: Data<'_>,
    rows: usize,
    cols: usize,
    out: &mut [f64],
) => velocity_columns);

/// [`Signal::padded_columns_into`], built for each instruction set (`M` only picks it).
#[inline(always)]
fn padded_columns<M: MulAdd>(
    data: Data<'_>,
    rows: usize,
    cols: usize,
    front: usize,
    back: usize,
    out: &mut [f64],
) {
    #[inline(always)]
    fn run<F: Copy + Into<f64>>(
        x: &[F],
        rows: usize,
        cols: usize,
        front: usize,
        back: usize,
        out: &mut [f64],
    ) {
        if rows == 0 || cols == 0 {
            return;
        }
        let len = front + rows + back;
        for (c, o) in out.chunks_exact_mut(len).enumerate().take(cols) {
            let (head, rest) = o.split_at_mut(front);
            let (body, tail) = rest.split_at_mut(rows);
            for (v, row) in body.iter_mut().zip(x.chunks_exact(cols)) {
                *v = row[c].into();
            }
            head.fill(body[0]);
            tail.fill(body[rows - 1]);
        }
    }
    match data {
        Data::F32(x) => run(x, rows, cols, front, back, out),
        Data::F64(x) => run(x, rows, cols, front, back, out),
    }
}

dispatch!(fn padded_columns_dispatch(
    data: Data<'_>,
    rows: usize,
    cols: usize,
    front: usize,
    back: usize,
    out: &mut [f64],
) => padded_columns);
