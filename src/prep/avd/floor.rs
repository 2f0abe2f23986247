//! The floor plane of a scene, fitted to the camera centres.

use super::files::{CameraPose, ImageStructs};
use crate::{Error, Result};
use nalgebra::Vector3;

/// The floor plane of the reconstruction's (not gravity-aligned) world.
#[derive(Debug, Clone, PartialEq)]
pub struct FloorFrame {
    pub up: Vector3<f64>,
    pub x_axis: Vector3<f64>,
    pub y_axis: Vector3<f64>,
    pub metres_per_unit: f64,
}

impl FloorFrame {
    /// Up = the normalised mean of Rᵀ·[0, −1, 0] over registered cameras
    /// (the camera's −y axis); x = the world x axis projected on the plane
    /// (or z if x is nearly vertical), y = up × x.
    pub fn from_cameras(structs: &ImageStructs) -> Result<Self> {
        let sum = structs
            .cameras
            .iter()
            .filter_map(|c| {
                c.rotation
                    .map(|r| r.transpose() * Vector3::new(0.0, -1.0, 0.0))
            })
            .fold(Vector3::zeros(), |a, u| a + u);
        let up = sum.try_normalize(1e-9).ok_or_else(|| {
            Error::invalid(
                "image_structs",
                "no registered camera to recover the up vector from",
            )
        })?;
        let project = |v: Vector3<f64>| v - up * up.dot(&v);
        let x_axis = project(Vector3::x())
            .try_normalize(0.1)
            .or_else(|| project(Vector3::z()).try_normalize(0.1))
            .ok_or_else(|| Error::invalid("image_structs", "degenerate up vector"))?;
        Ok(Self {
            up,
            x_axis,
            y_axis: up.cross(&x_axis),
            metres_per_unit: structs.scale / 1000.0,
        })
    }

    /// A world point on the floor frame: [x, y] and height, metres.
    pub fn to_floor(&self, p: &Vector3<f64>) -> ([f64; 2], f64) {
        let s = self.metres_per_unit;
        (
            [p.dot(&self.x_axis) * s, p.dot(&self.y_axis) * s],
            p.dot(&self.up) * s,
        )
    }

    /// The yaw of a world direction on the floor plane.
    pub fn yaw(&self, direction: &Vector3<f64>) -> f64 {
        direction
            .dot(&self.y_axis)
            .atan2(direction.dot(&self.x_axis))
    }

    /// A camera's SE(2) pose [x, y, yaw] and height.
    pub fn camera_pose(&self, camera: &CameraPose) -> ([f64; 3], f64) {
        let ([x, y], h) = self.to_floor(&camera.world_pos);
        ([x, y, self.yaw(&camera.direction)], h)
    }

    /// The world point of a detection: the ray of (bearing, elevation) from
    /// the camera (x right, y down, z forward; bearing positive to the left,
    /// elevation positive up) through Rᵀ, `range` metres long. Unregistered
    /// cameras (no R) are taken level, facing their direction.
    pub fn detection_point(
        &self,
        camera: &CameraPose,
        bearing: f64,
        elevation: f64,
        range: f64,
    ) -> [f64; 3] {
        let ray_camera = Vector3::new(
            -bearing.sin() * elevation.cos(),
            -elevation.sin(),
            bearing.cos() * elevation.cos(),
        );
        let ([cx, cy], ch) = self.to_floor(&camera.world_pos);
        match camera.rotation {
            Some(r) => {
                let ray = r.transpose() * ray_camera;
                let ([dx, dy], dz) = self.to_floor(&(ray * (range / self.metres_per_unit)));
                [cx + dx, cy + dy, ch + dz]
            }
            None => {
                let heading = self.yaw(&camera.direction) + bearing;
                let flat = range * elevation.cos();
                [
                    cx + flat * heading.cos(),
                    cy + flat * heading.sin(),
                    ch + range * elevation.sin(),
                ]
            }
        }
    }
}
