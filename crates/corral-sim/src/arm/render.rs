//! Camera frames of an arm scene through the software rasterizer ([`crate::raster`]): every
//! robot collider and scene object as a mesh with its colour, the episode's light, and the
//! declared cameras (fixed in the world, or carried by a link) with the episode's jitter.

use std::sync::Arc;

use corral_wire::record::CameraImage;
use rapier3d::math::{Pose, Real, Vector};
use rapier3d::prelude::*;

use super::ArmEnv;
use crate::SimError;
use crate::raster::{
    CameraModel, FrameEncoder, Mesh, MeshDetail, Outputs, Rasterizer, Scene, looking_at,
};

/// Background (beyond the table), RGB.
const BACKGROUND: [u8; 3] = [200, 205, 215];
/// Robot links, RGB.
const LINK_COLOR: [u8; 3] = [215, 215, 220];
/// Fingers, RGB.
const FINGER_COLOR: [u8; 3] = [60, 60, 65];
/// The darker tiles of the table top's checker pattern, RGB (the table itself is lighter).
const TILE_COLOR: [u8; 3] = [128, 102, 76];
/// Side of one tile, metres.
const TILE_M: f32 = 0.1;
/// Clipping range, metres.
const NEAR_M: f32 = 0.01;
const FAR_M: f32 = 10.0;

/// Where a scene object's pose comes from.
#[derive(Debug, Clone, Copy)]
enum Source {
    Collider(ColliderHandle),
    Body(RigidBodyHandle, Pose),
    /// Never moves (drawn where it was put).
    Fixed,
}

/// Rasterizer, encoder and the meshes of the current episode (rebuilt after each reset).
#[derive(Debug, Default)]
pub(crate) struct Renderer {
    rasterizer: Rasterizer,
    encoder: FrameEncoder,
    epoch: Option<u64>,
    scene: Option<Scene>,
    sources: Vec<Source>,
}

impl Renderer {
    fn build(&mut self, env: &ArmEnv) {
        let mut scene = Scene::new(BACKGROUND);
        scene.light = env.scene.light;
        let mut sources = Vec::new();
        let detail = MeshDetail::default();
        for (handle, _) in &env.robot.colliders {
            let Some(collider) = env.world.colliders.get(*handle) else {
                continue;
            };
            let Some(mesh) = Mesh::from_shape(collider.shape(), detail) else {
                continue;
            };
            let color = if env.robot.finger_colliders.contains(handle) {
                FINGER_COLOR
            } else {
                LINK_COLOR
            };
            scene.push(Arc::new(mesh), *collider.position(), color);
            sources.push(Source::Collider(*handle));
        }
        for object in &env.objects {
            let Some(mesh) = Mesh::from_shape(&*object.shape, detail) else {
                continue;
            };
            scene.push(Arc::new(mesh), Pose::IDENTITY, object.color);
            sources.push(Source::Body(object.body, object.shape_pose));
        }
        // A plain table top looks the same wherever a camera moves over it, so a wrist camera
        // would record identical frames while the arm moves (and the validation gate rightly
        // calls that a frozen camera). Real workspaces have texture; this one has a checker.
        if let Ok(tiles) = table_tiles() {
            scene.push(Arc::new(tiles), Pose::IDENTITY, TILE_COLOR);
            sources.push(Source::Fixed);
        }
        self.scene = Some(scene);
        self.sources = sources;
        self.epoch = Some(env.epoch);
    }

    /// The frames of `camera`: RGB, then depth (`<camera>/depth`) if `depth`.
    pub(crate) fn render(
        &mut self,
        env: &ArmEnv,
        camera: &str,
        depth: bool,
    ) -> Result<Vec<CameraImage>, SimError> {
        if self.epoch != Some(env.epoch) {
            self.build(env);
        }
        let model = camera_model(env, camera)?;
        let Some(scene) = self.scene.as_mut() else {
            return Err(SimError::InvalidFrame {
                reason: "no scene".to_owned(),
            });
        };
        for (object, source) in scene.objects.iter_mut().zip(&self.sources) {
            let pose = match *source {
                Source::Collider(c) => env.world.colliders.get(c).map(|c| *c.position()),
                Source::Body(b, local) => env.world.bodies.get(b).map(|b| *b.position() * local),
                Source::Fixed => None,
            };
            if let Some(pose) = pose {
                object.pose = pose;
            }
        }
        let outputs = if depth {
            Outputs::RgbDepth
        } else {
            Outputs::Rgb
        };
        let frame = self.rasterizer.render(scene, &model, outputs)?;
        let mut images = vec![self.encoder.rgb(frame, camera)?];
        if depth {
            images.push(self.encoder.depth_mm(frame, &format!("{camera}/depth"))?);
        }
        Ok(images)
    }
}

/// The camera `name` as it is now: declared pose (on its link, if any) with the episode's
/// jitter, the configured resolution and the declared field of view.
fn camera_model(env: &ArmEnv, name: &str) -> Result<CameraModel, SimError> {
    let cameras = &env.embodiment.declaration.cameras;
    let (index, decl) = cameras
        .iter()
        .enumerate()
        .find(|(_, c)| c.name == name)
        .ok_or_else(|| SimError::UnknownCamera {
            camera: name.to_owned(),
            available: env.spec.cameras.clone(),
        })?;
    let v = |a: [f64; 3]| Vector::new(a[0] as Real, a[1] as Real, a[2] as Real);
    let nominal = looking_at(v(decl.eye), v(decl.target), v(decl.up))?;
    let (t, r) = env
        .scene
        .camera_jitter
        .get(index)
        .copied()
        .unwrap_or((Vector::ZERO, rapier3d::glamx::Quat::IDENTITY));
    let local = Pose::from_translation(t) * nominal * Pose::from_rotation(r);
    let pose = match &decl.link {
        None => local,
        Some(link) => {
            let link_pose =
                env.robot
                    .link_pose(&env.world, link)
                    .ok_or_else(|| SimError::InvalidCamera {
                        reason: format!("camera {name:?}: link {link:?} has no body"),
                    })?;
            link_pose * local
        }
    };
    let options = env.options.cameras;
    Ok(CameraModel::from_pose(pose)
        .with_resolution(options.width, options.height)
        .with_fov_y(decl.fov_y_deg.to_radians() as f32)
        .with_clip_range(NEAR_M, FAR_M))
}

/// Every other tile of a checker over the table top (x ∈ [-0.1, 0.9] m, y ∈ [-0.55, 0.55] m; see
/// the scene layout), as upward-facing quads 0.5 mm above the top: one mesh, a few hundred
/// triangles.
fn table_tiles() -> Result<Mesh, SimError> {
    const LIFT: f32 = 0.0005;
    let (x0, x1, y0, y1) = (-0.1f32, 0.9f32, -0.55f32, 0.55f32);
    let mut positions = Vec::new();
    let mut indices = Vec::new();
    let nx = ((x1 - x0) / TILE_M).round() as i32;
    let ny = ((y1 - y0) / TILE_M).ceil() as i32;
    for i in 0..nx {
        for j in 0..ny {
            if (i + j) % 2 != 0 {
                continue;
            }
            let (ax, bx) = (
                x0 + i as f32 * TILE_M,
                (x0 + (i + 1) as f32 * TILE_M).min(x1),
            );
            let (ay, by) = (
                y0 + j as f32 * TILE_M,
                (y0 + (j + 1) as f32 * TILE_M).min(y1),
            );
            let base = positions.len() as u32;
            positions.extend([
                Vector::new(ax, ay, LIFT),
                Vector::new(bx, ay, LIFT),
                Vector::new(bx, by, LIFT),
                Vector::new(ax, by, LIFT),
            ]);
            // Counter-clockwise seen from above: the faces point up (+z).
            indices.push([base, base + 1, base + 2]);
            indices.push([base, base + 2, base + 3]);
        }
    }
    Mesh::with_flat_normals(positions, indices)
}
