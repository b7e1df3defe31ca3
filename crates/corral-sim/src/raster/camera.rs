//! Pinhole cameras: where a camera is, where it looks, and how it maps the world to pixels.
//!
//! Conventions (OpenGL-like): the camera frame has `x` to the right of the image, `y` up and the
//! camera looking along `−z`. A camera-frame point `(x, y, z)` with `z < 0` lands on pixel
//! coordinates
//!
//! ```text
//! u = width / 2  + f · x / (−z)
//! v = height / 2 − f · y / (−z)        f = (height / 2) / tan(fov_y / 2)   (pixels)
//! ```
//!
//! where pixel `(i, j)` (column `i`, row `j` from the top) covers `[i, i + 1) × [j, j + 1)` and is
//! sampled at its centre. Pixels are square; the horizontal field of view follows from the aspect
//! ratio. Depth is `−z`, metres along the viewing axis (not the distance to the eye).

use rapier3d::glamx::{Mat3, Quat};
use rapier3d::math::{Pose, Vector};

use crate::SimError;

/// A pinhole camera: pose, field of view, resolution and clipping range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraModel {
    /// Camera → world transform (metres): the camera frame's origin is the eye; it looks along
    /// its local `−z` with `+y` up in the image.
    pub pose: Pose,
    /// Vertical field of view, radians, in `(0, π)`.
    pub fov_y_rad: f32,
    /// Image width, pixels (1 to [`CameraModel::MAX_SIZE`]).
    pub width: u32,
    /// Image height, pixels (1 to [`CameraModel::MAX_SIZE`]).
    pub height: u32,
    /// Near clipping distance along the viewing axis, metres (> 0). Geometry closer than this is
    /// cut away.
    pub near_m: f32,
    /// Far clipping distance along the viewing axis, metres (> `near_m`). Geometry beyond it is
    /// not drawn.
    pub far_m: f32,
}

impl CameraModel {
    /// Default width and height, pixels.
    pub const DEFAULT_SIZE: u32 = 96;
    /// Default vertical field of view, radians (60°).
    pub const DEFAULT_FOV_Y_RAD: f32 = std::f32::consts::FRAC_PI_3;
    /// Default near clipping distance, metres.
    pub const DEFAULT_NEAR_M: f32 = 0.01;
    /// Default far clipping distance, metres.
    pub const DEFAULT_FAR_M: f32 = 20.0;
    /// Largest accepted width or height, pixels.
    pub const MAX_SIZE: u32 = 4096;

    /// A camera at `pose` (camera → world) with the default intrinsics: 96 × 96 pixels, 60°
    /// vertical field of view, clipping range 0.01–20 m.
    pub fn from_pose(pose: Pose) -> Self {
        Self {
            pose,
            fov_y_rad: Self::DEFAULT_FOV_Y_RAD,
            width: Self::DEFAULT_SIZE,
            height: Self::DEFAULT_SIZE,
            near_m: Self::DEFAULT_NEAR_M,
            far_m: Self::DEFAULT_FAR_M,
        }
    }

    /// A fixed camera at `eye` looking at `target` (world, metres), rolled so that `up` points up
    /// in the image; default intrinsics. Errors if the points coincide, `up` is parallel to the
    /// viewing direction, or anything is not finite.
    pub fn look_at(eye: Vector, target: Vector, up: Vector) -> Result<Self, SimError> {
        looking_at(eye, target, up).map(Self::from_pose)
    }

    /// A camera carried by a link, e.g. on a wrist: `link_pose` is the link's world pose, `offset`
    /// the camera's pose in the link's frame (camera → link, see [`looking_at`] to build one).
    /// Default intrinsics.
    pub fn attached(link_pose: Pose, offset: Pose) -> Self {
        Self::from_pose(link_pose * offset)
    }

    /// The same camera with another resolution, pixels.
    #[must_use]
    pub fn with_resolution(mut self, width: u32, height: u32) -> Self {
        self.width = width;
        self.height = height;
        self
    }

    /// The same camera with another vertical field of view, radians.
    #[must_use]
    pub fn with_fov_y(mut self, fov_y_rad: f32) -> Self {
        self.fov_y_rad = fov_y_rad;
        self
    }

    /// The same camera with another clipping range, metres along the viewing axis.
    #[must_use]
    pub fn with_clip_range(mut self, near_m: f32, far_m: f32) -> Self {
        self.near_m = near_m;
        self.far_m = far_m;
        self
    }

    /// Focal length, pixels: `(height / 2) / tan(fov_y / 2)`.
    pub fn focal_px(&self) -> f32 {
        0.5 * self.height as f32 / (0.5 * self.fov_y_rad).tan()
    }

    /// Checks that the camera can be rendered: finite pose, resolution within `1..=MAX_SIZE`,
    /// field of view in `(0, π)`, `0 < near < far`, all finite except that `far` may be infinite.
    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |reason: String| Err(SimError::InvalidCamera { reason });
        if !self.pose.is_finite() {
            return bad(format!("pose is not finite: {:?}", self.pose));
        }
        if !(1..=Self::MAX_SIZE).contains(&self.width)
            || !(1..=Self::MAX_SIZE).contains(&self.height)
        {
            return bad(format!(
                "resolution {} × {} is outside 1..={}",
                self.width,
                self.height,
                Self::MAX_SIZE
            ));
        }
        if !(self.fov_y_rad > 0.0 && self.fov_y_rad < std::f32::consts::PI) {
            return bad(format!(
                "vertical field of view {} rad is outside (0, π)",
                self.fov_y_rad
            ));
        }
        if !(self.near_m > 0.0 && self.near_m.is_finite() && self.far_m > self.near_m) {
            return bad(format!(
                "clipping range {}..{} m is not 0 < near < far",
                self.near_m, self.far_m
            ));
        }
        Ok(())
    }

    /// Where a world point (metres) lands: continuous pixel coordinates `(u, v)` and depth along
    /// the viewing axis (metres). `None` if the point is not in front of the near plane or the
    /// camera's pose is not finite. The coordinates may lie outside the image.
    pub fn project(&self, world: Vector) -> Option<(f32, f32, f32)> {
        let p = self.pose.inverse_transform_point(world);
        let depth = -p.z;
        if !(depth >= self.near_m && p.is_finite()) {
            return None;
        }
        let f = self.focal_px();
        Some((
            0.5 * self.width as f32 + f * p.x / depth,
            0.5 * self.height as f32 - f * p.y / depth,
            depth,
        ))
    }
}

/// The camera → parent pose of a camera at `eye` looking at `target` with `up` up in the image,
/// all in the parent's frame (metres). Use it for fixed cameras (parent = world) and for a wrist
/// camera's offset (parent = the link). Errors if the points coincide, `up` is parallel to the
/// viewing direction, or anything is not finite.
pub fn looking_at(eye: Vector, target: Vector, up: Vector) -> Result<Pose, SimError> {
    let forward = target - eye;
    let right = forward.cross(up);
    let (Some(forward), Some(right)) = (forward.try_normalize(), right.try_normalize()) else {
        return Err(SimError::InvalidCamera {
            reason: format!(
                "cannot look from {eye} at {target} with up {up}: coincident, parallel or not finite"
            ),
        });
    };
    if !eye.is_finite() {
        return Err(SimError::InvalidCamera {
            reason: format!("eye {eye} is not finite"),
        });
    }
    let true_up = right.cross(forward);
    // Columns are the camera axes in the parent frame: x right, y up, z backwards.
    let rotation = Quat::from_mat3(&Mat3::from_cols(right, true_up, -forward)).normalize();
    Ok(Pose::from_parts(eye, rotation))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn look_at_puts_the_target_in_the_centre_and_up_up() {
        let eye = Vector::new(1.0, 0.5, 2.0);
        let target = Vector::new(0.0, 0.2, 0.0);
        let cam = CameraModel::look_at(eye, target, Vector::Y).unwrap();
        let (u, v, depth) = cam.project(target).unwrap();
        assert!(
            (u - 48.0).abs() < 1e-3 && (v - 48.0).abs() < 1e-3,
            "{u} {v}"
        );
        assert!((depth - eye.distance(target)).abs() < 1e-4);
        // A point above the target lands above the centre (smaller row).
        let (_, v_above, _) = cam.project(target + 0.1 * Vector::Y).unwrap();
        assert!(v_above < 48.0);
        // Behind the camera: nothing.
        assert!(cam.project(eye + (eye - target)).is_none());
    }

    #[test]
    fn field_of_view_maps_to_the_image_edge() {
        // Looking down −z from the origin: a point at the top edge of a 90° view is at 45°.
        let cam = CameraModel::from_pose(Pose::IDENTITY)
            .with_fov_y(std::f32::consts::FRAC_PI_2)
            .with_resolution(64, 48);
        assert!((cam.focal_px() - 24.0).abs() < 1e-4);
        let (u, v, d) = cam.project(Vector::new(0.0, 1.0, -1.0)).unwrap();
        assert!((u - 32.0).abs() < 1e-4 && v.abs() < 1e-4 && (d - 1.0).abs() < 1e-6);
    }

    #[test]
    fn wrist_camera_follows_its_link() {
        // Camera 0.1 m along the link's +x, looking along the link's +y.
        let offset = looking_at(
            Vector::new(0.1, 0.0, 0.0),
            Vector::new(0.1, 1.0, 0.0),
            Vector::Z,
        )
        .unwrap();
        let link = Pose::from_parts(
            Vector::new(0.0, 0.0, 1.0),
            Quat::from_rotation_z(std::f32::consts::FRAC_PI_2),
        );
        let cam = CameraModel::attached(link, offset);
        // The link's +x is world +y, so the eye is at (0, 0.1, 1); the link's +y is world −x.
        assert!(cam.pose.translation.distance(Vector::new(0.0, 0.1, 1.0)) < 1e-5);
        let (u, v, d) = cam.project(Vector::new(-2.0, 0.1, 1.0)).unwrap();
        assert!((u - 48.0).abs() < 1e-3 && (v - 48.0).abs() < 1e-3 && (d - 2.0).abs() < 1e-4);
    }

    #[test]
    fn degenerate_and_invalid_cameras_are_errors() {
        let o = Vector::ZERO;
        assert!(CameraModel::look_at(o, o, Vector::Y).is_err());
        assert!(CameraModel::look_at(o, Vector::Y, Vector::Y).is_err());
        assert!(CameraModel::look_at(Vector::splat(f32::NAN), Vector::X, Vector::Y).is_err());
        assert!(CameraModel::look_at(Vector::splat(f32::INFINITY), Vector::X, Vector::Y).is_err());
        let ok = CameraModel::look_at(Vector::Z, o, Vector::Y).unwrap();
        ok.validate().unwrap();
        for bad in [
            ok.with_resolution(0, 10),
            ok.with_resolution(10, CameraModel::MAX_SIZE + 1),
            ok.with_fov_y(0.0),
            ok.with_fov_y(4.0),
            ok.with_fov_y(f32::NAN),
            ok.with_clip_range(0.0, 1.0),
            ok.with_clip_range(1.0, 0.5),
            ok.with_clip_range(f32::NAN, 1.0),
            CameraModel::from_pose(Pose::from_translation(Vector::splat(f32::NAN))),
        ] {
            let err = bad.validate().unwrap_err();
            assert!(matches!(err, SimError::InvalidCamera { .. }), "{err}");
        }
        ok.with_clip_range(0.1, f32::INFINITY).validate().unwrap();
    }
}
