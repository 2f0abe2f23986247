//! Every factor's Jacobians against central finite differences.

use crate::TestResult;

use super::*;
use crate::graph::testing::assert_jacobians;
use crate::graph::{Factor, Key, Value, Values};
use crate::math::geometry::Pose2;
use proptest::prelude::*;

fn pose() -> impl Strategy<Value = Pose2> {
    (-10.0f64..10.0, -10.0f64..10.0, -3.0f64..3.0).prop_map(|(x, y, t)| Pose2::new(x, y, t))
}

#[test]
fn gaussian_prior_hessian_is_its_jacobian_product() -> TestResult {
    let keys = vec![
        Key::Robot(3),
        Key::Llambda {
            object: 2,
            version: 1,
        },
    ];
    let mean = vec![
        Value::Pose(Pose2::new(1.0, 2.0, 0.3)),
        Value::Vector(DVector::from_vec(vec![0.5, -0.5])),
    ];
    let cov = DMatrix::from_fn(5, 5, |i, j| if i == j { 1.0 + i as f64 } else { 0.2 });
    let prior = GaussianPrior::from_covariance(keys.clone(), mean, cov.clone())?;
    let mut values = Values::new();
    values.insert(keys[0], Value::Pose(Pose2::new(1.3, 1.8, 0.1)));
    values.insert(keys[1], Value::Vector(DVector::from_vec(vec![0.1, 0.2])));
    let lin = prior.linearize(&values)?;
    let j = DMatrix::from_fn(5, 5, |r, c| {
        if c < 3 {
            lin.jacobians[0][(r, c)]
        } else {
            lin.jacobians[1][(r, c - 3)]
        }
    });
    let h = prior
        .hessian(&values)
        .ok_or("the prior holds its Hessian")??;
    assert!((j.tr_mul(&j) - &h.information).abs().max() < 1e-12);
    assert!((j.tr_mul(&lin.residual) - &h.gradient).abs().max() < 1e-12);
    // Λ is the inverse of the covariance.
    assert!(
        (&h.information * &cov - DMatrix::identity(5, 5))
            .abs()
            .max()
            < 1e-10
    );
    assert_jacobians(&prior, &values)?;
    Ok(())
}

proptest! {
    #[test]
    fn jacobians_match_finite_differences(a in pose(), b in pose(), z in pose(), v in prop::collection::vec(-5.0f64..5.0, 2)) {
        let mut values = Values::new();
        values.insert(Key::Robot(0), Value::Pose(a));
        values.insert(Key::Object(1), Value::Pose(b));
        values.insert(Key::Llambda { object: 1, version: 0 }, Value::Vector(DVector::from_vec(v)));
        assert_jacobians(&PosePrior::new(Key::Robot(0), z, [0.1, 0.2, 0.05]), &values)?;
        assert_jacobians(&RelativePose::new(Key::Robot(0), Key::Object(1), z, [0.1, 0.2, 0.05]), &values)?;
        assert_jacobians(&WorldOffset::new(Key::Robot(0), Key::Object(1), z, [0.1, 0.2, 0.05]), &values)?;
        if a.between(&b).x.hypot(a.between(&b).y) > 0.1 {
            assert_jacobians(&RangeBearing::new(Key::Robot(0), Key::Object(1), [z.x.abs(), z.yaw], [0.3, 0.2]), &values)?;
        }
        let cov = DMatrix::from_row_slice(2, 2, &[2.0, 0.3, 0.3, 1.0]);
        let prior = VectorPrior::new(Key::Llambda { object: 1, version: 0 }, DVector::from_vec(vec![0.5, -1.0]), cov).map_err(|e| TestCaseError::fail(e.to_string()))?;
        assert_jacobians(&prior, &values)?;
    }
}
