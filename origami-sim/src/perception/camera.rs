//! The simulated RGB-D camera's depth side: a pinhole camera (OpenCV frame: x right, y down,
//! z forward) that sees the scene by Rapier ray casts, one ray per pixel or per tracked point.
//!
//! Pixel centres are at integer coordinates (the convention of `origami_core::lift`), so the
//! ray of pixel (u, v) goes through the back-projection of (u, v) at depth 1.

use crate::config::CameraConfig;
use crate::convert;
use crate::scene::{Scene, SceneBody};
use nalgebra::{Isometry3, Point3, Vector3};
use origami_core::depth::DepthImage;
use origami_core::{Intrinsics, Result};
use rapier3d::prelude::{Collider, ColliderHandle, Ray, RayIntersection};

/// Farthest distance a camera ray is followed, m (the table is well inside).
pub const MAX_RAY_M: f64 = 5.0;

/// What one camera ray met first.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraHit {
    /// The body hit.
    pub body: SceneBody,
    /// The hit point, world frame, m.
    pub point_world: Point3<f64>,
    /// Depth of the hit along the optical axis (camera z), m.
    pub depth_m: f64,
    /// Cosine between the surface normal and the direction back to the camera (1 head-on).
    pub facing_cos: f64,
}

/// The camera rays of one frame: every collider of the scene with the pixel bounds its
/// bounding box projects to, so that a ray is tested only against the shapes it can meet.
///
/// Why not Rapier's query pipeline: its BVH walk cost about 0.27 us per ray here, most of the
/// `origami` observation's cost (256 keypoints a step); this culling by pixel bounds answers
/// the same first hit (the same shape tests, on every shape whose box the pixel falls in).
pub struct FrameRays<'s> {
    boxes: Vec<(ColliderHandle, &'s Collider, [f64; 4])>,
}

impl FrameRays<'_> {
    /// The nearest collider the world-frame `ray` through pixel `uv` meets within
    /// [`MAX_RAY_M`], and where.
    fn first_hit(&self, ray: &Ray, uv: [f64; 2]) -> Option<(ColliderHandle, RayIntersection)> {
        let mut best: Option<(ColliderHandle, RayIntersection)> = None;
        for (handle, co, b) in &self.boxes {
            if uv[0] < b[0] || uv[0] > b[2] || uv[1] < b[1] || uv[1] > b[3] {
                continue;
            }
            let max_toi = best.map_or(MAX_RAY_M as f32, |(_, h)| h.time_of_impact);
            if let Some(hit) = co
                .shape()
                .cast_ray_and_get_normal(co.position(), ray, max_toi, true)
                && best.is_none_or(|(_, h)| hit.time_of_impact < h.time_of_impact)
            {
                best = Some((*handle, hit));
            }
        }
        best
    }
}

/// A pinhole depth camera at a fixed pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimCamera {
    intrinsics: Intrinsics,
    world_from_camera: Isometry3<f64>,
    camera_from_world: Isometry3<f64>,
}

impl SimCamera {
    /// The camera of a camera config (pose from eye, target and up; its intrinsics).
    pub fn new(cfg: &CameraConfig) -> Result<Self> {
        cfg.intrinsics.validate()?;
        let world_from_camera = cfg.world_from_camera()?;
        Ok(Self {
            intrinsics: cfg.intrinsics,
            world_from_camera,
            camera_from_world: world_from_camera.inverse(),
        })
    }

    /// The camera of `scene` (its config's camera, with any randomisation of the episode).
    pub fn of_scene(scene: &Scene) -> Result<Self> {
        Self::new(scene.camera())
    }

    /// The intrinsics.
    pub fn intrinsics(&self) -> &Intrinsics {
        &self.intrinsics
    }

    /// The camera frame in the world (camera to world).
    pub fn world_from_camera(&self) -> &Isometry3<f64> {
        &self.world_from_camera
    }

    /// World to camera.
    pub fn camera_from_world(&self) -> &Isometry3<f64> {
        &self.camera_from_world
    }

    /// Pixel coordinates of a world point; None behind the camera.
    #[inline]
    pub fn project_world(&self, p: &Point3<f64>) -> Option<[f64; 2]> {
        let c = self.camera_from_world * p;
        self.intrinsics.project([c.x, c.y, c.z])
    }

    /// Unit direction (world frame) of the ray through pixel `uv`.
    #[inline]
    pub fn ray_dir_world(&self, uv: [f64; 2]) -> Vector3<f64> {
        let d = self.intrinsics.backproject(uv, 1.0);
        (self.world_from_camera.rotation * Vector3::from(d)).normalize()
    }

    /// The ray casts of one frame of `scene` (build it once per frame, after the scene moved).
    pub fn frame_rays<'s>(&self, scene: &'s Scene) -> FrameRays<'s> {
        let k = &self.intrinsics;
        let colliders = &scene.world().colliders;
        let mut boxes = Vec::with_capacity(colliders.len());
        for (handle, co) in colliders.iter() {
            let aabb = co.compute_aabb();
            let (lo, hi) = (
                convert::point_from_rapier(aabb.mins),
                convert::point_from_rapier(aabb.maxs),
            );
            // The projection of a box wholly in front of the camera lies within the bounds
            // of its corners' projections; a box reaching behind the camera may be hit
            // anywhere.
            let mut b = [
                f64::INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
            ];
            for i in 0..8 {
                let corner = Point3::new(
                    if i & 1 == 0 { lo.x } else { hi.x },
                    if i & 2 == 0 { lo.y } else { hi.y },
                    if i & 4 == 0 { lo.z } else { hi.z },
                );
                let c = self.camera_from_world * corner;
                if c.z <= 1e-6 {
                    b = [
                        f64::NEG_INFINITY,
                        f64::NEG_INFINITY,
                        f64::INFINITY,
                        f64::INFINITY,
                    ];
                    break;
                }
                let (u, v) = (k.fx * c.x / c.z + k.cx, k.fy * c.y / c.z + k.cy);
                b = [b[0].min(u), b[1].min(v), b[2].max(u), b[3].max(v)];
            }
            // Half a pixel of slack for the f32 shapes against the f64 projection.
            boxes.push((handle, co, [b[0] - 0.5, b[1] - 0.5, b[2] + 0.5, b[3] + 0.5]));
        }
        FrameRays { boxes }
    }

    /// The first thing the ray through pixel `uv` meets in the frame of `rays`.
    pub fn cast(&self, scene: &Scene, rays: &FrameRays<'_>, uv: [f64; 2]) -> Option<CameraHit> {
        if !(uv[0].is_finite() && uv[1].is_finite()) {
            return None;
        }
        let eye = Point3::from(self.world_from_camera.translation.vector);
        let dir = self.ray_dir_world(uv);
        let ray = Ray::new(convert::point_to_rapier(&eye), convert::vec_to_rapier(&dir));
        let (c, hit) = rays.first_hit(&ray, uv)?;
        let body = scene.body_of_collider(c)?;
        let toi = hit.time_of_impact as f64;
        let point_world = eye + dir * toi;
        let optical = self.world_from_camera.rotation * Vector3::z();
        let n = convert::vec_from_rapier(hit.normal);
        Some(CameraHit {
            body,
            point_world,
            depth_m: toi * dir.dot(&optical),
            facing_cos: -n.dot(&dir),
        })
    }

    /// The depth image of the scene by one ray per pixel, in units of the intrinsics'
    /// `depth_scale` (millimetres by default), rounded; 0 where a ray meets nothing.
    pub fn depth_image(&self, scene: &Scene) -> Result<DepthImage> {
        let k = &self.intrinsics;
        let qp = self.frame_rays(scene);
        let mut data = Vec::with_capacity((k.width * k.height) as usize);
        for v in 0..k.height {
            for u in 0..k.width {
                let d = self
                    .cast(scene, &qp, [u as f64, v as f64])
                    .map(|h| (h.depth_m / k.depth_scale).round())
                    .filter(|d| *d >= 1.0)
                    .map(|d| d.min(f64::from(u16::MAX)) as u16)
                    .unwrap_or(0);
                data.push(d);
            }
        }
        DepthImage::new(k.width, k.height, data)
    }

    /// The object link seen at every pixel (row-major, None: not the object), the
    /// segmentation mask a SAM-style segmenter would give.
    pub fn object_mask(&self, scene: &Scene) -> Vec<Option<usize>> {
        let k = &self.intrinsics;
        let qp = self.frame_rays(scene);
        let mut out = Vec::with_capacity((k.width * k.height) as usize);
        for v in 0..k.height {
            for u in 0..k.width {
                out.push(match self.cast(scene, &qp, [u as f64, v as f64]) {
                    Some(CameraHit {
                        body: SceneBody::Object(l),
                        ..
                    }) => Some(l),
                    _ => None,
                });
            }
        }
        out
    }
}
