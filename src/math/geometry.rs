//! SE(2) poses, relative poses and viewpoints (docs/design.md#conventions).
//!
//! A [`Pose2`] is `(x, y, yaw)` in the plane the robot moves in; `yaw` is kept in
//! (-π, π]. `a.compose(&b)` is `a ∘ b` (b expressed in a's frame, mapped to the
//! world), so `a.between(&b) = a⁻¹ ∘ b` is b seen from a. The relative pose
//! x_rel is the camera seen from the object, `object⁻¹ ∘ camera`, and its
//! viewpoint ψ is the bearing of the camera in the object frame.
//!
//! # Jacobian convention
//!
//! Poses are parametrised by `(x, y, yaw)` and perturbed *additively*, exactly as
//! [`Pose2::retract`] does (no Lie-group exponential). Every Jacobian here is
//! therefore the plain 3×3 matrix of partial derivatives of the output's
//! `(x, y, yaw)` with respect to the input's `(x, y, yaw)`, rows = outputs,
//! columns = inputs. The output yaw is differentiated as a continuous function
//! (the wrap to (-π, π] is locally a constant shift, so it adds nothing), which
//! is how solvers use it together with [`Pose2::local`]. All Jacobians are in
//! closed form.

use nalgebra::{Matrix3, RowVector3};
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};

/// Wraps an angle to (-π, π].
///
/// Angles already in range are returned unchanged, so wrapping is exactly
/// idempotent; non-finite input gives NaN.
pub fn wrap_angle(a: f64) -> f64 {
    if a > -PI && a <= PI {
        return a;
    }
    // rem_euclid gives [0, 2π] (2π only by rounding), hence [-π, π]; -π maps to π.
    let r = (a + PI).rem_euclid(TAU) - PI;
    if r <= -PI {
        PI
    } else {
        r
    }
}

/// An SE(2) pose `(x, y, yaw)`, serialised as `[x, y, yaw]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(from = "[f64; 3]", into = "[f64; 3]")]
pub struct Pose2 {
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
}

impl From<[f64; 3]> for Pose2 {
    /// Wraps the yaw, as [`Pose2::new`].
    fn from(a: [f64; 3]) -> Self {
        Pose2::new(a[0], a[1], a[2])
    }
}

impl From<Pose2> for [f64; 3] {
    fn from(p: Pose2) -> Self {
        p.to_array()
    }
}

impl Pose2 {
    /// A pose with its yaw wrapped to (-π, π].
    pub fn new(x: f64, y: f64, yaw: f64) -> Self {
        Pose2 {
            x,
            y,
            yaw: wrap_angle(yaw),
        }
    }

    /// `[x, y, yaw]`.
    pub fn to_array(&self) -> [f64; 3] {
        [self.x, self.y, self.yaw]
    }

    fn cos_sin(&self) -> (f64, f64) {
        let (s, c) = self.yaw.sin_cos();
        (c, s)
    }

    /// `self ∘ other`: `other` given in `self`'s frame, expressed in the world.
    pub fn compose(&self, other: &Pose2) -> Pose2 {
        let [x, y] = self.transform_point([other.x, other.y]);
        Pose2::new(x, y, self.yaw + other.yaw)
    }

    /// `self⁻¹`, so that `self ∘ self⁻¹` is the identity.
    pub fn inverse(&self) -> Pose2 {
        let (c, s) = self.cos_sin();
        Pose2::new(-c * self.x - s * self.y, s * self.x - c * self.y, -self.yaw)
    }

    /// `self⁻¹ ∘ other`: `other` expressed in `self`'s frame.
    pub fn between(&self, other: &Pose2) -> Pose2 {
        let [x, y] = self.inverse_transform_point([other.x, other.y]);
        Pose2::new(x, y, other.yaw - self.yaw)
    }

    /// Maps a point from the body frame of `self` to the world: `R p + t`.
    pub fn transform_point(&self, p: [f64; 2]) -> [f64; 2] {
        let (c, s) = self.cos_sin();
        [self.x + c * p[0] - s * p[1], self.y + s * p[0] + c * p[1]]
    }

    /// Maps a world point into the body frame of `self`: `Rᵀ (p − t)`
    /// (the inverse of [`Pose2::transform_point`]).
    pub fn inverse_transform_point(&self, p: [f64; 2]) -> [f64; 2] {
        let (c, s) = self.cos_sin();
        let (dx, dy) = (p[0] - self.x, p[1] - self.y);
        [c * dx + s * dy, -s * dx + c * dy]
    }

    /// `self ∘ other` with the Jacobians w.r.t. `self` and `other`.
    ///
    /// Only `self`'s yaw rotates `other`'s translation, hence the single
    /// non-trivial column of the first Jacobian; the second is `other`'s
    /// translation rotated by `self`'s yaw.
    pub fn compose_with_jacobians(&self, other: &Pose2) -> (Pose2, Matrix3<f64>, Matrix3<f64>) {
        let (c, s) = self.cos_sin();
        let out = self.compose(other);
        // ∂(R p)/∂yaw = (−(R p)_y, (R p)_x), with R p = out.t − self.t.
        let (rx, ry) = (out.x - self.x, out.y - self.y);
        let j_self = Matrix3::new(1.0, 0.0, -ry, 0.0, 1.0, rx, 0.0, 0.0, 1.0);
        let j_other = Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0);
        (out, j_self, j_other)
    }

    /// `self⁻¹` with its Jacobian w.r.t. `self`.
    ///
    /// The translation is `−Rᵀ t`; differentiating Rᵀ in yaw turns
    /// `(x', y')` into `(y', −x')`, which is the last column.
    pub fn inverse_with_jacobian(&self) -> (Pose2, Matrix3<f64>) {
        let (c, s) = self.cos_sin();
        let out = self.inverse();
        let j = Matrix3::new(-c, -s, out.y, s, -c, -out.x, 0.0, 0.0, -1.0);
        (out, j)
    }

    /// `self⁻¹ ∘ other` with the Jacobians w.r.t. `self` and `other`.
    ///
    /// Output translation is `Rᵀ(t_o − t_s)`: w.r.t. `other` it is `Rᵀ`, w.r.t.
    /// `self` it is `−Rᵀ` plus the yaw column `(y', −x')`.
    pub fn between_with_jacobians(&self, other: &Pose2) -> (Pose2, Matrix3<f64>, Matrix3<f64>) {
        let (c, s) = self.cos_sin();
        let out = self.between(other);
        let j_self = Matrix3::new(-c, -s, out.y, s, -c, -out.x, 0.0, 0.0, -1.0);
        let j_other = Matrix3::new(c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0);
        (out, j_self, j_other)
    }

    /// Additive update used by solvers: `(x+dx, y+dy, wrap(yaw+dyaw))`.
    pub fn retract(&self, delta: &[f64; 3]) -> Pose2 {
        Pose2::new(self.x + delta[0], self.y + delta[1], self.yaw + delta[2])
    }

    /// Inverse of [`Pose2::retract`]: `(x, y)` difference and wrapped yaw
    /// difference, so `self.retract(&self.local(other)) == other` (up to rounding).
    pub fn local(&self, other: &Pose2) -> [f64; 3] {
        [
            other.x - self.x,
            other.y - self.y,
            wrap_angle(other.yaw - self.yaw),
        ]
    }
}

/// Relative pose x_rel = x^o ⊖ x of (6.15): the camera pose in the object's
/// frame, `object⁻¹ ∘ camera` (docs/design.md#viewpoints).
pub fn relative_pose(object: &Pose2, camera: &Pose2) -> Pose2 {
    object.between(camera)
}

/// [`relative_pose`] with the Jacobians w.r.t. `object` and `camera`
/// (those of [`Pose2::between_with_jacobians`]).
pub fn relative_pose_with_jacobians(
    object: &Pose2,
    camera: &Pose2,
) -> (Pose2, Matrix3<f64>, Matrix3<f64>) {
    object.between_with_jacobians(camera)
}

/// Viewpoint (ψ, θ) of a camera on an object, in radians.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Viewpoint {
    /// Azimuth of the camera in the object frame, in (-π, π]; 0 in front of the object.
    pub psi: f64,
    /// Pitch.
    pub theta: f64,
}

impl Viewpoint {
    /// ψ = atan2(y, x) of the camera position in the object frame (ψ = 0: camera in
    /// front of the object); θ given (pitch). ψ is wrapped to (-π, π] (atan2 gives
    /// -π for y = -0.0). A camera at the object's origin gives ψ = 0.
    pub fn from_relative_pose(rel: &Pose2, theta: f64) -> Viewpoint {
        Viewpoint {
            psi: bearing([rel.x, rel.y]),
            theta,
        }
    }

    /// Gradient of ψ w.r.t. (x, y, yaw) of the relative pose: `[-y/r², x/r², 0]`.
    ///
    /// ψ is undefined at r = 0; there the gradient is returned as zero rather than NaN.
    pub fn psi_jacobian(rel: &Pose2) -> RowVector3<f64> {
        let r2 = rel.x * rel.x + rel.y * rel.y;
        if r2 == 0.0 {
            return RowVector3::zeros();
        }
        RowVector3::new(-rel.y / r2, rel.x / r2, 0.0)
    }

    /// Gradients of ψ w.r.t. the object pose and the camera pose, by the
    /// chain rule through [`relative_pose_with_jacobians`]: what the JLP
    /// factor needs, as its mean and covariance depend on ψ.
    pub fn psi_jacobians(object: &Pose2, camera: &Pose2) -> (RowVector3<f64>, RowVector3<f64>) {
        let (rel, j_object, j_camera) = relative_pose_with_jacobians(object, camera);
        let g = Viewpoint::psi_jacobian(&rel);
        (g * j_object, g * j_camera)
    }
}

/// θ = atan2(h_cam − h_obj, planar distance) (docs/design.md#viewpoints): positive when the camera is above.
pub fn pitch_from_heights(camera_height: f64, object_height: f64, planar_distance: f64) -> f64 {
    (camera_height - object_height).atan2(planar_distance)
}

/// Bearing of a point in the robot frame, atan2(y, x), for field-of-view checks;
/// wrapped to (-π, π].
pub fn bearing(rel_point: [f64; 2]) -> f64 {
    wrap_angle(rel_point[1].atan2(rel_point[0]))
}

/// The range–bearing measurement h^geo(x, x^o) = [‖p‖, atan2(p_y, p_x)] of
/// the object position p in the robot frame (Sec. 3.3), with its Jacobians
/// w.r.t. the robot pose and the object pose (additive tangents, as
/// [`Pose2::retract`]; the object's yaw column is zero). At r = 0 the
/// bearing is undefined and its row is returned as zero.
pub fn range_bearing_with_jacobians(
    robot: &Pose2,
    object: &Pose2,
) -> ([f64; 2], [[f64; 3]; 2], [[f64; 3]; 2]) {
    let (dx, dy) = (object.x - robot.x, object.y - robot.y);
    let (s, c) = robot.yaw.sin_cos();
    // p = R(−yaw)·(object − robot).
    let (px, py) = (c * dx + s * dy, -s * dx + c * dy);
    let r2 = px * px + py * py;
    let r = r2.sqrt();
    let b = bearing([px, py]);
    if r2 == 0.0 {
        return ([0.0, 0.0], [[0.0; 3]; 2], [[0.0; 3]; 2]);
    }
    // ∂r/∂(dx, dy) = (dx, dy)/r (rotation-invariant); ∂b/∂(dx, dy) =
    // (−dy, dx)/r², and ∂b/∂yaw = −1.
    let j_object = [[dx / r, dy / r, 0.0], [-dy / r2, dx / r2, 0.0]];
    let j_robot = [[-dx / r, -dy / r, 0.0], [dy / r2, -dx / r2, -1.0]];
    ([r, b], j_robot, j_object)
}

/// `pose` perturbed by independent zero-mean Gaussian noise of standard
/// deviations `sigmas` on (x, y, yaw), added as [`Pose2::retract`] does (the
/// yaw wrapped): three standard normals drawn in that order.
pub fn perturb(pose: &Pose2, sigmas: &[f64; 3], rng: &mut dyn rand::Rng) -> Pose2 {
    use rand_distr::{Distribution, StandardNormal};
    let mut d = [0.0; 3];
    for (v, s) in d.iter_mut().zip(sigmas) {
        let z: f64 = StandardNormal.sample(&mut *rng);
        *v = s * z;
    }
    pose.retract(&d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::f64::consts::FRAC_PI_2;

    const H: f64 = 1e-6;

    fn pose() -> impl Strategy<Value = Pose2> {
        (-20.0..20.0f64, -20.0..20.0f64, -PI..PI).prop_map(|(x, y, t)| Pose2::new(x, y, t))
    }

    /// Central finite differences of `f` at `p`, differencing outputs with
    /// `local` (so the yaw difference is wrapped).
    fn fd(f: impl Fn(&Pose2) -> Pose2, p: &Pose2) -> Matrix3<f64> {
        let mut j = Matrix3::zeros();
        for i in 0..3 {
            let mut d = [0.0; 3];
            d[i] = H;
            let plus = f(&p.retract(&d));
            d[i] = -H;
            let minus = f(&p.retract(&d));
            let diff = minus.local(&plus);
            for r in 0..3 {
                j[(r, i)] = diff[r] / (2.0 * H);
            }
        }
        j
    }

    fn assert_close(a: &Matrix3<f64>, b: &Matrix3<f64>) -> Result<(), TestCaseError> {
        for (x, y) in a.iter().zip(b.iter()) {
            prop_assert!(
                (x - y).abs() <= 1e-6 * x.abs().max(1.0),
                "\n{a}\nvs FD\n{b}"
            );
        }
        Ok(())
    }

    fn assert_pose_eq(a: &Pose2, b: &Pose2) {
        let d = a.local(b);
        assert!(d.iter().all(|v| v.abs() < 1e-9), "{a:?} != {b:?}");
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]

        #[test]
        fn compose_jacobians(a in pose(), b in pose()) {
            let (out, ja, jb) = a.compose_with_jacobians(&b);
            prop_assert_eq!(out, a.compose(&b));
            assert_close(&ja, &fd(|p| p.compose(&b), &a))?;
            assert_close(&jb, &fd(|p| a.compose(p), &b))?;
        }

        #[test]
        fn inverse_jacobian(a in pose()) {
            let (out, j) = a.inverse_with_jacobian();
            prop_assert_eq!(out, a.inverse());
            assert_close(&j, &fd(Pose2::inverse, &a))?;
        }

        #[test]
        fn between_jacobians(a in pose(), b in pose()) {
            let (out, ja, jb) = a.between_with_jacobians(&b);
            prop_assert_eq!(out, a.between(&b));
            assert_close(&ja, &fd(|p| p.between(&b), &a))?;
            assert_close(&jb, &fd(|p| a.between(p), &b))?;
        }

        #[test]
        fn relative_pose_jacobians(o in pose(), c in pose()) {
            let (out, jo, jc) = relative_pose_with_jacobians(&o, &c);
            prop_assert_eq!(out, relative_pose(&o, &c));
            assert_close(&jo, &fd(|p| relative_pose(p, &c), &o))?;
            assert_close(&jc, &fd(|p| relative_pose(&o, p), &c))?;
        }

        #[test]
        fn psi_jacobian_fd(o in pose(), c in pose()) {
            let rel = relative_pose(&o, &c);
            prop_assume!(rel.x.hypot(rel.y) > 0.1);
            let g = Viewpoint::psi_jacobian(&rel);
            let psi = |p: &Pose2| Viewpoint::from_relative_pose(p, 0.0).psi;
            for i in 0..3 {
                let mut d = [0.0; 3];
                d[i] = H;
                let plus = psi(&rel.retract(&d));
                d[i] = -H;
                let minus = psi(&rel.retract(&d));
                let num = wrap_angle(plus - minus) / (2.0 * H);
                prop_assert!((g[i] - num).abs() <= 1e-6 * g[i].abs().max(1.0), "{g} vs {num} at {i}");
            }
        }

        #[test]
        fn psi_jacobians_fd(o in pose(), c in pose()) {
            prop_assume!(relative_pose(&o, &c).x.hypot(relative_pose(&o, &c).y) > 0.1);
            let (go, gc) = Viewpoint::psi_jacobians(&o, &c);
            let psi = |o: &Pose2, c: &Pose2| Viewpoint::from_relative_pose(&relative_pose(o, c), 0.0).psi;
            for i in 0..3 {
                let mut d = [0.0; 3];
                d[i] = H;
                let (op, cp) = (o.retract(&d), c.retract(&d));
                d[i] = -H;
                let (om, cm) = (o.retract(&d), c.retract(&d));
                let num_o = wrap_angle(psi(&op, &c) - psi(&om, &c)) / (2.0 * H);
                let num_c = wrap_angle(psi(&o, &cp) - psi(&o, &cm)) / (2.0 * H);
                prop_assert!((go[i] - num_o).abs() <= 1e-6 * go[i].abs().max(1.0), "object {go} vs {num_o} at {i}");
                prop_assert!((gc[i] - num_c).abs() <= 1e-6 * gc[i].abs().max(1.0), "camera {gc} vs {num_c} at {i}");
            }
        }

        #[test]
        fn algebra(a in pose(), b in pose(), c in pose()) {
            assert_pose_eq(&a.compose(&a.inverse()), &Pose2::default());
            assert_pose_eq(&a.inverse().compose(&a), &Pose2::default());
            assert_pose_eq(&a.between(&b), &a.inverse().compose(&b));
            assert_pose_eq(&a.compose(&b).compose(&c), &a.compose(&b.compose(&c)));
            assert_pose_eq(&a.compose(&a.between(&b)), &b);
            assert_pose_eq(&a.retract(&a.local(&b)), &b);
            let p = [b.x, b.y];
            let q = a.inverse_transform_point(a.transform_point(p));
            prop_assert!((q[0] - p[0]).abs() < 1e-9 && (q[1] - p[1]).abs() < 1e-9);
        }

        #[test]
        fn wrap_range_idempotent(a in -1e4..1e4f64) {
            let w = wrap_angle(a);
            prop_assert!(w > -PI && w <= PI, "{a} -> {w}");
            prop_assert_eq!(wrap_angle(w), w);
            let k = ((a - w) / TAU).round();
            prop_assert!((a - w - k * TAU).abs() < 1e-9, "{a} -> {w} not a multiple of 2π away");
        }
    }

    #[test]
    fn wrap_closed_values() {
        assert_eq!(wrap_angle(PI), PI);
        assert_eq!(wrap_angle(-PI), PI);
        assert_eq!(wrap_angle(0.0), 0.0);
        assert_eq!(wrap_angle(TAU), 0.0);
        assert!((wrap_angle(3.0 * PI).abs() - PI).abs() < 1e-12);
        assert!((wrap_angle(-3.0 * PI).abs() - PI).abs() < 1e-12);
        assert!((wrap_angle(1.5 * PI) + FRAC_PI_2).abs() < 1e-12);
        assert!((wrap_angle(-1.5 * PI) - FRAC_PI_2).abs() < 1e-12);
        assert!(wrap_angle(f64::NAN).is_nan());
    }

    #[test]
    fn compose_closed_value() {
        let a = Pose2::new(1.0, 2.0, FRAC_PI_2);
        let b = Pose2::new(3.0, 0.0, FRAC_PI_2);
        // b sits 3 along a's x axis, which points to world +y.
        assert_pose_eq(&a.compose(&b), &Pose2::new(1.0, 5.0, PI));
        assert_pose_eq(&a.inverse(), &Pose2::new(-2.0, 1.0, -FRAC_PI_2));
    }

    fn psi(object: Pose2, camera: [f64; 2]) -> f64 {
        let rel = relative_pose(&object, &Pose2::new(camera[0], camera[1], 0.3));
        Viewpoint::from_relative_pose(&rel, 0.1).psi
    }

    #[test]
    fn viewpoint_closed_cases() {
        let close = |a: f64, b: f64| assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        let o = Pose2::default();
        close(psi(o, [5.0, 0.0]), 0.0);
        close(psi(o, [0.0, 5.0]), FRAC_PI_2);
        close(psi(o, [-5.0, 0.0]), PI);
        close(psi(o, [0.0, -5.0]), -FRAC_PI_2);
        // Object turned by 90° faces +y: a camera on +y is in front of it, one on +x on its right.
        let r = Pose2::new(0.0, 0.0, FRAC_PI_2);
        close(psi(r, [0.0, 5.0]), 0.0);
        close(psi(r, [5.0, 0.0]), -FRAC_PI_2);
        close(psi(r, [-5.0, 0.0]), FRAC_PI_2);
        // Translated object facing -x, camera in front of it.
        let t = Pose2::new(1.0, 1.0, PI);
        close(psi(t, [-4.0, 1.0]), 0.0);
        close(psi(t, [1.0, 3.0]), -FRAC_PI_2);
        // atan2(-0.0, -x) is -π; ψ stays in (-π, π].
        let v = Viewpoint::from_relative_pose(&Pose2::new(-5.0, -0.0, 0.0), 0.2);
        assert_eq!(
            v,
            Viewpoint {
                psi: PI,
                theta: 0.2
            }
        );
        assert_eq!(bearing([-1.0, -0.0]), PI);
        close(bearing([1.0, 1.0]), PI / 4.0);
        assert_eq!(
            Viewpoint::psi_jacobian(&Pose2::default()),
            RowVector3::zeros()
        );
        let g = Viewpoint::psi_jacobian(&Pose2::new(0.0, 2.0, 1.0));
        assert_eq!(g, RowVector3::new(-0.5, 0.0, 0.0));
    }

    #[test]
    fn pitch_closed_values() {
        let close = |a: f64, b: f64| assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        close(pitch_from_heights(1.0, 0.0, 1.0), PI / 4.0);
        close(pitch_from_heights(2.0, 1.0, 3f64.sqrt()), PI / 6.0);
        close(pitch_from_heights(0.5, 1.5, 1.0), -PI / 4.0);
        close(pitch_from_heights(1.2, 1.2, 4.0), 0.0);
        close(pitch_from_heights(3.0, 1.0, 0.0), FRAC_PI_2);
    }

    #[test]
    fn serde_as_array() {
        let p = Pose2::new(1.5, -2.0, 0.25);
        let s = serde_json::to_string(&p).unwrap();
        assert_eq!(s, "[1.5,-2.0,0.25]");
        let back: Pose2 = serde_json::from_str(&s).unwrap();
        assert_eq!(back, p);
        let wrapped: Pose2 = serde_json::from_str("[0.0, 0.0, 7.0]").unwrap();
        assert!((wrapped.yaw - (7.0 - TAU)).abs() < 1e-12);
        assert_eq!(<[f64; 3]>::from(p), p.to_array());
    }
}
