//! Seeded randomness helpers. Every stochastic routine takes its RNG from
//! the caller; this module only lets `rand_distr` samplers draw from a
//! `&mut dyn Rng` (trait objects keep model traits object-safe).

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

/// Adapter: a `&mut dyn Rng` as a sized RNG.
pub(crate) struct DynRng<'a>(pub &'a mut dyn Rng);

impl rand::TryRng for DynRng<'_> {
    type Error = std::convert::Infallible;
    fn try_next_u32(&mut self) -> Result<u32, Self::Error> {
        Ok(self.0.next_u32())
    }
    fn try_next_u64(&mut self) -> Result<u64, Self::Error> {
        Ok(self.0.next_u64())
    }
    fn try_fill_bytes(&mut self, dst: &mut [u8]) -> Result<(), Self::Error> {
        self.0.fill_bytes(dst);
        Ok(())
    }
}

/// One draw of N(0, 1).
pub(crate) fn standard_normal(rng: &mut dyn Rng) -> f64 {
    StandardNormal.sample(&mut DynRng(rng))
}
