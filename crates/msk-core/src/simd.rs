//! Run-time choice between a plain, an AVX2+FMA and an AVX-512+FMA build of the same loops.
//!
//! The hot loops are written once, generic over [`MulAdd`], and compiled three times: plain
//! (the SSE2 baseline every x86-64 machine has) and inside `target_feature(enable =
//! "avx2,fma")` and `target_feature(enable = "avx512f,avx2,fma")` functions chosen at run
//! time, so no `target-cpu` flag can break a user's machine. The two fused builds do the
//! same operations in the same order on every frame (only the frames per register block
//! differ), so they give bit-identical results.

/// `a * b + c`, fused where the build has FMA.
pub(crate) trait MulAdd {
    /// True in the AVX-512 build: register blocks of 8 frames instead of 4.
    const WIDE: bool = false;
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

/// Fused multiply-adds in the AVX-512 build (only ever called from it).
#[cfg(target_arch = "x86_64")]
pub(crate) struct Fused512;

#[cfg(target_arch = "x86_64")]
impl MulAdd for Fused512 {
    const WIDE: bool = true;
    #[inline(always)]
    fn madd(a: f64, b: f64, c: f64) -> f64 {
        a.mul_add(b, c)
    }
}

/// True where the AVX-512 builds may run (AVX-512F besides AVX2 and FMA).
#[inline]
pub(crate) fn has_avx512() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx512f") && has_avx2_fma()
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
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

/// Defines `$name(args)` that runs `$kernel::<Fused512>` in an AVX-512 build, else
/// `$kernel::<Fused>` in an AVX2+FMA build, where the CPU has them, else `$kernel::<Plain>`.
macro_rules! dispatch {
    ($vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? => $kernel:ident) => {
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx2,fma")]
                fn wide($($arg: $ty),*) $(-> $ret)? {
                    $kernel::<$crate::simd::Fused512>($($arg),*)
                }
                #[target_feature(enable = "avx2,fma")]
                fn fast($($arg: $ty),*) $(-> $ret)? {
                    $kernel::<$crate::simd::Fused>($($arg),*)
                }
                if $crate::simd::has_avx512() {
                    // SAFETY: the CPU has AVX-512F, AVX2 and FMA, checked on the line above.
                    return unsafe { wide($($arg),*) };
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
