//! The renderer against independent expectations: Rapier ray casts for depth, the pinhole
//! projection for silhouettes, closed-form Lambert shading for colours.
//!
//! Without any graphics adapter a test prints why and returns, unless ORIGAMI_REQUIRE_GPU is
//! set (scripts/test.sh sets it where lavapipe is installed).

mod common;

use common::{away_from_edges, pixel_ray};
use origami_core::camera::Intrinsics;
use origami_core::depth::DepthImage;
use origami_core::error::OrigamiError;
use origami_core::image::RgbImage;
use origami_sim::render::{
    Camera, ColliderDrawer, FrameSpec, Instance, MeshData, Pose, RenderConfig, Renderer, RgbdFrame,
    is_no_adapter, save_rgbd_pngs, tint,
};
use rapier3d::glamx::{Mat3, Quat, Vec3};
use rapier3d::parry::query::Ray;
use rapier3d::prelude::{ColliderBuilder, ColliderSet, SharedShape};

fn renderer(cfg: RenderConfig) -> Option<Renderer> {
    match Renderer::new(cfg) {
        Ok(r) => Some(r),
        Err(e) if is_no_adapter(&e) && std::env::var_os("ORIGAMI_REQUIRE_GPU").is_none() => {
            eprintln!(
                "skipping the renderer test: {e} (set ORIGAMI_REQUIRE_GPU=1 to fail instead)"
            );
            None
        }
        Err(e) => panic!("cannot create the renderer: {e}"),
    }
}

/// A camera at `eye` looking at `target`, world z up, OpenCV axes (x right, y down).
fn look_at(eye: Vec3, target: Vec3) -> Pose {
    let z = (target - eye).normalize();
    let x = z.cross(Vec3::Z).normalize();
    let y = z.cross(x);
    Pose::from_parts(eye, Quat::from_mat3(&Mat3::from_cols(x, y, z)))
}

fn intrinsics(w: u32, h: u32) -> Intrinsics {
    let mut k = Intrinsics::default_256();
    let s = w as f64 / 256.0;
    k.width = w;
    k.height = h;
    k.fx *= s;
    k.fy *= s;
    k.cx = (w as f64 - 1.0) / 2.0;
    k.cy = (h as f64 - 1.0) / 2.0;
    k
}

/// A table with a box, a ball, a capsule (and a cylinder) on it, z up. The depth test leaves
/// the cylinder out: parry's cylinder ray cast is iterative (GJK) and was measured 4.5 mm off
/// the analytic intersection near a rim, where the rendered depth was 0.2 mm off.
fn table_scene(with_cylinder: bool) -> ColliderSet {
    let mut set = ColliderSet::new();
    let rot_z = |a: f32| Quat::from_rotation_z(a);
    set.insert(
        ColliderBuilder::cuboid(0.3, 0.25, 0.01)
            .position(Pose::from_parts(Vec3::new(0.0, 0.0, -0.01), Quat::IDENTITY))
            .build(),
    );
    set.insert(
        ColliderBuilder::cuboid(0.05, 0.03, 0.04)
            .position(Pose::from_parts(Vec3::new(0.1, 0.02, 0.04), rot_z(0.4)))
            .build(),
    );
    set.insert(
        ColliderBuilder::ball(0.045)
            .position(Pose::from_parts(
                Vec3::new(-0.1, 0.06, 0.045),
                Quat::IDENTITY,
            ))
            .build(),
    );
    set.insert(
        ColliderBuilder::capsule_y(0.06, 0.025)
            .position(Pose::from_parts(
                Vec3::new(-0.05, -0.1, 0.025),
                Quat::from_rotation_z(0.9) * Quat::from_rotation_x(std::f32::consts::FRAC_PI_2),
            ))
            .build(),
    );
    if with_cylinder {
        set.insert(
            ColliderBuilder::cylinder(0.05, 0.03)
                .position(Pose::from_parts(
                    Vec3::new(0.12, -0.12, 0.05),
                    Quat::IDENTITY,
                ))
                .build(),
        );
    }
    set
}

/// Ray-cast depth (camera z), surface normal and collider index through pixel centre (u, v).
fn cast(set: &ColliderSet, cam: &Camera, u: f64, v: f64) -> Option<(f32, Vec3, usize)> {
    let k = &cam.intrinsics;
    let d_cam = Vec3::new(((u - k.cx) / k.fx) as f32, ((v - k.cy) / k.fy) as f32, 1.0);
    // The direction has unit camera z, so the time of impact is the depth along the axis.
    let dir = cam.world_from_camera.rotation * d_cam;
    let ray = Ray::new(cam.world_from_camera.translation, dir);
    set.iter()
        .enumerate()
        .filter_map(|(i, (_, c))| {
            c.shape()
                .cast_ray_and_get_normal(c.position(), &ray, 100.0, true)
                .map(|hit| (hit.time_of_impact, hit.normal, i))
        })
        .min_by(|a, b| a.0.total_cmp(&b.0))
}

/// Pixels whose colour differs by more than `colour_tol` or depth by more than `depth_tol_m`.
fn differing_pixels(a: &RgbdFrame, b: &RgbdFrame, colour_tol: u8, depth_tol_m: f32) -> usize {
    assert_eq!((a.width, a.height), (b.width, b.height));
    (0..a.depth_m.len())
        .filter(|&i| {
            let c = (0..3).any(|c| a.rgb[3 * i + c].abs_diff(b.rgb[3 * i + c]) > colour_tol);
            let (p, q) = (a.depth_m[i], b.depth_m[i]);
            c || (p > 0.0) != (q > 0.0) || (p - q).abs() > depth_tol_m
        })
        .count()
}

/// Every frame of a batch is drawn into its own layer through the same viewport as a single
/// render: bit for bit the same colour, metric and millimetre depth.
fn assert_batch_matches(single: &RgbdFrame, batched: &RgbdFrame, i: usize) {
    let differ = differing_pixels(single, batched, 0, 0.0);
    assert!(
        differ == 0 && single == batched,
        "frame {i}: {differ} pixels differ from its single render"
    );
}

fn draw(r: &mut Renderer, set: &ColliderSet) -> Vec<Instance> {
    let mut out = Vec::new();
    ColliderDrawer::new()
        .instances(r, set, |_, _| Some([0.7, 0.6, 0.5]), &mut out)
        .unwrap();
    out
}

#[test]
fn depth_agrees_with_rapier_ray_casts_away_from_edges() {
    let (w, h) = (128, 96);
    let Some(mut r) = renderer(RenderConfig::new(w, h)) else {
        return;
    };
    let set = table_scene(false);
    let inst = draw(&mut r, &set);
    let cam = camera(w, h, Vec3::new(0.05, -0.45, 0.4), Vec3::new(0.0, 0.0, 0.02));
    let f = r.render(&frame(cam, &inst)).unwrap();
    // Ray-cast depth on every pixel; 0 where the ray misses.
    let truth: Vec<Option<(f32, Vec3, usize)>> = (0..h)
        .flat_map(|v| (0..w).map(move |u| (u, v)))
        .map(|(u, v)| cast(&set, &cam, u as f64, v as f64))
        .collect();
    let at = |u: i64, v: i64| truth[(v * w as i64 + u) as usize];
    let (mut compared, mut misses, mut worst) = (0, 0, 0.0f32);
    for v in 1..h as i64 - 1 {
        for u in 1..w as i64 - 1 {
            let centre = at(u, v);
            if !away_from_edges(at, u, v) {
                continue;
            }
            let got = f.depth_at(u as u32, v as u32);
            match centre {
                None => {
                    assert_eq!(got, 0.0, "pixel ({u}, {v}) should see nothing");
                    assert_eq!(f.depth_mm[(v * w as i64 + u) as usize], 0);
                    misses += 1;
                }
                Some((z, n, _)) => {
                    // Facets of round shapes are chords: compare where the view is not
                    // grazing, as a depth camera's own tolerance would.
                    let dir = pixel_ray(&cam, u as f64, v as f64);
                    if n.dot(dir).abs() < 0.7 {
                        continue;
                    }
                    let err = (got - z).abs();
                    worst = worst.max(err);
                    assert!(
                        err < 1e-3,
                        "pixel ({u}, {v}): rendered {got} m, ray cast {z} m"
                    );
                    let mm = f.depth_mm[(v * w as i64 + u) as usize];
                    assert!((mm as f32 - z * 1000.0).abs() <= 1.5, "{mm} mm vs {z} m");
                    compared += 1;
                }
            }
        }
    }
    eprintln!(
        "depth vs ray cast: {compared} surface and {misses} background pixels, worst {worst:.2e} m"
    );
    assert!(compared > 3000 && misses > 300, "{compared} {misses}");
}

/// Ray-cylinder entry (time along `dir`, outward normal) in f64: side |(x - c) x a| = r
/// within |(x - c) . a| <= hh, or a cap disc.
fn cast_cylinder(c: Vec3, a: Vec3, r: f64, hh: f64, o: Vec3, dir: Vec3) -> Option<(f64, Vec3)> {
    let v = |p: Vec3| [p.x as f64, p.y as f64, p.z as f64];
    let dot = |p: [f64; 3], q: [f64; 3]| p[0] * q[0] + p[1] * q[1] + p[2] * q[2];
    let (c, a, o, d) = (v(c), v(a), v(o), v(dir));
    let oc = [o[0] - c[0], o[1] - c[1], o[2] - c[2]];
    let (oa, da) = (dot(oc, a), dot(d, a));
    let perp = |p: [f64; 3], pa: f64| [p[0] - pa * a[0], p[1] - pa * a[1], p[2] - pa * a[2]];
    let (op, dp) = (perp(oc, oa), perp(d, da));
    let mut best: Option<(f64, Vec3)> = None;
    let mut consider = |t: f64, n: [f64; 3]| {
        if t > 0.0 && best.is_none_or(|b| t < b.0) {
            best = Some((
                t,
                Vec3::new(n[0] as f32, n[1] as f32, n[2] as f32).normalize(),
            ));
        }
    };
    let (qa, qb, qc) = (dot(dp, dp), dot(op, dp), dot(op, op) - r * r);
    let disc = qb * qb - qa * qc;
    if qa > 0.0 && disc >= 0.0 {
        let t = (-qb - disc.sqrt()) / qa;
        if (oa + t * da).abs() <= hh {
            let n = [op[0] + t * dp[0], op[1] + t * dp[1], op[2] + t * dp[2]];
            consider(t, n);
        }
    }
    for sign in [1.0, -1.0] {
        if da != 0.0 {
            let t = (sign * hh - oa) / da;
            let q = [op[0] + t * dp[0], op[1] + t * dp[1], op[2] + t * dp[2]];
            if dot(q, q) <= r * r {
                consider(t, [sign * a[0], sign * a[1], sign * a[2]]);
            }
        }
    }
    best
}

#[test]
fn spheres_capsules_and_cylinders_are_exact_at_every_pixel() {
    let (w, h) = (96, 96);
    let mut cfg = RenderConfig::new(w, h);
    cfg.light_dir_camera = [0.2, -0.3, -1.0];
    let Some(mut r) = renderer(cfg.clone()) else {
        return;
    };
    let albedo = [0.8, 0.6, 0.4];
    let tilt = Quat::from_rotation_z(0.7) * Quat::from_rotation_x(1.1);
    let mut set = ColliderSet::new();
    set.insert(
        ColliderBuilder::ball(0.04)
            .position(Pose::from_parts(
                Vec3::new(-0.08, 0.0, 0.03),
                Quat::IDENTITY,
            ))
            .build(),
    );
    set.insert(
        ColliderBuilder::capsule_y(0.05, 0.02)
            .position(Pose::from_parts(Vec3::new(0.0, 0.05, -0.02), tilt))
            .build(),
    );
    let inst = draw(&mut r, &set);
    let (cyl_c, cyl_rot, cyl_r, cyl_hh) =
        (Vec3::new(0.09, -0.02, 0.0), tilt.inverse(), 0.035, 0.05);
    let mut inst: Vec<Instance> = inst
        .iter()
        .map(|i| Instance {
            colour: albedo,
            ..*i
        })
        .collect();
    inst.push(r.cylinder(Pose::from_parts(cyl_c, cyl_rot), cyl_r, cyl_hh, albedo));
    let cam = camera(w, h, Vec3::new(0.05, -0.28, 0.14), Vec3::ZERO);
    let f = r.render(&frame(cam, &inst)).unwrap();
    let k = cam.intrinsics;
    let light_cam = Vec3::from(cfg.light_dir_camera).normalize();
    let (mut hits, mut silhouette_flips, mut worst) = (0, 0, 0.0f64);
    for v in 0..h {
        for u in 0..w {
            let d_cam = Vec3::new(
                ((u as f64 - k.cx) / k.fx) as f32,
                ((v as f64 - k.cy) / k.fy) as f32,
                1.0,
            );
            let dir = cam.world_from_camera.rotation * d_cam;
            let o = cam.world_from_camera.translation;
            // Unit camera z along the ray: the time of impact is the depth.
            let mut truth = cast(&set, &cam, u as f64, v as f64).map(|(t, n, _)| (t as f64, n));
            let axis = cyl_rot * Vec3::Y;
            if let Some(c) = cast_cylinder(cyl_c, axis, cyl_r as f64, cyl_hh as f64, o, dir)
                && truth.is_none_or(|t| c.0 < t.0)
            {
                truth = Some(c);
            }
            let got = f.depth_at(u, v) as f64;
            match truth {
                Some((z, n)) if got > 0.0 => {
                    let err = (got - z).abs();
                    worst = worst.max(err);
                    assert!(err < 5e-5, "({u}, {v}): rendered {got} m, exact {z} m");
                    let n_cam = cam.world_from_camera.rotation.inverse() * n;
                    let shade = cfg.ambient + cfg.diffuse * n_cam.dot(light_cam).max(0.0);
                    let want = albedo.map(|a| (a * shade * 255.0).round() as i32);
                    let rgb = f.rgb_at(u, v).map(i32::from);
                    for c in 0..3 {
                        assert!(
                            (rgb[c] - want[c]).abs() <= 1,
                            "({u}, {v}): {rgb:?} vs {want:?}"
                        );
                    }
                    hits += 1;
                }
                None if got == 0.0 => {}
                // Only a ray grazing a silhouette may disagree, by float rounding.
                _ => silhouette_flips += 1,
            }
        }
    }
    eprintln!(
        "exact shapes: {hits} pixels, worst depth error {worst:.1e} m, {silhouette_flips} flips"
    );
    assert!(hits > 1000, "{hits}");
    assert!(
        silhouette_flips <= 3,
        "{silhouette_flips} pixels disagree on hit or miss"
    );
}

/// Monotone-chain convex hull, counter-clockwise.
fn hull(mut p: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    p.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut lower: Vec<[f64; 2]> = Vec::new();
    for &q in &p {
        while lower.len() >= 2 && cross(lower[lower.len() - 2], lower[lower.len() - 1], q) <= 0.0 {
            lower.pop();
        }
        lower.push(q);
    }
    let mut upper: Vec<[f64; 2]> = Vec::new();
    for &q in p.iter().rev() {
        while upper.len() >= 2 && cross(upper[upper.len() - 2], upper[upper.len() - 1], q) <= 0.0 {
            upper.pop();
        }
        upper.push(q);
    }
    lower.pop();
    upper.pop();
    lower.extend(upper);
    lower
}

/// Signed distance of a point to a counter-clockwise convex polygon (positive inside).
fn inside_distance(poly: &[[f64; 2]], q: [f64; 2]) -> f64 {
    (0..poly.len())
        .map(|i| {
            let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
            let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
            (ex * (q[1] - a[1]) - ey * (q[0] - a[0])) / (ex * ex + ey * ey).sqrt()
        })
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn cuboid_silhouette_matches_the_pinhole_projection_of_its_corners() {
    let (w, h) = (84, 84);
    let Some(mut r) = renderer(RenderConfig::new(w, h)) else {
        return;
    };
    let half = [0.06f32, 0.04, 0.03];
    let pose = Pose::from_parts(
        Vec3::new(0.02, -0.01, 0.0),
        Quat::from_rotation_z(0.5) * Quat::from_rotation_x(0.3),
    );
    let inst = [r.cuboid(pose, half, [0.2, 0.8, 0.3])];
    let cam = camera(w, h, Vec3::new(0.1, -0.3, 0.25), Vec3::ZERO);
    let f = r.render(&frame(cam, &inst)).unwrap();
    let camera_from_world = cam.world_from_camera.inverse();
    let mut corners = Vec::new();
    for sx in [-1.0, 1.0] {
        for sy in [-1.0, 1.0] {
            for sz in [-1.0, 1.0] {
                let p = pose * Vec3::new(sx * half[0], sy * half[1], sz * half[2]);
                let c = camera_from_world * p;
                corners.push(
                    cam.intrinsics
                        .project([c.x as f64, c.y as f64, c.z as f64])
                        .unwrap(),
                );
            }
        }
    }
    let poly = hull(corners);
    // The hull's orientation in (u, v) with v down: make the distance positive inside.
    let centre = poly
        .iter()
        .fold([0.0, 0.0], |s, p| [s[0] + p[0], s[1] + p[1]]);
    let centre = [centre[0] / poly.len() as f64, centre[1] / poly.len() as f64];
    let sign = inside_distance(&poly, centre).signum();
    let (mut inside, mut checked) = (0, 0);
    for v in 0..h {
        for u in 0..w {
            let d = sign * inside_distance(&poly, [u as f64, v as f64]);
            if d.abs() < 0.1 {
                continue;
            }
            let hit = f.depth_at(u, v) > 0.0;
            assert_eq!(
                hit,
                d > 0.0,
                "pixel ({u}, {v}) at {d:.2} px from the silhouette"
            );
            inside += hit as usize;
            checked += 1;
        }
    }
    assert!(inside > 200 && checked > 6500, "{inside} of {checked}");
}

#[test]
fn lambert_shading_matches_its_closed_form_and_background_is_kept() {
    let (w, h) = (96, 96);
    let mut cfg = RenderConfig::new(w, h);
    cfg.light_dir_camera = [0.0, 0.0, -1.0];
    cfg.background = [0.2, 0.4, 0.6];
    let Some(mut r) = renderer(cfg.clone()) else {
        return;
    };
    // A cube seen along the horizontal: one face turned 25 degrees from the camera, the
    // next 65 degrees (grazing); a light at the camera.
    let yaw = 25f32.to_radians();
    let pose = Pose::from_parts(Vec3::ZERO, Quat::from_rotation_z(yaw));
    let albedo = [0.9, 0.5, 0.25];
    let inst = [r.cuboid(pose, [0.05; 3], albedo)];
    let cam = camera(w, h, Vec3::new(0.0, -0.5, 0.0), Vec3::ZERO);
    let f = r.render(&frame(cam, &inst)).unwrap();
    let camera_from_world = cam.world_from_camera.inverse();
    let expected = |normal_world: Vec3| {
        let n = camera_from_world.rotation * normal_world;
        let lambert = n.dot(Vec3::new(0.0, 0.0, -1.0)).max(0.0);
        albedo.map(|a| (a * (cfg.ambient + cfg.diffuse * lambert) * 255.0).round() as i32)
    };
    // Hit the two faces through their centres' projections.
    let face_pixel = |n_local: Vec3| {
        let p = camera_from_world * (pose * (n_local * 0.05));
        let uv = cam
            .intrinsics
            .project([p.x as f64, p.y as f64, p.z as f64])
            .unwrap();
        (uv[0].round() as u32, uv[1].round() as u32)
    };
    let front = pose.rotation * -Vec3::Y;
    let side = pose.rotation * -Vec3::X;
    let (lit, grazing) = (expected(front), expected(side));
    for (n_local, want) in [(-Vec3::Y, lit), (-Vec3::X, grazing)] {
        let (u, v) = face_pixel(n_local);
        let got = f.rgb_at(u, v).map(i32::from);
        for c in 0..3 {
            assert!(
                (got[c] - want[c]).abs() <= 1,
                "({u}, {v}): {got:?} vs {want:?}"
            );
        }
    }
    assert!(lit[0] > grazing[0] + 20);
    let bg = cfg.background.map(|c| (c * 255.0).round() as i32);
    assert_eq!(f.rgb_at(1, 1).map(i32::from), bg);
    assert_eq!(f.depth_at(1, 1), 0.0);
}

#[test]
fn a_batch_of_k_frames_equals_k_single_renders() {
    let (w, h) = (84, 84);
    let Some(mut r) = renderer(RenderConfig::new(w, h)) else {
        return;
    };
    let set = table_scene(true);
    let inst = draw(&mut r, &set);
    let ghosts = tint(&inst[1..3], [0.1, 0.9, 0.1], 0.6);
    let k = 7;
    let specs: Vec<FrameSpec> = (0..k)
        .map(|i| {
            let a = i as f32 * 0.6;
            FrameSpec {
                camera: camera(
                    w,
                    h,
                    Vec3::new(0.45 * a.cos(), 0.45 * a.sin(), 0.35),
                    Vec3::ZERO,
                ),
                instances: &inst[..inst.len() - i % 3],
                ghosts: if i % 2 == 0 { &ghosts } else { &[] },
            }
        })
        .collect();
    let batch = r.render_batch(&specs).unwrap();
    assert_eq!(batch.len(), k);
    for (i, s) in specs.iter().enumerate() {
        let single = r.render(s).unwrap();
        assert_batch_matches(&single, &batch[i], i);
    }
    // Frames differ from each other (the batch is not one frame repeated).
    assert_ne!(batch[0].rgb, batch[1].rgb);
    // The allocation-light variant reuses its buffers and gives the same frames.
    let mut out = batch.clone();
    let ptr = out[0].rgb.as_ptr();
    r.render_batch_into(&specs, &mut out).unwrap();
    assert!(out == batch);
    assert_eq!(out[0].rgb.as_ptr(), ptr);
}

#[test]
fn batches_larger_than_one_submission_are_split_and_equal() {
    let (w, h) = (32, 24);
    let mut cfg = RenderConfig::new(w, h);
    cfg.max_batch = 3;
    let Some(mut r) = renderer(cfg) else {
        return;
    };
    assert_eq!(r.batch_capacity(), 3);
    let inst: Vec<Instance> = (0..8)
        .map(|i| {
            r.ball(
                Pose::from_parts(Vec3::new(0.03 * i as f32 - 0.1, 0.0, 0.0), Quat::IDENTITY),
                0.02,
                [0.1 * i as f32, 0.5, 0.5],
            )
        })
        .collect();
    let specs: Vec<FrameSpec> = (0..8)
        .map(|i| FrameSpec {
            camera: camera(w, h, Vec3::new(0.0, -0.4, 0.05 * i as f32), Vec3::ZERO),
            instances: &inst[..=i],
            ghosts: &[],
        })
        .collect();
    let batch = r.render_batch(&specs).unwrap();
    for (i, s) in specs.iter().enumerate() {
        let single = r.render(s).unwrap();
        assert_batch_matches(&single, &batch[i], i);
    }
}

#[test]
fn ghosts_blend_over_colour_and_leave_depth_alone() {
    let (w, h) = (64, 64);
    let mut cfg = RenderConfig::new(w, h);
    cfg.light_dir_camera = [0.0, 0.0, -1.0];
    cfg.ghost_alpha = 0.4;
    let Some(mut r) = renderer(cfg.clone()) else {
        return;
    };
    let cam = camera(w, h, Vec3::new(0.0, -0.5, 0.0), Vec3::ZERO);
    let back = [r.cuboid(
        Pose::from_parts(Vec3::new(0.0, 0.1, 0.0), Quat::IDENTITY),
        [0.2, 0.01, 0.2],
        [0.8, 0.2, 0.2],
    )];
    let ghost = [r.cuboid(Pose::IDENTITY, [0.03; 3], [0.1, 0.2, 1.0])];
    let plain = r.render(&frame(cam, &back)).unwrap();
    let with = r
        .render(&FrameSpec {
            camera: cam,
            instances: &back,
            ghosts: &ghost,
        })
        .unwrap();
    assert_eq!(plain.depth_m, with.depth_m);
    let (u, v) = (32, 32);
    let under = plain.rgb_at(u, v).map(f32::from);
    // The ghost's front face looks straight at the camera and the light: full shading.
    let shade = cfg.ambient + cfg.diffuse;
    let got = with.rgb_at(u, v).map(f32::from);
    for c in 0..3 {
        let g = (ghost[0].colour[c] * shade).min(1.0) * 255.0;
        let want = 0.4 * g + 0.6 * under[c];
        assert!((got[c] - want).abs() <= 1.5, "{got:?} vs {want}");
    }
    // Outside the ghost nothing changed.
    assert_eq!(plain.rgb_at(2, 2), with.rgb_at(2, 2));
}

#[test]
fn compounds_and_triangle_meshes_draw_like_their_primitives() {
    let (w, h) = (64, 48);
    let Some(mut r) = renderer(RenderConfig::new(w, h)) else {
        return;
    };
    let a = Pose::from_parts(Vec3::new(-0.05, 0.0, 0.0), Quat::from_rotation_z(0.3));
    let b = Pose::from_parts(Vec3::new(0.06, 0.02, 0.01), Quat::from_rotation_x(0.7));
    let he = Vec3::new(0.03, 0.02, 0.04);
    let at = Pose::from_parts(Vec3::new(0.0, 0.0, 0.02), Quat::from_rotation_z(-0.2));
    // Two separate cuboid colliders...
    let mut plain = ColliderSet::new();
    plain.insert(
        ColliderBuilder::cuboid(he.x, he.y, he.z)
            .position(at * a)
            .build(),
    );
    plain.insert(
        ColliderBuilder::cuboid(he.x, he.y, he.z)
            .position(at * b)
            .build(),
    );
    // ...one compound of both, and a triangle mesh of the second plus a cuboid.
    let mut compound = ColliderSet::new();
    compound.insert(
        ColliderBuilder::compound(vec![
            (a, SharedShape::cuboid(he.x, he.y, he.z)),
            (b, SharedShape::cuboid(he.x, he.y, he.z)),
        ])
        .position(at)
        .build(),
    );
    let cube = rapier3d::parry::shape::Cuboid::new(he);
    let (verts, tris) = cube.to_trimesh();
    let mut mesh = ColliderSet::new();
    mesh.insert(
        ColliderBuilder::cuboid(he.x, he.y, he.z)
            .position(at * a)
            .build(),
    );
    mesh.insert(
        ColliderBuilder::trimesh(verts, tris)
            .unwrap()
            .position(at * b)
            .build(),
    );
    let cam = camera(w, h, Vec3::new(0.1, -0.35, 0.2), Vec3::ZERO);
    let mut drawer = ColliderDrawer::new();
    let mut frames = Vec::new();
    for set in [&plain, &compound, &mesh] {
        let mut inst = Vec::new();
        drawer
            .instances(&mut r, set, |_, _| Some([0.6, 0.6, 0.9]), &mut inst)
            .unwrap();
        assert_eq!(inst.len(), 2);
        frames.push(r.render(&frame(cam, &inst)).unwrap());
    }
    assert!(
        frames[0] == frames[1],
        "{} pixels differ",
        differing_pixels(&frames[0], &frames[1], 0, 0.0)
    );
    // The mesh's flat normals are the box's face normals: same colours; depth to rounding.
    let seen = frames[0].depth_m.iter().filter(|z| **z > 0.0).count();
    assert!(seen > 150, "{seen}");
    let mut differ = 0;
    for i in 0..(w * h) as usize {
        let (p, q) = (frames[0].depth_m[i], frames[2].depth_m[i]);
        if (p > 0.0) != (q > 0.0) {
            differ += 1;
        } else {
            assert!((p - q).abs() < 1e-5, "{p} vs {q}");
        }
    }
    // Silhouette pixels may flip where an edge passes through a pixel centre.
    assert!(differ <= 4, "{differ}");
    assert_eq!(drawer.num_cached_meshes(), 1);
    // A hidden collider is not drawn.
    let mut none = Vec::new();
    drawer
        .instances(&mut r, &mesh, |_, _| None, &mut none)
        .unwrap();
    assert!(none.is_empty());
}

/// Every reset (and goal view) builds a new scene whose colliders are new shapes of the same
/// geometry: their meshes are uploaded once, the renderer's mesh count stays put, and the
/// cache keeps none of the dropped shapes alive.
#[test]
fn fresh_scenes_of_the_same_shapes_upload_their_meshes_once() {
    let (w, h) = (48, 36);
    let Some(mut r) = renderer(RenderConfig::new(w, h)) else {
        return;
    };
    let hull: Vec<Vec3> = [
        [0.03, 0.0, 0.0],
        [-0.02, 0.025, 0.0],
        [-0.02, -0.025, 0.01],
        [0.0, 0.0, 0.05],
        [0.01, 0.01, -0.02],
        [-0.015, 0.0, 0.03],
    ]
    .map(Vec3::from)
    .to_vec();
    let (verts, tris) =
        rapier3d::parry::shape::Cuboid::new(Vec3::new(0.02, 0.03, 0.01)).to_trimesh();
    let scene = |hull: &[Vec3]| {
        let mut set = ColliderSet::new();
        set.insert(
            ColliderBuilder::convex_hull(hull)
                .unwrap()
                .position(Pose::from_translation(Vec3::new(-0.04, 0.0, 0.0)))
                .build(),
        );
        set.insert(
            ColliderBuilder::trimesh(verts.clone(), tris.clone())
                .unwrap()
                .position(Pose::from_translation(Vec3::new(0.05, 0.0, 0.0)))
                .build(),
        );
        set
    };
    let cam = camera(w, h, Vec3::new(0.0, -0.15, 0.08), Vec3::ZERO);
    let mut drawer = ColliderDrawer::new();
    let built_in = r.num_meshes();
    let mut first: Option<RgbdFrame> = None;
    let mut dropped = Vec::new();
    for reset in 0..200 {
        let set = scene(&hull);
        let mut inst = Vec::new();
        drawer
            .instances(&mut r, &set, |_, _| Some([0.7, 0.5, 0.3]), &mut inst)
            .unwrap();
        let f = r.render(&frame(cam, &inst)).unwrap();
        match &first {
            None => first = Some(f),
            Some(f0) => assert!(*f0 == f, "reset {reset} draws another picture"),
        }
        assert_eq!(r.num_meshes(), built_in + 2, "reset {reset}");
        dropped.extend(
            set.iter()
                .map(|(_, c)| std::sync::Arc::downgrade(&c.shared_shape().0)),
        );
    }
    let seen = first.unwrap().depth_m.iter().filter(|z| **z > 0.0).count();
    assert!(seen > 100, "{seen} pixels see the shapes");
    assert_eq!(drawer.num_cached_meshes(), 2);
    assert!(
        dropped.iter().all(|s| s.strong_count() == 0),
        "the mesh cache keeps dropped shapes alive"
    );
    assert!(
        drawer.num_tracked_shapes() < 100,
        "{}",
        drawer.num_tracked_shapes()
    );
    // A hull of other points is another mesh.
    let mut other = hull.clone();
    other[3].z = 0.06;
    let mut inst = Vec::new();
    drawer
        .instances(
            &mut r,
            &scene(&other),
            |_, _| Some([0.7, 0.5, 0.3]),
            &mut inst,
        )
        .unwrap();
    assert_eq!(
        (drawer.num_cached_meshes(), r.num_meshes()),
        (3, built_in + 3)
    );
}

/// A camera of `w` x `h` pixels at `eye` looking at `target`.
fn camera(w: u32, h: u32, eye: Vec3, target: Vec3) -> Camera {
    Camera {
        intrinsics: intrinsics(w, h),
        world_from_camera: look_at(eye, target),
    }
}

fn frame(camera: Camera, instances: &[Instance]) -> FrameSpec<'_> {
    FrameSpec {
        camera,
        instances,
        ghosts: &[],
    }
}

#[test]
fn facets_follow_the_chord_error_bound() {
    let Some(r) = renderer(RenderConfig::new(8, 8)) else {
        return;
    };
    let tol = r.config().max_chord_error_m;
    for radius in [0.005f32, 0.02, 0.045, 0.2, 5.0] {
        let n = r.segments_for_radius(radius);
        let sag = radius * (1.0 - (std::f32::consts::PI / n as f32).cos().powi(2));
        assert!(
            n == r.config().segments || sag <= tol * 1.0001,
            "{radius}: {n} facets, {sag}"
        );
        assert!(
            n == 8 || radius * (1.0 - (std::f32::consts::PI / (n - 1) as f32).cos().powi(2)) > tol
        );
    }
}

#[test]
fn bad_inputs_are_typed_errors() {
    let zero = Renderer::new(RenderConfig::new(0, 64));
    assert!(matches!(zero, Err(OrigamiError::InvalidInput(_))));
    let mut cfg = RenderConfig::new(16, 16);
    cfg.near_m = f32::NAN;
    assert!(matches!(
        Renderer::new(cfg),
        Err(OrigamiError::InvalidInput(_))
    ));
    let Some(mut r) = renderer(RenderConfig::new(16, 16)) else {
        return;
    };
    let good = camera(16, 16, Vec3::new(0.0, -0.5, 0.0), Vec3::ZERO);
    let inst = [r.ball(Pose::IDENTITY, 0.05, [1.0, 0.0, 0.0])];
    let mut nan_pose = good;
    nan_pose.world_from_camera.translation.x = f32::NAN;
    let mut wrong_size = good;
    wrong_size.intrinsics = intrinsics(32, 16);
    let mut bad_k = good;
    bad_k.intrinsics.fx = -1.0;
    let mut not_unit = good;
    not_unit.world_from_camera.rotation = Quat::from_xyzw(0.0, 0.0, 0.0, 2.0);
    for cam in [nan_pose, wrong_size, bad_k, not_unit] {
        let e = r.render(&frame(cam, &inst)).unwrap_err();
        assert!(matches!(e, OrigamiError::InvalidInput(_)), "{e}");
    }
    let mut zero_scale = inst;
    zero_scale[0].scale = [0.0, 1.0, 1.0];
    let mut nan_instance = inst;
    nan_instance[0].world_from_mesh.rotation.x = f32::NAN;
    for bad in [zero_scale, nan_instance] {
        let e = r.render(&frame(good, &bad)).unwrap_err();
        assert!(matches!(e, OrigamiError::InvalidInput(_)), "{e}");
    }
    assert!(
        r.add_mesh(&MeshData {
            positions: vec![[0.0; 3]],
            normals: vec![[0.0, 0.0, 1.0]],
            indices: vec![0, 0, 1],
            two_sided: true,
        })
        .is_err()
    );
    // The renderer still works after rejected input.
    let ok = r.render(&frame(good, &inst)).unwrap();
    assert!(ok.depth_at(8, 8) > 0.0);
}

#[test]
fn rgbd_pngs_read_back_as_written() {
    let Some(mut r) = renderer(RenderConfig::new(40, 30)) else {
        return;
    };
    let inst = [r.cylinder(Pose::IDENTITY, 0.04, 0.05, [0.3, 0.7, 0.9])];
    let f: RgbdFrame = r
        .render(&FrameSpec {
            camera: camera(40, 30, Vec3::new(0.0, -0.3, 0.2), Vec3::ZERO),
            instances: &inst,
            ghosts: &[],
        })
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let (rgb, depth) = save_rgbd_pngs(&f, &dir.path().join("frames"), "000").unwrap();
    assert_eq!(RgbImage::read_png(&rgb).unwrap().data, f.rgb);
    assert_eq!(DepthImage::read(&depth).unwrap().data, f.depth_mm);
    assert!(f.depth_mm.iter().any(|&d| d > 0) && f.depth_mm.contains(&0));
}

/// A removed mesh frees its slot for the next one; its old id is refused from then on (not
/// taken for the new mesh there), and the renderer's own primitives cannot be removed.
#[test]
fn removed_meshes_free_their_slot_and_their_ids_are_refused() {
    let (w, h) = (32, 24);
    let Some(mut r) = renderer(RenderConfig::new(w, h)) else {
        return;
    };
    let cam = camera(w, h, Vec3::new(0.0, -0.2, 0.1), Vec3::ZERO);
    let built_in = r.num_meshes();
    let cube = MeshData::cuboid([0.03, 0.03, 0.03]).unwrap();
    let inst_of = |id| Instance {
        mesh: id,
        world_from_mesh: Pose::IDENTITY,
        scale: [1.0; 3],
        colour: [0.8, 0.4, 0.2],
    };
    let a = r.add_mesh(&cube).unwrap();
    let drawn = r.render(&frame(cam, &[inst_of(a)])).unwrap();
    assert!(drawn.depth_m.iter().filter(|z| **z > 0.0).count() > 20);
    r.remove_mesh(a).unwrap();
    assert_eq!(r.num_meshes(), built_in);
    for e in [
        r.render(&frame(cam, &[inst_of(a)])).unwrap_err(),
        r.remove_mesh(a).unwrap_err(),
    ] {
        assert!(
            matches!(e, OrigamiError::InvalidInput(_)) && e.to_string().contains("unknown mesh"),
            "{e}"
        );
    }
    // The next mesh takes the slot under another id; the old id stays refused.
    let b = r.add_mesh(&cube).unwrap();
    assert_ne!(a, b);
    assert_eq!(r.num_meshes(), built_in + 1);
    assert!(r.render(&frame(cam, &[inst_of(a)])).is_err());
    assert!(r.render(&frame(cam, &[inst_of(b)])).unwrap() == drawn);
    // Primitives (the unit cube the analytic shapes draw through, a cylinder) stay.
    for p in [
        r.cuboid(Pose::IDENTITY, [0.01; 3], [1.0; 3]).mesh,
        r.cylinder(Pose::IDENTITY, 0.01, 0.02, [1.0; 3]).mesh,
    ] {
        let e = r.remove_mesh(p).unwrap_err();
        assert!(e.to_string().contains("primitives"), "{e}");
    }
    let ball = [r.ball(Pose::IDENTITY, 0.03, [0.2, 0.9, 0.2])];
    assert!(r.render(&frame(cam, &ball)).unwrap().depth_at(16, 12) > 0.0);
}

/// A new object every episode (a convex hull of other points each time): the drawer frees
/// the meshes of dropped shapes, so the device holds a bounded number of meshes, while a
/// shape that stays (the table) keeps its one mesh and draws the same throughout.
#[test]
fn a_stream_of_new_shapes_keeps_a_bounded_number_of_meshes_on_the_device() {
    let (w, h) = (40, 30);
    let Some(mut r) = renderer(RenderConfig::new(w, h)) else {
        return;
    };
    let cam = camera(w, h, Vec3::new(0.0, -0.2, 0.12), Vec3::ZERO);
    let (tv, tt) = rapier3d::parry::shape::Cuboid::new(Vec3::new(0.08, 0.08, 0.005)).to_trimesh();
    // Its clones share its shape, which stays alive as long as `table` does.
    let table = ColliderBuilder::trimesh(tv, tt)
        .unwrap()
        .position(Pose::from_translation(Vec3::new(0.0, 0.0, -0.03)))
        .build();
    let mut drawer = ColliderDrawer::new();
    let built_in = r.num_meshes();
    let draw = |r: &mut Renderer, drawer: &mut ColliderDrawer, set: &ColliderSet| {
        let mut inst = Vec::new();
        drawer
            .instances(r, set, |_, _| Some([0.7, 0.5, 0.3]), &mut inst)
            .unwrap();
        let meshes: Vec<_> = inst.iter().map(|i| i.mesh).collect();
        (r.render(&frame(cam, &inst)).unwrap().depth_m, meshes)
    };
    let mut alone = ColliderSet::new();
    alone.insert(table.clone());
    let (table_depth, table_mesh) = draw(&mut r, &mut drawer, &alone);
    let centre = (15 * w + 20) as usize;
    assert!(table_depth[centre] > 0.0);
    let mut most = 0;
    for episode in 0..120 {
        let s = 0.02 + 0.0001 * episode as f32;
        let hull = [
            [s, 0.0, 0.0],
            [-0.02, 0.025, 0.0],
            [-0.02, -0.025, 0.01],
            [0.0, 0.0, 0.04],
            [0.0, 0.0, -0.01],
        ]
        .map(Vec3::from);
        let mut set = ColliderSet::new();
        set.insert(table.clone());
        set.insert(ColliderBuilder::convex_hull(&hull).unwrap().build());
        let (d, _) = draw(&mut r, &mut drawer, &set);
        assert!(
            d[centre] > 0.0 && d[centre] < table_depth[centre] - 0.01,
            "episode {episode}: the hull is not drawn"
        );
        drop(set);
        drawer.release_unused(&mut r).unwrap();
        most = most.max(r.num_meshes() - built_in);
        // The table keeps its one mesh (never freed and uploaded again) and draws the same.
        assert!(
            draw(&mut r, &mut drawer, &alone) == (table_depth.clone(), table_mesh.clone()),
            "episode {episode}: the table draws otherwise"
        );
    }
    // 121 distinct meshes were made; at most 2 x 1 + 16 stay between releases (the table's
    // and the hulls' since the last release).
    assert!(most <= 18, "{most} meshes on the device");
    drop((alone, table));
    drawer.release_all_unused(&mut r).unwrap();
    assert_eq!((drawer.num_cached_meshes(), r.num_meshes()), (0, built_in));
}
