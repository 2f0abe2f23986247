//! Per-image classifier summaries in the format of AVD's
//! `classification_data_vgg.json` (docs/design.md#avd-summaries): keyed by
//! image name, parallel lists with one entry per detection.

use crate::{Error, Result};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;

/// One detection's precomputed classifier summary.
#[derive(Debug, Clone, PartialEq)]
pub struct ClassifiedDetection {
    pub instance: u32,
    pub difficulty: u8,
    /// Radians, box centre in the camera frame (bearing positive to the left).
    pub bearing: f64,
    pub elevation: f64,
    /// Metres; `None` where depth was missing (stored as 0).
    pub range: Option<f64>,
    pub logit_gamma_mean: Vec<f64>,
    pub logit_gamma_cov: Vec<Vec<f64>>,
    pub cpv: Vec<f64>,
}

#[derive(Deserialize)]
struct RawClassified {
    #[serde(rename = "DA")]
    da: Vec<Vec<f64>>,
    #[serde(rename = "Angles")]
    angles: Vec<Vec<f64>>,
    #[serde(rename = "Range")]
    range: Vec<f64>,
    #[serde(rename = "LG expectation")]
    mean: Vec<Vec<f64>>,
    #[serde(rename = "LG covariance")]
    cov: Vec<Vec<f64>>,
    #[serde(rename = "CPV")]
    cpv: Vec<Vec<f64>>,
}

/// A whole number in `0..=max` stored as a JSON number, or why not.
fn whole(v: f64, max: u32) -> std::result::Result<u32, String> {
    if v.fract() == 0.0 && (0.0..=f64::from(max)).contains(&v) {
        Ok(v as u32)
    } else {
        Err(format!("{v} is not a whole number in 0..={max}"))
    }
}

/// Reads per-image classifier summaries for `m` classes: parallel lists per
/// image, `DA` = [instance, difficulty], `Angles` = [bearing, elevation] in
/// degrees, `Range` (0 = no depth), `LG expectation` (m − 1), `LG covariance`
/// (upper triangle row by row), `CPV` (m).
pub fn read_classifications(
    path: &Path,
    m: usize,
) -> Result<BTreeMap<String, Vec<ClassifiedDetection>>> {
    let text = crate::fs::read_text(path)?;
    let err = |message: String| Error::File {
        path: path.to_path_buf(),
        message,
    };
    let raw: BTreeMap<String, RawClassified> =
        serde_json::from_str(&text).map_err(|e| err(e.to_string()))?;
    let d = m.saturating_sub(1);
    let mut out = BTreeMap::new();
    for (name, r) in raw {
        let n = r.da.len();
        if [
            r.angles.len(),
            r.range.len(),
            r.mean.len(),
            r.cov.len(),
            r.cpv.len(),
        ]
        .iter()
        .any(|&l| l != n)
        {
            return Err(err(format!("{name}: the lists DA, Angles, Range, LG expectation, LG covariance, CPV differ in length")));
        }
        let mut dets = Vec::with_capacity(n);
        for k in 0..n {
            let item = |what: String| err(format!("{name}: detection {k}: {what}"));
            let (da, angles) = (&r.da[k], &r.angles[k]);
            if da.len() != 2 || angles.len() != 2 {
                return Err(item("DA and Angles need 2 numbers each".into()));
            }
            if r.mean[k].len() != d || r.cov[k].len() != d * (d + 1) / 2 || r.cpv[k].len() != m {
                return Err(item(format!(
                    "expected {d} logit means, {} covariance entries and {m} probabilities for {m} classes",
                    d * (d + 1) / 2
                )));
            }
            let instance = whole(da[0], u32::MAX).map_err(|e| item(format!("DA instance: {e}")))?;
            let difficulty =
                whole(da[1], u8::MAX.into()).map_err(|e| item(format!("DA difficulty: {e}")))?;
            let mut cov = vec![vec![0.0; d]; d];
            let mut idx = 0;
            for i in 0..d {
                for j in i..d {
                    cov[i][j] = r.cov[k][idx];
                    cov[j][i] = r.cov[k][idx];
                    idx += 1;
                }
            }
            dets.push(ClassifiedDetection {
                instance,
                difficulty: difficulty as u8,
                bearing: angles[0].to_radians(),
                elevation: angles[1].to_radians(),
                range: (r.range[k] > 0.0).then_some(r.range[k]),
                logit_gamma_mean: r.mean[k].clone(),
                logit_gamma_cov: cov,
                cpv: r.cpv[k].clone(),
            });
        }
        out.insert(name, dets);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TestResult;

    fn write(text: &str) -> std::result::Result<tempfile::NamedTempFile, std::io::Error> {
        let mut f = tempfile::NamedTempFile::new()?;
        std::io::Write::write_all(&mut f, text.as_bytes())?;
        Ok(f)
    }

    const ONE: &str = r#"{"a.jpg": {"DA": [[15, 4]], "Angles": [[-47.0, -0.5]], "Range": [0.0],
        "LG expectation": [[2.2]], "LG covariance": [[0.8]], "CPV": [[0.7, 0.3]]}}"#;

    #[test]
    fn reads_one_detection_and_refuses_bad_numbers() -> TestResult {
        let f = write(ONE)?;
        let read = read_classifications(f.path(), 2)?;
        let det = &read["a.jpg"][0];
        assert_eq!((det.instance, det.difficulty, det.range), (15, 4, None));
        assert!((det.bearing + 47f64.to_radians()).abs() < 1e-15);
        for (from, to, want) in [
            ("[[15, 4]]", "[[15.5, 4]]", "DA instance: 15.5"),
            ("[[15, 4]]", "[[-1, 4]]", "DA instance: -1"),
            ("[[15, 4]]", "[[15, 300]]", "DA difficulty: 300"),
            ("[[0.7, 0.3]]", "[[0.7]]", "expected 1 logit means"),
        ] {
            let f = write(&ONE.replace(from, to))?;
            let err = read_classifications(f.path(), 2).unwrap_err().to_string();
            assert!(
                err.contains("a.jpg: ") && err.contains(want),
                "{want:?}: {err}"
            );
        }
        Ok(())
    }
}
