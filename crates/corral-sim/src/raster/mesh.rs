//! Triangle meshes in an object's local frame, and their construction from the shapes of rapier
//! colliders.
//!
//! Winding: a triangle `[a, b, c]` faces the side from which `a → b → c` runs counter-clockwise,
//! i.e. its front normal is `(b − a) × (c − a)`. Every constructor here builds closed meshes whose
//! triangles face outwards, so the rasterizer can cull back faces.
//!
//! Curved shapes (ball, cylinder, capsule, cone) are lathed around their axis with
//! [`MeshDetail::segments`] vertices per ring and carry per-vertex normals (smooth shading); hard
//! edges (a cylinder's rim) duplicate their vertices with the normal of each side. Boxes, convex
//! polyhedra and trimeshes carry per-triangle normals (flat shading).

use rapier3d::glamx::{Quat, Vec3};
use rapier3d::math::Vector;
use rapier3d::parry::shape::{ConvexPolyhedron, Shape, ShapeType, TriMesh};

use crate::SimError;

/// Surface normals of a [`Mesh`], unit vectors in the mesh's local frame.
#[derive(Debug, Clone, PartialEq)]
pub enum Normals {
    /// One normal per triangle (flat shading), same order as [`Mesh::indices`].
    PerTriangle(Vec<Vector>),
    /// One normal per vertex (smooth shading), same order as [`Mesh::positions`].
    PerVertex(Vec<Vector>),
}

/// How finely curved shapes are tessellated. The default (12 segments, 3 rings) is meant for
/// frames of about 100 × 100 pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MeshDetail {
    /// Vertices per ring around the axis of a ball, cylinder, capsule or cone (clamped to
    /// `3..=256`).
    pub segments: u32,
    /// Latitude bands per hemisphere of a ball or a capsule's caps (clamped to `1..=64`).
    pub rings: u32,
}

impl Default for MeshDetail {
    fn default() -> Self {
        Self {
            segments: 12,
            rings: 3,
        }
    }
}

impl MeshDetail {
    fn clamped_segments(self) -> u32 {
        self.segments.clamp(3, 256)
    }

    fn clamped_rings(self) -> u32 {
        self.rings.clamp(1, 64)
    }
}

/// A triangle mesh in its object's local frame: positions in metres, triangles as indices into
/// them, and normals.
///
/// Built by the shape constructors ([`Mesh::cuboid`], [`Mesh::from_shape`], …) or from raw data
/// with [`Mesh::new`], which checks that every index and normal is where it should be. Positions
/// may be non-finite; the rasterizer skips the triangles that use them.
#[derive(Debug, Clone, PartialEq)]
pub struct Mesh {
    positions: Vec<Vector>,
    indices: Vec<[u32; 3]>,
    normals: Normals,
    double_sided: bool,
    centre: Vector,
    radius: f32,
}

/// One ring of a lathed surface: radius and height on the axis (metres) and the outward normal
/// in the `(radial, axial)` half-plane.
#[derive(Debug, Clone, Copy)]
struct Ring {
    r: f32,
    y: f32,
    nr: f32,
    ny: f32,
}

impl Mesh {
    /// A mesh from raw data.
    ///
    /// `positions` are metres in the local frame; each `indices` entry is one triangle, counter-
    /// clockwise seen from its front. Errors if an index is out of range or the number of
    /// normals does not match the triangles ([`Normals::PerTriangle`]) or the vertices
    /// ([`Normals::PerVertex`]).
    pub fn new(
        positions: Vec<Vector>,
        indices: Vec<[u32; 3]>,
        normals: Normals,
    ) -> Result<Self, SimError> {
        if let Some((t, tri)) = indices
            .iter()
            .enumerate()
            .find(|(_, tri)| tri.iter().any(|&i| i as usize >= positions.len()))
        {
            return Err(SimError::InvalidMesh {
                reason: format!(
                    "triangle {t} {tri:?} indexes past the {} vertices",
                    positions.len()
                ),
            });
        }
        let (got, expected, of) = match &normals {
            Normals::PerTriangle(n) => (n.len(), indices.len(), "triangles"),
            Normals::PerVertex(n) => (n.len(), positions.len(), "vertices"),
        };
        if got != expected {
            return Err(SimError::InvalidMesh {
                reason: format!("{got} normals for {expected} {of}"),
            });
        }
        let (centre, radius) = bounding_sphere(&positions);
        Ok(Self {
            positions,
            indices,
            normals,
            double_sided: false,
            centre,
            radius,
        })
    }

    /// A flat-shaded mesh from raw data: per-triangle normals are computed from the winding.
    /// Errors if an index is out of range.
    pub fn with_flat_normals(
        positions: Vec<Vector>,
        indices: Vec<[u32; 3]>,
    ) -> Result<Self, SimError> {
        let normals = face_normals(&positions, &indices);
        Self::new(positions, indices, Normals::PerTriangle(normals))
    }

    /// Whether back faces are drawn too (with the normal flipped), for open surfaces that may be
    /// seen from either side. Closed meshes are single-sided.
    #[must_use]
    pub fn double_sided(mut self, double_sided: bool) -> Self {
        self.double_sided = double_sided;
        self
    }

    /// Vertex positions, metres, local frame.
    pub fn positions(&self) -> &[Vector] {
        &self.positions
    }

    /// Triangles, as indices into [`Mesh::positions`].
    pub fn indices(&self) -> &[[u32; 3]] {
        &self.indices
    }

    /// Normals, unit vectors, local frame.
    pub fn normals(&self) -> &Normals {
        &self.normals
    }

    /// Whether back faces are drawn too (see [`Mesh::double_sided`]).
    pub fn is_double_sided(&self) -> bool {
        self.double_sided
    }

    /// Number of triangles.
    pub fn triangle_count(&self) -> usize {
        self.indices.len()
    }

    /// A sphere holding every vertex: centre (local frame, metres) and radius (metres; infinite
    /// if a position is not finite).
    pub fn bounding_sphere(&self) -> (Vector, f32) {
        (self.centre, self.radius)
    }

    /// Signed enclosed volume, m³ (divergence theorem over the triangles): positive for a closed
    /// mesh whose triangles face outwards.
    pub fn signed_volume(&self) -> f32 {
        let sum: f64 = self
            .indices
            .iter()
            .map(|&[a, b, c]| {
                let p = |i: u32| self.positions[i as usize].as_dvec3();
                p(a).dot(p(b).cross(p(c)))
            })
            .sum();
        (sum / 6.0) as f32
    }

    /// Whether the surface is closed and consistently wound: after merging vertices at the same
    /// position (within 1 µm), every edge `a → b` of a triangle is matched by exactly one edge
    /// `b → a` of another.
    pub fn is_closed(&self) -> bool {
        // Merge coincident vertices (hard edges duplicate them) by quantised position.
        let key = |p: Vector| -> Option<[i64; 3]> {
            let q = (p * 1e6).round();
            q.is_finite()
                .then_some([q.x as i64, q.y as i64, q.z as i64])
        };
        let mut keys: Vec<[i64; 3]> = Vec::with_capacity(self.positions.len());
        for &p in &self.positions {
            match key(p) {
                Some(k) => keys.push(k),
                None => return false,
            }
        }
        let mut unique = keys.clone();
        unique.sort_unstable();
        unique.dedup();
        let id = |i: u32| unique.binary_search(&keys[i as usize]).unwrap_or(0);
        let mut edges: Vec<(usize, usize)> = Vec::with_capacity(self.indices.len() * 3);
        for &[a, b, c] in &self.indices {
            let (a, b, c) = (id(a), id(b), id(c));
            if a == b || b == c || c == a {
                // A triangle collapsed by the merge has no area and no edges to match.
                continue;
            }
            edges.extend([(a, b), (b, c), (c, a)]);
        }
        edges.sort_unstable();
        let count = |e: (usize, usize)| {
            let lo = edges.partition_point(|&x| x < e);
            let hi = edges.partition_point(|&x| x <= e);
            hi - lo
        };
        !edges.is_empty()
            && edges
                .iter()
                .all(|&(a, b)| count((a, b)) == 1 && count((b, a)) == 1)
    }

    /// A box centred on the origin with the given half extents (metres) along x, y, z: 8 vertices,
    /// 12 triangles, flat shaded.
    pub fn cuboid(half_extents: Vector) -> Self {
        let h = half_extents.abs();
        let positions: Vec<Vector> = (0..8u32)
            .map(|i| {
                let s = |bit: u32| if i & bit != 0 { 1.0 } else { -1.0 };
                Vector::new(s(1) * h.x, s(2) * h.y, s(4) * h.z)
            })
            .collect();
        let mut indices = Vec::with_capacity(12);
        for axis in 0..3u32 {
            // (u, v, axis) is a right-handed cyclic permutation, so u × v points along +axis.
            let u = 1u32 << ((axis + 1) % 3);
            let v = 1u32 << ((axis + 2) % 3);
            let a = 1u32 << axis;
            for side in [0, a] {
                // Corners of the face, counter-clockwise seen from +axis.
                let c = [side, side | u, side | u | v, side | v];
                if side == 0 {
                    indices.push([c[0], c[2], c[1]]);
                    indices.push([c[0], c[3], c[2]]);
                } else {
                    indices.push([c[0], c[1], c[2]]);
                    indices.push([c[0], c[2], c[3]]);
                }
            }
        }
        let normals = face_normals(&positions, &indices);
        Self::trusted(positions, indices, Normals::PerTriangle(normals))
    }

    /// A sphere of `radius` metres centred on the origin: `2 × rings` latitude bands of
    /// `segments` vertices, smooth shaded.
    pub fn ball(radius: f32, detail: MeshDetail) -> Self {
        let rings = hemisphere(radius.abs(), detail.clamped_rings(), -1.0, 0.0)
            .into_iter()
            .chain(
                hemisphere(radius.abs(), detail.clamped_rings(), 1.0, 0.0)
                    .into_iter()
                    .skip(1),
            )
            .collect::<Vec<_>>();
        lathe(&[&rings], detail.clamped_segments())
    }

    /// A cylinder along the local y axis, centred on the origin, `2 × half_height` metres long and
    /// `radius` metres wide (parry's convention), with flat caps.
    pub fn cylinder(half_height: f32, radius: f32, detail: MeshDetail) -> Self {
        let (h, r) = (half_height.abs(), radius.abs());
        let ring = |r, y, nr, ny| Ring { r, y, nr, ny };
        lathe(
            &[
                &[ring(0.0, -h, 0.0, -1.0), ring(r, -h, 0.0, -1.0)],
                &[ring(r, -h, 1.0, 0.0), ring(r, h, 1.0, 0.0)],
                &[ring(r, h, 0.0, 1.0), ring(0.0, h, 0.0, 1.0)],
            ],
            detail.clamped_segments(),
        )
    }

    /// A cone along the local y axis: base of `radius` metres at `y = −half_height`, apex at
    /// `y = +half_height` (parry's convention).
    pub fn cone(half_height: f32, radius: f32, detail: MeshDetail) -> Self {
        let (h, r) = (half_height.abs(), radius.abs());
        // The side's outward normal is the profile (r, −h) → (0, h) turned clockwise.
        let len = (4.0 * h * h + r * r).sqrt();
        let (nr, ny) = if len > 0.0 {
            (2.0 * h / len, r / len)
        } else {
            (1.0, 0.0)
        };
        let ring = |r, y, nr, ny| Ring { r, y, nr, ny };
        lathe(
            &[
                &[ring(0.0, -h, 0.0, -1.0), ring(r, -h, 0.0, -1.0)],
                &[ring(r, -h, nr, ny), ring(0.0, h, nr, ny)],
            ],
            detail.clamped_segments(),
        )
    }

    /// A capsule: the points within `radius` metres of the segment `a`–`b` (local frame,
    /// metres), i.e. a cylinder with hemispherical caps; smooth shaded.
    pub fn capsule(a: Vector, b: Vector, radius: f32, detail: MeshDetail) -> Self {
        let r = radius.abs();
        let axis = b - a;
        let length = axis.length();
        let half = 0.5 * length;
        let rings = hemisphere(r, detail.clamped_rings(), -1.0, -half)
            .into_iter()
            .chain(hemisphere(r, detail.clamped_rings(), 1.0, half))
            .collect::<Vec<_>>();
        let mut mesh = lathe(&[&rings], detail.clamped_segments());
        let rotation = if length > 0.0 && length.is_finite() {
            Quat::from_rotation_arc(Vec3::Y, axis / length)
        } else {
            Quat::IDENTITY
        };
        let centre = 0.5 * (a + b);
        for p in &mut mesh.positions {
            *p = rotation * *p + centre;
        }
        if let Normals::PerVertex(normals) = &mut mesh.normals {
            for n in normals {
                *n = rotation * *n;
            }
        }
        let (centre, radius) = bounding_sphere(&mesh.positions);
        mesh.centre = centre;
        mesh.radius = radius;
        mesh
    }

    /// A convex polyhedron's faces, fan-triangulated, flat shaded. Every triangle is oriented
    /// away from the centroid, whatever the face order.
    pub fn convex_polyhedron(poly: &ConvexPolyhedron) -> Option<Self> {
        let (positions, mut indices) = poly.to_trimesh();
        if positions.is_empty() || indices.is_empty() {
            return None;
        }
        let centroid = positions.iter().copied().sum::<Vector>() / positions.len() as f32;
        for tri in &mut indices {
            let [a, b, c] = tri.map(|i| positions.get(i as usize).copied());
            let (Some(a), Some(b), Some(c)) = (a, b, c) else {
                return None;
            };
            let n = (b - a).cross(c - a);
            if n.dot((a + b + c) / 3.0 - centroid) < 0.0 {
                tri.swap(1, 2);
            }
        }
        Self::with_flat_normals(positions, indices).ok()
    }

    /// A triangle mesh shape as it is, flat shaded. If its surface is not closed (see
    /// [`Mesh::is_closed`]), it is made double-sided so that it is visible from both sides.
    pub fn trimesh(trimesh: &TriMesh) -> Option<Self> {
        let mesh = Self::with_flat_normals(trimesh.vertices().to_vec(), trimesh.indices().to_vec())
            .ok()?;
        let open = !mesh.is_closed();
        Some(mesh.double_sided(open))
    }

    /// The mesh of a collider shape (`SharedShape` dereferences to `dyn Shape`): cuboid, ball,
    /// cylinder, capsule, cone, convex polyhedron or trimesh. `None` for any other shape type
    /// (half-spaces, heightfields, compounds, rounded shapes, …): the caller skips it.
    pub fn from_shape(shape: &dyn Shape, detail: MeshDetail) -> Option<Self> {
        match shape.shape_type() {
            ShapeType::Cuboid => shape.as_cuboid().map(|s| Self::cuboid(s.half_extents)),
            ShapeType::Ball => shape.as_ball().map(|s| Self::ball(s.radius, detail)),
            ShapeType::Cylinder => shape
                .as_cylinder()
                .map(|s| Self::cylinder(s.half_height, s.radius, detail)),
            ShapeType::Capsule => shape
                .as_capsule()
                .map(|s| Self::capsule(s.segment.a, s.segment.b, s.radius, detail)),
            ShapeType::Cone => shape
                .as_cone()
                .map(|s| Self::cone(s.half_height, s.radius, detail)),
            ShapeType::ConvexPolyhedron => shape
                .as_convex_polyhedron()
                .and_then(Self::convex_polyhedron),
            ShapeType::TriMesh => shape.as_trimesh().and_then(Self::trimesh),
            _ => None,
        }
    }

    /// A mesh whose indices and normals are correct by construction.
    fn trusted(positions: Vec<Vector>, indices: Vec<[u32; 3]>, normals: Normals) -> Self {
        let (centre, radius) = bounding_sphere(&positions);
        Self {
            positions,
            indices,
            normals,
            double_sided: false,
            centre,
            radius,
        }
    }
}

/// Unit normals `(b − a) × (c − a)` of each triangle (zero for a degenerate or non-finite one).
fn face_normals(positions: &[Vector], indices: &[[u32; 3]]) -> Vec<Vector> {
    indices
        .iter()
        .map(|tri| {
            let [a, b, c] = tri.map(|i| positions.get(i as usize).copied());
            match (a, b, c) {
                (Some(a), Some(b), Some(c)) => (b - a).cross(c - a).normalize_or_zero(),
                _ => Vector::ZERO,
            }
        })
        .collect()
}

/// Centre of the bounding box and the largest distance from it to a vertex (infinite if a vertex
/// is not finite).
fn bounding_sphere(positions: &[Vector]) -> (Vector, f32) {
    if positions.is_empty() {
        return (Vector::ZERO, 0.0);
    }
    if positions.iter().any(|p| !p.is_finite()) {
        return (Vector::ZERO, f32::INFINITY);
    }
    let (lo, hi) = positions
        .iter()
        .fold((positions[0], positions[0]), |(lo, hi), &p| {
            (lo.min(p), hi.max(p))
        });
    let centre = 0.5 * (lo + hi);
    let radius = positions
        .iter()
        .map(|&p| p.distance(centre))
        .fold(0.0f32, f32::max);
    (centre, radius)
}

/// The rings of one hemisphere of radius `r` centred at height `y0` on the axis, from its pole to
/// its equator (`pole = −1`, bottom) or from its equator to its pole (`pole = +1`, top), so that
/// bottom then top runs upwards.
fn hemisphere(r: f32, rings: u32, pole: f32, y0: f32) -> Vec<Ring> {
    let n = rings;
    (0..=n)
        .map(|k| {
            // Latitude from the equator, radians: bottom runs −π/2 → 0, top 0 → π/2.
            let t = k as f32 / n as f32;
            let phi = if pole < 0.0 {
                -std::f32::consts::FRAC_PI_2 * (1.0 - t)
            } else {
                std::f32::consts::FRAC_PI_2 * t
            };
            let (s, c) = phi.sin_cos();
            // Exactly on the axis at the pole, so that the lathe sees a pole.
            let at_pole = if pole < 0.0 { k == 0 } else { k == n };
            let c = if at_pole { 0.0 } else { c };
            Ring {
                r: r * c,
                y: y0 + r * s,
                nr: c,
                ny: s,
            }
        })
        .collect()
}

/// A surface of revolution about the local y axis. Each strip is a profile of rings, running
/// from the bottom of the shape towards its top along the outside; consecutive rings of a strip
/// are joined by quads, and separate strips meet at hard edges. A ring of radius 0 is a pole:
/// the triangles that would collapse onto it are left out.
fn lathe(strips: &[&[Ring]], segments: u32) -> Mesh {
    let n = segments as usize;
    let angles: Vec<(f32, f32)> = (0..n)
        .map(|j| (std::f32::consts::TAU * j as f32 / n as f32).sin_cos())
        .collect();
    let vertex_count: usize = strips.iter().map(|s| s.len() * n).sum();
    let mut positions = Vec::with_capacity(vertex_count);
    let mut normals = Vec::with_capacity(vertex_count);
    let mut indices = Vec::new();
    for strip in strips {
        let base = positions.len() as u32;
        for ring in strip.iter() {
            for &(s, c) in &angles {
                positions.push(Vector::new(ring.r * c, ring.y, ring.r * s));
                normals.push(Vector::new(ring.nr * c, ring.ny, ring.nr * s).normalize_or_zero());
            }
        }
        for (k, pair) in strip.windows(2).enumerate() {
            let v = |j: usize, dk: usize| base + ((k + dk) * n + j % n) as u32;
            for j in 0..n {
                let (a, b, c, d) = (v(j, 0), v(j, 1), v(j + 1, 0), v(j + 1, 1));
                // Front normal (b − a) × (c − a) = axial × tangential = outwards.
                if pair[0].r != 0.0 {
                    indices.push([a, b, c]);
                }
                if pair[1].r != 0.0 {
                    indices.push([c, b, d]);
                }
            }
        }
    }
    Mesh::trusted(positions, indices, Normals::PerVertex(normals))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rapier3d::prelude::SharedShape;
    use std::f32::consts::PI;

    /// Closed, outward and, for the analytic shapes, within `[min_ratio, 1]` of the exact volume
    /// (tessellations are inscribed, so a little smaller).
    fn check(name: &str, mesh: &Mesh, volume: f32, min_ratio: f32) {
        assert!(mesh.is_closed(), "{name}: not closed");
        let v = mesh.signed_volume();
        assert!(v > 0.0, "{name}: signed volume {v} is not positive");
        let ratio = v / volume;
        assert!(
            (min_ratio..=1.0001).contains(&ratio),
            "{name}: volume {v} vs exact {volume} (ratio {ratio})"
        );
        match mesh.normals() {
            Normals::PerTriangle(n) => assert_eq!(n.len(), mesh.triangle_count()),
            Normals::PerVertex(n) => assert_eq!(n.len(), mesh.positions().len()),
        }
    }

    /// Per-vertex normals point away from the centre of the shape, per-triangle ones agree
    /// with the winding.
    fn normals_point_outwards(name: &str, mesh: &Mesh, centre: Vector) {
        match mesh.normals() {
            Normals::PerVertex(normals) => {
                for (p, n) in mesh.positions().iter().zip(normals) {
                    assert!(
                        n.dot(*p - centre) > 0.0,
                        "{name}: normal {n} at {p} points inwards"
                    );
                }
            }
            Normals::PerTriangle(normals) => {
                for (&[a, b, c], n) in mesh.indices().iter().zip(normals) {
                    let p = |i: u32| mesh.positions()[i as usize];
                    let w = (p(b) - p(a)).cross(p(c) - p(a));
                    assert!(w.dot(*n) > 0.0, "{name}: normal disagrees with winding");
                }
            }
        }
    }

    #[test]
    fn every_supported_shape_gives_a_closed_outward_mesh_of_about_its_volume() {
        let detail = MeshDetail::default();
        let cases: Vec<(&str, SharedShape, f32, f32)> = vec![
            (
                "cuboid",
                SharedShape::cuboid(0.1, 0.2, 0.3),
                0.2 * 0.4 * 0.6,
                0.9999,
            ),
            ("ball", SharedShape::ball(0.5), 4.0 / 3.0 * PI * 0.125, 0.8),
            (
                "cylinder",
                SharedShape::cylinder(0.3, 0.1),
                PI * 0.01 * 0.6,
                0.95,
            ),
            (
                "capsule",
                SharedShape::capsule_z(0.2, 0.05),
                PI * 0.0025 * 0.4 + 4.0 / 3.0 * PI * 0.05f32.powi(3),
                0.88,
            ),
            (
                "cone",
                SharedShape::cone(0.25, 0.1),
                PI * 0.01 * 0.5 / 3.0,
                0.95,
            ),
        ];
        for (name, shape, volume, min_ratio) in &cases {
            let mesh = Mesh::from_shape(shape.as_ref(), detail).unwrap();
            check(name, &mesh, *volume, *min_ratio);
            normals_point_outwards(name, &mesh, Vector::ZERO);
            assert!(!mesh.is_double_sided());
        }

        // Low-poly by default: a few dozen to a few hundred triangles.
        let cylinder = Mesh::from_shape(&*SharedShape::cylinder(0.3, 0.1), detail).unwrap();
        assert_eq!(cylinder.triangle_count(), 48);
        let ball = Mesh::from_shape(&*SharedShape::ball(0.3), detail).unwrap();
        assert_eq!(ball.triangle_count(), 120);
    }

    #[test]
    fn convex_polyhedron_and_trimesh() {
        // A tetrahedron-ish hull and a unit cube, as a convex hull and as a trimesh.
        let cube = Mesh::cuboid(Vector::splat(0.5));
        let hull = SharedShape::convex_hull(cube.positions()).unwrap();
        assert_eq!(hull.shape_type(), ShapeType::ConvexPolyhedron);
        let mesh = Mesh::from_shape(&*hull, MeshDetail::default()).unwrap();
        check("hull", &mesh, 1.0, 0.9999);
        normals_point_outwards("hull", &mesh, Vector::ZERO);

        let points = [
            Vector::new(0.0, 0.0, 0.0),
            Vector::new(1.0, 0.0, 0.0),
            Vector::new(0.0, 1.0, 0.0),
            Vector::new(0.0, 0.0, 1.0),
            Vector::new(0.2, 0.2, 0.2),
        ];
        let hull = SharedShape::convex_hull(&points).unwrap();
        let mesh = Mesh::from_shape(&*hull, MeshDetail::default()).unwrap();
        check("tetrahedron", &mesh, 1.0 / 6.0, 0.9999);

        let trimesh =
            SharedShape::trimesh(cube.positions().to_vec(), cube.indices().to_vec()).unwrap();
        let mesh = Mesh::from_shape(&*trimesh, MeshDetail::default()).unwrap();
        check("trimesh", &mesh, 1.0, 0.9999);
        assert!(!mesh.is_double_sided(), "a closed trimesh is single-sided");

        // An open trimesh (one square) is drawn from both sides.
        let square = SharedShape::trimesh(
            vec![
                Vector::new(0.0, 0.0, 0.0),
                Vector::new(1.0, 0.0, 0.0),
                Vector::new(1.0, 1.0, 0.0),
                Vector::new(0.0, 1.0, 0.0),
            ],
            vec![[0, 1, 2], [0, 2, 3]],
        )
        .unwrap();
        let mesh = Mesh::from_shape(&*square, MeshDetail::default()).unwrap();
        assert!(!mesh.is_closed());
        assert!(mesh.is_double_sided());
    }

    #[test]
    fn capsule_follows_its_segment() {
        let a = Vector::new(0.1, 0.2, 0.3);
        let b = Vector::new(0.5, -0.1, 0.3);
        let mesh = Mesh::capsule(a, b, 0.05, MeshDetail::default());
        let exact = PI * 0.0025 * 0.5 + 4.0 / 3.0 * PI * 0.05f32.powi(3);
        check("tilted capsule", &mesh, exact, 0.88);
        // Every vertex lies at most the radius from the segment (inscribed tessellation).
        for &p in mesh.positions() {
            let t = ((p - a).dot(b - a) / (b - a).length_squared()).clamp(0.0, 1.0);
            let d = p.distance(a + t * (b - a));
            assert!(d <= 0.05 + 1e-5 && d > 0.04, "{p}: {d}");
        }
        let (centre, radius) = mesh.bounding_sphere();
        assert!(centre.distance(0.5 * (a + b)) < 0.02);
        assert!(radius < 0.25 + 0.06);
        // A degenerate segment is a ball.
        let ball = Mesh::capsule(a, a, 0.05, MeshDetail::default());
        check(
            "degenerate capsule",
            &ball,
            4.0 / 3.0 * PI * 0.05f32.powi(3),
            0.8,
        );
    }

    #[test]
    fn unsupported_shapes_are_none() {
        let half_space = SharedShape::halfspace(Vector::Y);
        assert!(Mesh::from_shape(&*half_space, MeshDetail::default()).is_none());
        let segment = SharedShape::segment(Vector::ZERO, Vector::X);
        assert!(Mesh::from_shape(&*segment, MeshDetail::default()).is_none());
        let round = SharedShape::round_cuboid(0.1, 0.1, 0.1, 0.01);
        assert!(Mesh::from_shape(&*round, MeshDetail::default()).is_none());
    }

    #[test]
    fn raw_meshes_are_checked() {
        let p = vec![Vector::ZERO, Vector::X, Vector::Y];
        assert!(Mesh::with_flat_normals(p.clone(), vec![[0, 1, 2]]).is_ok());
        let err = Mesh::with_flat_normals(p.clone(), vec![[0, 1, 3]]).unwrap_err();
        assert!(matches!(err, SimError::InvalidMesh { .. }), "{err}");
        let err = Mesh::new(p.clone(), vec![[0, 1, 2]], Normals::PerVertex(vec![])).unwrap_err();
        assert!(matches!(err, SimError::InvalidMesh { .. }), "{err}");
        // Non-finite positions are accepted (the rasterizer skips their triangles).
        let mesh = Mesh::with_flat_normals(
            vec![Vector::ZERO, Vector::new(f32::NAN, 0.0, 0.0), Vector::Y],
            vec![[0, 1, 2]],
        )
        .unwrap();
        assert_eq!(mesh.bounding_sphere().1, f32::INFINITY);
        assert!(!mesh.is_closed());
    }

    #[test]
    fn detail_is_clamped() {
        let mesh = Mesh::ball(
            1.0,
            MeshDetail {
                segments: 0,
                rings: 0,
            },
        );
        check("tiny ball", &mesh, 4.0 / 3.0 * PI, 0.1);
        let coarse = Mesh::cylinder(
            0.5,
            0.5,
            MeshDetail {
                segments: 1,
                rings: 1,
            },
        );
        assert_eq!(coarse.triangle_count(), 12);
    }
}
