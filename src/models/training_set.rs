//! Training sets D_c = {x_rel, {lγ}} of the classifier uncertainty models
//! (Sec. 5.C): one row per (object image, class model), holding the image's
//! viewpoint (ψ, θ) and the statistics of its MC-dropout cloud in logit
//! space (6.14), E(lγ) and the unbiased Σ(lγ) (docs/design.md#cloud-statistics).
//!
//! The CSV format, written by data preparation and by
//! [`simulate`] (`eusbsp simulate-training-set`):
//!
//! ```text
//! object,image,class_index,class,psi,theta,cloud_size,mean_0,…,mean_{d-1},cov_0_0,cov_0_1,…,cov_{d-1}_{d-1}
//! ```
//!
//! d = m − 1 logit dimensions (reference class m − 1); `class_index` is the
//! class' position in the candidate list and `class` its name, so the file
//! carries its own class order; ψ, θ in radians; the covariance as its upper
//! triangle, row by row.

use crate::fs::write_atomic;
use crate::math::geometry::Viewpoint;
use crate::math::simplex::cloud::cloud_statistics;
use crate::models::ClassifierUncertaintyModel;
use crate::{Error, Result};
use nalgebra::{DMatrix, DVector};
use rand::{Rng, RngExt};
use std::collections::BTreeMap;
use std::f64::consts::{FRAC_PI_2, PI};
use std::path::Path;

/// One row: the cloud of one image, for the model of its object's class.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainingSample {
    /// The object (a BigBIRD object, an AVD instance, `sim`).
    pub object: String,
    /// The image the cloud comes from.
    pub image: String,
    /// Index of the class in the set's class list.
    pub class: usize,
    pub viewpoint: Viewpoint,
    /// |W|, the number of weight realizations of the cloud.
    pub cloud_size: usize,
    /// E(lγ) ∈ R^{m−1}.
    pub logit_gamma_mean: DVector<f64>,
    /// Σ(lγ), unbiased.
    pub logit_gamma_cov: DMatrix<f64>,
}

/// A training set: the class list (its order fixes the logit coordinates)
/// and the rows.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainingSet {
    pub classes: Vec<String>,
    pub samples: Vec<TrainingSample>,
}

/// Names of the upper-triangle covariance columns for d logit dimensions.
fn cov_columns(d: usize) -> Vec<String> {
    (0..d)
        .flat_map(|i| (i..d).map(move |j| format!("cov_{i}_{j}")))
        .collect()
}

fn header(d: usize) -> Vec<String> {
    let mut h: Vec<String> = [
        "object",
        "image",
        "class_index",
        "class",
        "psi",
        "theta",
        "cloud_size",
    ]
    .map(String::from)
    .to_vec();
    h.extend((0..d).map(|i| format!("mean_{i}")));
    h.extend(cov_columns(d));
    h
}

impl TrainingSet {
    /// Number of logit dimensions m − 1.
    pub fn logit_dim(&self) -> usize {
        self.classes.len().saturating_sub(1)
    }

    /// Checks the class indices, the dimensions and that every covariance
    /// is symmetric positive semi-definite with finite entries.
    pub fn validate(&self) -> Result<()> {
        let m = self.classes.len();
        if m < 2 {
            return Err(Error::invalid(
                "classes",
                format!("a training set needs at least 2 classes, got {m}"),
            ));
        }
        let d = m - 1;
        for (i, s) in self.samples.iter().enumerate() {
            let field = |f: &str| format!("samples[{i}].{f}");
            if s.class >= m {
                return Err(Error::invalid(
                    field("class"),
                    format!("class index {} but only {m} classes", s.class),
                ));
            }
            if s.logit_gamma_mean.len() != d || s.logit_gamma_cov.shape() != (d, d) {
                return Err(Error::invalid(
                    field("lgamma"),
                    format!("expected {d} logit dimensions for {m} classes"),
                ));
            }
            check_sample_values(s).map_err(|(name, m)| Error::invalid(field(name), m))?;
        }
        // The file names its classes through its rows: each needs one.
        let missing: Vec<&str> = (0..m)
            .filter(|c| !self.samples.iter().any(|s| s.class == *c))
            .map(|c| self.classes[c].as_str())
            .collect();
        if !missing.is_empty() {
            return Err(Error::invalid(
                "classes",
                format!("no rows for {missing:?}: a training set needs data for every class"),
            ));
        }
        Ok(())
    }

    /// Adds rows for class `absent` borrowed from the rows of class
    /// `present`, with the two classes exchanged: each cloud's γ has its
    /// `absent` and `present` entries swapped, so its logit statistics map
    /// linearly (6.14, last class the reference), E' = A E, Σ' = A Σ Aᵀ with
    /// lγ'_i = lγ_{π(i)} − lγ_{π(m−1)}, lγ_{m−1} = 0. This assumes the
    /// classifier treats the two classes alike; it stands in for data of a
    /// class that the source (e.g. one AVD scene) never shows. Returns the
    /// number of rows added.
    pub fn stand_in(&mut self, absent: usize, present: usize) -> Result<usize> {
        let m = self.classes.len();
        if absent >= m || present >= m || absent == present {
            return Err(Error::invalid(
                "stand-in",
                format!(
                    "expected two different class indices below {m}, got {absent} and {present}"
                ),
            ));
        }
        let d = m - 1;
        let swap = |k: usize| match k {
            k if k == absent => present,
            k if k == present => absent,
            k => k,
        };
        let mut a = DMatrix::zeros(d, d);
        for i in 0..d {
            if swap(i) < d {
                a[(i, swap(i))] += 1.0;
            }
            if swap(d) < d {
                a[(i, swap(d))] -= 1.0;
            }
        }
        let borrowed: Vec<TrainingSample> = self
            .samples
            .iter()
            .filter(|s| s.class == present)
            .map(|s| TrainingSample {
                object: format!("{} (stand-in for {})", s.object, self.classes[absent]),
                class: absent,
                logit_gamma_mean: &a * &s.logit_gamma_mean,
                logit_gamma_cov: &a * &s.logit_gamma_cov * a.transpose(),
                ..s.clone()
            })
            .collect();
        let n = borrowed.len();
        self.samples.extend(borrowed);
        Ok(n)
    }

    /// Writes the CSV atomically (a temporary file renamed into place).
    pub fn write_csv(&self, path: &Path) -> Result<()> {
        self.validate()?;
        let d = self.logit_dim();
        write_atomic(path, |w| {
            let mut out = csv::Writer::from_writer(w);
            out.write_record(header(d)).map_err(csv_io)?;
            for s in &self.samples {
                let mut rec = vec![
                    s.object.clone(),
                    s.image.clone(),
                    s.class.to_string(),
                    self.classes[s.class].clone(),
                    s.viewpoint.psi.to_string(),
                    s.viewpoint.theta.to_string(),
                    s.cloud_size.to_string(),
                ];
                rec.extend(s.logit_gamma_mean.iter().map(|v| v.to_string()));
                for i in 0..d {
                    rec.extend((i..d).map(|j| s.logit_gamma_cov[(i, j)].to_string()));
                }
                out.write_record(&rec).map_err(csv_io)?;
            }
            out.flush()
        })
    }

    /// Reads a CSV written by [`TrainingSet::write_csv`] (or by hand):
    /// every error names the file, the line and the column.
    pub fn read_csv(path: &Path) -> Result<Self> {
        let file_error = |message: String| Error::File {
            path: path.to_path_buf(),
            message,
        };
        let mut reader = csv::Reader::from_path(path).map_err(|e| match e.into_kind() {
            csv::ErrorKind::Io(io) => Error::io(path, io),
            other => file_error(format!("{other:?}")),
        })?;
        let head: Vec<String> = reader
            .headers()
            .map_err(|e| file_error(format!("cannot read the header: {e}")))?
            .iter()
            .map(String::from)
            .collect();
        let d = head.iter().filter(|c| c.starts_with("mean_")).count();
        if d == 0 || head != header(d) {
            return Err(file_error(format!(
                "line 1: unexpected header; expected `{}` with d = m − 1 mean columns \
                 (see `eusbsp simulate-training-set --help` for the format)",
                header(d.max(1)).join(",")
            )));
        }
        let mut names: BTreeMap<usize, (String, usize)> = BTreeMap::new();
        let mut samples = Vec::new();
        for (k, record) in reader.records().enumerate() {
            let line = k + 2;
            let line_error = |message: String| Error::Line {
                path: path.to_path_buf(),
                line,
                message,
            };
            let record = record.map_err(|e| line_error(e.to_string()))?;
            let number = |col: usize| -> Result<f64> {
                let text = record.get(col).unwrap_or("");
                text.trim().parse::<f64>().map_err(|_| {
                    line_error(format!(
                        "column {}: expected a number, got {text:?}",
                        head[col]
                    ))
                })
            };
            let count = |col: usize| -> Result<usize> {
                let text = record.get(col).unwrap_or("");
                text.trim().parse::<usize>().map_err(|_| {
                    line_error(format!(
                        "column {}: expected a non-negative integer, got {text:?}",
                        head[col]
                    ))
                })
            };
            let class = count(2)?;
            let name = record.get(3).unwrap_or("").to_string();
            match names.get(&class) {
                Some((known, first)) if *known != name => {
                    return Err(line_error(format!(
                        "class_index {class} is {name:?} here but {known:?} on line {first}"
                    )))
                }
                Some(_) => {}
                None => {
                    names.insert(class, (name, line));
                }
            }
            let mean = DVector::from_iterator(
                d,
                (0..d).map(|i| number(7 + i)).collect::<Result<Vec<_>>>()?,
            );
            let mut cov = DMatrix::zeros(d, d);
            let mut col = 7 + d;
            for i in 0..d {
                for j in i..d {
                    let v = number(col)?;
                    cov[(i, j)] = v;
                    cov[(j, i)] = v;
                    col += 1;
                }
            }
            let sample = TrainingSample {
                object: record.get(0).unwrap_or("").to_string(),
                image: record.get(1).unwrap_or("").to_string(),
                class,
                viewpoint: Viewpoint {
                    psi: number(4)?,
                    theta: number(5)?,
                },
                cloud_size: count(6)?,
                logit_gamma_mean: mean,
                logit_gamma_cov: cov,
            };
            check_sample_values(&sample).map_err(|(_, m)| line_error(m))?;
            samples.push(sample);
        }
        let m = d + 1;
        if let Some(missing) = (0..m).find(|c| !names.contains_key(c)) {
            return Err(file_error(format!(
                "{d} logit columns mean {m} classes, but no row has class_index {missing}"
            )));
        }
        if let Some((&extra, (_, line))) = names.range(m..).next() {
            return Err(Error::Line {
                path: path.to_path_buf(),
                line: *line,
                message: format!(
                    "class_index {extra} out of range: {d} logit columns mean {m} classes"
                ),
            });
        }
        let classes = names.into_values().map(|(n, _)| n).collect();
        Ok(Self { classes, samples })
    }
}

fn csv_io(e: csv::Error) -> std::io::Error {
    std::io::Error::other(e)
}

/// Finite values, a cloud of at least 2, and a symmetric positive
/// semi-definite covariance (a cloud covariance can be singular but never
/// indefinite).
/// Why a sample's values are not what they stand for, with the field at fault.
fn check_sample_values(s: &TrainingSample) -> std::result::Result<(), (&'static str, String)> {
    let (psi, theta) = (s.viewpoint.psi, s.viewpoint.theta);
    // A little slack for angles wrapped in f32 or printed rounded.
    let slack = 1e-6;
    if !(psi.abs() <= PI + slack) {
        return Err((
            "viewpoint.psi",
            format!("psi = {psi}: expected an angle in [−π, π] (radians)"),
        ));
    }
    if !(theta.abs() <= FRAC_PI_2 + slack) {
        return Err((
            "viewpoint.theta",
            format!("theta = {theta}: expected an elevation in [−π/2, π/2] (radians)"),
        ));
    }
    if s.cloud_size > crate::models::MAX_CLOUD_SIZE {
        return Err((
            "cloud_size",
            format!(
                "cloud_size {}: more than {} members",
                s.cloud_size,
                crate::models::MAX_CLOUD_SIZE
            ),
        ));
    }
    if s.cloud_size < 2 {
        return Err((
            "cloud_size",
            format!(
                "cloud_size {}: a cloud covariance needs at least 2 members",
                s.cloud_size
            ),
        ));
    }
    if s.logit_gamma_mean
        .iter()
        .chain(s.logit_gamma_cov.iter())
        .any(|v| !v.is_finite())
    {
        return Err((
            "lgamma",
            "mean and covariance entries must be finite".into(),
        ));
    }
    let sym = s.logit_gamma_cov.clone().symmetric_eigenvalues();
    let scale = sym.iter().fold(1e-300_f64, |a, v| a.max(v.abs()));
    if let Some(v) = sym.iter().find(|v| **v < -1e-9 * scale) {
        return Err((
            "lgamma",
            format!("the covariance is not positive semi-definite (eigenvalue {v:e})"),
        ));
    }
    Ok(())
}

/// Where the simulated viewpoints lie.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ViewpointLayout {
    /// `count` azimuths evenly spaced over (−π, π], at θ = 0.
    Grid { count: usize },
    /// `count` azimuths uniform over (−π, π], θ uniform in [0, theta_max].
    Random { count: usize, theta_max: f64 },
}

/// [`simulate`] from a model spec, with classes named `class-0`, `class-1`,
/// … and draws from a generator seeded by `seed`.
pub fn simulate_from_spec(
    spec: &crate::models::ClassifierModelSpec,
    layout: ViewpointLayout,
    cloud_size: usize,
    seed: u64,
) -> Result<TrainingSet> {
    use rand::SeedableRng;
    let model = spec.build()?;
    let classes = (0..model.num_classes())
        .map(|c| format!("class-{c}"))
        .collect();
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    simulate(model.as_ref(), classes, layout, cloud_size, &mut rng)
}

/// The most probability vectors [`simulate`] draws.
pub const MAX_SIMULATED_MEMBERS: usize = 100_000_000;

/// A training set drawn from a model (`eusbsp simulate-training-set`): at
/// every viewpoint and for every class, a cloud of `cloud_size` members
/// from LG(h_c, Σ_c), summarised by its sample statistics exactly as a real
/// classifier's cloud would be. All classes share the viewpoints, as in a
/// turntable capture.
pub fn simulate(
    model: &dyn ClassifierUncertaintyModel,
    classes: Vec<String>,
    layout: ViewpointLayout,
    cloud_size: usize,
    rng: &mut dyn Rng,
) -> Result<TrainingSet> {
    let m = model.num_classes();
    if classes.len() != m {
        return Err(Error::invalid(
            "classes",
            format!("{} class names for a model with {m} classes", classes.len()),
        ));
    }
    if !(2..=super::MAX_CLOUD_SIZE).contains(&cloud_size) {
        return Err(Error::invalid(
            "cloud_size",
            format!(
                "a cloud needs 2 to {} members, got {cloud_size}",
                super::MAX_CLOUD_SIZE
            ),
        ));
    }
    let count = match layout {
        ViewpointLayout::Grid { count } | ViewpointLayout::Random { count, .. } => count,
    };
    // Every member is drawn and summarised: bound the work, not the memory
    // of a failed allocation.
    let members = count.checked_mul(m).and_then(|n| n.checked_mul(cloud_size));
    if members.is_none_or(|n| n > MAX_SIMULATED_MEMBERS) {
        return Err(Error::invalid(
            "viewpoints",
            format!(
                "{count} viewpoints × {m} classes × {cloud_size} members is more than \
                 {MAX_SIMULATED_MEMBERS} draws: ask for fewer viewpoints or a smaller cloud"
            ),
        ));
    }
    if let ViewpointLayout::Random { theta_max, .. } = layout {
        // An elevation: the samples' θ must lie in [0, π/2] (else every
        // sample is refused, and the error named the first sample's field).
        if !(0.0..=FRAC_PI_2).contains(&theta_max) {
            return Err(Error::invalid(
                "theta_max",
                format!(
                    "{} rad: expected an elevation from 0 to π/2",
                    crate::error::readable(theta_max)
                ),
            ));
        }
    }
    let viewpoints: Vec<Viewpoint> = match layout {
        ViewpointLayout::Grid { count } => (0..count)
            .map(|i| Viewpoint {
                psi: PI - 2.0 * PI * (i as f64) / (count as f64),
                theta: 0.0,
            })
            .collect(),
        ViewpointLayout::Random { count, theta_max } => (0..count)
            .map(|_| Viewpoint {
                psi: PI - 2.0 * PI * rng.random::<f64>(),
                theta: theta_max * rng.random::<f64>(),
            })
            .collect(),
    };
    let mut samples = Vec::with_capacity(viewpoints.len() * m);
    for (i, viewpoint) in viewpoints.iter().enumerate() {
        for class in 0..m {
            let cloud = model.sample_cloud(class, viewpoint, cloud_size, rng)?;
            let (logit_gamma_mean, logit_gamma_cov) = cloud_statistics(&cloud);
            samples.push(TrainingSample {
                object: "sim".into(),
                image: format!("view-{i}"),
                class,
                viewpoint: *viewpoint,
                cloud_size,
                logit_gamma_mean,
                logit_gamma_cov,
            });
        }
    }
    Ok(TrainingSet { classes, samples })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::models::{SimMClass, SimUnequalCov};
    use rand::SeedableRng;
    use std::error::Error as _;

    use crate::TestResult;

    /// Stand-in rows equal the statistics of the clouds with the two γ
    /// entries swapped, computed directly; with and without the reference class.
    #[test]
    fn stand_in_rows_are_the_swapped_clouds() -> TestResult {
        let mut rng = rand::rngs::StdRng::seed_from_u64(9);
        let model = SimMClass::new(4)?;
        let vp = Viewpoint {
            psi: 0.4,
            theta: 0.0,
        };
        let cloud = model.sample_cloud(1, &vp, 30, &mut rng)?;
        let (mean, cov) = crate::math::simplex::cloud::cloud_statistics(&cloud);
        for (absent, present) in [(0, 1), (3, 1), (1, 3)] {
            let mut set = TrainingSet {
                classes: vec!["a".into(), "b".into(), "c".into(), "d".into()],
                samples: vec![TrainingSample {
                    object: "o".into(),
                    image: "i".into(),
                    class: present,
                    viewpoint: vp,
                    cloud_size: 30,
                    logit_gamma_mean: mean.clone(),
                    logit_gamma_cov: cov.clone(),
                }],
            };
            assert_eq!(set.stand_in(absent, present)?, 1);
            let swapped: Vec<Vec<f64>> = cloud
                .iter()
                .map(|g| {
                    let mut g = g.clone();
                    g.swap(absent, present);
                    g
                })
                .collect();
            let (m2, c2) = crate::math::simplex::cloud::cloud_statistics(&swapped);
            let row = &set.samples[1];
            assert_eq!(row.class, absent);
            assert!(
                (&row.logit_gamma_mean - m2).amax() < 1e-12,
                "{absent}, {present}"
            );
            assert!(
                (&row.logit_gamma_cov - c2).amax() < 1e-12,
                "{absent}, {present}"
            );
        }
        Ok(())
    }

    #[test]
    fn round_trip_keeps_every_value() -> TestResult {
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let model = SimMClass::new(3)?;
        let names = vec!["a".to_string(), "b".into(), "c".into()];
        let set = simulate(
            &model,
            names,
            ViewpointLayout::Random {
                count: 7,
                theta_max: 0.5,
            },
            10,
            &mut rng,
        )?;
        assert_eq!(set.samples.len(), 21);
        let dir = tempfile::tempdir()?;
        let path = dir.path().join("d.csv");
        set.write_csv(&path)?;
        let back = TrainingSet::read_csv(&path)?;
        assert_eq!(back, set);
        Ok(())
    }

    #[test]
    fn simulated_clouds_estimate_the_model() -> TestResult {
        // 4000 clouds of 10 at ψ = π: the average cloud mean and the average
        // unbiased covariance converge to h and Σ (within 4 standard errors).
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        let n = 4000;
        let model = SimUnequalCov;
        let mut one_view = || {
            simulate(
                &model,
                vec!["a".into(), "b".into()],
                ViewpointLayout::Grid { count: 1 },
                10,
                &mut rng,
            )
        };
        let set = one_view()?;
        let vp = set.samples[0].viewpoint;
        assert!((vp.psi - PI).abs() < 1e-15);
        let mut sum_mean = [0.0; 2];
        let mut sum_cov = [0.0; 2];
        for _ in 0..n {
            let s = one_view()?;
            for c in 0..2 {
                sum_mean[c] += s.samples[c].logit_gamma_mean[0];
                sum_cov[c] += s.samples[c].logit_gamma_cov[(0, 0)];
            }
        }
        for c in 0..2 {
            let lik = model.likelihood(c, &vp)?;
            let var = lik.cov[(0, 0)];
            let se_mean = (var / 10.0 / n as f64).sqrt();
            // Var of the unbiased sample variance: 2σ⁴/(n−1).
            let se_var = (2.0 * var * var / 9.0 / n as f64).sqrt();
            assert!((sum_mean[c] / n as f64 - lik.mean[0]).abs() < 4.0 * se_mean);
            assert!((sum_cov[c] / n as f64 - var).abs() < 4.0 * se_var);
        }
        Ok(())
    }

    fn write(dir: &Path, text: &str) -> std::io::Result<std::path::PathBuf> {
        let p = dir.join("bad.csv");
        std::fs::write(&p, text)?;
        Ok(p)
    }

    #[test]
    fn bad_files_name_the_line_and_column() -> TestResult {
        let dir = tempfile::tempdir()?;
        let head = "object,image,class_index,class,psi,theta,cloud_size,mean_0,cov_0_0\n";
        let cases = [
            (
                format!("{head}o,i,0,a,0.1,0,10,x,1\no,i,1,b,0,0,10,0,1\n"),
                "bad.csv:2: column mean_0: expected a number",
            ),
            (
                format!("{head}o,i,0,a,0.1,0,10,0,1\no,i,0,b,0,0,10,0,1\n"),
                "bad.csv:3: class_index 0 is \"b\" here but \"a\" on line 2",
            ),
            (
                format!("{head}o,i,0,a,0.1,0,10,0,-1\n"),
                "bad.csv:2: the covariance is not positive semi-definite",
            ),
            (
                format!("{head}o,i,0,a,0.1,0,10,0,1\n"),
                "no row has class_index 1",
            ),
            (
                format!("{head}o,i,0,a,0.1,0,1,0,1\no,i,1,b,0,0,10,0,1\n"),
                "bad.csv:2: cloud_size 1",
            ),
            (
                "object,image,class\n".to_string(),
                "bad.csv: line 1: unexpected header",
            ),
        ];
        for (text, expected) in cases {
            let p = write(dir.path(), &text)?;
            let err = TrainingSet::read_csv(&p)
                .err()
                .ok_or("accepted a bad file")?;
            let msg = err.to_string();
            assert!(
                msg.contains(expected),
                "{msg:?} lacks {expected:?} (source {:?})",
                err.source()
            );
        }
        Ok(())
    }
}
