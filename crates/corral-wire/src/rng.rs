//! The one seeded random number generator of corral: SplitMix64 with a Box–Muller normal on
//! `libm`, so that every stream is a pure function of its seed, bit for bit on every platform.
//!
//! The simulator draws resets, scenes and scripted operators from it, `dataset augment` its
//! noise and crops, behaviour cloning its initial weights and minibatch order. The simulator's
//! stream is part of the dataset contract (`corral replay` re-simulates recorded episodes from
//! config, seed and actions and compares bit for bit), so nothing here may change what a given
//! seed draws. Callers that want a stream of their own derive its seed at the call site (e.g.
//! `seed ^ CONSTANT`).
//!
//! ```
//! use corral_wire::rng::SplitMix64;
//! let mut a = SplitMix64::new(7);
//! let mut b = SplitMix64::new(7);
//! assert_eq!(a.normal().to_bits(), b.normal().to_bits());
//! assert!(a.below(3) < 3);
//! ```

/// SplitMix64 (Steele, Lea, Flood 2014): 64 bits of state, passes BigCrush; good enough for
/// initial states, operator and augmentation noise, weight initialisation and shuffling. Not
/// for cryptography (keys and secrets come from the OS, see [`crate::auth`]).
#[derive(Debug, Clone)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// A generator whose whole output is fixed by `seed`.
    pub fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)`, 53 bits of precision (one [`SplitMix64::next_u64`]).
    pub fn next_f64(&mut self) -> f64 {
        // 53-bit integers are exact in an f64.
        #[allow(clippy::cast_precision_loss)]
        let v = (self.next_u64() >> 11) as f64;
        v * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in `[low, high)` (one [`SplitMix64::next_f64`]).
    pub fn uniform(&mut self, low: f64, high: f64) -> f64 {
        low + (high - low) * self.next_f64()
    }

    /// Uniform in `0..n`, as `next_u64() % n` (one draw; the modulo bias is below 2^-40 for
    /// any `n` under 2^24). `n = 0` is read as 1 and gives 0.
    pub fn below(&mut self, n: usize) -> usize {
        let n = (n as u64).max(1);
        // The remainder is below `n`, which came from a usize.
        #[allow(clippy::cast_possible_truncation)]
        let i = (self.next_u64() % n) as usize;
        i
    }

    /// Standard normal by the Box–Muller transform on `libm` (two [`SplitMix64::next_f64`]
    /// draws per value; the pair's second value is not kept, so every call costs the same two
    /// draws). `libm` is pure Rust, so the bits do not depend on the platform's C library.
    pub fn normal(&mut self) -> f64 {
        // 1 - u is in (0, 1], so the logarithm is finite.
        let u1 = 1.0 - self.next_f64();
        let u2 = self.next_f64();
        libm::sqrt(-2.0 * libm::log(u1)) * libm::cos(std::f64::consts::TAU * u2)
    }

    /// `true` with probability `p` (one [`SplitMix64::next_f64`]).
    pub fn chance(&mut self, p: f64) -> bool {
        self.next_f64() < p
    }

    /// Fisher–Yates shuffle, drawing [`SplitMix64::below`] from the last index down.
    pub fn shuffle<T>(&mut self, items: &mut [T]) {
        for i in (1..items.len()).rev() {
            let j = self.below(i + 1);
            items.swap(i, j);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_stream_and_ranges_hold() {
        let mut a = SplitMix64::new(42);
        let mut b = SplitMix64::new(42);
        for _ in 0..1000 {
            assert_eq!(a.next_u64(), b.next_u64());
        }
        assert_ne!(SplitMix64::new(4).next_u64(), SplitMix64::new(3).next_u64());
        let mut c = SplitMix64::new(7);
        let mut sum = 0.0;
        for _ in 0..10_000 {
            let u = c.uniform(-2.0, 3.0);
            assert!((-2.0..3.0).contains(&u));
            assert!(c.below(7) < 7);
            sum += c.normal();
        }
        // Mean of 10k standard normals: |mean| < 4 sigma / sqrt(n) = 0.04.
        assert!((sum / 10_000.0).abs() < 0.04, "mean {}", sum / 10_000.0);
        assert_eq!(c.below(0), 0);
        let mut v: Vec<u32> = (0..50).collect();
        c.shuffle(&mut v);
        let mut sorted = v.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..50).collect::<Vec<_>>());
        assert_ne!(v, sorted);
    }

    #[test]
    fn known_first_output() {
        // Reference value of SplitMix64 seeded with 0 (first output).
        assert_eq!(SplitMix64::new(0).next_u64(), 0xE220_A839_7B1D_CDAF);
    }

    /// The normal draws are pinned bit for bit: a change here changes every recorded episode's
    /// re-simulation (`corral replay`), every augmented copy and every trained policy.
    #[test]
    fn normal_draws_are_pinned_bit_for_bit() {
        let mut rng = SplitMix64::new(42);
        let draws: Vec<u64> = (0..4).map(|_| rng.normal().to_bits()).collect();
        assert_eq!(draws, PINNED_NORMALS_SEED_42);
        let mut rng = SplitMix64::new(0x5eed);
        assert_eq!(rng.below(1000), PINNED_BELOW_SEED_5EED);
        assert_eq!(rng.uniform(-1.0, 1.0).to_bits(), PINNED_UNIFORM_SEED_5EED);
    }

    // Computed once (x86-64 Linux) and written down; every platform must draw these bits.
    const PINNED_NORMALS_SEED_42: [u64; 4] = [
        0x3FEC_3B62_0EE5_015B,
        0xBFDC_DAB9_6FE7_9013,
        0x3FC8_1BF0_69D2_5A44,
        0x3FCC_1B68_0EA2_BC5D,
    ];
    const PINNED_BELOW_SEED_5EED: usize = 52;
    const PINNED_UNIFORM_SEED_5EED: u64 = 0xBFD5_66C5_F4F2_2040;
}
