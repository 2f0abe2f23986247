//! Training sets from a prepared scene's own clouds.

use super::files::ImageName;
use crate::io::scene_file::SceneFile;
use crate::{Error, Result};

/// How [`training_set`] draws rows from a scene.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SceneTrainingOptions {
    /// |W| of summaries, which do not record it (a cloud knows its own).
    pub cloud_size: Option<usize>,
    /// θ = 0 in every row: a model over ψ alone, matching planar inference.
    pub planar: bool,
    /// Leave out the capture points p with p mod N = 0 (p = (index − 1) / 12).
    pub hold_out_every: Option<u32>,
    /// Rows for a class the scene never shows, borrowed from a present one
    /// ([`crate::models::training_set::TrainingSet::stand_in`]).
    pub stand_ins: Vec<StandIn>,
}

/// A class the scene never shows and the present class whose rows it
/// borrows, written `ABSENT=PRESENT` (`--stand-in "book jacket=packet"`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StandIn {
    pub absent: String,
    pub present: String,
}

impl std::str::FromStr for StandIn {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        s.split_once('=')
            .map(|(a, p)| StandIn {
                absent: a.trim().to_string(),
                present: p.trim().to_string(),
            })
            .ok_or_else(|| format!("{s:?}: expected ABSENT=PRESENT"))
    }
}

/// Whether `image` is at a capture point that `hold_out_every` leaves out.
pub fn held_out(image: &str, hold_out_every: Option<u32>) -> Result<bool> {
    Ok(match hold_out_every {
        Some(n) if n > 0 => ((ImageName::parse(image)?.index.saturating_sub(1)) / 12) % n == 0,
        _ => false,
    })
}

/// A training set (the training stage's CSV) from a prepared scene's own
/// detections: per detection with class evidence (a cloud `gamma`, or a
/// classifier summary), a viewpoint and a ground-truth class, one row for
/// the model of that class. Fitting on the scene that is replayed is
/// optimistic: hold out part of it.
pub fn training_set(
    scene: &SceneFile,
    options: &SceneTrainingOptions,
) -> Result<crate::models::training_set::TrainingSet> {
    use crate::models::training_set::{TrainingSample, TrainingSet};
    let d = scene.classes.len().saturating_sub(1);
    let cloud_size = options.cloud_size;
    let mut samples = Vec::new();
    for img in &scene.images {
        if held_out(&img.name, options.hold_out_every)? {
            continue;
        }
        for det in &img.detections {
            let object = scene.objects.iter().find(|o| o.instance == det.instance);
            let class = object
                .and_then(|o| o.class.as_ref())
                .and_then(|c| scene.classes.iter().position(|k| k == c));
            let (Some(class), Some(vp)) = (class, det.viewpoint) else {
                continue;
            };
            let (cloud_size, logit_gamma_mean, logit_gamma_cov) =
                match (&det.gamma, &det.logit_gamma_mean, &det.logit_gamma_cov) {
                    (Some(cloud), _, _) => {
                        let (mean, cov) = crate::math::simplex::cloud::cloud_statistics(cloud);
                        (cloud.len(), mean, cov)
                    }
                    (None, Some(mean), Some(cov)) => (
                        cloud_size.ok_or_else(|| {
                            Error::invalid(
                                "cloud_size",
                                "the detections carry summaries, which do not record their cloud size |W|: state it",
                            )
                        })?,
                        nalgebra::DVector::from_column_slice(mean),
                        nalgebra::DMatrix::from_fn(d, d, |i, j| cov[i][j]),
                    ),
                    _ => continue,
                };
            samples.push(TrainingSample {
                object: det.instance.to_string(),
                image: img.name.clone(),
                class,
                viewpoint: crate::math::geometry::Viewpoint {
                    psi: vp[0],
                    theta: if options.planar { 0.0 } else { vp[1] },
                },
                cloud_size,
                logit_gamma_mean,
                logit_gamma_cov,
            });
        }
    }
    let mut set = TrainingSet {
        classes: scene.classes.clone(),
        samples,
    };
    let index = |name: &str| {
        scene.classes.iter().position(|c| c == name).ok_or_else(|| {
            Error::invalid(
                "stand-in",
                format!("{name:?} is not a class of the scene ({:?})", scene.classes),
            )
        })
    };
    for StandIn { absent, present } in &options.stand_ins {
        let (a, p) = (index(absent)?, index(present)?);
        if set.samples.iter().any(|s| s.class == a) {
            return Err(Error::invalid(
                "stand-in",
                format!("the scene has rows for {absent:?}: it needs no stand-in"),
            ));
        }
        set.stand_in(a, p)?;
    }
    set.validate()?;
    Ok(set)
}
