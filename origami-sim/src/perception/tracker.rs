//! The simulated point tracker (the stand-in for SAM + CoTracker3 + depth lifting, paper
//! §III-B): keypoints on a uniform pixel grid over the object's mask in a first frame, then,
//! frame by frame, each keypoint carried by its link, projected, jittered and drifted in the
//! image, and lifted with the depth that the ray through its tracked pixel returns.
//!
//! **Visibility.** A keypoint is visible in a frame when its tracked pixel is inside the image
//! and the ray through that pixel first meets the keypoint's own link, facing the camera
//! (cosine above [`TrackerConfig::grazing_cos`]), within [`TrackerConfig::visibility_tolerance_m`]
//! of the keypoint (plus twice the pixel offset of jitter and drift at that depth, since an
//! offset pixel lands that far away on the same face). Anything else first (another link, the
//! arm, the table, the handle around a retracted blade) hides it; so does a dropout draw.
//! Invisible points are NaN with `visible = false`, as in `origami_core::Tracks`.
//!
//! **Depth.** The hit's depth along the optical axis, plus Gaussian noise, rounded to
//! [`TrackerConfig::depth_quantum_m`] (1 mm: a 16-bit millimetre depth image), then the
//! tracked pixel is back-projected at that depth (camera frame, metres).
//!
//! The per-frame call allocates nothing: every buffer lives in the [`Tracker`]. Random numbers
//! are drawn only for the noise sources that are switched on, so a noise-free tracker leaves
//! the caller's generator untouched.

use super::camera::{CameraHit, ColliderHistory, OwnHitMemo, SimCamera};
use crate::config::Randomisation;
use crate::scene::{Scene, SceneBody};
use nalgebra::{Isometry3, Point3};
use origami_core::{OrigamiError, Result, Tracks};
use rand::{Rng, RngExt};
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

/// A keypoint: a point fixed on one object link's surface.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Keypoint {
    /// The object link it lies on (its true label).
    pub link: usize,
    /// Its position in the link's frame, m.
    pub local_m: [f64; 3],
}

/// How keypoints are chosen in the first frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SampleConfig {
    /// Number of keypoints N.
    pub num_points: usize,
    /// Every link gets at least this many (from a finer grid over that link when the common
    /// grid gives it fewer), so that every link can be segmented and aligned.
    pub min_points_per_link: usize,
    /// Surfaces seen more obliquely than this cosine are not sampled.
    pub grazing_cos: f64,
}

impl Default for SampleConfig {
    fn default() -> Self {
        Self {
            num_points: 256,
            min_points_per_link: 24,
            grazing_cos: 0.2,
        }
    }
}

/// The finest grid step tried, pixels.
const MIN_STEP_PX: f64 = 1.0 / 16.0;

/// Hits of a grid of step `step` px over `bbox` (u0, v0, u1, v1) on the object's links
/// (`only`: one link), in raster order: (link, world point).
fn grid_hits(
    scene: &Scene,
    camera: &SimCamera,
    bbox: [f64; 4],
    step: f64,
    only: Option<usize>,
    grazing_cos: f64,
) -> Vec<(usize, Point3<f64>)> {
    let qp = camera.frame_rays(scene);
    let cols = ((bbox[2] - bbox[0]) / step).ceil() as usize;
    let rows = ((bbox[3] - bbox[1]) / step).ceil() as usize;
    let mut out = Vec::new();
    for r in 0..rows {
        for c in 0..cols {
            let uv = [
                bbox[0] + (c as f64 + 0.5) * step,
                bbox[1] + (r as f64 + 0.5) * step,
            ];
            if let Some(CameraHit {
                body: SceneBody::Object(l),
                point_world,
                facing_cos,
                ..
            }) = camera.cast(&qp, uv)
                && facing_cos >= grazing_cos
                && only.is_none_or(|o| o == l)
            {
                out.push((l, point_world));
            }
        }
    }
    out
}

/// Keypoints on a uniform pixel grid over the object as the camera sees it in the scene's
/// current state (like a grid in a segmentation mask): the grid step is chosen so that about
/// N pixels fall on the object, every link gets at least its minimum (a finer grid over links
/// the common grid leaves short), and N are kept, spread evenly in raster order, per link in
/// proportion to its share. Errors when a link is not seen at all.
pub fn sample_keypoints(
    scene: &Scene,
    camera: &SimCamera,
    cfg: &SampleConfig,
) -> Result<Vec<Keypoint>> {
    let n = cfg.num_points;
    let num_links = scene.object().links.len();
    if n < num_links * cfg.min_points_per_link.max(3) {
        return Err(OrigamiError::invalid(format!(
            "{n} keypoints cannot give each of {num_links} links {} points",
            cfg.min_points_per_link.max(3)
        )));
    }
    let k = camera.intrinsics();
    let mask = camera.object_mask(scene);
    let mut per_link = vec![0usize; num_links];
    let mut bbox = [
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    ];
    for (i, m) in mask.iter().enumerate() {
        if let Some(l) = m {
            per_link[*l] += 1;
            let (u, v) = ((i as u32 % k.width) as f64, (i as u32 / k.width) as f64);
            bbox = [
                bbox[0].min(u),
                bbox[1].min(v),
                bbox[2].max(u),
                bbox[3].max(v),
            ];
        }
    }
    if let Some(l) = per_link.iter().position(|&c| c == 0) {
        return Err(OrigamiError::invalid(format!(
            "object {}: the camera does not see link {l} ({}) in the first frame",
            scene.object().name,
            scene.object().links[l].name
        )));
    }
    // Pixels are unit squares about integer centres.
    let bbox = [bbox[0] - 0.5, bbox[1] - 0.5, bbox[2] + 0.5, bbox[3] + 0.5];
    let area: usize = per_link.iter().sum();
    let mut step = (area as f64 / n as f64).sqrt().max(MIN_STEP_PX);
    let mut hits = grid_hits(scene, camera, bbox, step, None, cfg.grazing_cos);
    for _ in 0..12 {
        if hits.len() >= n && (hits.len() as f64) <= 1.15 * n as f64 || step <= MIN_STEP_PX {
            break;
        }
        let ratio = (hits.len().max(1) as f64 / (1.07 * n as f64)).sqrt();
        step = (step * ratio).max(MIN_STEP_PX);
        hits = grid_hits(scene, camera, bbox, step, None, cfg.grazing_cos);
    }
    let mut by_link: Vec<Vec<Point3<f64>>> = vec![Vec::new(); num_links];
    for (l, p) in hits {
        by_link[l].push(p);
    }
    for (l, pts) in by_link.iter_mut().enumerate() {
        let mut s = step;
        while pts.len() < cfg.min_points_per_link && s > MIN_STEP_PX {
            s = (s * 0.7).max(MIN_STEP_PX);
            *pts = grid_hits(scene, camera, bbox, s, Some(l), cfg.grazing_cos)
                .into_iter()
                .map(|(_, p)| p)
                .collect();
        }
        if pts.len() < cfg.min_points_per_link.max(3) {
            return Err(OrigamiError::invalid(format!(
                "object {}: link {l} shows only {} sampleable points in the first frame",
                scene.object().name,
                pts.len()
            )));
        }
    }
    let quotas = quotas(
        &by_link.iter().map(Vec::len).collect::<Vec<_>>(),
        n,
        cfg.min_points_per_link,
    );
    let mut out = Vec::with_capacity(n);
    for (l, pts) in by_link.iter().enumerate() {
        let inv = scene.object_link_pose(l).inverse();
        let q = quotas[l];
        for j in 0..q {
            let idx = ((j as f64 + 0.5) * pts.len() as f64 / q as f64) as usize;
            let local = inv * pts[idx.min(pts.len() - 1)];
            out.push(Keypoint {
                link: l,
                local_m: local.coords.into(),
            });
        }
    }
    Ok(out)
}

/// Shares of `n` among links with `counts` candidates: each at least `min` (or all it has),
/// the rest in proportion to the candidates beyond that (largest remainders), never more than
/// a link has.
fn quotas(counts: &[usize], n: usize, min: usize) -> Vec<usize> {
    let mut q: Vec<usize> = counts.iter().map(|&c| c.min(min)).collect();
    let total: usize = counts.iter().sum();
    let n = n.min(total);
    let mut left = n.saturating_sub(q.iter().sum());
    let spare: Vec<usize> = counts.iter().zip(&q).map(|(c, q)| c - q).collect();
    let spare_sum: usize = spare.iter().sum();
    if spare_sum > 0 && left > 0 {
        let exact: Vec<f64> = spare
            .iter()
            .map(|&s| s as f64 * left as f64 / spare_sum as f64)
            .collect();
        for (qi, e) in q.iter_mut().zip(&exact) {
            *qi += e.floor() as usize;
        }
        left = n - q.iter().sum::<usize>();
        let mut order: Vec<usize> = (0..counts.len()).collect();
        order.sort_by(|&a, &b| {
            let (ra, rb) = (exact[a] - exact[a].floor(), exact[b] - exact[b].floor());
            rb.total_cmp(&ra).then(a.cmp(&b))
        });
        for &l in order.iter().cycle().take(4 * counts.len()) {
            if left == 0 {
                break;
            }
            if q[l] < counts[l] {
                q[l] += 1;
                left -= 1;
            }
        }
    }
    q
}

/// Noise and visibility settings of the tracker.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrackerConfig {
    /// Standard deviation of the per-frame pixel jitter, px.
    pub pixel_noise_px: f64,
    /// Standard deviation of the depth noise, m.
    pub depth_noise_m: f64,
    /// Standard deviation of each point's random-walk drift step per frame, px.
    pub drift_px: f64,
    /// Probability that a visible point is reported invisible in a frame.
    pub dropout: f64,
    /// A ray's first hit counts as the keypoint when within this distance of it, m (plus twice
    /// the jitter-and-drift offset at that depth).
    pub visibility_tolerance_m: f64,
    /// Faces seen more obliquely than this cosine lose their points.
    pub grazing_cos: f64,
    /// Depth quantisation step, m (1 mm: 16-bit millimetre depth).
    pub depth_quantum_m: f64,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            pixel_noise_px: 0.0,
            depth_noise_m: 0.0,
            drift_px: 0.0,
            dropout: 0.0,
            visibility_tolerance_m: 0.004,
            grazing_cos: 0.05,
            depth_quantum_m: 0.001,
        }
    }
}

impl TrackerConfig {
    /// The sensor part of a scene's randomisation: pixel and depth noise, drift, dropout.
    pub fn from_randomisation(r: &Randomisation) -> Self {
        Self {
            pixel_noise_px: r.pixel_noise_px,
            depth_noise_m: r.depth_noise_m,
            drift_px: r.tracker_drift_px,
            dropout: r.tracker_dropout,
            ..Self::default()
        }
    }

    /// Checks every number.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("pixel_noise_px", self.pixel_noise_px),
            ("depth_noise_m", self.depth_noise_m),
            ("drift_px", self.drift_px),
            ("visibility_tolerance_m", self.visibility_tolerance_m),
            ("grazing_cos", self.grazing_cos),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(OrigamiError::invalid(format!("tracker {name} = {v}")));
            }
        }
        if !(0.0..=1.0).contains(&self.dropout) {
            return Err(OrigamiError::invalid(format!(
                "tracker dropout = {} (0..=1)",
                self.dropout
            )));
        }
        if !(self.depth_quantum_m.is_finite() && self.depth_quantum_m > 0.0) {
            return Err(OrigamiError::invalid(format!(
                "tracker depth_quantum_m = {}",
                self.depth_quantum_m
            )));
        }
        Ok(())
    }
}

/// Tracks a fixed set of keypoints frame by frame (one [`Tracker::observe`] per frame).
#[derive(Clone, Debug)]
pub struct Tracker {
    keypoints: Vec<Keypoint>,
    cfg: TrackerConfig,
    drift: Vec<[f64; 2]>,
    uv: Vec<[f64; 2]>,
    points: Vec<[f64; 3]>,
    visible: Vec<bool>,
    link_poses: Vec<Isometry3<f64>>,
    /// Each point's ray and own-link hit of the last frame.
    memos: Vec<OwnHitMemo>,
    /// Which colliders moved since the last frame.
    history: ColliderHistory,
    /// Points whose last-frame pixel, point and visibility a noise-free frame may keep.
    reusable: Vec<bool>,
    /// The last frame's camera and link poses (exact bits), and which links kept theirs.
    last_camera: Option<Isometry3<f64>>,
    last_pose_bits: Vec<[u32; 7]>,
    unchanged: Vec<bool>,
}

impl Tracker {
    /// A tracker of `keypoints` with `cfg`'s noise.
    pub fn new(keypoints: Vec<Keypoint>, cfg: TrackerConfig) -> Result<Self> {
        cfg.validate()?;
        if keypoints.is_empty() {
            return Err(OrigamiError::invalid("tracker: no keypoints"));
        }
        let n = keypoints.len();
        Ok(Self {
            keypoints,
            cfg,
            drift: vec![[0.0; 2]; n],
            uv: vec![[f64::NAN; 2]; n],
            points: vec![[f64::NAN; 3]; n],
            visible: vec![false; n],
            link_poses: Vec::new(),
            memos: vec![OwnHitMemo::default(); n],
            history: ColliderHistory::default(),
            reusable: vec![false; n],
            last_camera: None,
            last_pose_bits: Vec::new(),
            unchanged: Vec::new(),
        })
    }

    /// The keypoints, in track order.
    pub fn keypoints(&self) -> &[Keypoint] {
        &self.keypoints
    }

    /// The noise settings.
    pub fn config(&self) -> &TrackerConfig {
        &self.cfg
    }

    /// Replaces the noise settings (a new episode's randomisation).
    pub fn set_config(&mut self, cfg: TrackerConfig) -> Result<()> {
        cfg.validate()?;
        self.cfg = cfg;
        // The last frame's points were made with the old noise.
        self.forget_last_frame();
        Ok(())
    }

    /// Starts a new sequence: the drift goes back to zero (a re-initialised tracker).
    pub fn reset(&mut self) {
        self.drift.fill([0.0; 2]);
        self.forget_last_frame();
    }

    fn forget_last_frame(&mut self) {
        self.memos.iter_mut().for_each(OwnHitMemo::clear);
        self.history.clear();
        self.reusable.fill(false);
        self.last_camera = None;
        self.last_pose_bits.clear();
    }

    /// Number of keypoints N.
    pub fn num_points(&self) -> usize {
        self.keypoints.len()
    }

    /// Tracked pixels of the last frame (NaN where the point left the image plane).
    pub fn uv(&self) -> &[[f64; 2]] {
        &self.uv
    }

    /// Lifted points of the last frame, camera frame, m (NaN where invisible).
    pub fn points(&self) -> &[[f64; 3]] {
        &self.points
    }

    /// Which object links kept their exact pose (and the camera its) from the frame before the
    /// last one: their points' rays and own-link hits were reused, occlusion tested afresh.
    pub fn links_unchanged(&self) -> &[bool] {
        &self.unchanged
    }

    /// Visibility of the last frame.
    pub fn visible(&self) -> &[bool] {
        &self.visible
    }

    /// Observes one frame of `scene` through `camera`: tracks, checks visibility and lifts
    /// every keypoint. `rng` feeds the noise (untouched when every noise source is off).
    pub fn observe<R: Rng + ?Sized>(
        &mut self,
        scene: &Scene,
        camera: &SimCamera,
        rng: &mut R,
    ) -> Result<()> {
        let num_links = scene.object().links.len();
        if let Some(kp) = self.keypoints.iter().find(|kp| kp.link >= num_links) {
            return Err(OrigamiError::invalid(format!(
                "tracker: a keypoint lies on link {} but the object {} has {num_links} links",
                kp.link,
                scene.object().name
            )));
        }
        self.link_poses.clear();
        self.link_poses
            .extend((0..num_links).map(|l| scene.object_link_pose(l)));
        if self.last_camera != Some(*camera.world_from_camera()) {
            self.forget_last_frame();
            self.last_camera = Some(*camera.world_from_camera());
        }
        self.unchanged.clear();
        for l in 0..num_links {
            let bits = scene.object_link_pose_bits(l);
            self.unchanged
                .push(self.last_pose_bits.get(l) == Some(&bits));
            if l < self.last_pose_bits.len() {
                self.last_pose_bits[l] = bits;
            } else {
                self.last_pose_bits.push(bits);
            }
        }
        self.last_pose_bits.truncate(num_links);
        let qp = camera.frame_rays_since(scene, &mut self.history);
        let k = *camera.intrinsics();
        let f = 0.5 * (k.fx + k.fy);
        let c = self.cfg;
        // Without noise a point of a link that kept its pose (the camera its) projects to
        // the same pixel, and its ray meets the same things unless a moved collider covers
        // that pixel now or did in the last frame: the last frame's answer stands, bit for
        // bit.
        let noise_free = c.pixel_noise_px == 0.0
            && c.drift_px == 0.0
            && c.dropout == 0.0
            && c.depth_noise_m == 0.0;
        for (i, kp) in self.keypoints.iter().enumerate() {
            if noise_free
                && self.reusable[i]
                && self.unchanged[kp.link]
                && !qp.moved_over(self.uv[i])
            {
                continue;
            }
            self.reusable[i] = noise_free;
            let world = self.link_poses[kp.link] * Point3::from(kp.local_m);
            if c.drift_px > 0.0 {
                for a in 0..2 {
                    self.drift[i][a] += c.drift_px * rng.sample::<f64, _>(StandardNormal);
                }
            }
            let mut offset = self.drift[i];
            if c.pixel_noise_px > 0.0 {
                for o in &mut offset {
                    *o += c.pixel_noise_px * rng.sample::<f64, _>(StandardNormal);
                }
            }
            let dropped = c.dropout > 0.0 && rng.random::<f64>() < c.dropout;
            let depth_noise = if c.depth_noise_m > 0.0 {
                c.depth_noise_m * rng.sample::<f64, _>(StandardNormal)
            } else {
                0.0
            };
            self.visible[i] = false;
            self.points[i] = [f64::NAN; 3];
            let Some(uv0) = camera.project_world(&world) else {
                self.uv[i] = [f64::NAN; 2];
                self.memos[i].clear();
                continue;
            };
            let uv = [uv0[0] + offset[0], uv0[1] + offset[1]];
            self.uv[i] = uv;
            if dropped || !k.contains(uv) {
                // A memo holds only the frame before: this one leaves none.
                self.memos[i].clear();
                continue;
            }
            // Seen only where the first thing on the ray is the point's own link.
            let Some(hit) = camera.cast_onto_memo(
                &qp,
                uv,
                SceneBody::Object(kp.link),
                self.unchanged[kp.link],
                &mut self.memos[i],
            ) else {
                continue;
            };
            let off_px = offset[0].hypot(offset[1]);
            let tol = c.visibility_tolerance_m + 2.0 * off_px * hit.depth_m / f;
            if hit.facing_cos < c.grazing_cos || (hit.point_world - world).norm() > tol {
                continue;
            }
            let z = ((hit.depth_m + depth_noise) / c.depth_quantum_m).round() * c.depth_quantum_m;
            if z <= 0.0 {
                continue;
            }
            self.points[i] = k.backproject(uv, z);
            self.visible[i] = true;
        }
        Ok(())
    }
}

/// Frames of lifted keypoints gathered into origami-core tracks (T x N), e.g. a demonstration.
#[derive(Clone, Debug, Default)]
pub struct TrackRecorder {
    num_points: usize,
    points: Vec<[f64; 3]>,
    visible: Vec<bool>,
    uv: Vec<[f64; 2]>,
}

impl TrackRecorder {
    /// An empty recording of `num_points` keypoints.
    pub fn new(num_points: usize) -> Self {
        Self {
            num_points,
            ..Self::default()
        }
    }

    /// Appends the tracker's last frame.
    pub fn push(&mut self, tracker: &Tracker) {
        self.points.extend_from_slice(tracker.points());
        self.visible.extend_from_slice(tracker.visible());
        self.uv.extend_from_slice(tracker.uv());
    }

    /// Frames recorded.
    pub fn num_frames(&self) -> usize {
        self.visible.len() / self.num_points.max(1)
    }

    /// The 3D tracks (camera frame, m).
    pub fn tracks(&self) -> Result<Tracks> {
        Tracks::new(
            self.num_frames(),
            self.num_points,
            self.points.clone(),
            self.visible.clone(),
        )
    }

    /// The 2D tracks (pixels, tracker visibility) as a point tracker would write them.
    pub fn tracks2d(&self) -> Result<origami_core::tracks2d::Tracks2d> {
        origami_core::tracks2d::Tracks2d::new(
            self.num_frames(),
            self.num_points,
            self.uv.clone(),
            self.visible.clone(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::quotas;

    #[test]
    fn quotas_sum_to_n_respect_minimum_and_capacity() {
        let q = quotas(&[500, 20, 8], 256, 12);
        assert_eq!(q.iter().sum::<usize>(), 256);
        assert!(q[1] >= 12 && q[2] == 8, "{q:?}");
        assert!(q.iter().zip([500, 20, 8]).all(|(a, b)| *a <= b));
        assert_eq!(quotas(&[100, 100], 50, 12), vec![25, 25]);
    }
}
