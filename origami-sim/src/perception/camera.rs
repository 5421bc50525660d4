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
use rapier3d::prelude::{QueryFilter, QueryPipeline, Ray};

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

    /// The first thing the ray through pixel `uv` meets, with a query pipeline of the scene's
    /// world (`scene.world().query_pipeline()`, built once per frame by the caller).
    pub fn cast(&self, scene: &Scene, qp: &QueryPipeline<'_>, uv: [f64; 2]) -> Option<CameraHit> {
        if !(uv[0].is_finite() && uv[1].is_finite()) {
            return None;
        }
        let eye = Point3::from(self.world_from_camera.translation.vector);
        let dir = self.ray_dir_world(uv);
        let ray = Ray::new(convert::point_to_rapier(&eye), convert::vec_to_rapier(&dir));
        let (c, hit) = qp.cast_ray_and_get_normal(&ray, MAX_RAY_M as f32, true)?;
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
        let qp = scene
            .world()
            .query_pipeline_with_filter(QueryFilter::default());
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
        let qp = scene.world().query_pipeline();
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
