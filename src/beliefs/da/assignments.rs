//! The data-association hypotheses of one step (Alg. 3.1, PROPWEIGHTS line
//! 2): every injective assignment β_k of the step's n_k detections to the
//! known objects, N!/(N − n_k)! of them when every object is a candidate.

use crate::{Error, Result};

/// Every injective assignment of detection i to one of `candidates[i]`
/// (β_k, one object id per detection), in lexicographic order of the
/// candidate lists. More than `limit` is an error that names the count, so
/// that a step never silently drops hypotheses.
pub fn injective_assignments(candidates: &[Vec<u32>], limit: usize) -> Result<Vec<Vec<u32>>> {
    let mut out = Vec::new();
    let mut current = Vec::with_capacity(candidates.len());
    extend(candidates, &mut current, &mut out, limit)?;
    Ok(out)
}

fn extend(
    candidates: &[Vec<u32>],
    current: &mut Vec<u32>,
    out: &mut Vec<Vec<u32>>,
    limit: usize,
) -> Result<()> {
    let i = current.len();
    if i == candidates.len() {
        if out.len() == limit {
            return Err(Error::invalid(
                "data association",
                format!(
                    "more than {limit} assignments of {} detections: raise `max_assignments` \
                     or set a `gate`",
                    candidates.len()
                ),
            ));
        }
        out.push(current.clone());
        return Ok(());
    }
    for &object in &candidates[i] {
        if !current.contains(&object) {
            current.push(object);
            extend(candidates, current, out, limit)?;
            current.pop();
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TestResult;
    use std::collections::BTreeSet;

    /// Against brute force: every map of n detections to N objects, kept
    /// when injective; the count N!/(N − n)!.
    #[test]
    fn enumerates_exactly_the_injective_assignments() -> TestResult {
        for objects in 1u32..=5 {
            for n in 0usize..=4 {
                let all: Vec<u32> = (1..=objects).collect();
                let got = injective_assignments(&vec![all.clone(); n], usize::MAX)?;
                let mut brute = BTreeSet::new();
                for code in 0..(objects as usize).pow(n as u32) {
                    let mut c = code;
                    let map: Vec<u32> = (0..n)
                        .map(|_| {
                            let o = all[c % objects as usize];
                            c /= objects as usize;
                            o
                        })
                        .collect();
                    if map.iter().collect::<BTreeSet<_>>().len() == n {
                        brute.insert(map);
                    }
                }
                let got_set: BTreeSet<Vec<u32>> = got.iter().cloned().collect();
                assert_eq!(got_set.len(), got.len(), "no duplicates");
                assert_eq!(got_set, brute, "N = {objects}, n = {n}");
                let falling: usize = (0..n)
                    .map(|i| (objects as usize).saturating_sub(i))
                    .product();
                assert_eq!(got.len(), falling);
            }
        }
        // Restricted candidates (a gate) and the limit.
        let gated = injective_assignments(&[vec![1, 2], vec![2]], 10)?;
        assert_eq!(gated, vec![vec![1, 2]]);
        let err = injective_assignments(&vec![vec![1, 2, 3, 4]; 3], 23)
            .err()
            .ok_or("24 assignments must pass a limit of 23")?;
        assert!(err.to_string().contains("max_assignments"), "{err}");
        Ok(())
    }
}
