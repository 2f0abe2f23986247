//! The rows of a multi-robot study (docs/design.md#multi-robot): per run,
//! robot, method and step the metrics of Sec. 4.3 — MSDE (4.48), the
//! weighted-average position errors x̃^{w_avg} of the robot and the known
//! objects, the square root of their position covariances, the number of
//! realizations and known objects — and their summaries and paired
//! differences.

use crate::beliefs::distributed::{Fusion, MultiRobotBelief, RealizationEstimate, StepReport};
use crate::experiment::study::rows::{number, plain};
use crate::experiment::study::stats::{mean_std, median};
use crate::experiment::study::PairedRow;
use crate::graph::Key;
use crate::math::geometry::Pose2;
use crate::worlds::multirobot::MultiRobotScenario;
use crate::{Error, Result};
use serde::{Deserialize, Deserializer, Serialize};
use std::collections::BTreeMap;

/// A number written by [`number`] or [`plain`] read back ("" is NaN).
fn read_number<'de, D: Deserializer<'de>>(d: D) -> std::result::Result<f64, D::Error> {
    let s = String::deserialize(d)?;
    if s.is_empty() {
        return Ok(f64::NAN);
    }
    s.parse().map_err(serde::de::Error::custom)
}

/// One row of `steps.csv`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct StepRow {
    pub run: u64,
    pub robot: u32,
    pub method: String,
    pub step: usize,
    /// Objects in the belief (observed, or from slots): the map's size.
    pub objects_known: usize,
    pub realizations: usize,
    /// MSDE (4.48) averaged over the known objects (the thesis' metric).
    #[serde(serialize_with = "number", deserialize_with = "read_number")]
    pub msde_known: f64,
    /// MSDE over every object, an unknown one at its prior (comparable
    /// across maps of different sizes).
    #[serde(serialize_with = "number", deserialize_with = "read_number")]
    pub msde_all: f64,
    /// x̃^{w_avg} of the robot position (m).
    #[serde(serialize_with = "number", deserialize_with = "read_number")]
    pub robot_error: f64,
    /// x̃^{w_avg} of the known objects' positions, averaged (m).
    #[serde(serialize_with = "number", deserialize_with = "read_number")]
    pub object_error: f64,
    /// Σ_C w_C √tr Σ_xy of the robot (m).
    #[serde(serialize_with = "number", deserialize_with = "read_number")]
    pub robot_sigma: f64,
    /// The same for the known objects, averaged (m).
    #[serde(serialize_with = "number", deserialize_with = "read_number")]
    pub object_sigma: f64,
    /// Slots newly fused at this step.
    pub slots_fused: usize,
    /// The robot's stack when it stepped: `robot:stamp` per slot (Table A.1).
    pub stamps: String,
    pub pruned: usize,
    pub capped: bool,
    #[serde(serialize_with = "plain", deserialize_with = "read_number")]
    pub step_seconds: f64,
}

/// The true position error of an estimate.
fn distance(p: &Pose2, truth: &Pose2) -> f64 {
    (p.x - truth.x).hypot(p.y - truth.y)
}

/// √tr of the position block of a 3×3 covariance.
fn position_sigma(cov: &nalgebra::DMatrix<f64>) -> f64 {
    (cov[(0, 0)] + cov[(1, 1)]).max(0.0).sqrt()
}

/// MSDE (4.48) of a class marginal against the true class.
pub fn msde(p: &[f64], class: usize) -> f64 {
    let m = p.len() as f64;
    p.iter()
        .enumerate()
        .map(|(i, q)| (f64::from(u8::from(i == class)) - q).powi(2))
        .sum::<f64>()
        / m
}

/// The row of one belief after step `k` of run `run` (robot index `i`).
#[allow(clippy::too_many_arguments)]
pub fn step_row(
    scenario: &MultiRobotScenario,
    i: usize,
    belief: &MultiRobotBelief,
    estimates: &[RealizationEstimate],
    report: &StepReport,
    stamps: &BTreeMap<u32, u32>,
    run: u64,
    k: usize,
) -> Result<StepRow> {
    let truth = scenario.robots[i]
        .truth
        .get(k)
        .ok_or_else(|| Error::invalid("scenario", format!("no true pose at step {k}")))?;
    let robot = Key::Robot(k as u32);
    let weighted = |key: Key, f: &dyn Fn(&Pose2, &nalgebra::DMatrix<f64>) -> f64| -> f64 {
        estimates
            .iter()
            .filter_map(|e| e.poses.get(&key).map(|(p, c)| e.weight * f(p, c)))
            .sum()
    };
    let known: Vec<_> = scenario
        .objects
        .iter()
        .filter(|o| belief.objects().contains(&o.id))
        .collect();
    let mean_over_known = |f: &dyn Fn(&crate::worlds::da::TrueObject) -> f64| {
        mean_std(&known.iter().map(|o| f(o)).collect::<Vec<_>>()).0
    };
    // MSDE of every object once; the known ones are a subset.
    let msde_of: Vec<(u32, f64)> = scenario
        .objects
        .iter()
        .map(|o| (o.id, msde(&belief.class_marginal(o.id), o.class)))
        .collect();
    let msde_all = mean_std(&msde_of.iter().map(|(_, v)| *v).collect::<Vec<_>>()).0;
    Ok(StepRow {
        run,
        robot: scenario.robots[i].id,
        method: belief.fusion().name().into(),
        step: k,
        objects_known: known.len(),
        realizations: belief.num_components(),
        msde_known: mean_over_known(&|o| {
            msde_of
                .iter()
                .find(|(id, _)| *id == o.id)
                .map_or(f64::NAN, |(_, v)| *v)
        }),
        msde_all,
        robot_error: weighted(robot, &|p, _| distance(p, truth)),
        object_error: mean_over_known(&|o| {
            weighted(Key::Object(o.id), &|p, _| distance(p, &o.pose))
        }),
        robot_sigma: weighted(robot, &|_, c| position_sigma(c)),
        object_sigma: mean_over_known(&|o| weighted(Key::Object(o.id), &|_, c| position_sigma(c))),
        slots_fused: report.slots_fused,
        stamps: stamps
            .iter()
            .map(|(r, s)| format!("{r}:{s}"))
            .collect::<Vec<_>>()
            .join(";"),
        pruned: report.pruned,
        capped: report.capped,
        step_seconds: report.seconds,
    })
}

/// One row of `summary.csv`: a method's final-step metrics over runs and
/// robots (mean and σ), and its mean over steps ≥ 10 where the thesis reads
/// its localization claim.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct SummaryRow {
    pub method: String,
    /// (run, robot) pairs.
    pub samples: usize,
    pub metric: String,
    #[serde(serialize_with = "number")]
    pub final_mean: f64,
    #[serde(serialize_with = "number")]
    pub final_std: f64,
    #[serde(serialize_with = "number")]
    pub mean_from_step_10: f64,
}

/// A metric: its name and how to read it from a row.
pub type Metric = (&'static str, fn(&StepRow) -> f64);

/// The metrics summarised.
pub const METRICS: [Metric; 8] = [
    ("msde_known", |r| r.msde_known),
    ("msde_all", |r| r.msde_all),
    ("robot_error", |r| r.robot_error),
    ("object_error", |r| r.object_error),
    ("robot_sigma", |r| r.robot_sigma),
    ("object_sigma", |r| r.object_sigma),
    ("realizations", |r| r.realizations as f64),
    ("objects_known", |r| r.objects_known as f64),
];

/// Per (run, robot) of a method: the final value and the mean over steps ≥ 10.
fn per_sample(
    rows: &[StepRow],
    method: &str,
    f: fn(&StepRow) -> f64,
) -> BTreeMap<(u64, u32), (f64, f64)> {
    let mut grouped: BTreeMap<(u64, u32), Vec<&StepRow>> = BTreeMap::new();
    for r in rows.iter().filter(|r| r.method == method) {
        grouped.entry((r.run, r.robot)).or_default().push(r);
    }
    grouped
        .into_iter()
        .map(|(key, mut rs)| {
            rs.sort_by_key(|r| r.step);
            let last = rs.last().map_or(f64::NAN, |r| f(r));
            let late: Vec<f64> = rs.iter().filter(|r| r.step >= 10).map(|r| f(r)).collect();
            (key, (last, mean_std(&late).0))
        })
        .collect()
}

/// `summary.csv`, and the median step time per method.
pub fn summarise(rows: &[StepRow], methods: &[Fusion]) -> (Vec<SummaryRow>, Vec<(String, f64)>) {
    let mut out = Vec::new();
    let mut times = Vec::new();
    for m in methods {
        for (name, f) in METRICS {
            let samples = per_sample(rows, m.name(), f);
            let finals: Vec<f64> = samples.values().map(|v| v.0).collect();
            let late: Vec<f64> = samples.values().map(|v| v.1).collect();
            let (mean, std) = mean_std(&finals);
            out.push(SummaryRow {
                method: m.name().into(),
                samples: samples.len(),
                metric: name.into(),
                final_mean: mean,
                final_std: std,
                mean_from_step_10: mean_std(&late).0,
            });
        }
        let mut seconds: Vec<f64> = rows
            .iter()
            .filter(|r| r.method == m.name())
            .map(|r| r.step_seconds)
            .collect();
        times.push((m.name().to_string(), median(&mut seconds)));
    }
    (out, times)
}

/// `paired.csv`: the distributed belief against each other method.
pub fn paired(rows: &[StepRow], methods: &[Fusion], seed: u64) -> Vec<PairedRow> {
    let mut out = Vec::new();
    if !methods.contains(&Fusion::Distributed) {
        return out;
    }
    for baseline in methods.iter().filter(|m| **m != Fusion::Distributed) {
        for (name, f) in METRICS {
            let ours = per_sample(rows, Fusion::Distributed.name(), f);
            let theirs = per_sample(rows, baseline.name(), f);
            for (over, pick) in [("final", 0usize), ("from-step-10", 1)] {
                let d: Vec<f64> = ours
                    .iter()
                    .filter_map(|(k, a)| {
                        let b = theirs.get(k)?;
                        Some(if pick == 0 { a.0 - b.0 } else { a.1 - b.1 })
                    })
                    .collect();
                out.push(PairedRow::of(
                    over,
                    name,
                    Fusion::Distributed.name(),
                    baseline.name(),
                    &d,
                    seed,
                ));
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn msde_is_zero_when_right_and_one_when_wrong_and_sure() {
        assert_eq!(msde(&[1.0, 0.0], 0), 0.0);
        assert_eq!(msde(&[1.0, 0.0], 1), 1.0);
        assert!((msde(&[0.5, 0.5], 0) - 0.25).abs() < 1e-15);
        assert!((msde(&[0.2, 0.3, 0.5], 2) - (0.04 + 0.09 + 0.25) / 3.0).abs() < 1e-15);
    }

    /// Rows written to CSV and read back are the same (NaN included): what
    /// a robot process hands its parent.
    #[test]
    fn rows_round_trip_through_csv() -> crate::TestResult {
        let row = StepRow {
            run: 3,
            robot: 2,
            method: "distributed".into(),
            step: 7,
            msde_known: 0.1 + 0.2,
            msde_all: f64::NAN,
            robot_error: 1e-300,
            stamps: "1:6;2:7".into(),
            step_seconds: 0.001234,
            ..StepRow::default()
        };
        let mut w = csv::Writer::from_writer(Vec::new());
        w.serialize(&row)?;
        let bytes = w.into_inner().map_err(|e| e.to_string())?;
        let back: StepRow = csv::Reader::from_reader(bytes.as_slice())
            .deserialize()
            .next()
            .ok_or("no row")??;
        assert!(back.msde_all.is_nan());
        assert_eq!(
            StepRow {
                msde_all: 0.0,
                ..back
            },
            StepRow {
                msde_all: 0.0,
                ..row
            }
        );
        Ok(())
    }
}
