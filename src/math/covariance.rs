//! What a covariance read from a file must be: square, finite, symmetric
//! and positive semi-definite (to rounding). Readers check it so that a
//! hand-edited or corrupt file fails at its field, not in a solver later.

/// Relative tolerance of symmetry (of the largest entry) and of a negative
/// eigenvalue (of the largest eigenvalue): far above the rounding of a
/// computed covariance, far below any real asymmetry or indefiniteness.
pub const TOLERANCE: f64 = 1e-8;

/// Why `rows` is not an `n`×`n` covariance, or `Ok`.
pub fn check_covariance(rows: &[Vec<f64>], n: usize) -> Result<(), String> {
    if rows.len() != n || rows.iter().any(|r| r.len() != n) {
        return Err(format!("expected a {n}×{n} matrix"));
    }
    if let Some(v) = rows.iter().flatten().find(|v| !v.is_finite()) {
        return Err(format!("holds {v}, expected finite entries"));
    }
    let scale = rows.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
    for i in 0..n {
        for j in 0..i {
            if (rows[i][j] - rows[j][i]).abs() > TOLERANCE * scale {
                return Err(format!(
                    "is not symmetric: entry ({i}, {j}) is {}, ({j}, {i}) is {}",
                    crate::error::readable(rows[i][j]),
                    crate::error::readable(rows[j][i])
                ));
            }
        }
    }
    let matrix = nalgebra::DMatrix::from_fn(n, n, |i, j| 0.5 * (rows[i][j] + rows[j][i]));
    let eigen = nalgebra::SymmetricEigen::new(matrix).eigenvalues;
    let largest = eigen.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let smallest = eigen.iter().copied().fold(f64::INFINITY, f64::min);
    if n > 0 && smallest < -TOLERANCE * largest {
        return Err(format!(
            "is not positive semi-definite: its smallest eigenvalue is {}",
            crate::error::readable(smallest)
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn covariances_are_told_from_what_is_not_one() {
        let ok = vec![vec![2.0, 0.5], vec![0.5, 1.0]];
        assert_eq!(check_covariance(&ok, 2), Ok(()));
        // Singular (rank 1) is a covariance.
        assert_eq!(
            check_covariance(&[vec![1.0, 1.0], vec![1.0, 1.0]], 2),
            Ok(())
        );
        // Rounding-level asymmetry of a computed inverse passes.
        assert_eq!(
            check_covariance(&[vec![1.0, 0.3 + 1e-15], vec![0.3, 1.0]], 2),
            Ok(())
        );
        for (rows, n, why) in [
            (vec![vec![1.0, 0.0]], 2, "2×2"),
            (vec![vec![1.0, 0.2], vec![0.7, 1.0]], 2, "not symmetric"),
            // Eigenvalues 3 and −1.
            (
                vec![vec![1.0, 2.0], vec![2.0, 1.0]],
                2,
                "positive semi-definite",
            ),
            (vec![vec![f64::NAN]], 1, "finite"),
            (vec![vec![-1.0]], 1, "positive semi-definite"),
        ] {
            let err = check_covariance(&rows, n).unwrap_err();
            assert!(err.contains(why), "{rows:?}: {err}");
        }
    }
}
