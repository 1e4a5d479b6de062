//! The paper's experiments (Section IV) as plain functions over the simulator: the batched
//! validity study ([`validity`]) and recorded runs with a constant ū and ᾱ ([`trace`]), which
//! the figures and the fixed-vs-adaptive comparison are made of.
//!
//! Trial seeds: [`trial_seed`]`(seed, i)` (SplitMix64 of SplitMix64(seed) + i) seeds the
//! simulator; a trial's ᾱ and ū come from a ChaCha8 stream 1 with the same seed, so they do not
//! shift the noise.

pub mod trace;
pub mod validity;

pub use trace::{run_trace, TraceConfig};
pub use validity::{
    run_validity, run_validity_range, summarize, validity_trace, validity_trial, TrialStats,
    ValidityConfig, ValiditySummary,
};

/// SplitMix64: a fast bijective mixer (Steele et al. 2014), used to derive per-trial seeds.
#[inline]
pub fn splitmix64(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

/// The simulator seed of trial `i` of a study seeded with `seed`.
#[inline]
pub fn trial_seed(seed: u64, i: u64) -> u64 {
    splitmix64(splitmix64(seed).wrapping_add(i))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trial_seeds_are_distinct_and_deterministic() {
        let a: Vec<u64> = (0..1000).map(|i| trial_seed(7, i)).collect();
        let mut b = a.clone();
        b.sort_unstable();
        b.dedup();
        assert_eq!(b.len(), a.len());
        assert_eq!(trial_seed(7, 3), a[3]);
        assert_ne!(trial_seed(8, 2), trial_seed(7, 3));
    }
}
