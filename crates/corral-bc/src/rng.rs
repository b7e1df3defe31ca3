//! Where training's random streams come from: the one seeded generator
//! ([`corral_wire::rng::SplitMix64`]) with behaviour cloning's own seed mix, so initial weights
//! and minibatch order are a pure function of the training seed, independent of candle's
//! process-wide generator and distinct from the simulator's stream for the same seed.

use corral_wire::rng::SplitMix64;

/// Mixed into every training seed (the first 64 bits of SHA-512's initial state).
const SEED_MIX: u64 = 0x6a09_e667_f3bc_c908;

/// The generator of training stream `seed`.
pub(crate) fn stream(seed: u64) -> SplitMix64 {
    SplitMix64::new(seed ^ SEED_MIX)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_differ_by_seed_and_from_the_plain_generator() {
        assert_eq!(stream(3).next_u64(), stream(3).next_u64());
        assert_ne!(stream(4).next_u64(), stream(3).next_u64());
        assert_ne!(stream(3).next_u64(), SplitMix64::new(3).next_u64());
    }
}
