//! The simulated scenario of thesis Sec. 5.3.A: one object of a known true
//! class photographed in a sequence of images, each image with its own
//! distribution P(γ_t | z_t).
//!
//! The thesis does not say how its image clouds were drawn. Here image t's
//! cloud is Dir(κ μ_t) (docs/design.md#sequential-classification): μ_t is
//! the image's mean output (`image_means`, cycled when there are fewer
//! than `images`) and κ (`concentration`) how much dropout spreads it. The
//! single γ_t of a pass without dropout is one more, independent draw of
//! the same Dir(κ μ_t) (the thesis samples it from the cloud's law).

use super::{stream_seed, ObjectSequence, SequenceSet};
use crate::beliefs::sequential::ImageEvidence;
use crate::math::simplex::dirichlet::Dirichlet;
use crate::math::simplex::validate_probability_vector;
use crate::models::MAX_CLOUD_SIZE;
use crate::{Error, Result};
use rand::SeedableRng;
use serde::{Deserialize, Serialize};

/// The largest number of images of a simulated sequence.
pub const MAX_IMAGES: usize = 10_000;

/// The `[sequence]` table of a simulated sequential-classification study.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimSequenceConfig {
    pub classes: Vec<String>,
    /// Index into `classes`.
    pub true_class: usize,
    pub images: usize,
    /// |{γ_1}|; the thesis draws 100.
    pub first_cloud_size: usize,
    /// |{γ_t}| for t > 1; the thesis draws 10.
    pub cloud_size: usize,
    /// κ of each image's Dir(κ μ_t).
    pub concentration: f64,
    /// μ_t, one probability vector per image (cycled).
    pub image_means: Vec<Vec<f64>>,
}

impl SimSequenceConfig {
    /// Checks every field, naming it.
    pub fn validate(&self) -> Result<()> {
        let m = self.classes.len();
        let bad =
            |field: &str, what: String| Err(Error::invalid(format!("sequence.{field}"), what));
        if m < 2 {
            return bad("classes", "expected at least 2 classes".into());
        }
        if self.true_class >= m {
            return bad("true_class", format!("expected an index below {m}"));
        }
        if !(1..=MAX_IMAGES).contains(&self.images) {
            return bad("images", format!("expected 1 to {MAX_IMAGES}"));
        }
        for (field, n) in [
            ("first_cloud_size", self.first_cloud_size),
            ("cloud_size", self.cloud_size),
        ] {
            if !(1..=MAX_CLOUD_SIZE).contains(&n) {
                return bad(field, format!("expected 1 to {MAX_CLOUD_SIZE}"));
            }
        }
        if !(self.concentration.is_finite() && self.concentration > 0.0) {
            return bad("concentration", "expected a finite number > 0".into());
        }
        if self.image_means.is_empty() {
            return bad("image_means", "expected at least one mean".into());
        }
        for (t, mu) in self.image_means.iter().enumerate() {
            let field = format!("sequence.image_means[{t}]");
            if mu.len() != m {
                return Err(Error::invalid(field, format!("expected {m} entries")));
            }
            validate_probability_vector(mu, &field)?;
            if mu.iter().any(|p| *p <= 0.0) {
                return Err(Error::invalid(field, "every entry must be > 0"));
            }
        }
        Ok(())
    }

    /// The sequence of run `seed`: one object, id 1.
    pub fn generate(&self, seed: u64) -> Result<SequenceSet> {
        let mut rng = rand::rngs::StdRng::seed_from_u64(stream_seed(seed, &[1]));
        let mut images = Vec::with_capacity(self.images);
        for t in 0..self.images {
            let mu = &self.image_means[t % self.image_means.len()];
            let law = Dirichlet::new(mu.iter().map(|p| self.concentration * p).collect())?;
            let n = if t == 0 {
                self.first_cloud_size
            } else {
                self.cloud_size
            };
            let cloud = (0..n).map(|_| law.sample(&mut rng)).collect();
            let single = law.sample(&mut rng);
            images.push(ImageEvidence { cloud, single });
        }
        Ok(SequenceSet {
            classes: self.classes.clone(),
            objects: vec![ObjectSequence {
                id: 1,
                true_class: self.true_class,
                image_names: (1..=self.images).map(|t| format!("image {t}")).collect(),
                images,
            }],
        })
    }
}
