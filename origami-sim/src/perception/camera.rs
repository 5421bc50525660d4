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
use rapier3d::prelude::{Collider, Ray, RayIntersection};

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
    boxes: Vec<RayBox<'s>>,
    /// Pixel bounds, this frame's and the last one's, of every collider that moved since the
    /// frame of the [`ColliderHistory`] the rays were built with (everything, without one).
    moved_px: Vec<[f64; 4]>,
    /// The bounds of all of `moved_px` (a quick test for pixels far from anything moved).
    moved_union: [f64; 4],
}

/// The colliders' poses and pixel bounds in a tracker's last frame, which tell the next frame
/// which colliders moved ([`SimCamera::frame_rays_since`]).
#[derive(Clone, Debug, Default)]
pub struct ColliderHistory {
    last: Vec<KeptBox>,
}

/// A collider's pose bits in the last frame and what its box projected to then.
#[derive(Clone, Copy, Debug)]
struct KeptBox {
    bits: [u32; 7],
    view: BoxView,
}

impl ColliderHistory {
    /// Forgets the last frame (a new scene or camera): every collider counts as moved.
    pub fn clear(&mut self) {
        self.last.clear();
    }
}

/// Pixel bounds that cover no pixel (the start of a union).
const NO_PX: [f64; 4] = [
    f64::INFINITY,
    f64::INFINITY,
    f64::NEG_INFINITY,
    f64::NEG_INFINITY,
];

/// Pixel bounds that cover every pixel.
const ALL_PX: [f64; 4] = [
    f64::NEG_INFINITY,
    f64::NEG_INFINITY,
    f64::INFINITY,
    f64::INFINITY,
];

#[inline]
fn px_covers(px: &[f64; 4], uv: [f64; 2]) -> bool {
    uv[0] >= px[0] && uv[0] <= px[2] && uv[1] >= px[1] && uv[1] <= px[3]
}

/// One collider of a frame, with what culls rays against it.
struct RayBox<'s> {
    body: Option<SceneBody>,
    collider: &'s Collider,
    view: BoxView,
}

/// What a collider's bounding box looks like from the camera in one pose.
#[derive(Clone, Copy, Debug)]
struct BoxView {
    /// Pixel bounds (u0, v0, u1, v1) of its projection.
    px: [f64; 4],
    /// Its nearest depth (camera z), m.
    near_depth_m: f64,
    /// Its top (world z), m.
    top_z_m: f64,
}

impl RayBox<'_> {
    #[inline]
    fn covers(&self, uv: [f64; 2]) -> bool {
        px_covers(&self.view.px, uv)
    }
}

/// Slack of the culling tests for the f32 shapes against the f64 camera, m.
const CULL_SLACK_M: f64 = 1e-4;

impl<'s> FrameRays<'s> {
    fn new(boxes: Vec<RayBox<'s>>, moved_px: Vec<[f64; 4]>) -> Self {
        let moved_union = moved_px.iter().fold(NO_PX, |u, b| {
            [
                u[0].min(b[0]),
                u[1].min(b[1]),
                u[2].max(b[2]),
                u[3].max(b[3]),
            ]
        });
        Self {
            boxes,
            moved_px,
            moved_union,
        }
    }
}

impl FrameRays<'_> {
    /// Whether a collider that moved since the history's frame covers pixel `uv` now or
    /// covered it then: only then can what the ray through `uv` meets have changed, for a
    /// ray whose own target did not move (false for a NaN pixel).
    #[inline]
    pub fn moved_over(&self, uv: [f64; 2]) -> bool {
        px_covers(&self.moved_union, uv) && self.moved_px.iter().any(|px| px_covers(px, uv))
    }

    /// The nearest collider the world-frame `ray` through pixel `uv` meets within
    /// [`MAX_RAY_M`], and where.
    fn first_hit(&self, ray: &Ray, uv: [f64; 2]) -> Option<(&RayBox<'_>, RayIntersection)> {
        nearest(ray, self.boxes.iter().filter(|b| b.covers(uv)))
    }

    /// The nearest hit of `ray` through `uv` on `body`'s colliders (whatever lies before it).
    #[inline]
    fn own_hit(&self, ray: &Ray, uv: [f64; 2], body: SceneBody) -> Option<RayIntersection> {
        nearest(
            ray,
            self.boxes
                .iter()
                .filter(|b| b.body == Some(body) && b.covers(uv)),
        )
        .map(|(_, h)| h)
    }

    /// Whether a collider not of `body` meets `ray` through `uv` before `hit` (on `body`). A
    /// collider can only hide the hit when its box lies partly nearer than the hit and reaches
    /// above the lower end of the segment from the eye.
    #[inline]
    fn hidden(
        &self,
        ray: &Ray,
        uv: [f64; 2],
        body: SceneBody,
        hit: &RayIntersection,
        eye_z_m: f64,
        depth_per_toi: f64,
    ) -> bool {
        let toi = f64::from(hit.time_of_impact);
        let hit_z = f64::from(ray.origin.z) + f64::from(ray.dir.z) * toi;
        let low_z = eye_z_m.min(hit_z) - CULL_SLACK_M;
        let depth = toi * depth_per_toi + CULL_SLACK_M;
        self.boxes.iter().any(|b| {
            b.body != Some(body)
                && b.view.top_z_m >= low_z
                && b.view.near_depth_m <= depth
                && b.covers(uv)
                && b.collider
                    .shape()
                    .cast_ray(b.collider.position(), ray, hit.time_of_impact, true)
                    .is_some_and(|t| t < hit.time_of_impact)
        })
    }
}

/// A tracked point's ray and the hit on its own link in the last frame, which
/// [`SimCamera::cast_onto_memo`] reuses while the pixel and the link's pose are unchanged
/// (most links lie still most of the time; occlusion by the rest is tested afresh).
#[derive(Clone, Copy, Debug, Default)]
pub struct OwnHitMemo {
    entry: Option<MemoEntry>,
}

#[derive(Clone, Copy, Debug)]
struct MemoEntry {
    uv: [f64; 2],
    ray: Ray,
    dir: Vector3<f64>,
    own: Option<RayIntersection>,
}

impl OwnHitMemo {
    /// Forgets the last frame (a new scene or camera).
    pub fn clear(&mut self) {
        self.entry = None;
    }
}

/// The nearest of `boxes` that `ray` meets within [`MAX_RAY_M`], with the hit (the first one
/// met on a tie).
fn nearest<'a, 's>(
    ray: &Ray,
    boxes: impl Iterator<Item = &'a RayBox<'s>>,
) -> Option<(&'a RayBox<'s>, RayIntersection)>
where
    's: 'a,
{
    let mut best: Option<(&RayBox<'s>, RayIntersection)> = None;
    for b in boxes {
        let max_toi = best.map_or(MAX_RAY_M as f32, |(_, h)| h.time_of_impact);
        if let Some(hit) =
            b.collider
                .shape()
                .cast_ray_and_get_normal(b.collider.position(), ray, max_toi, true)
            && best.is_none_or(|(_, h)| hit.time_of_impact < h.time_of_impact)
        {
            best = Some((b, hit));
        }
    }
    best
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
        let boxes = scene
            .world()
            .colliders
            .iter()
            .map(|(_, co)| self.ray_box(co))
            .collect();
        FrameRays::new(boxes, vec![ALL_PX])
    }

    /// [`Self::frame_rays`], telling which colliders moved since the frame of `history`
    /// (every one when it is empty or holds another number of colliders), and updating it
    /// to this frame; a collider that kept its pose keeps its box without recomputing it. A
    /// camera that moved must clear the history.
    pub fn frame_rays_since<'s>(
        &self,
        scene: &'s Scene,
        history: &mut ColliderHistory,
    ) -> FrameRays<'s> {
        let colliders = &scene.world().colliders;
        let same_scene = history.last.len() == colliders.len();
        let mut moved_px = Vec::new();
        if !same_scene {
            moved_px.push(ALL_PX);
            history.last.clear();
        }
        let mut boxes = Vec::with_capacity(colliders.len());
        for (j, (_, co)) in colliders.iter().enumerate() {
            let bits = convert::pose_bits(co.position());
            match history.last.get_mut(j) {
                Some(last) if last.bits == bits => boxes.push(RayBox {
                    body: SceneBody::from_user_data(co.user_data),
                    collider: co,
                    view: last.view,
                }),
                kept => {
                    let b = self.ray_box(co);
                    let now = KeptBox { bits, view: b.view };
                    match kept {
                        Some(last) => {
                            moved_px.push(last.view.px);
                            moved_px.push(b.view.px);
                            *last = now;
                        }
                        None => history.last.push(now),
                    }
                    boxes.push(b);
                }
            }
        }
        FrameRays::new(boxes, moved_px)
    }

    /// Collider `co` with the pixel bounds and depth its bounding box projects to.
    fn ray_box<'s>(&self, co: &'s Collider) -> RayBox<'s> {
        let k = &self.intrinsics;
        let aabb = co.compute_aabb();
        let (lo, hi) = (
            convert::point_from_rapier(aabb.mins),
            convert::point_from_rapier(aabb.maxs),
        );
        // The projection of a box wholly in front of the camera lies within the bounds of
        // its corners' projections; a box reaching behind the camera may be hit anywhere.
        let mut b = NO_PX;
        let mut near = f64::INFINITY;
        for i in 0..8 {
            let corner = Point3::new(
                if i & 1 == 0 { lo.x } else { hi.x },
                if i & 2 == 0 { lo.y } else { hi.y },
                if i & 4 == 0 { lo.z } else { hi.z },
            );
            let c = self.camera_from_world * corner;
            near = near.min(c.z);
            if c.z <= 1e-6 {
                b = ALL_PX;
                near = f64::NEG_INFINITY;
                break;
            }
            let (u, v) = (k.fx * c.x / c.z + k.cx, k.fy * c.y / c.z + k.cy);
            b = [b[0].min(u), b[1].min(v), b[2].max(u), b[3].max(v)];
        }
        RayBox {
            body: SceneBody::from_user_data(co.user_data),
            collider: co,
            view: BoxView {
                // Half a pixel of slack for the f32 shapes against the f64 projection.
                px: [b[0] - 0.5, b[1] - 0.5, b[2] + 0.5, b[3] + 0.5],
                near_depth_m: near,
                top_z_m: hi.z,
            },
        }
    }

    /// The first thing the ray through pixel `uv` meets in the frame of `rays`.
    pub fn cast(&self, rays: &FrameRays<'_>, uv: [f64; 2]) -> Option<CameraHit> {
        let (ray, dir) = self.ray(uv)?;
        let (b, hit) = rays.first_hit(&ray, uv)?;
        Some(self.camera_hit(b.body?, &hit, &dir))
    }

    /// What the ray through pixel `uv` meets first when that is `body` (a tracked point's
    /// test: is its own surface the first thing seen there?); None when it meets something
    /// else first or nothing. Equal to [`Self::cast`] filtered to `body`, and cheaper.
    pub fn cast_onto(
        &self,
        rays: &FrameRays<'_>,
        uv: [f64; 2],
        body: SceneBody,
    ) -> Option<CameraHit> {
        self.cast_onto_memo(rays, uv, body, false, &mut OwnHitMemo::default())
    }

    /// [`Self::cast_onto`], reusing the ray and the own-link hit of `memo` when `uv` is the
    /// memo's pixel and `body_unchanged` says that `body` has not moved since (nor the
    /// camera): the same answer, without the ray and own-link tests.
    pub fn cast_onto_memo(
        &self,
        rays: &FrameRays<'_>,
        uv: [f64; 2],
        body: SceneBody,
        body_unchanged: bool,
        memo: &mut OwnHitMemo,
    ) -> Option<CameraHit> {
        if !body_unchanged {
            // A moving link is likely to move on: nothing is kept (writing the memo costs
            // more than it saves there).
            memo.clear();
            let (ray, dir) = self.ray(uv)?;
            let hit = rays.own_hit(&ray, uv, body)?;
            return self.unless_hidden(rays, &ray, &dir, uv, body, &hit);
        }
        if memo.entry.as_ref().is_none_or(|e| e.uv != uv) {
            memo.clear();
            let (ray, dir) = self.ray(uv)?;
            let own = rays.own_hit(&ray, uv, body);
            memo.entry = Some(MemoEntry { uv, ray, dir, own });
        }
        let e = memo.entry.as_ref()?;
        self.unless_hidden(rays, &e.ray, &e.dir, uv, body, e.own.as_ref()?)
    }

    /// The camera hit of `hit` on `body` along `ray` (direction `dir`) through `uv`, unless
    /// another collider of `rays` is met first.
    #[inline]
    fn unless_hidden(
        &self,
        rays: &FrameRays<'_>,
        ray: &Ray,
        dir: &Vector3<f64>,
        uv: [f64; 2],
        body: SceneBody,
        hit: &RayIntersection,
    ) -> Option<CameraHit> {
        let eye_z = self.world_from_camera.translation.vector.z;
        let depth_per_toi = dir.dot(&self.optical_axis());
        (!rays.hidden(ray, uv, body, hit, eye_z, depth_per_toi))
            .then(|| self.camera_hit(body, hit, dir))
    }

    fn optical_axis(&self) -> Vector3<f64> {
        self.world_from_camera.rotation * Vector3::z()
    }

    /// The world ray through pixel `uv` and its unit direction; None for a non-finite pixel.
    fn ray(&self, uv: [f64; 2]) -> Option<(Ray, Vector3<f64>)> {
        if !(uv[0].is_finite() && uv[1].is_finite()) {
            return None;
        }
        let eye = Point3::from(self.world_from_camera.translation.vector);
        let dir = self.ray_dir_world(uv);
        let ray = Ray::new(convert::point_to_rapier(&eye), convert::vec_to_rapier(&dir));
        Some((ray, dir))
    }

    #[inline]
    fn camera_hit(&self, body: SceneBody, hit: &RayIntersection, dir: &Vector3<f64>) -> CameraHit {
        let eye = Point3::from(self.world_from_camera.translation.vector);
        let toi = f64::from(hit.time_of_impact);
        let point_world = eye + dir * toi;
        let n = convert::vec_from_rapier(hit.normal);
        CameraHit {
            body,
            point_world,
            depth_m: toi * dir.dot(&self.optical_axis()),
            facing_cos: -n.dot(dir),
        }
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
                    .cast(&qp, [u as f64, v as f64])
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
                out.push(match self.cast(&qp, [u as f64, v as f64]) {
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
