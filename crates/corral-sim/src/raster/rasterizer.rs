//! The triangle pipeline: per object, vertices to the camera frame and per-vertex shading; per
//! triangle, clipping, projection, back-face culling and scan conversion into a z-buffer.
//!
//! Scan conversion works on vertices snapped to 1/16 pixel, with exact integer edge functions
//! and the top-left fill rule, so triangles sharing an edge cover each of its pixels exactly
//! once. Rows of the triangle's bounding box (clamped to the image) are stepped incrementally;
//! in each row the run of inside pixels is found from where the edges cross it (a floating-point
//! guess settled by the exact integer test), so the per-pixel loop only tests and writes depth.
//! The z-buffer holds `1 / depth`, which is affine in screen space and so interpolates exactly;
//! the same affine interpolation is used for smooth-shaded colours.

use rapier3d::glamx::{Mat3, Vec3};

use super::camera::CameraModel;
use super::mesh::Normals;
use super::{Light, Scene};
use crate::SimError;

/// What [`Rasterizer::render`] produces besides colour.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outputs {
    /// Colour only; [`Frame::depth_m`] is left empty.
    Rgb,
    /// Colour and depth.
    RgbDepth,
}

/// One rendered image.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Frame {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Colour, row-major from the top-left pixel, 3 bytes (R, G, B) per pixel.
    pub rgb: Vec<u8>,
    /// Depth of the nearest surface along the viewing axis, metres, row-major; `+∞` where
    /// nothing was hit. Empty when rendered with [`Outputs::Rgb`].
    pub depth_m: Vec<f32>,
}

impl Frame {
    /// The colour of pixel `(x, y)` (column, row from the top).
    pub fn pixel(&self, x: u32, y: u32) -> Option<[u8; 3]> {
        if x >= self.width || y >= self.height {
            return None;
        }
        let i = 3 * (y as usize * self.width as usize + x as usize);
        let p = self.rgb.get(i..i + 3)?;
        Some([p[0], p[1], p[2]])
    }

    /// The depth at pixel `(x, y)`, metres (`+∞`: nothing hit); `None` outside the image or if
    /// depth was not rendered.
    pub fn depth(&self, x: u32, y: u32) -> Option<f32> {
        if x >= self.width || y >= self.height {
            return None;
        }
        self.depth_m
            .get(y as usize * self.width as usize + x as usize)
            .copied()
    }
}

/// Counters of the last [`Rasterizer::render`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RenderStats {
    /// Objects whose triangles were processed.
    pub objects_drawn: u32,
    /// Objects skipped because their bounding sphere lies outside the view.
    pub objects_culled: u32,
    /// Objects skipped because their pose (relative to the camera) is not finite.
    pub objects_invalid: u32,
    /// Triangles of the processed objects.
    pub triangles: u32,
    /// Triangles skipped because a vertex is not finite (or absurdly far, beyond 10⁶ m).
    pub triangles_invalid: u32,
    /// Triangles (or clipped pieces) dropped as back-facing or without area.
    pub triangles_culled: u32,
    /// Triangles that crossed the near plane or the guard band and were clipped.
    pub triangles_clipped: u32,
    /// Triangles (or clipped pieces) scan-converted over at least one pixel centre.
    pub triangles_rasterized: u32,
}

/// Subpixel precision of vertex positions: 1/16 pixel.
const SUB_BITS: u32 = 4;
const SUB: i64 = 1 << SUB_BITS;
const SUB_F: f32 = SUB as f32;
/// Half the guard band, pixels from the image centre: triangles reaching further out are clipped
/// in the camera frame, which keeps fixed-point edge functions far from overflow.
const GUARD_PX: f32 = 8192.0;
/// Camera-frame coordinates beyond this (metres) make a vertex invalid.
const MAX_COORD_M: f32 = 1e6;

/// Vertex states after the camera transform. In front of the near plane and within the guard
/// band: projected.
const IN: u8 = 0;
/// Finite but behind the near plane or outside the guard band: its triangles are clipped.
const CLIP: u8 = 1;
/// Not finite or absurdly far: its triangles are skipped.
const BAD: u8 = 2;

#[derive(Debug, Clone, Copy, Default)]
struct CamVertex {
    /// Camera frame, metres.
    p: Vec3,
    /// Projection (valid when `code == IN`).
    s: Projected,
    code: u8,
}

/// A vertex on the image.
#[derive(Debug, Clone, Copy, Default)]
struct Projected {
    /// Pixel coordinates.
    x: f32,
    y: f32,
    /// 1 / depth, 1/m.
    iw: f32,
    /// Pixel coordinates in fixed point (1/16 pixel).
    fx: i32,
    fy: i32,
}

impl Projected {
    /// `(x, y)` must lie within the guard band (give or take rounding).
    fn new((x, y, iw): (f32, f32, f32)) -> Self {
        Self {
            x,
            y,
            iw,
            fx: to_fixed(x),
            fy: to_fixed(y),
        }
    }
}

/// A camera-frame vertex on the clipping path.
#[derive(Debug, Clone, Copy, Default)]
struct ClipVertex {
    p: Vec3,
    front: [f32; 3],
    back: [f32; 3],
}

impl ClipVertex {
    fn lerp(&self, other: &Self, t: f32) -> Self {
        let mix = |a: [f32; 3], b: [f32; 3]| std::array::from_fn(|k| a[k] + (b[k] - a[k]) * t);
        Self {
            p: self.p + (other.p - self.p) * t,
            front: mix(self.front, other.front),
            back: mix(self.back, other.back),
        }
    }
}

/// Capacity of a clipped polygon: a triangle cut by five planes has at most 8 vertices.
const MAX_POLY: usize = 9;

/// Per-render constants of the projection.
#[derive(Debug, Clone, Copy)]
struct Projection {
    cx: f32,
    cy: f32,
    f: f32,
    near: f32,
}

impl Projection {
    fn project(&self, p: Vec3) -> (f32, f32, f32) {
        let iw = 1.0 / -p.z;
        (self.cx + self.f * p.x * iw, self.cy - self.f * p.y * iw, iw)
    }

    /// Signed distances to the clipping planes (near, then the four guard-band sides); inside is
    /// `≥ 0`.
    fn plane_distances(&self, p: Vec3) -> [f32; 5] {
        let w = -p.z;
        let (gx, gy) = (GUARD_PX * w, GUARD_PX * w);
        let (fx, fy) = (self.f * p.x, self.f * p.y);
        [w - self.near, gx - fx, gx + fx, gy - fy, gy + fy]
    }
}

/// Colour and depth targets.
#[derive(Debug)]
struct Target<'a> {
    width: usize,
    height: usize,
    rgb: &'a mut [u8],
    inv_depth: &'a mut [f32],
}

/// A CPU rasterizer that keeps its buffers between frames: after the first frame at a given
/// resolution (and the largest mesh), rendering allocates nothing.
#[derive(Debug, Default)]
pub struct Rasterizer {
    frame: Frame,
    inv_depth: Vec<f32>,
    verts: Vec<CamVertex>,
    front: Vec<[f32; 3]>,
    back: Vec<[f32; 3]>,
    stats: RenderStats,
}

impl Rasterizer {
    /// A rasterizer with empty buffers; they grow on the first render.
    pub fn new() -> Self {
        Self::default()
    }

    /// The last rendered frame.
    pub fn frame(&self) -> &Frame {
        &self.frame
    }

    /// Counters of the last render.
    pub fn stats(&self) -> RenderStats {
        self.stats
    }

    /// Renders `scene` through `camera` into the rasterizer's frame and returns it.
    ///
    /// Errors only if the camera is invalid ([`CameraModel::validate`]). Objects with a
    /// non-finite pose and triangles with non-finite vertices are skipped (and counted in
    /// [`Rasterizer::stats`]).
    pub fn render(
        &mut self,
        scene: &Scene,
        camera: &CameraModel,
        outputs: Outputs,
    ) -> Result<&Frame, SimError> {
        camera.validate()?;
        let (width, height) = (camera.width as usize, camera.height as usize);
        let n = width * height;
        self.frame.width = camera.width;
        self.frame.height = camera.height;
        fill_rgb(&mut self.frame.rgb, n, scene.background);
        let inv_far = 1.0 / camera.far_m;
        self.inv_depth.clear();
        self.inv_depth.resize(n, inv_far);
        self.stats = RenderStats::default();

        let proj = Projection {
            cx: 0.5 * width as f32,
            cy: 0.5 * height as f32,
            f: camera.focal_px(),
            near: camera.near_m,
        };
        let view = camera.pose.inverse();
        let light = LightTerms::new(&scene.light);
        let mut target = Target {
            width,
            height,
            rgb: &mut self.frame.rgb,
            inv_depth: &mut self.inv_depth,
        };
        for object in &scene.objects {
            let mesh = &*object.mesh;
            let pose = view * object.pose;
            if !pose.is_finite() || !object.pose.is_finite() {
                self.stats.objects_invalid += 1;
                continue;
            }
            let (centre, radius) = mesh.bounding_sphere();
            if radius.is_finite() && outside_view(&proj, camera, pose * centre, radius) {
                self.stats.objects_culled += 1;
                continue;
            }
            self.stats.objects_drawn += 1;
            self.stats.triangles += mesh.indices().len() as u32;

            // Vertices to the camera frame, projected where possible.
            let rotation = Mat3::from_quat(pose.rotation);
            let translation = pose.translation;
            self.verts.clear();
            self.verts.extend(mesh.positions().iter().map(|&p| {
                let q = rotation * p + translation;
                to_cam_vertex(&proj, q)
            }));

            // Lighting in the object's frame: one rotation of the light instead of one per
            // normal.
            let to_light = object.pose.rotation.inverse() * light.to_light;
            let base = object.color.map(f32::from);
            let double_sided = mesh.is_double_sided();
            let per_triangle = match mesh.normals() {
                Normals::PerVertex(normals) => {
                    self.front.clear();
                    self.back.clear();
                    self.front.extend(
                        normals
                            .iter()
                            .map(|n| light.shade(base, n.dot(to_light).max(0.0))),
                    );
                    if double_sided {
                        self.back.extend(
                            normals
                                .iter()
                                .map(|n| light.shade(base, (-n.dot(to_light)).max(0.0))),
                        );
                    }
                    None
                }
                Normals::PerTriangle(normals) => Some(normals.as_slice()),
            };

            for (t, tri) in mesh.indices().iter().enumerate() {
                let [a, b, c] = tri.map(|i| i as usize);
                let (va, vb, vc) = (&self.verts[a], &self.verts[b], &self.verts[c]);
                let codes = va.code | vb.code | vc.code;
                if codes & BAD != 0 {
                    self.stats.triangles_invalid += 1;
                    continue;
                }
                // Colours are only worked out for triangles that survive culling.
                let (front_colours, back_colours) = (&self.front, &self.back);
                let vertex_colours = |i: usize, front: bool| {
                    let side = if front || !double_sided {
                        front_colours
                    } else {
                        back_colours
                    };
                    side.get(i).copied().unwrap_or_default()
                };
                let colours = |front: bool| match per_triangle {
                    Some(normals) => {
                        let ndl = normals.get(t).map_or(0.0, |n| n.dot(to_light));
                        let ndl = if front { ndl } else { -ndl };
                        Colours::Flat(light.shade(base, ndl.max(0.0)))
                    }
                    None => Colours::Smooth([a, b, c].map(|i| vertex_colours(i, front))),
                };
                if codes == IN {
                    draw_triangle(
                        &mut target,
                        &[va.s, vb.s, vc.s],
                        double_sided,
                        &mut self.stats,
                        colours,
                    );
                } else {
                    self.stats.triangles_clipped += 1;
                    let cv = |v: &CamVertex, i: usize| ClipVertex {
                        p: v.p,
                        front: vertex_colours(i, true),
                        back: vertex_colours(i, false),
                    };
                    let flat = per_triangle.map(|_| (colours(true), colours(false)));
                    clip_and_draw(
                        &mut target,
                        &proj,
                        [cv(va, a), cv(vb, b), cv(vc, c)],
                        flat,
                        double_sided,
                        &mut self.stats,
                    );
                }
            }
        }

        self.frame.depth_m.clear();
        if outputs == Outputs::RgbDepth {
            self.frame.depth_m.resize(n, f32::INFINITY);
            for (d, &iw) in self.frame.depth_m.iter_mut().zip(&self.inv_depth) {
                // Branch-free, so that it vectorises.
                let depth = 1.0 / iw;
                *d = if iw > inv_far { depth } else { f32::INFINITY };
            }
        }
        Ok(&self.frame)
    }
}

/// Sets `rgb` to `n` pixels of `colour`, doubling a filled prefix (a few large copies rather
/// than one small one per pixel).
fn fill_rgb(rgb: &mut Vec<u8>, n: usize, colour: [u8; 3]) {
    let len = 3 * n;
    rgb.clear();
    rgb.resize(len, 0);
    if let Some(first) = rgb.get_mut(..3) {
        first.copy_from_slice(&colour);
    }
    let mut filled = 3.min(len);
    while filled < len {
        let chunk = filled.min(len - filled);
        rgb.copy_within(..chunk, filled);
        filled += chunk;
    }
}

/// The light, prepared for shading: unit direction towards the light (world) and the per-channel
/// ambient and directional factors.
#[derive(Debug, Clone, Copy)]
struct LightTerms {
    to_light: Vec3,
    ambient: [f32; 3],
    direct: [f32; 3],
}

impl LightTerms {
    fn new(light: &Light) -> Self {
        let to_light = (-light.direction).try_normalize().unwrap_or(Vec3::ZERO);
        let finite = |x: f32| if x.is_finite() { x.max(0.0) } else { 0.0 };
        Self {
            to_light,
            ambient: light.ambient.map(finite),
            direct: light.color.map(|c| finite(c * light.intensity)),
        }
    }

    /// Colour (0–255 per channel, unclamped, plus ½ so that truncation rounds) of a surface of
    /// colour `base` (0–255) whose normal makes `cos_incidence` (≥ 0) with the direction to the
    /// light.
    fn shade(&self, base: [f32; 3], cos_incidence: f32) -> [f32; 3] {
        std::array::from_fn(|k| base[k] * (self.ambient[k] + self.direct[k] * cos_incidence) + 0.5)
    }
}

fn to_cam_vertex(proj: &Projection, q: Vec3) -> CamVertex {
    let mut v = CamVertex {
        p: q,
        ..CamVertex::default()
    };
    if !(q.is_finite() && q.abs().max_element() <= MAX_COORD_M) {
        v.code = BAD;
        return v;
    }
    if -q.z >= proj.near {
        let (sx, sy, iw) = proj.project(q);
        if (sx - proj.cx).abs() <= GUARD_PX && (sy - proj.cy).abs() <= GUARD_PX {
            v.s = Projected::new((sx, sy, iw));
            v.code = IN;
            return v;
        }
    }
    v.code = CLIP;
    v
}

/// Whether a sphere (camera frame, metres) lies entirely outside the view frustum.
fn outside_view(proj: &Projection, camera: &CameraModel, c: Vec3, r: f32) -> bool {
    let depth = -c.z;
    if depth + r < camera.near_m || depth - r > camera.far_m {
        return true;
    }
    // Side planes through the eye; outward normals (±1, 0, t) / √(1 + t²).
    let tx = proj.cx / proj.f;
    let ty = proj.cy / proj.f;
    let nx = 1.0 / (1.0 + tx * tx).sqrt();
    let ny = 1.0 / (1.0 + ty * ty).sqrt();
    (c.x.abs() - tx * depth) * nx > r || (c.y.abs() - ty * depth) * ny > r
}

/// Clips a camera-frame triangle against the near plane and the guard band, then draws the
/// pieces.
fn clip_and_draw(
    target: &mut Target<'_>,
    proj: &Projection,
    tri: [ClipVertex; 3],
    flat: Option<(Colours, Colours)>,
    double_sided: bool,
    stats: &mut RenderStats,
) {
    let mut poly = [ClipVertex::default(); MAX_POLY];
    let mut scratch = [ClipVertex::default(); MAX_POLY];
    poly[..3].copy_from_slice(&tri);
    let mut len = 3;
    for plane in 0..5 {
        let d = |v: &ClipVertex| proj.plane_distances(v.p)[plane];
        if poly[..len].iter().all(|v| d(v) >= 0.0) {
            continue;
        }
        let mut out = 0;
        for i in 0..len {
            let (a, b) = (&poly[i], &poly[(i + 1) % len]);
            let (da, db) = (d(a), d(b));
            if da >= 0.0 {
                scratch[out] = *a;
                out += 1;
            }
            if (da >= 0.0) != (db >= 0.0) && out < MAX_POLY {
                scratch[out] = a.lerp(b, da / (da - db));
                out += 1;
            }
        }
        len = out;
        poly[..len].copy_from_slice(&scratch[..len]);
        if len < 3 {
            return;
        }
    }
    let screen = |v: &ClipVertex| {
        // On the near plane after clipping, up to rounding; never behind the eye.
        Projected::new(proj.project(Vec3::new(v.p.x, v.p.y, v.p.z.min(-0.5 * proj.near))))
    };
    for i in 1..len - 1 {
        let piece = [&poly[0], &poly[i], &poly[i + 1]];
        let colours = |front: bool| match flat {
            Some((f, b)) => {
                if front {
                    f
                } else {
                    b
                }
            }
            None => Colours::Smooth(piece.map(|v| if front { v.front } else { v.back })),
        };
        draw_triangle(target, &piece.map(screen), double_sided, stats, colours);
    }
}

/// Pixel coordinate → fixed point, rounded to the nearest 1/16 pixel. Inputs lie within the
/// guard band (about ±10⁴ px), where this is exact.
fn to_fixed(x: f32) -> i32 {
    // Shift to positive values so that truncation rounds down; `as` saturates far outside.
    const OFFSET: f64 = (1u64 << 30) as f64;
    ((f64::from(x) * SUB as f64 + 0.5 + OFFSET) as i64 - OFFSET as i64) as i32
}

/// The colours of one triangle, as seen from one side: 0–255 per channel, plus ½ so that
/// truncation rounds.
#[derive(Debug, Clone, Copy)]
enum Colours {
    /// One colour (flat shading).
    Flat([f32; 3]),
    /// One colour per vertex, interpolated (smooth shading).
    Smooth([[f32; 3]; 3]),
}

/// Back-face culling, orientation and colour selection for one projected triangle: `v` holds
/// pixel coordinates and 1 / depth per vertex; `colours(front)` gives the colours of the side
/// that is seen.
#[inline]
fn draw_triangle(
    target: &mut Target<'_>,
    v: &[Projected; 3],
    double_sided: bool,
    stats: &mut RenderStats,
    colours: impl FnOnce(bool) -> Colours,
) {
    let x = v.map(|v| i64::from(v.fx));
    let y = v.map(|v| i64::from(v.fy));
    let area = (x[1] - x[0]) * (y[2] - y[0]) - (y[1] - y[0]) * (x[2] - x[0]);
    // Image rows grow downwards, so a triangle counter-clockwise seen from the camera (its
    // front) has negative area here.
    let front = area < 0;
    if area == 0 || !(front || double_sided) {
        stats.triangles_culled += 1;
        return;
    }
    let drawn = match colours(front) {
        Colours::Flat(c) => fill::<false>(target, v, x, y, area, [c; 3]),
        Colours::Smooth(c) => fill::<true>(target, v, x, y, area, c),
    };
    if drawn {
        stats.triangles_rasterized += 1;
    }
}

/// Scan-converts a triangle of either orientation (fixed-point `x`, `y`; signed `area`, not 0,
/// in 1/256 px²). Returns whether any pixel centre was inside its bounding box.
#[inline]
fn fill<const SMOOTH: bool>(
    target: &mut Target<'_>,
    v: &[Projected; 3],
    x: [i64; 3],
    y: [i64; 3],
    area: i64,
    colours: [[f32; 3]; 3],
) -> bool {
    let half = SUB / 2;
    let min_x = x[0].min(x[1]).min(x[2]);
    let max_x = x[0].max(x[1]).max(x[2]);
    let min_y = y[0].min(y[1]).min(y[2]);
    let max_y = y[0].max(y[1]).max(y[2]);
    // Pixel columns/rows whose centres (i · 16 + 8) lie within the box, clamped to the image.
    let x0 = ((min_x - half + SUB - 1) >> SUB_BITS).max(0);
    let x1 = ((max_x - half) >> SUB_BITS).min(target.width as i64 - 1);
    let y0 = ((min_y - half + SUB - 1) >> SUB_BITS).max(0);
    let y1 = ((max_y - half) >> SUB_BITS).min(target.height as i64 - 1);
    if x0 > x1 || y0 > y1 {
        return false;
    }

    // Edge k is opposite vertex k, directed so that inside is E ≥ 0 (after the fill-rule bias):
    // from vertex k+1 to k+2 for a positive area, the other way round for a negative one.
    let px = x0 * SUB + half;
    let py = y0 * SUB + half;
    let mut row = [0i64; 3];
    let mut step_x = [0i64; 3];
    let mut step_y = [0i64; 3];
    for k in 0..3 {
        let (a, b) = if area > 0 {
            ((k + 1) % 3, (k + 2) % 3)
        } else {
            ((k + 2) % 3, (k + 1) % 3)
        };
        let (dx, dy) = (x[b] - x[a], y[b] - y[a]);
        // Top-left rule: pixels exactly on an edge belong to the triangle only if the edge is
        // a left edge (inside to its right) or a top edge (horizontal, inside below).
        let top_left = dy < 0 || (dy == 0 && dx > 0);
        row[k] = dx * (py - y[a]) - dy * (px - x[a]) - i64::from(!top_left);
        step_x[k] = -dy * SUB;
        step_y[k] = dx * SUB;
    }

    // Attribute planes over pixel coordinates, from the exact (unsnapped) positions so that
    // depth is not shifted by the snapping; from the snapped ones if those are degenerate.
    let (mut d1x, mut d1y) = (v[1].x - v[0].x, v[1].y - v[0].y);
    let (mut d2x, mut d2y) = (v[2].x - v[0].x, v[2].y - v[0].y);
    let (mut ox, mut oy) = (v[0].x, v[0].y);
    let mut det = d1x * d2y - d2x * d1y;
    if !(det != 0.0 && det.is_finite()) {
        let f = |q: i64| q as f32 / SUB_F;
        (d1x, d1y) = (f(x[1] - x[0]), f(y[1] - y[0]));
        (d2x, d2y) = (f(x[2] - x[0]), f(y[2] - y[0]));
        (ox, oy) = (f(x[0]), f(y[0]));
        det = area as f32 / (SUB * SUB) as f32;
    }
    let inv_det = 1.0 / det;
    let (sx, sy) = (x0 as f32 + 0.5 - ox, y0 as f32 + 0.5 - oy);
    let plane = |a0: f32, a1: f32, a2: f32| {
        let (da1, da2) = (a1 - a0, a2 - a0);
        let gx = (da1 * d2y - da2 * d1y) * inv_det;
        let gy = (d1x * da2 - d2x * da1) * inv_det;
        (a0 + gx * sx + gy * sy, gx, gy)
    };
    let (mut w_row, w_dx, w_dy) = plane(v[0].iw, v[1].iw, v[2].iw);
    let mut c_row = [0.0f32; 3];
    let mut c_dx = [0.0f32; 3];
    let mut c_dy = [0.0f32; 3];
    if SMOOTH {
        for k in 0..3 {
            (c_row[k], c_dx[k], c_dy[k]) = plane(colours[0][k], colours[1][k], colours[2][k]);
        }
    }
    let flat = colours[0].map(|c| c as u8);

    // Each row's run of inside pixels, from where its edges cross it (located with the
    // reciprocal of each edge's step).
    let last = x1 - x0;
    let inv_step: [f64; 3] = step_x.map(|a| if a != 0 { 1.0 / a.abs() as f64 } else { 0.0 });
    let x0 = x0 as usize;
    for yy in y0 as usize..=y1 as usize {
        if let Some((lo, hi)) = span(row, step_x, inv_step, last) {
            let (lo_f, count) = (lo as f32, (hi - lo + 1) as usize);
            let start = yy * target.width + x0 + lo as usize;
            let depth = &mut target.inv_depth[start..start + count];
            let rgb = &mut target.rgb[3 * start..3 * (start + count)];
            let mut w = w_row + w_dx * lo_f;
            if SMOOTH {
                let mut c: [f32; 3] = std::array::from_fn(|k| c_row[k] + c_dx[k] * lo_f);
                for (z, px) in depth.iter_mut().zip(rgb.chunks_exact_mut(3)) {
                    if w > *z {
                        *z = w;
                        px.copy_from_slice(&[c[0] as u8, c[1] as u8, c[2] as u8]);
                    }
                    w += w_dx;
                    for k in 0..3 {
                        c[k] += c_dx[k];
                    }
                }
            } else {
                for (z, px) in depth.iter_mut().zip(rgb.chunks_exact_mut(3)) {
                    if w > *z {
                        *z = w;
                        px.copy_from_slice(&flat);
                    }
                    w += w_dx;
                }
            }
        }
        for k in 0..3 {
            row[k] += step_y[k];
        }
        w_row += w_dy;
        if SMOOTH {
            for k in 0..3 {
                c_row[k] += c_dy[k];
            }
        }
    }
    true
}

/// The pixels `lo..=hi` (offsets from the bounding box's first column, within `0..=last`) of one
/// row where all three edge functions are `≥ 0`. `row` holds their values at offset 0 and `step`
/// their change per pixel; `inv_step` is `1 / |step|`, used to guess each crossing, which the
/// exact integer test then settles.
#[inline(always)]
fn span(row: [i64; 3], step: [i64; 3], inv_step: [f64; 3], last: i64) -> Option<(i64, i64)> {
    let (mut lo, mut hi) = (0i64, last);
    for k in 0..3 {
        let (e, a) = (row[k], step[k]);
        let inside = |i: i64| e + a * i >= 0;
        if a > 0 {
            // Inside from the crossing on: the first i with e + a·i ≥ 0.
            if e < 0 {
                let mut i = (-e as f64 * inv_step[k]) as i64;
                while !inside(i) {
                    i += 1;
                }
                while i > 0 && inside(i - 1) {
                    i -= 1;
                }
                lo = lo.max(i);
            }
        } else if a < 0 {
            // Inside up to the crossing: the last i with e + a·i ≥ 0.
            if e < 0 {
                return None;
            }
            let mut i = (e as f64 * inv_step[k]) as i64;
            while !inside(i) {
                i -= 1;
            }
            while inside(i + 1) && i < last {
                i += 1;
            }
            hi = hi.min(i);
        } else if e < 0 {
            return None;
        }
        if lo > hi {
            return None;
        }
    }
    Some((lo, hi))
}

#[cfg(test)]
mod tests {
    use super::*;
    use corral_wire::rng::SplitMix64;

    #[test]
    fn spans_match_testing_every_pixel() {
        let mut rng = SplitMix64::new(7);
        let mut int = |lo: i64, hi: i64| lo + rng.below((hi - lo + 1) as usize) as i64;
        for _ in 0..20_000 {
            let last = int(0, 40);
            let scale = [1, 16, 1 << 12][int(0, 2) as usize];
            let row: [i64; 3] = std::array::from_fn(|_| int(-600, 600) * scale);
            let step: [i64; 3] = std::array::from_fn(|_| int(-40, 40) * 16);
            let inside = |i: i64| (0..3).all(|k| row[k] + step[k] * i >= 0);
            let all: Vec<i64> = (0..=last).filter(|&i| inside(i)).collect();
            let expected = all.first().map(|&lo| (lo, *all.last().unwrap_or(&lo)));
            let inv = step.map(|a| if a != 0 { 1.0 / a.abs() as f64 } else { 0.0 });
            assert_eq!(
                span(row, step, inv, last),
                expected,
                "{row:?} {step:?} {last}"
            );
        }
    }
}
