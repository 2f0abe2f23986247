//! Object positions fused across views: median depth, bearing
//! triangulation, fused points.

use super::files::CameraPose;
use super::files::{BoundingBox, Intrinsics};
use super::floor::FloorFrame;
use nalgebra::Vector3;

/// The median of the valid (non-zero) depths inside a box, millimetres;
/// `None` when every pixel is missing.
pub fn median_depth(
    depth: &image::ImageBuffer<image::Luma<u16>, Vec<u16>>,
    b: &BoundingBox,
) -> Option<f64> {
    let (w, h) = depth.dimensions();
    let clamp = |v: i64, hi: u32| v.clamp(0, i64::from(hi) - 1) as u32;
    let (x0, x1, y0, y1) = (
        clamp(b.xmin, w),
        clamp(b.xmax, w),
        clamp(b.ymin, h),
        clamp(b.ymax, h),
    );
    let mut values: Vec<f64> = Vec::new();
    for y in y0..=y1 {
        for x in x0..=x1 {
            let d = depth.get_pixel(x, y).0[0];
            if d > 0 {
                values.push(f64::from(d));
            }
        }
    }
    (!values.is_empty()).then(|| median(values))
}

/// The world point of a box from depth: the box centre (u, v) back-projected
/// with the intrinsics at the median depth z (metres),
/// p_cam = [(u − cx)z/fx, (v − cy)z/fy, z], then through the camera pose.
/// Unregistered cameras have no pose to do this with: `None`.
pub fn depth_point(
    floor: &FloorFrame,
    camera: &CameraPose,
    k: &Intrinsics,
    b: &BoundingBox,
    z: f64,
) -> Option<[f64; 3]> {
    let r = camera.rotation?;
    let u = 0.5 * (b.xmin + b.xmax) as f64;
    let v = 0.5 * (b.ymin + b.ymax) as f64;
    let p_cam = Vector3::new((u - k.cx) * z / k.fx, (v - k.cy) * z / k.fy, z);
    let world = camera.world_pos + r.transpose() * p_cam / floor.metres_per_unit;
    let ([x, y], h) = floor.to_floor(&world);
    Some([x, y, h])
}

/// A bearing ray of a detection on the floor plane: from the camera at
/// `origin` (height `height`) along `heading` = camera yaw + bearing, with
/// the box centre's `elevation`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BearingRay {
    pub origin: [f64; 2],
    pub height: f64,
    pub heading: f64,
    pub elevation: f64,
}

/// An object's position from bearings alone: the planar point p that
/// minimises Σ (n_iᵀ(p − c_i))² over the inlier rays (n_i the rays'
/// normals). Inliers: rays whose perpendicular residual is within
/// max(3·1.4826·MAD, `floor`) and that point toward p, starting from the
/// median of the pairwise intersections and refitted until the inlier set
/// is stable (at most 5 times). The height is the
/// median of c_h + D_i tan e_i over the inliers (D_i the planar distance).
/// `spread` is the inliers' RMS perpendicular residual. `None` when fewer
/// than two rays remain or they are (nearly) parallel.
pub fn triangulate_bearings(rays: &[BearingRay], floor: f64) -> Option<FusedPoint> {
    let fit = |use_ray: &[bool]| -> Option<[f64; 2]> {
        let (mut a, mut b) = (
            nalgebra::Matrix2::<f64>::zeros(),
            nalgebra::Vector2::<f64>::zeros(),
        );
        for (r, _) in rays.iter().zip(use_ray).filter(|(_, u)| **u) {
            let n = nalgebra::Vector2::new(-r.heading.sin(), r.heading.cos());
            let c = nalgebra::Vector2::new(r.origin[0], r.origin[1]);
            a += n * n.transpose();
            b += n * n.dot(&c);
        }
        // Nearly parallel rays leave the system ill-conditioned.
        let eig = a.symmetric_eigenvalues();
        if eig.min() < 1e-3 * eig.max().max(1e-12) {
            return None;
        }
        a.lu().solve(&b).map(|p| [p.x, p.y])
    };
    let residual = |r: &BearingRay, p: &[f64; 2]| {
        let (dx, dy) = (p[0] - r.origin[0], p[1] - r.origin[1]);
        let along = dx * r.heading.cos() + dy * r.heading.sin();
        let perp = -dx * r.heading.sin() + dy * r.heading.cos();
        (perp.abs(), along)
    };
    // A robust start: the coordinate-wise median of the pairwise
    // intersections (in front of both cameras, rays ≥ 6° apart).
    let mut xs = Vec::new();
    let mut ys = Vec::new();
    for (i, a) in rays.iter().enumerate() {
        for b in &rays[i + 1..] {
            let det = (b.heading - a.heading).sin();
            if det.abs() < 0.1 {
                continue;
            }
            let (dx, dy) = (b.origin[0] - a.origin[0], b.origin[1] - a.origin[1]);
            // a.origin + s·u_a = b.origin + t·u_b
            let s_a = (dx * b.heading.sin() - dy * b.heading.cos()) / det;
            let t_b = (dx * a.heading.sin() - dy * a.heading.cos()) / det;
            if s_a > 0.0 && t_b > 0.0 {
                xs.push(a.origin[0] + s_a * a.heading.cos());
                ys.push(a.origin[1] + s_a * a.heading.sin());
            }
        }
    }
    if xs.is_empty() {
        return None;
    }
    let mut p = [median(xs), median(ys)];
    let mut inlier = vec![false; rays.len()];
    for _ in 0..5 {
        let res: Vec<(f64, f64)> = rays.iter().map(|r| residual(r, &p)).collect();
        let mad = median(res.iter().map(|r| r.0).collect());
        let cut = (3.0 * 1.4826 * mad).max(floor);
        let next: Vec<bool> = res
            .iter()
            .map(|(perp, along)| *perp <= cut && *along > 0.0)
            .collect();
        if next.iter().filter(|u| **u).count() < 2 {
            return None;
        }
        let stable = next == inlier;
        inlier = next;
        p = fit(&inlier)?;
        if stable {
            break;
        }
    }
    let kept: Vec<&BearingRay> = rays
        .iter()
        .zip(&inlier)
        .filter(|(_, u)| **u)
        .map(|(r, _)| r)
        .collect();
    let heights = kept
        .iter()
        .map(|r| r.height + (p[0] - r.origin[0]).hypot(p[1] - r.origin[1]) * r.elevation.tan())
        .collect();
    let spread =
        (kept.iter().map(|r| residual(r, &p).0.powi(2)).sum::<f64>() / kept.len() as f64).sqrt();
    Some(FusedPoint {
        position: [p[0], p[1], median(heights)],
        inliers: kept.len(),
        outliers: rays.len() - kept.len(),
        spread,
    })
}

/// A robust fusion of point estimates: the coordinate-wise median, then the
/// mean of the points within max(3·1.4826·MAD, `floor`) of it.
#[derive(Debug, Clone, PartialEq)]
pub struct FusedPoint {
    pub position: [f64; 3],
    pub inliers: usize,
    pub outliers: usize,
    /// RMS distance of the inliers to `position`.
    pub spread: f64,
}

pub(super) fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Fuses point estimates of one object (see [`FusedPoint`]); `None` if empty.
pub fn fuse_points(points: &[[f64; 3]], floor: f64) -> Option<FusedPoint> {
    if points.is_empty() {
        return None;
    }
    let med = [0, 1, 2].map(|k| median(points.iter().map(|p| p[k]).collect()));
    let dist = |p: &[f64; 3], q: &[f64; 3]| {
        ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
    };
    let mad = median(points.iter().map(|p| dist(p, &med)).collect());
    let cut = (3.0 * 1.4826 * mad).max(floor);
    let inliers: Vec<&[f64; 3]> = points.iter().filter(|p| dist(p, &med) <= cut).collect();
    let n = inliers.len().max(1) as f64;
    let position = [0, 1, 2].map(|k| inliers.iter().map(|p| p[k]).sum::<f64>() / n);
    let spread = (inliers
        .iter()
        .map(|p| dist(p, &position).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    Some(FusedPoint {
        position,
        inliers: inliers.len(),
        outliers: points.len() - inliers.len(),
        spread,
    })
}
