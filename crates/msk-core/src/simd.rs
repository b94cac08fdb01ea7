//! Run-time choice between a plain and an AVX2+FMA build of the same loops.
//!
//! The hot loops are written once, generic over [`MulAdd`], and compiled twice: plain (the
//! SSE2 baseline every x86-64 machine has) and inside a `target_feature(enable = "avx2,fma")`
//! function chosen at run time, so no `target-cpu` flag can break a user's machine.

/// `a * b + c`, fused where the build has FMA.
pub(crate) trait MulAdd {
    fn madd(a: f64, b: f64, c: f64) -> f64;
}

/// Separate multiply and add.
pub(crate) struct Plain;

impl MulAdd for Plain {
    #[inline(always)]
    fn madd(a: f64, b: f64, c: f64) -> f64 {
        a * b + c
    }
}

/// One fused multiply-add (only ever called from an FMA build).
#[cfg(target_arch = "x86_64")]
pub(crate) struct Fused;

#[cfg(target_arch = "x86_64")]
impl MulAdd for Fused {
    #[inline(always)]
    fn madd(a: f64, b: f64, c: f64) -> f64 {
        a.mul_add(b, c)
    }
}

/// True where the AVX2+FMA builds may run.
#[inline]
pub(crate) fn has_avx2_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Defines `$name(args)` that runs `$kernel::<Fused>` in an AVX2+FMA build where the CPU has
/// them, else `$kernel::<Plain>`.
macro_rules! dispatch {
    ($vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? => $kernel:ident) => {
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2,fma")]
                fn fast($($arg: $ty),*) $(-> $ret)? {
                    $kernel::<$crate::simd::Fused>($($arg),*)
                }
                if $crate::simd::has_avx2_fma() {
                    // SAFETY: the CPU has AVX2 and FMA, checked on the line above.
                    return unsafe { fast($($arg),*) };
                }
            }
            $kernel::<$crate::simd::Plain>($($arg),*)
        }
    };
}

pub(crate) use dispatch;
