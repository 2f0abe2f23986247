//! Seeds of independent random streams derived from one seed, the same in
//! every process and on every thread (reproducible parallel draws).

/// A seed for one stream of a run (object, purpose), from the run's seed:
/// splitmix64 of their combination, so streams do not overlap and the
/// same inputs give the same stream in every process.
pub fn stream_seed(seed: u64, parts: &[u64]) -> u64 {
    let mut x = seed;
    for &p in parts {
        x = splitmix64(x ^ splitmix64(p.wrapping_add(0x9e37_79b9_7f4a_7c15)));
    }
    splitmix64(x)
}

fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}
