//! Seeded inputs shared by the integration tests.
#![allow(dead_code)]

/// A small deterministic generator (SplitMix64), so tests need no RNG crate.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [-1, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }

    pub fn vec(&mut self, n: usize) -> Vec<f64> {
        (0..n).map(|_| self.uniform()).collect()
    }

    /// A (t, d) random walk, row-major.
    pub fn walk(&mut self, t: usize, d: usize) -> Vec<f64> {
        let mut x = vec![0.0; d];
        let mut out = Vec::with_capacity(t * d);
        for _ in 0..t {
            for v in &mut x {
                *v += 0.05 * self.uniform();
            }
            out.extend_from_slice(&x);
        }
        out
    }
}
