//! One step of the sequential classifier: Alg. 5.1 and its three siblings.

use super::cloud::LambdaCloud;
use crate::models::{DirichletClassifierModel, GAMMA_FLOOR};
use crate::{Error, Result};
use rand::Rng;

/// The four methods of thesis Sec. 5.3.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SequentialMethod {
    /// Naive Bayes without the model, λ_t ∝ λ_{t−1} ⊙ γ_t, one γ per image
    /// (Method-P(c|z)-w/o-model, SSBF).
    Naive,
    /// (5.11) with the model, one γ per image (Method-P(c|z)-w-model).
    Model,
    /// Every product of an old point and a new vector's likelihood
    /// (Method-P(λ|z)-AP): the cloud grows as Π_t N_t; a step that would
    /// pass `max_points` is refused.
    AllPairs { max_points: usize },
    /// Alg. 5.1: `samples` (N_ss) pairs drawn uniformly without replacement
    /// from the N_{t−1} × N_t products, never building the product
    /// (Method-P(λ|z)-SS). All of them while there are at most N_ss.
    SubSampled { samples: usize },
}

impl SequentialMethod {
    /// The name of the method in studies and files.
    pub fn name(&self) -> String {
        match self {
            Self::Naive => "seq-naive".into(),
            Self::Model => "seq-model".into(),
            Self::AllPairs { .. } => "seq-ap".into(),
            Self::SubSampled { samples } => format!("seq-ss-{samples}"),
        }
    }

    /// Whether the method takes each image's whole cloud {γ_t} (AP, SS) or
    /// one γ_t (the forward pass without dropout).
    pub fn uses_cloud(&self) -> bool {
        matches!(self, Self::AllPairs { .. } | Self::SubSampled { .. })
    }

    /// The number of λ points after each image whose vector counts are
    /// `sizes` (as the method sees them: 1 for the single-γ methods), or
    /// why the method cannot run them; checked before a run starts.
    pub fn cloud_sizes(&self, sizes: &[usize]) -> Result<Vec<usize>> {
        let mut n = 1usize;
        let mut out = Vec::with_capacity(sizes.len());
        for (t, &size) in sizes.iter().enumerate() {
            let size = if self.uses_cloud() { size } else { 1 };
            let product = n.checked_mul(size);
            n = match (*self, product) {
                (Self::SubSampled { samples }, p) => p.map_or(samples, |p| p.min(samples)),
                (Self::AllPairs { max_points }, Some(p)) if p <= max_points => p,
                (Self::AllPairs { max_points }, _) => {
                    return Err(Error::invalid(
                        "seq-ap",
                        format!(
                            "all pairs after image {} would hold {} points, over max_points = {max_points}; \
                             cap the images it sees (images = {t}) or use seq-ss",
                            t + 1,
                            product.map_or("more than 2^64".to_string(), |p| p.to_string()),
                        ),
                    ))
                }
                (_, p) => p.unwrap_or(usize::MAX),
            };
            out.push(n);
        }
        Ok(out)
    }
}

/// What one image gives: its MC-dropout cloud {γ_t} and the single γ_t of
/// a forward pass without dropout.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageEvidence {
    pub cloud: Vec<Vec<f64>>,
    pub single: Vec<f64>,
}

/// The belief P(λ_k | z_{1:k}) of one object under one method.
#[derive(Debug, Clone)]
pub struct SequentialBelief<'a> {
    method: SequentialMethod,
    model: &'a DirichletClassifierModel,
    cloud: LambdaCloud,
    /// ln L(γ) of the step's vectors, n × m.
    ln_likelihood: Vec<f64>,
}

impl<'a> SequentialBelief<'a> {
    /// λ_0 = `prior` (Alg. 5.1 line 1; the thesis' prior is uniform).
    pub fn new(
        method: SequentialMethod,
        model: &'a DirichletClassifierModel,
        prior: &[f64],
    ) -> Result<Self> {
        if prior.len() != model.num_classes() {
            return Err(Error::invalid(
                "prior",
                format!(
                    "has {} classes, the model {}",
                    prior.len(),
                    model.num_classes()
                ),
            ));
        }
        Ok(Self {
            method,
            model,
            cloud: LambdaCloud::prior(prior)?,
            ln_likelihood: Vec::new(),
        })
    }

    /// The current cloud {λ_k}.
    pub fn cloud(&self) -> &LambdaCloud {
        &self.cloud
    }

    /// Folds in one image (5.11), (5.14): every vector's likelihood, then the
    /// method's products. `rng` draws SS's pairs (no other method uses it).
    pub fn update(&mut self, image: &ImageEvidence, rng: &mut impl Rng) -> Result<()> {
        let vectors = if self.method.uses_cloud() {
            image.cloud.as_slice()
        } else {
            std::slice::from_ref(&image.single)
        };
        if vectors.is_empty() {
            return Err(Error::invalid("cloud", "an image needs at least one γ"));
        }
        let m = self.model.num_classes();
        self.ln_likelihood.clear();
        self.ln_likelihood.resize(vectors.len() * m, 0.0);
        for (w, (gamma, out)) in vectors
            .iter()
            .zip(self.ln_likelihood.chunks_exact_mut(m))
            .enumerate()
        {
            self.model.check_gamma(gamma, &format!("γ[{w}]"))?;
            match self.method {
                // The naive likelihood of class i is γ^i itself, floored as the model's.
                SequentialMethod::Naive => out
                    .iter_mut()
                    .zip(gamma)
                    .for_each(|(o, g)| *o = g.max(GAMMA_FLOOR).ln()),
                _ => self.model.ln_likelihoods_into(gamma, out),
            }
        }
        let (old, new) = (self.cloud.len(), vectors.len());
        let total = old.checked_mul(new);
        let pairs: Vec<usize> = match (self.method, total) {
            (SequentialMethod::SubSampled { samples }, total)
                if total.is_none_or(|t| t > samples) =>
            {
                let total = total
                    .ok_or_else(|| Error::invalid("seq-ss", "more than 2^64 pairs to draw from"))?;
                let mut drawn = rand::seq::index::sample(rng, total, samples).into_vec();
                // Canonical order: the cloud does not depend on the draw's order.
                drawn.sort_unstable();
                drawn
            }
            (SequentialMethod::AllPairs { max_points }, total)
                if total.is_none_or(|t| t > max_points) =>
            {
                return Err(Error::invalid(
                    "seq-ap",
                    format!("the next cloud would pass max_points = {max_points}"),
                ))
            }
            (_, Some(total)) => (0..total).collect(),
            (_, None) => return Err(Error::invalid("cloud", "more than 2^64 products")),
        };
        let mut next = LambdaCloud::with_capacity(m, pairs.len());
        for p in pairs {
            let (k, w) = (p / new, p % new);
            next.push_product(
                self.cloud.ln_point(k),
                &self.ln_likelihood[w * m..(w + 1) * m],
            );
        }
        self.cloud = next;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TestResult;
    use rand::rngs::StdRng;
    use rand::SeedableRng;

    fn thesis() -> Result<DirichletClassifierModel> {
        DirichletClassifierModel::thesis_simulation()
    }

    const UNIFORM: [f64; 3] = [1.0 / 3.0; 3];

    /// L_i(γ) of (5.16) by its closed form (C = 42, 5040, 13.125).
    fn likelihood(g: &[f64]) -> [f64; 3] {
        [
            42.0 * g[0].powi(5),
            5040.0 * g[0] * g[1].powi(6) * g[2],
            13.125 * g[1].sqrt() * g[2],
        ]
    }

    fn image(cloud: Vec<Vec<f64>>) -> ImageEvidence {
        ImageEvidence {
            single: cloud[0].clone(),
            cloud,
        }
    }

    #[test]
    fn two_steps_of_5_11_by_hand() -> TestResult {
        let model = thesis()?;
        let (g1, g2) = ([0.3, 0.4, 0.3], [0.2, 0.5, 0.3]);
        let mut rng = StdRng::seed_from_u64(1);
        let mut belief = SequentialBelief::new(SequentialMethod::Model, &model, &UNIFORM)?;
        belief.update(&image(vec![g1.to_vec()]), &mut rng)?;
        belief.update(&image(vec![g2.to_vec()]), &mut rng)?;
        let (l1, l2) = (likelihood(&g1), likelihood(&g2));
        let unnormalised: Vec<f64> = (0..3).map(|i| l1[i] * l2[i] / 3.0).collect();
        let z: f64 = unnormalised.iter().sum();
        let got = belief.cloud().summary();
        for i in 0..3 {
            assert!((got.expected[i] - unnormalised[i] / z).abs() < 1e-14);
            assert_eq!(got.sigma[i], 0.0);
        }
        // Naive Bayes multiplies the γ themselves.
        let mut naive = SequentialBelief::new(SequentialMethod::Naive, &model, &UNIFORM)?;
        naive.update(&image(vec![g1.to_vec()]), &mut rng)?;
        naive.update(&image(vec![g2.to_vec()]), &mut rng)?;
        let z: f64 = (0..3).map(|i| g1[i] * g2[i]).sum();
        for i in 0..3 {
            let want = g1[i] * g2[i] / z;
            assert!((naive.cloud().summary().expected[i] - want).abs() < 1e-15);
        }
        Ok(())
    }

    fn random_images(rng: &mut StdRng, sizes: &[usize]) -> Result<Vec<ImageEvidence>> {
        let d = crate::math::simplex::dirichlet::Dirichlet::new(vec![3.0, 4.0, 3.0])?;
        Ok(sizes
            .iter()
            .map(|&n| image((0..n).map(|_| d.sample(rng)).collect()))
            .collect())
    }

    #[test]
    fn all_pairs_equal_brute_force_enumeration() -> TestResult {
        let model = thesis()?;
        let mut rng = StdRng::seed_from_u64(2);
        let images = random_images(&mut rng, &[4, 3, 5])?;
        let method = SequentialMethod::AllPairs { max_points: 60 };
        let mut belief = SequentialBelief::new(method, &model, &UNIFORM)?;
        for im in &images {
            belief.update(im, &mut rng)?;
        }
        assert_eq!(method.cloud_sizes(&[4, 3, 5])?, vec![4, 12, 60]);
        // Every sequence (a, b, c) of one vector per image, in order.
        let mut want = Vec::new();
        for a in &images[0].cloud {
            for b in &images[1].cloud {
                for c in &images[2].cloud {
                    let p: Vec<f64> = (0..3)
                        .map(|i| likelihood(a)[i] * likelihood(b)[i] * likelihood(c)[i])
                        .collect();
                    let z: f64 = p.iter().sum();
                    want.push(p.iter().map(|v| v / z).collect::<Vec<f64>>());
                }
            }
        }
        let got = belief.cloud().points();
        assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(&want) {
            for i in 0..3 {
                assert!((g[i] - w[i]).abs() < 1e-13, "{g:?} vs {w:?}");
            }
        }
        // One more image of 2 vectors passes max_points = 60.
        let more = random_images(&mut rng, &[2])?;
        assert!(belief.update(&more[0], &mut rng).is_err());
        let err = method.cloud_sizes(&[4, 3, 5, 2]).unwrap_err().to_string();
        assert!(
            err.contains("after image 4") && err.contains("120 points"),
            "{err}"
        );
        Ok(())
    }

    /// SS's E(λ) converges to AP's as N_ss grows: mean over 40 seeds of the
    /// squared error, which for a uniform subsample scales as 1/N_ss
    /// (finite-population correction aside). Tolerance: at N_ss = 2000 of
    /// 6000 products the RMS error is below 0.01, and it falls with N_ss.
    #[test]
    fn subsampling_converges_to_all_pairs() -> TestResult {
        let model = thesis()?;
        let mut rng = StdRng::seed_from_u64(3);
        let images = random_images(&mut rng, &[30, 10, 20])?;
        let mut ap = SequentialBelief::new(
            SequentialMethod::AllPairs { max_points: 10_000 },
            &model,
            &UNIFORM,
        )?;
        for im in &images {
            ap.update(im, &mut rng)?;
        }
        let exact = ap.cloud().summary().expected;
        let mut rms = Vec::new();
        for samples in [20, 200, 2000] {
            let mut sq = 0.0;
            for seed in 0..40 {
                let mut rng = StdRng::seed_from_u64(100 + seed);
                let method = SequentialMethod::SubSampled { samples };
                let mut ss = SequentialBelief::new(method, &model, &UNIFORM)?;
                for im in &images {
                    ss.update(im, &mut rng)?;
                }
                assert_eq!(ss.cloud().len(), samples.min(6000));
                let e = ss.cloud().summary().expected;
                sq += (0..3).map(|i| (e[i] - exact[i]).powi(2)).sum::<f64>() / 3.0;
            }
            rms.push((sq / 40.0).sqrt());
        }
        assert!(
            rms[0] > rms[1] && rms[1] > rms[2] && rms[2] < 0.01,
            "{rms:?}"
        );
        Ok(())
    }

    #[test]
    fn subsampled_pairs_are_distinct_and_reproducible() -> TestResult {
        let model = thesis()?;
        let mut rng = StdRng::seed_from_u64(4);
        let images = random_images(&mut rng, &[10, 10])?;
        let run = |seed| -> Result<Vec<Vec<f64>>> {
            let mut rng = StdRng::seed_from_u64(seed);
            let method = SequentialMethod::SubSampled { samples: 30 };
            let mut b = SequentialBelief::new(method, &model, &UNIFORM)?;
            for im in &images {
                b.update(im, &mut rng)?;
            }
            Ok(b.cloud().points())
        };
        let (a, b) = (run(9)?, run(9)?);
        assert_eq!(a, b);
        let mut keys: Vec<String> = a.iter().map(|p| format!("{p:?}")).collect();
        keys.sort();
        keys.dedup();
        assert_eq!(keys.len(), 30, "pairs drawn twice");
        Ok(())
    }
}
