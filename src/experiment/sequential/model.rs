//! Each object's classifier model: the given θ, or θ fitted leaving the
//! object out.

use super::config::{ModelConfig, TrainingVectors};
use crate::math::simplex::dirichlet::FitOptions;
use crate::models::{ClassFit, DirichletClassifierModel};
use crate::worlds::sequences::SequenceSet;
use crate::Result;

/// The model object `o` of `set` is classified with, and how each class
/// was fitted (empty for a given model).
pub fn object_model(
    config: &ModelConfig,
    set: &SequenceSet,
    o: usize,
) -> Result<(DirichletClassifierModel, Vec<ClassFit>)> {
    match config {
        ModelConfig::Given { theta } => Ok((DirichletClassifierModel::new(theta)?, Vec::new())),
        ModelConfig::LeaveOneOut { vectors } => DirichletClassifierModel::fit(
            &training_vectors(set, o, *vectors),
            &FitOptions::default(),
        ),
    }
}

/// Per class, the single γ (or the cloud) of every image of every object but
/// `exclude`: the training set of the leave-one-out model of object `exclude`.
fn training_vectors(
    set: &SequenceSet,
    exclude: usize,
    vectors: TrainingVectors,
) -> Vec<Vec<Vec<f64>>> {
    let mut per_class = vec![Vec::new(); set.classes.len()];
    for (o, object) in set.objects.iter().enumerate() {
        if o == exclude {
            continue;
        }
        let class = &mut per_class[object.true_class];
        for image in &object.images {
            match vectors {
                TrainingVectors::Single => class.push(image.single.clone()),
                TrainingVectors::Cloud => class.extend(image.cloud.iter().cloned()),
            }
        }
    }
    per_class
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::beliefs::sequential::ImageEvidence;
    use crate::math::simplex::dirichlet::Dirichlet;
    use crate::worlds::sequences::ObjectSequence;
    use crate::TestResult;
    use rand::SeedableRng;

    fn object(
        id: u32,
        class: usize,
        law: &Dirichlet,
        rng: &mut rand::rngs::StdRng,
    ) -> ObjectSequence {
        let images: Vec<ImageEvidence> = (0..40)
            .map(|_| {
                let g = law.sample(rng);
                ImageEvidence {
                    cloud: vec![g.clone()],
                    single: g,
                }
            })
            .collect();
        ObjectSequence {
            id,
            true_class: class,
            image_names: vec![String::new(); images.len()],
            images,
        }
    }

    /// The model of object o must not change when o's own images do: a
    /// fit that saw them would.
    #[test]
    fn leave_one_out_never_sees_the_object() -> TestResult {
        let mut rng = rand::rngs::StdRng::seed_from_u64(8);
        let laws = [
            Dirichlet::new(vec![5.0, 1.0])?,
            Dirichlet::new(vec![1.0, 4.0])?,
        ];
        let mut set = SequenceSet {
            classes: vec!["a".into(), "b".into()],
            objects: (0..6)
                .map(|k| object(k, (k % 2) as usize, &laws[(k % 2) as usize], &mut rng))
                .collect(),
        };
        let config = ModelConfig::LeaveOneOut {
            vectors: TrainingVectors::Single,
        };
        for o in 0..set.objects.len() {
            let (before, fits) = object_model(&config, &set, o)?;
            assert_eq!(fits.iter().map(|f| f.samples).sum::<usize>(), 5 * 40);
            let saved = set.objects[o].clone();
            for im in &mut set.objects[o].images {
                im.single = vec![0.5, 0.5];
            }
            let (after, _) = object_model(&config, &set, o)?;
            assert_eq!(before, after, "object {o}'s model saw its own images");
            // Another object's change does move it: the test can fail.
            let other = (o + 2) % set.objects.len();
            let saved_other = set.objects[other].clone();
            set.objects[other].images[0].single = vec![0.01, 0.99];
            assert_ne!(before, object_model(&config, &set, o)?.0);
            set.objects[other] = saved_other;
            set.objects[o] = saved;
        }
        Ok(())
    }
}
