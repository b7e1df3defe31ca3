//! A 3D software rasterizer for the simulator's cameras: fixed scene cameras and cameras carried
//! by links (a wrist camera), colour and optional depth, on the CPU.
//!
//! A [`Scene`] is a list of objects — a shared [`Mesh`] in its local frame, a world pose and a
//! colour — lit by one directional [`Light`] plus an ambient term (Lambertian shading), in
//! front of a background colour. A floor or a table is just another object. A [`CameraModel`]
//! is a pinhole camera; a [`Rasterizer`] renders a scene through a camera into a [`Frame`] of
//! RGB8 pixels and, optionally, depth in metres, reusing its buffers from frame to frame. A
//! [`FrameEncoder`] turns frames into lossless PNG
//! [`CameraImage`](corral_wire::record::CameraImage)s for the dataset.
//!
//! For a rapier collider, the mesh is `Mesh::from_shape(collider.shape(), MeshDetail::default())`
//! (`None` for shapes that are not drawn) and the object's pose is `*collider.position()`.
//!
//! Conventions:
//! * Units are metres and radians; poses are rapier's `Pose` (rotation + translation, `f32`).
//! * Camera frame as in OpenGL: `x` right, `y` up, looking along `−z`; depth is `−z`, metres
//!   along the viewing axis. Pixel `(i, j)` is column `i`, row `j` from the top, sampled at its
//!   centre `(i + 0.5, j + 0.5)`. See [`camera`] for the projection.
//! * Triangles are counter-clockwise seen from their front; back faces are culled unless the
//!   mesh is double-sided. Geometry nearer than the near plane is clipped away, geometry beyond
//!   the far plane is not drawn.
//! * Shading is done on the 0–255 colour values as they are (no gamma handling): a surface of
//!   colour `c` whose normal makes angle `θ` with the direction to the light shows
//!   `c · (ambient + intensity · light colour · max(0, cos θ))`, per channel, clamped.
//!   Smooth meshes are shaded per vertex and interpolated (Gouraud), flat ones per triangle.
//! * Nothing panics on bad input: objects with a non-finite pose and triangles with a
//!   non-finite vertex are skipped; an invalid camera is an error.
//!
//! ```
//! use std::sync::Arc;
//! use corral_sim::raster::{
//!     CameraModel, FrameEncoder, Mesh, MeshDetail, Outputs, Rasterizer, Scene,
//! };
//! use rapier3d::math::{Pose, Vector};
//! use rapier3d::prelude::SharedShape;
//!
//! let mut scene = Scene::new([30, 30, 40]);
//! let table = Arc::new(Mesh::cuboid(Vector::new(0.6, 0.02, 0.4)));
//! scene.push(table, Pose::from_translation(Vector::new(0.0, 0.73, 0.0)), [140, 110, 80]);
//! let cube = Mesh::from_shape(&*SharedShape::cuboid(0.03, 0.03, 0.03), MeshDetail::default())
//!     .expect("cuboids are supported");
//! scene.push(Arc::new(cube), Pose::from_translation(Vector::new(0.1, 0.78, 0.0)), [200, 40, 40]);
//!
//! let camera = CameraModel::look_at(
//!     Vector::new(0.0, 1.3, 0.9),
//!     Vector::new(0.0, 0.75, 0.0),
//!     Vector::Y,
//! )?;
//! let mut rasterizer = Rasterizer::new();
//! let frame = rasterizer.render(&scene, &camera, Outputs::RgbDepth)?;
//! assert_eq!((frame.width, frame.height), (96, 96));
//! // The table fills the middle of the image, about a metre away.
//! let depth = frame.depth(48, 48).unwrap_or(f32::INFINITY);
//! assert!((0.8..1.3).contains(&depth), "{depth}");
//!
//! let mut encoder = FrameEncoder::default();
//! let rgb = encoder.rgb(frame, "front")?;
//! let depth = encoder.depth_mm(frame, "front")?;
//! assert!(rgb.data.len() < 96 * 96 * 3 && depth.data.len() < 96 * 96 * 2);
//! # Ok::<(), corral_sim::SimError>(())
//! ```

pub mod camera;
pub mod encode;
pub mod mesh;
mod rasterizer;

use std::sync::Arc;

use rapier3d::math::{Pose, Vector};

pub use camera::{CameraModel, looking_at};
pub use encode::{FrameEncoder, PngSettings, depth_to_mm};
pub use mesh::{Mesh, MeshDetail, Normals};
pub use rasterizer::{Frame, Outputs, Rasterizer, RenderStats};

/// One thing to draw.
#[derive(Debug, Clone)]
pub struct SceneObject {
    /// The shape, in the object's local frame; shared between objects and frames.
    pub mesh: Arc<Mesh>,
    /// Local → world transform, metres.
    pub pose: Pose,
    /// Surface colour, RGB 0–255 (the colour under full white light).
    pub color: [u8; 3],
}

/// A directional light and an ambient term.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Light {
    /// Direction the light travels in, world frame (any length; normalised when used; zero or
    /// non-finite means no directional light).
    pub direction: Vector,
    /// Colour of the directional light, per channel (1.0 = white).
    pub color: [f32; 3],
    /// Strength of the directional light, dimensionless factor on `color` (≥ 0).
    pub intensity: f32,
    /// Ambient light, per channel, added whatever the orientation (≥ 0; 1.0 = a surface shows
    /// its full colour from ambient light alone).
    pub ambient: [f32; 3],
}

impl Default for Light {
    /// White light from above, slightly from the front right for a `y`-up world (the crate's
    /// tasks are `y`-up): direction `(−0.3, −1, −0.5)`, intensity 0.75, ambient 0.3.
    fn default() -> Self {
        Self {
            direction: Vector::new(-0.3, -1.0, -0.5),
            color: [1.0; 3],
            intensity: 0.75,
            ambient: [0.3; 3],
        }
    }
}

/// Everything a camera can see.
#[derive(Debug, Clone)]
pub struct Scene {
    /// Objects, drawn in any order (the z-buffer sorts them out).
    pub objects: Vec<SceneObject>,
    /// The light.
    pub light: Light,
    /// Colour of pixels where nothing was hit, RGB 0–255.
    pub background: [u8; 3],
}

impl Scene {
    /// An empty scene with the default light.
    pub fn new(background: [u8; 3]) -> Self {
        Self {
            objects: Vec::new(),
            light: Light::default(),
            background,
        }
    }

    /// Adds an object and returns its index in [`Scene::objects`] (to update its pose later).
    pub fn push(&mut self, mesh: Arc<Mesh>, pose: Pose, color: [u8; 3]) -> usize {
        self.objects.push(SceneObject { mesh, pose, color });
        self.objects.len() - 1
    }
}

#[cfg(test)]
mod tests;
