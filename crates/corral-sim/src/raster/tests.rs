//! Rendering checks against geometry worked out by hand, and the speed measurement.

use std::sync::Arc;
use std::time::{Duration, Instant};

use rapier3d::glamx::Quat;
use rapier3d::math::{Pose, Vector};

use super::encode::decode_png;
use super::*;
use crate::SimError;

const BG: [u8; 3] = [10, 20, 30];
const RED: [u8; 3] = [200, 30, 20];
const BLUE: [u8; 3] = [20, 40, 220];

/// Light that shows every surface at exactly its colour.
fn flat_light() -> Light {
    Light {
        direction: Vector::NEG_Y,
        color: [1.0; 3],
        intensity: 0.0,
        ambient: [1.0; 3],
    }
}

fn scene() -> Scene {
    let mut s = Scene::new(BG);
    s.light = flat_light();
    s
}

fn at(x: f32, y: f32, z: f32) -> Pose {
    Pose::from_translation(Vector::new(x, y, z))
}

/// A camera at the origin looking down −z (camera frame = world frame).
fn origin_camera() -> CameraModel {
    CameraModel::from_pose(Pose::IDENTITY)
}

fn count(frame: &Frame, colour: [u8; 3]) -> usize {
    frame
        .rgb
        .chunks_exact(3)
        .filter(|p| *p == colour.as_slice())
        .count()
}

/// One triangle facing +z (towards a camera on the +z side), corners in its local frame.
fn triangle(a: Vector, b: Vector, c: Vector) -> Mesh {
    Mesh::with_flat_normals(vec![a, b, c], vec![[0, 1, 2]]).unwrap()
}

#[test]
fn cube_in_front_covers_the_expected_square_in_its_colour() {
    let mut s = scene();
    s.push(
        Arc::new(Mesh::cuboid(Vector::splat(0.25))),
        at(0.0, 0.0, -2.0),
        RED,
    );
    let camera = origin_camera();
    let mut r = Rasterizer::new();
    let frame = r.render(&s, &camera, Outputs::Rgb).unwrap();
    assert_eq!((frame.width, frame.height), (96, 96));
    assert_eq!(frame.rgb.len(), 96 * 96 * 3);
    assert!(frame.depth_m.is_empty());

    // The front face (z = −1.75) spans ±f·0.25/1.75 = ±11.9 px around the centre: pixel
    // centres 36.5 … 59.5 are inside, i.e. columns and rows 36..=59.
    let half = camera.focal_px() * 0.25 / 1.75;
    assert!((half - 11.88).abs() < 0.01, "{half}");
    for y in 0..96 {
        for x in 0..96 {
            let inside = (36..=59).contains(&x) && (36..=59).contains(&y);
            let expected = if inside { RED } else { BG };
            assert_eq!(frame.pixel(x, y), Some(expected), "pixel ({x}, {y})");
        }
    }
    assert_eq!(count(frame, RED), 24 * 24);
    let stats = r.stats();
    assert_eq!(stats.objects_drawn, 1);
    assert_eq!(stats.triangles, 12);
    // Only the front face's two triangles face the camera; the back and four sides are culled.
    assert_eq!(stats.triangles_rasterized, 2);
    assert_eq!(stats.triangles_culled, 10);
}

#[test]
fn resolution_is_configurable() {
    let mut s = scene();
    s.push(
        Arc::new(Mesh::cuboid(Vector::splat(0.25))),
        at(0.0, 0.0, -2.0),
        RED,
    );
    let camera = origin_camera().with_resolution(64, 48);
    let mut r = Rasterizer::new();
    let frame = r.render(&s, &camera, Outputs::RgbDepth).unwrap();
    assert_eq!((frame.width, frame.height), (64, 48));
    assert_eq!(frame.rgb.len(), 64 * 48 * 3);
    assert_eq!(frame.depth_m.len(), 64 * 48);
    // Centred on (32, 24); f = 24 / tan 30° = 41.6 px, half size 41.6 · 0.25 / 1.75 = 5.9 px.
    assert_eq!(frame.pixel(32, 24), Some(RED));
    assert_eq!(frame.pixel(27, 19), Some(RED));
    assert_eq!(frame.pixel(26, 24), Some(RED));
    assert_eq!(frame.pixel(25, 24), Some(BG));
    assert_eq!(frame.pixel(38, 24), Some(BG));
    assert_eq!(frame.pixel(32, 30), Some(BG));
    assert_eq!(count(frame, RED), 12 * 12);
    assert_eq!(frame.pixel(64, 0), None);
    // Back to the default size with the same rasterizer.
    let frame = r.render(&s, &origin_camera(), Outputs::Rgb).unwrap();
    assert_eq!(count(frame, RED), 24 * 24);
}

#[test]
fn nearer_object_occludes_farther_one_in_any_order() {
    let near = Arc::new(Mesh::cuboid(Vector::new(0.1, 0.1, 0.1)));
    let far = Arc::new(Mesh::cuboid(Vector::new(0.5, 0.5, 0.1)));
    for near_first in [true, false] {
        let mut s = scene();
        if near_first {
            s.push(near.clone(), at(0.0, 0.0, -1.0), RED);
            s.push(far.clone(), at(0.0, 0.0, -3.0), BLUE);
        } else {
            s.push(far.clone(), at(0.0, 0.0, -3.0), BLUE);
            s.push(near.clone(), at(0.0, 0.0, -1.0), RED);
        }
        let mut r = Rasterizer::new();
        let frame = r.render(&s, &origin_camera(), Outputs::RgbDepth).unwrap();
        assert_eq!(frame.pixel(48, 48), Some(RED), "near first: {near_first}");
        assert!((frame.depth(48, 48).unwrap() - 0.9).abs() < 1e-4);
        // Around the small cube the big one shows, at its depth.
        assert_eq!(frame.pixel(48, 34), Some(BLUE));
        assert!((frame.depth(48, 34).unwrap() - 2.9).abs() < 1e-3);
        assert_eq!(frame.depth(0, 0), Some(f32::INFINITY));
        assert_eq!(frame.pixel(0, 0), Some(BG));
    }
}

#[test]
fn depth_of_a_facing_plane_is_its_distance_along_the_axis() {
    // A wall 3 m ahead, wider than the view: depth 3 everywhere (along the axis, not the
    // distance to the eye, which grows towards the corners).
    let mut s = scene();
    s.push(
        Arc::new(Mesh::cuboid(Vector::new(10.0, 10.0, 0.5))),
        at(0.0, 0.0, -3.5),
        RED,
    );
    let mut r = Rasterizer::new();
    let frame = r.render(&s, &origin_camera(), Outputs::RgbDepth).unwrap();
    for (i, &d) in frame.depth_m.iter().enumerate() {
        assert!((d - 3.0).abs() < 1e-4, "pixel {i}: {d}");
    }
    assert_eq!(count(frame, RED), 96 * 96);
}

/// Depth of the floor `y = −1` seen from the origin looking down −z, at a pixel row below the
/// centre: the ray through row `v` drops `(v + 0.5 − cy) / f` per metre of depth.
fn floor_depth(camera: &CameraModel, row: u32) -> f32 {
    let drop = (row as f32 + 0.5 - 0.5 * camera.height as f32) / camera.focal_px();
    1.0 / drop
}

#[test]
fn depth_of_a_receding_floor_is_perspective_correct() {
    let mut s = scene();
    // Floor of ±20 m from z = −40 to z = 0 (in front of the camera only).
    s.push(
        Arc::new(Mesh::cuboid(Vector::new(20.0, 0.05, 20.0))),
        at(0.0, -1.05, -20.0),
        RED,
    );
    let camera = origin_camera().with_clip_range(0.01, 100.0);
    let mut r = Rasterizer::new();
    let frame = r.render(&s, &camera, Outputs::RgbDepth).unwrap();
    for row in 0..96 {
        for col in [0, 20, 48, 95] {
            let d = frame.depth(col, row).unwrap();
            if row < 48 {
                assert_eq!(d, f32::INFINITY, "above the horizon ({col}, {row})");
                assert_eq!(frame.pixel(col, row), Some(BG));
            } else if row > 50 {
                let expected = floor_depth(&camera, row);
                assert!(
                    ((d - expected) / expected).abs() < 1e-3,
                    "({col}, {row}): {d} vs {expected}"
                );
            }
        }
    }
}

#[test]
fn geometry_through_and_behind_the_near_plane_is_clipped_not_garbage() {
    // The same floor, now extending 20 m behind the camera: triangles cross the near plane
    // and the guard band. The visible part must be exactly the same.
    let mut s = scene();
    s.push(
        Arc::new(Mesh::cuboid(Vector::new(20.0, 0.05, 20.0))),
        at(0.0, -1.05, 0.0),
        RED,
    );
    let camera = origin_camera().with_clip_range(0.01, 100.0);
    let mut r = Rasterizer::new();
    r.render(&s, &camera, Outputs::RgbDepth).unwrap();
    assert!(r.stats().triangles_clipped > 0);
    let frame = r.frame();
    for row in 0..96 {
        for col in [0, 20, 48, 95] {
            let d = frame.depth(col, row).unwrap();
            if row < 48 {
                assert_eq!(d, f32::INFINITY, "above the horizon ({col}, {row})");
            } else if row > 54 {
                // Nearer than 15 m, well within the floor.
                let expected = floor_depth(&camera, row);
                assert!(
                    ((d - expected) / expected).abs() < 1e-3,
                    "({col}, {row}): {d} vs {expected}"
                );
                assert_eq!(frame.pixel(col, row), Some(RED));
            }
        }
    }

    // A single triangle with one corner behind the camera and two in front: what is drawn
    // lies in front of the near plane, below the horizon, where the triangle is.
    let mut s = scene();
    s.push(
        Arc::new(triangle(
            Vector::new(-1.0, -1.0, 2.0),
            Vector::new(1.0, -1.0, -2.0),
            Vector::new(-1.0, -1.0, -2.0),
        )),
        Pose::IDENTITY,
        RED,
    );
    let frame = r.render(&s, &camera, Outputs::RgbDepth).unwrap();
    let drawn = count(frame, RED);
    assert!(drawn > 100, "{drawn}");
    for row in 0..96 {
        for col in 0..96 {
            let d = frame.depth(col, row).unwrap();
            if d.is_finite() {
                assert!(row >= 48, "({col}, {row}) above the horizon");
                assert!(d >= camera.near_m * 0.99, "({col}, {row}) at {d}");
                let expected = floor_depth(&camera, row);
                assert!(((d - expected) / expected).abs() < 1e-3);
            }
        }
    }

    // Entirely behind the camera: nothing.
    let mut s = scene();
    s.push(
        Arc::new(Mesh::cuboid(Vector::splat(0.5))),
        at(0.0, 0.0, 2.0),
        RED,
    );
    s.push(
        Arc::new(triangle(
            Vector::new(-1.0, -1.0, 0.5),
            Vector::new(1.0, -1.0, 0.5),
            Vector::new(0.0, 1.0, 0.5),
        )),
        Pose::IDENTITY,
        RED,
    );
    let frame = r.render(&s, &camera, Outputs::RgbDepth).unwrap();
    assert_eq!(count(frame, BG), 96 * 96);
    assert!(frame.depth_m.iter().all(|d| d.is_infinite()));

    // The camera inside a box: all its faces are seen from the back and culled.
    let mut s = scene();
    s.push(
        Arc::new(Mesh::cuboid(Vector::splat(2.0))),
        Pose::IDENTITY,
        RED,
    );
    let frame = r.render(&s, &camera, Outputs::Rgb).unwrap();
    assert_eq!(count(frame, BG), 96 * 96);
}

#[test]
fn back_faces_are_culled_unless_double_sided() {
    let tri = triangle(
        Vector::new(-1.0, -1.0, 0.0),
        Vector::new(1.0, -1.0, 0.0),
        Vector::new(0.0, 1.0, 0.0),
    );
    let facing = at(0.0, 0.0, -3.0);
    let away = Pose::from_parts(
        Vector::new(0.0, 0.0, -3.0),
        Quat::from_rotation_y(std::f32::consts::PI),
    );
    let mut r = Rasterizer::new();
    let render = |r: &mut Rasterizer, mesh: &Mesh, pose: Pose| {
        let mut s = scene();
        s.push(Arc::new(mesh.clone()), pose, RED);
        count(r.render(&s, &origin_camera(), Outputs::Rgb).unwrap(), RED)
    };
    let front = render(&mut r, &tri, facing);
    assert!(front > 500, "{front}");
    assert_eq!(render(&mut r, &tri, away), 0);
    assert_eq!(r.stats().triangles_culled, 1);
    let two_sided = tri.clone().double_sided(true);
    assert_eq!(
        render(&mut r, &two_sided, away),
        front,
        "mirror image, same pixels"
    );
    assert_eq!(render(&mut r, &two_sided, facing), front);
}

#[test]
fn faces_towards_the_light_are_brighter() {
    // Cube seen from a corner, lit from +x: the +x face is lit, the +z face gets ambient only.
    let mut s = Scene::new(BG);
    s.light = Light {
        direction: Vector::NEG_X,
        color: [1.0; 3],
        intensity: 0.7,
        ambient: [0.2; 3],
    };
    s.push(
        Arc::new(Mesh::cuboid(Vector::splat(0.3))),
        Pose::IDENTITY,
        [200, 200, 200],
    );
    let camera = CameraModel::look_at(Vector::new(2.0, 0.8, 2.0), Vector::ZERO, Vector::Y).unwrap();
    let mut r = Rasterizer::new();
    let frame = r.render(&s, &camera, Outputs::Rgb).unwrap();
    let sample = |p: Vector| {
        let (u, v, _) = camera.project(p).unwrap();
        frame.pixel(u as u32, v as u32).unwrap()
    };
    let lit = sample(Vector::new(0.3, 0.0, 0.0));
    let unlit = sample(Vector::new(0.0, 0.0, 0.3));
    let top = sample(Vector::new(0.0, 0.3, 0.0));
    // 200 · (0.2 + 0.7) = 180 and 200 · 0.2 = 40; the top is perpendicular to the light.
    assert_eq!(lit, [180; 3]);
    assert_eq!(unlit, [40; 3]);
    assert_eq!(top, [40; 3]);

    // A smooth ball lit from above: its top is brighter than its bottom, and shading varies
    // smoothly (many distinct grey levels).
    let mut s = Scene::new(BG);
    s.light = Light {
        direction: Vector::NEG_Y,
        ..Light::default()
    };
    s.push(
        Arc::new(Mesh::ball(0.5, MeshDetail::default())),
        at(0.0, 0.0, -2.0),
        [200, 200, 200],
    );
    let frame = r.render(&s, &origin_camera(), Outputs::Rgb).unwrap();
    let top = frame.pixel(48, 30).unwrap()[0];
    let bottom = frame.pixel(48, 66).unwrap()[0];
    assert!(top > bottom + 50, "top {top} bottom {bottom}");
    let mut levels: Vec<u8> = frame.rgb.chunks_exact(3).map(|p| p[0]).collect();
    levels.sort_unstable();
    levels.dedup();
    assert!(levels.len() > 30, "{} levels", levels.len());
}

#[test]
fn fans_of_thin_triangles_leave_no_cracks() {
    // A fine cylinder seen end-on: its cap is a fan of 256 slivers around the centre. Every
    // pixel well inside the rim must be covered.
    let mut s = scene();
    let cylinder = Mesh::cylinder(
        0.1,
        0.5,
        MeshDetail {
            segments: 256,
            rings: 1,
        },
    );
    // Axis along the viewing direction: rotate y onto z.
    let pose = Pose::from_parts(
        Vector::new(0.0, 0.0, -2.0),
        Quat::from_rotation_x(std::f32::consts::FRAC_PI_2),
    );
    s.push(Arc::new(cylinder), pose, RED);
    let camera = origin_camera();
    let mut r = Rasterizer::new();
    let frame = r.render(&s, &camera, Outputs::Rgb).unwrap();
    let radius_px = camera.focal_px() * 0.5 / 1.9;
    for y in 0..96u32 {
        for x in 0..96u32 {
            let (dx, dy) = (x as f32 + 0.5 - 48.0, y as f32 + 0.5 - 48.0);
            if (dx * dx + dy * dy).sqrt() < radius_px - 0.5 {
                assert_eq!(frame.pixel(x, y), Some(RED), "crack at ({x}, {y})");
            }
        }
    }
}

#[test]
fn non_finite_poses_and_vertices_are_skipped() {
    let mut s = scene();
    let cube = Arc::new(Mesh::cuboid(Vector::splat(0.25)));
    s.push(cube.clone(), at(f32::NAN, 0.0, -2.0), BLUE);
    s.push(cube.clone(), at(f32::INFINITY, 0.0, -2.0), BLUE);
    s.push(cube.clone(), at(1e30, 1e30, -1e30), BLUE);
    let broken = Mesh::with_flat_normals(
        vec![
            Vector::new(-1.0, -1.0, 0.0),
            Vector::new(1.0, -1.0, 0.0),
            Vector::new(f32::NAN, 1.0, 0.0),
            Vector::new(1.0, 1.0, f32::INFINITY),
        ],
        vec![[0, 1, 2], [0, 1, 3]],
    )
    .unwrap();
    s.push(Arc::new(broken), at(0.0, 0.0, -3.0), BLUE);
    s.push(cube, at(0.0, 0.0, -2.0), RED);
    let mut r = Rasterizer::new();
    let frame = r.render(&s, &origin_camera(), Outputs::RgbDepth).unwrap();
    assert_eq!(count(frame, RED), 24 * 24);
    assert_eq!(count(frame, BLUE), 0);
    let stats = r.stats();
    assert_eq!(stats.objects_invalid, 2);
    assert_eq!(stats.objects_culled, 1, "the one 10³⁰ m away");
    assert_eq!(stats.triangles_invalid, 2);

    // A broken camera is an error, not a panic.
    let bad = CameraModel::from_pose(at(f32::NAN, 0.0, 0.0));
    let err = r.render(&s, &bad, Outputs::Rgb).unwrap_err();
    assert!(matches!(err, SimError::InvalidCamera { .. }), "{err}");
    let err = r
        .render(&s, &origin_camera().with_resolution(0, 0), Outputs::Rgb)
        .unwrap_err();
    assert!(matches!(err, SimError::InvalidCamera { .. }), "{err}");
}

#[test]
fn buffers_are_reused_between_frames() {
    let mut s = scene();
    s.push(
        Arc::new(Mesh::ball(0.3, MeshDetail::default())),
        at(0.0, 0.0, -2.0),
        RED,
    );
    let mut r = Rasterizer::new();
    let camera = origin_camera();
    let (rgb, depth) = {
        let f = r.render(&s, &camera, Outputs::RgbDepth).unwrap();
        (f.rgb.as_ptr(), f.depth_m.as_ptr())
    };
    for i in 0..5 {
        s.objects[0].pose = at(0.01 * i as f32, 0.0, -2.0);
        let f = r.render(&s, &camera, Outputs::RgbDepth).unwrap();
        assert_eq!((f.rgb.as_ptr(), f.depth_m.as_ptr()), (rgb, depth));
    }
}

#[test]
fn rendered_frames_round_trip_through_png() {
    let (scene, cameras) = bench_scene();
    let mut r = Rasterizer::new();
    let mut encoder = FrameEncoder::default();
    for camera in &cameras {
        let frame = r.render(&scene, camera, Outputs::RgbDepth).unwrap();
        let rgb = encoder.rgb(frame, "front").unwrap();
        let (_, _, _, _, bytes) = decode_png(&rgb.data);
        assert_eq!(bytes, frame.rgb);
        let depth = encoder.depth_mm(frame, "front").unwrap();
        let (_, _, _, _, bytes) = decode_png(&depth.data);
        let mm: Vec<u16> = frame.depth_m.iter().map(|&d| depth_to_mm(d)).collect();
        let decoded: Vec<u16> = bytes
            .chunks_exact(2)
            .map(|b| u16::from_be_bytes([b[0], b[1]]))
            .collect();
        assert_eq!(decoded, mm);
        // Something is in view, and something is not.
        assert!(mm.iter().any(|&d| d > 0));
    }
}

/// A table-top scene like the arm tasks will have: a floor, a table, a 7-link arm of
/// cylinders, capsules and boxes, four cubes and three distractors (15 objects), and the front
/// and wrist cameras.
fn bench_scene() -> (Scene, [CameraModel; 2]) {
    let d = MeshDetail::default();
    let mut s = Scene::new([40, 44, 52]);
    s.push(
        Arc::new(Mesh::cuboid(Vector::new(3.0, 0.01, 3.0))),
        at(0.0, -0.01, 0.0),
        [90, 90, 95],
    );
    s.push(
        Arc::new(Mesh::cuboid(Vector::new(0.6, 0.02, 0.4))),
        at(0.0, 0.73, 0.0),
        [150, 115, 80],
    );

    // The arm: base on the table's back edge, links chained by rotations about x and y.
    let base = at(0.0, 0.75, -0.3);
    let links: [(Mesh, Pose, [u8; 3]); 7] = [
        (
            Mesh::cylinder(0.04, 0.07, d),
            at(0.0, 0.04, 0.0),
            [60, 60, 70],
        ),
        (
            Mesh::capsule(Vector::ZERO, Vector::new(0.0, 0.2, 0.0), 0.045, d),
            at(0.0, 0.08, 0.0),
            [230, 230, 235],
        ),
        (
            Mesh::capsule(Vector::ZERO, Vector::new(0.0, 0.25, 0.0), 0.04, d),
            Pose::from_parts(Vector::new(0.0, 0.2, 0.0), Quat::from_rotation_x(1.1)),
            [230, 230, 235],
        ),
        (
            Mesh::cylinder(0.05, 0.035, d),
            at(0.0, 0.25, 0.0),
            [60, 60, 70],
        ),
        (
            Mesh::capsule(Vector::ZERO, Vector::new(0.0, 0.2, 0.0), 0.035, d),
            Pose::from_parts(Vector::new(0.0, 0.05, 0.0), Quat::from_rotation_x(1.2)),
            [230, 230, 235],
        ),
        (
            Mesh::cuboid(Vector::new(0.04, 0.03, 0.03)),
            Pose::from_parts(Vector::new(0.0, 0.22, 0.0), Quat::from_rotation_y(0.4)),
            [60, 60, 70],
        ),
        (
            Mesh::cuboid(Vector::new(0.06, 0.02, 0.015)),
            at(0.0, 0.05, 0.0),
            [200, 120, 40],
        ),
    ];
    let mut pose = base;
    for (mesh, joint, colour) in links {
        pose *= joint;
        s.push(Arc::new(mesh), pose, colour);
    }
    let wrist = pose;

    let cube = Arc::new(Mesh::cuboid(Vector::splat(0.025)));
    for (i, (x, z)) in [(0.15, 0.1), (-0.1, 0.15), (0.3, -0.05), (-0.25, -0.1)]
        .into_iter()
        .enumerate()
    {
        let colour = [[200, 40, 40], [40, 170, 60], [40, 80, 200], [220, 200, 40]][i];
        let pose = Pose::from_parts(
            Vector::new(x, 0.775, z),
            Quat::from_rotation_y(0.3 * i as f32),
        );
        s.push(cube.clone(), pose, colour);
    }
    s.push(
        Arc::new(Mesh::ball(0.04, d)),
        at(-0.35, 0.79, 0.2),
        [180, 60, 160],
    );
    s.push(
        Arc::new(Mesh::cylinder(0.05, 0.03, d)),
        at(0.4, 0.8, 0.2),
        [60, 170, 170],
    );
    s.push(
        Arc::new(Mesh::cone(0.05, 0.04, d)),
        at(0.05, 0.8, 0.28),
        [240, 140, 40],
    );
    assert_eq!(s.objects.len(), 16);

    let front = CameraModel::look_at(
        Vector::new(0.0, 1.35, 1.0),
        Vector::new(0.0, 0.8, -0.05),
        Vector::Y,
    )
    .unwrap();
    // Wrist camera: 5 cm out along the gripper's −z, looking along its +y (away from the arm).
    let offset = looking_at(
        Vector::new(0.0, 0.0, 0.05),
        Vector::new(0.0, 1.0, 0.05),
        Vector::Z,
    )
    .unwrap();
    let wrist_camera = CameraModel::attached(wrist, offset);
    (s, [front, wrist_camera])
}

/// Median and best of `batches` batch means of `f`, per call.
fn time_per_call(batches: u32, per_batch: u32, mut f: impl FnMut()) -> (Duration, Duration) {
    let mut means: Vec<Duration> = (0..batches)
        .map(|_| {
            let start = Instant::now();
            for _ in 0..per_batch {
                f();
            }
            start.elapsed() / per_batch
        })
        .collect();
    means.sort_unstable();
    (means[means.len() / 2], means[0])
}

/// Raster and encode cost of the bench scene (median and best of 40 batches, so that other
/// load on the machine shows as a spread rather than a wrong figure); run on demand with
/// `cargo test -p corral-sim --release raster_speed -- --ignored --nocapture`.
#[test]
#[ignore = "measurement, not a check; run on demand"]
fn raster_speed() {
    let (scene, cameras) = bench_scene();
    let triangles: usize = scene.objects.iter().map(|o| o.mesh.triangle_count()).sum();
    eprintln!(
        "bench scene: {} objects, {triangles} triangles",
        scene.objects.len()
    );
    let mut r = Rasterizer::new();
    for (name, camera) in ["front", "wrist"].iter().zip(&cameras) {
        for outputs in [Outputs::Rgb, Outputs::RgbDepth] {
            r.render(&scene, camera, outputs).unwrap();
            let (median, best) = time_per_call(200, 100, || {
                r.render(&scene, camera, outputs).unwrap();
            });
            eprintln!(
                "raster {name:>5} {outputs:>8?}: median {median:>8.1?} best {best:>8.1?} | {:?}",
                r.stats()
            );
        }
    }

    let frame = r
        .render(&scene, &cameras[0], Outputs::RgbDepth)
        .unwrap()
        .clone();
    let settings = [
        (
            "none/none",
            png::DeflateCompression::NoCompression,
            png::Filter::NoFilter,
        ),
        (
            "ultrafast/none",
            png::DeflateCompression::FdeflateUltraFast,
            png::Filter::NoFilter,
        ),
        (
            "ultrafast/sub",
            png::DeflateCompression::FdeflateUltraFast,
            png::Filter::Sub,
        ),
        (
            "ultrafast/up",
            png::DeflateCompression::FdeflateUltraFast,
            png::Filter::Up,
        ),
        (
            "ultrafast/paeth",
            png::DeflateCompression::FdeflateUltraFast,
            png::Filter::Paeth,
        ),
        (
            "ultrafast/adaptive",
            png::DeflateCompression::FdeflateUltraFast,
            png::Filter::Adaptive,
        ),
        (
            "zlib1/sub",
            png::DeflateCompression::Level(1),
            png::Filter::Sub,
        ),
        (
            "zlib1/adaptive",
            png::DeflateCompression::Level(1),
            png::Filter::Adaptive,
        ),
        (
            "zlib6/adaptive",
            png::DeflateCompression::Level(6),
            png::Filter::Adaptive,
        ),
    ];
    for (label, deflate, filter) in settings {
        let mut encoder = FrameEncoder::new(PngSettings { deflate, filter });
        let rgb_bytes = encoder.rgb(&frame, "front").unwrap().data.len();
        let depth_bytes = encoder.depth_mm(&frame, "front").unwrap().data.len();
        let (rgb, _) = time_per_call(100, 20, || {
            encoder.rgb(&frame, "front").unwrap();
        });
        let (depth, _) = time_per_call(100, 20, || {
            encoder.depth_mm(&frame, "front").unwrap();
        });
        eprintln!(
            "encode {label:>18}: rgb {rgb:>8.1?} {rgb_bytes:>6} B | depth {depth:>8.1?} \
             {depth_bytes:>6} B"
        );
    }
}
