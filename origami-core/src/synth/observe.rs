//! What a depth camera and a point tracker report: visibility (back-facing, occluded by a box,
//! outside the image, dropped out in bursts) and noise (pixel jitter, depth noise, 1 mm
//! quantisation, back-projection).

use super::faults::TrackPlan;
use super::keypoints::Keypoint;
use super::mechanism::{Mechanism, slab};
use crate::camera::Intrinsics;
use crate::error::{OrigamiError, Result};
use crate::tracks::Tracks;
use nalgebra::{Isometry3, Point3, Vector3};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use std::fmt;
use std::str::FromStr;

/// A face is tracked only while the cosine between its normal and the direction to the camera
/// exceeds this (faces within about 1 degree of edge-on are lost, as a real tracker loses them).
pub const GRAZING_COS: f64 = 0.02;
/// Mean length of a dropout burst (frames), unless a [`NoiseConfig`] says otherwise.
pub const MEAN_BURST_FRAMES: f64 = 4.0;

/// Sensor and tracker noise of the observations.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NoiseConfig {
    /// Standard deviation of the Gaussian jitter added to u and v (pixels).
    pub sigma_px: f64,
    /// Standard deviation of the Gaussian depth noise (m).
    pub sigma_z: f64,
    /// Stationary share of frames in which a track is dropped out, in [0, 1).
    pub dropout: f64,
    /// Mean length of a dropout burst (frames, >= 1).
    pub mean_burst: f64,
    /// Round depth to the camera's depth unit ([`Intrinsics::depth_scale`], 1 mm).
    pub quantize_depth: bool,
}

impl Default for NoiseConfig {
    /// 0.5 px jitter, 1 mm depth noise, 1 mm quantisation, 5% dropout in bursts of 4 frames.
    fn default() -> Self {
        Self {
            sigma_px: 0.5,
            sigma_z: 0.001,
            dropout: 0.05,
            mean_burst: MEAN_BURST_FRAMES,
            quantize_depth: true,
        }
    }
}

impl NoiseConfig {
    /// Harder conditions: 1.5 px jitter, 2 mm depth noise, 15% dropout.
    pub fn hard() -> Self {
        Self {
            sigma_px: 1.5,
            sigma_z: 0.002,
            dropout: 0.15,
            ..Self::default()
        }
    }

    /// Exact points: no jitter, no depth noise or quantisation, no dropout. Points are still
    /// invisible when back-facing, occluded or outside the image.
    pub fn none() -> Self {
        Self {
            sigma_px: 0.0,
            sigma_z: 0.0,
            dropout: 0.0,
            mean_burst: MEAN_BURST_FRAMES,
            quantize_depth: false,
        }
    }

    /// Checks that the numbers are usable.
    pub fn validate(&self) -> Result<()> {
        let checks = [
            (
                "sigma_px",
                self.sigma_px,
                self.sigma_px >= 0.0,
                "finite and >= 0",
            ),
            (
                "sigma_z",
                self.sigma_z,
                self.sigma_z >= 0.0,
                "finite and >= 0",
            ),
            (
                "dropout",
                self.dropout,
                (0.0..1.0).contains(&self.dropout),
                "in [0, 1)",
            ),
            (
                "mean_burst",
                self.mean_burst,
                self.mean_burst >= 1.0,
                "finite and >= 1",
            ),
        ];
        if let Some((key, v, _, want)) = checks.iter().find(|c| !(c.1.is_finite() && c.2)) {
            return Err(OrigamiError::invalid(format!(
                "noise {key} = {v}: must be {want}"
            )));
        }
        if self.dropout_transitions().0 > 1.0 {
            return Err(OrigamiError::invalid(format!(
                "dropout {} is too high for bursts of {} frames on average",
                self.dropout, self.mean_burst
            )));
        }
        Ok(())
    }

    /// Per-frame probabilities (visible -> dropped, dropped -> visible) of the two-state chain.
    ///
    /// Leaving a burst with probability b = 1 / mean_burst makes bursts geometric with that mean;
    /// entering one with a = p b / (1 - p) makes the stationary dropped share a / (a + b) = p.
    pub fn dropout_transitions(&self) -> (f64, f64) {
        let b = 1.0 / self.mean_burst;
        (self.dropout * b / (1.0 - self.dropout), b)
    }

    /// The observed position of a true camera-frame point: project, jitter (u, v), add depth
    /// noise, quantise depth, back-project. `None` when the point is behind the camera.
    pub fn observe_point(
        &self,
        p: &Point3<f64>,
        k: &Intrinsics,
        rng: &mut ChaCha8Rng,
    ) -> Option<[f64; 3]> {
        let [u, v] = k.project(p.coords.into())?;
        if self.sigma_px == 0.0 && self.sigma_z == 0.0 && !self.quantize_depth {
            return Some(p.coords.into());
        }
        let mut gauss = |s: f64| {
            if s > 0.0 {
                s * rng.sample::<f64, _>(StandardNormal)
            } else {
                0.0
            }
        };
        let uv = [u + gauss(self.sigma_px), v + gauss(self.sigma_px)];
        let mut z = p.z + gauss(self.sigma_z);
        if self.quantize_depth {
            z = (z / k.depth_scale).round() * k.depth_scale;
        }
        // A depth sensor reports no depth (0) at or behind the camera: no point then.
        (z > 0.0).then(|| k.backproject(uv, z))
    }
}

/// A named noise preset, as command lines take it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum NoiseLevel {
    /// [`NoiseConfig::none`].
    None,
    /// [`NoiseConfig::default`].
    Default,
    /// [`NoiseConfig::hard`].
    Hard,
}

impl NoiseLevel {
    /// The preset's noise.
    pub fn config(self) -> NoiseConfig {
        match self {
            Self::None => NoiseConfig::none(),
            Self::Default => NoiseConfig::default(),
            Self::Hard => NoiseConfig::hard(),
        }
    }

    fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Default => "default",
            Self::Hard => "hard",
        }
    }
}

impl fmt::Display for NoiseLevel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for NoiseLevel {
    type Err = OrigamiError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        [Self::None, Self::Default, Self::Hard]
            .into_iter()
            .find(|l| l.name() == s.trim().to_ascii_lowercase())
            .ok_or_else(|| {
                OrigamiError::invalid(format!(
                    "unknown noise level {s:?}: expected default, hard or none"
                ))
            })
    }
}

/// One box of the mechanism with the link it belongs to.
#[derive(Clone, Debug)]
pub(crate) struct BoxEntry {
    pub link: usize,
    /// Pose of the box in its link's frame.
    pub pose: Isometry3<f64>,
    pub half: Vector3<f64>,
}

/// All boxes of a mechanism in one list, so that occlusion tests run over one flat array.
#[derive(Clone, Debug)]
pub(crate) struct BoxTable {
    pub boxes: Vec<BoxEntry>,
    offsets: Vec<usize>,
}

impl BoxTable {
    pub fn new(mech: &Mechanism) -> Self {
        let mut boxes = Vec::new();
        let mut offsets = Vec::with_capacity(mech.num_links());
        for (l, link) in mech.links.iter().enumerate() {
            offsets.push(boxes.len());
            boxes.extend(link.boxes.iter().map(|b| BoxEntry {
                link: l,
                pose: b.pose,
                half: b.half_extents,
            }));
        }
        Self { boxes, offsets }
    }

    /// Flat index of box `cuboid` of link `link`.
    pub fn index(&self, link: usize, cuboid: usize) -> usize {
        self.offsets[link] + cuboid
    }

    /// Position of box `index` within its link's boxes.
    pub fn local_index(&self, index: usize) -> usize {
        index - self.offsets[self.boxes[index].link]
    }
}

/// A point on a box's surface: which box, and where (in its link's frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct SurfacePoint {
    pub link: usize,
    /// Flat box index ([`BoxTable`]).
    pub cuboid: usize,
    pub local: Point3<f64>,
    pub normal: Vector3<f64>,
}

/// The first box surface a camera ray meets.
#[derive(Clone, Copy, Debug)]
pub(crate) struct RayHit {
    pub cuboid: usize,
    /// Hit point in the camera frame.
    pub point: Point3<f64>,
    /// Outward normal of the face hit, camera frame.
    pub normal: Vector3<f64>,
}

/// The mechanism's boxes at one frame, ready for visibility tests.
pub(crate) struct FrameGeometry<'a> {
    table: &'a BoxTable,
    /// Link poses, link frame -> camera frame.
    pub link_poses: &'a [Isometry3<f64>],
    /// Camera frame -> box frame, per flat box index.
    box_from_camera: Vec<Isometry3<f64>>,
}

impl<'a> FrameGeometry<'a> {
    pub fn new(table: &'a BoxTable, link_poses: &'a [Isometry3<f64>]) -> Self {
        let box_from_camera = table
            .boxes
            .iter()
            .map(|b| (link_poses[b.link] * b.pose).inverse())
            .collect();
        Self {
            table,
            link_poses,
            box_from_camera,
        }
    }

    /// A surface point's position and normal in the camera frame.
    pub fn place(&self, s: &SurfacePoint) -> (Point3<f64>, Vector3<f64>) {
        let pose = &self.link_poses[s.link];
        (pose * s.local, pose.rotation * s.normal)
    }

    /// Whether no box but `own` (the one the point lies on, convex, so covered by the facing
    /// test) cuts the segment from the camera centre to `p`.
    fn unoccluded(&self, p: &Point3<f64>, own: usize) -> bool {
        // Stop a micrometre short of the point so that boxes merely touching it do not count.
        let t_max = 1.0 - 1e-6 / p.coords.norm();
        self.box_from_camera
            .iter()
            .zip(&self.table.boxes)
            .enumerate()
            .all(|(b, (inv, entry))| {
                if b == own {
                    return true;
                }
                let d = inv.rotation * p.coords;
                slab(&inv.translation.vector, &d, &entry.half)
                    .is_none_or(|h| h.t_enter >= t_max || h.t_exit <= 0.0)
            })
    }

    /// Whether the camera sees point `p` with normal `n` on box `own`: facing the camera, inside
    /// the image and not hidden behind another box.
    pub fn visible(&self, p: &Point3<f64>, n: &Vector3<f64>, own: usize, k: &Intrinsics) -> bool {
        let dist = p.coords.norm();
        if dist <= 0.0 || -n.dot(&p.coords) / dist <= GRAZING_COS {
            return false;
        }
        match k.project(p.coords.into()) {
            Some(uv) if k.contains(uv) => self.unoccluded(p, own),
            _ => false,
        }
    }

    /// The first box surface along the ray from the camera centre in direction `dir`.
    pub fn cast(&self, dir: &Vector3<f64>) -> Option<RayHit> {
        let mut best: Option<(f64, usize, usize, f64)> = None;
        for (b, (inv, entry)) in self
            .box_from_camera
            .iter()
            .zip(&self.table.boxes)
            .enumerate()
        {
            let d = inv.rotation * dir;
            if let Some(h) = slab(&inv.translation.vector, &d, &entry.half)
                && h.t_enter > 0.0
                && best.is_none_or(|(t, ..)| h.t_enter < t)
            {
                best = Some((h.t_enter, b, h.axis, h.sign));
            }
        }
        let (t, b, axis, sign) = best?;
        let mut local_n = Vector3::zeros();
        local_n[axis] = sign;
        let inv = &self.box_from_camera[b];
        Some(RayHit {
            cuboid: b,
            point: Point3::from(t * dir),
            normal: inv.rotation.inverse() * local_n,
        })
    }
}

/// How dropouts are drawn over a sequence.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Dropout {
    /// The two-state Markov chain over consecutive frames; every track is visible at frame 0,
    /// the tracker's query frame.
    Bursts,
    /// Independent frames (the test set's unrelated configurations): each point dropped with
    /// the stationary probability.
    Independent,
}

/// Everything fixed while observing a sequence: the boxes, the keypoints, the noise, the camera.
pub(crate) struct Observer<'a> {
    pub table: &'a BoxTable,
    pub keypoints: &'a [Keypoint],
    pub noise: &'a NoiseConfig,
    pub intrinsics: &'a Intrinsics,
}

impl Observer<'_> {
    /// Observes the keypoints over a sequence of link poses (`poses[t][link]`, camera frame);
    /// invisible entries are NaN.
    pub fn sequence(
        &self,
        poses: &[Vec<Isometry3<f64>>],
        plan: &TrackPlan,
        dropout: Dropout,
        rng: &mut ChaCha8Rng,
    ) -> Result<Tracks> {
        let (n, k, noise) = (self.keypoints.len(), self.intrinsics, self.noise);
        let mut points = Vec::with_capacity(poses.len() * n);
        let mut visible = Vec::with_capacity(poses.len() * n);
        let (to_dropped, to_visible) = noise.dropout_transitions();
        let mut dropped = vec![false; n];
        for (t, frame_poses) in poses.iter().enumerate() {
            let geom = FrameGeometry::new(self.table, frame_poses);
            for (i, gone) in dropped.iter_mut().enumerate() {
                *gone = match dropout {
                    Dropout::Bursts if t == 0 => false,
                    Dropout::Bursts if *gone => !rng.random_bool(to_visible),
                    Dropout::Bursts => to_dropped > 0.0 && rng.random_bool(to_dropped),
                    Dropout::Independent => noise.dropout > 0.0 && rng.random_bool(noise.dropout),
                };
                let s = plan.surface(self.keypoints, self.table, i, t);
                let (p, nrm) = geom.place(&s);
                let seen = !*gone && !plan.hidden(i, t) && geom.visible(&p, &nrm, s.cuboid, k);
                let obs = if seen {
                    noise.observe_point(&p, k, rng)
                } else {
                    None
                };
                visible.push(obs.is_some());
                points.push(obs.unwrap_or([f64::NAN; 3]));
            }
        }
        Tracks::new(poses.len(), n, points, visible)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::mechanism::{Cuboid, LinkGeometry};
    use rand::SeedableRng;

    #[test]
    fn presets_parse_and_validate() {
        assert_eq!(
            "hard".parse::<NoiseLevel>().unwrap().config(),
            NoiseConfig::hard()
        );
        assert_eq!(
            "Default".parse::<NoiseLevel>().unwrap(),
            NoiseLevel::Default
        );
        assert_eq!(
            NoiseLevel::None.to_string().parse::<NoiseLevel>().unwrap(),
            NoiseLevel::None
        );
        assert!("loud".parse::<NoiseLevel>().unwrap_err().is_bad_input());
        for c in [
            NoiseConfig::default(),
            NoiseConfig::hard(),
            NoiseConfig::none(),
        ] {
            c.validate().unwrap();
        }
        let d = NoiseConfig::default();
        assert_eq!((d.sigma_px, d.sigma_z, d.dropout), (0.5, 0.001, 0.05));
        let h = NoiseConfig::hard();
        assert_eq!((h.sigma_px, h.sigma_z, h.dropout), (1.5, 0.002, 0.15));
        assert!(NoiseConfig { dropout: 1.0, ..d }.validate().is_err());
        assert!(
            NoiseConfig {
                dropout: 0.9,
                mean_burst: 1.0,
                ..d
            }
            .validate()
            .is_err()
        );
        assert!(
            NoiseConfig {
                sigma_px: -1.0,
                ..d
            }
            .validate()
            .is_err()
        );
    }

    #[test]
    fn chain_has_the_stationary_share_and_burst_length() {
        let c = NoiseConfig::default();
        let (a, b) = c.dropout_transitions();
        assert!(
            (a / (a + b) - c.dropout).abs() < 1e-12 && (1.0 / b - MEAN_BURST_FRAMES).abs() < 1e-12
        );
    }

    #[test]
    fn quantised_depth_is_a_multiple_of_the_depth_unit() {
        let k = Intrinsics::default_256();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let p = Point3::new(0.03, -0.02, 0.5004);
        let q = NoiseConfig {
            sigma_px: 0.0,
            sigma_z: 0.0,
            ..NoiseConfig::default()
        }
        .observe_point(&p, &k, &mut rng);
        let q = q.unwrap();
        assert!((q[2] - 0.5).abs() < 1e-12);
        // Same pixel: the point slides along its ray to the quantised depth.
        let uv = k.project(q).unwrap();
        let uv0 = k.project(p.coords.into()).unwrap();
        assert!((uv[0] - uv0[0]).abs() < 1e-9 && (uv[1] - uv0[1]).abs() < 1e-9);
        assert_eq!(
            NoiseConfig::none().observe_point(&p, &k, &mut rng),
            Some(p.coords.into())
        );
    }

    fn two_boxes() -> (Mechanism, Vec<Isometry3<f64>>) {
        // A big box 1 m ahead and a small one half-way, both straight ahead of the camera.
        let m = Mechanism {
            links: vec![
                LinkGeometry::new("far", vec![Cuboid::new([0.0, 0.0, 1.0], [0.2, 0.2, 0.01])]),
                LinkGeometry::new(
                    "near",
                    vec![Cuboid::new([0.0, 0.0, 0.5], [0.02, 0.02, 0.01])],
                ),
            ],
            joints: vec![crate::synth::JointSpec::prismatic(
                0,
                1,
                [0.0; 3],
                [1.0, 0.0, 0.0],
                [0.0, 1.0],
            )],
            root: 0,
        };
        (m, vec![Isometry3::identity(); 2])
    }

    #[test]
    fn occlusion_back_faces_and_ray_casting() {
        let (m, poses) = two_boxes();
        let table = BoxTable::new(&m);
        let g = FrameGeometry::new(&table, &poses);
        let k = Intrinsics::default_256();
        let front = Vector3::new(0.0, 0.0, -1.0);
        // The far box's front face centre is behind the near box; a point off to the side is not.
        assert!(!g.visible(&Point3::new(0.0, 0.0, 0.99), &front, 0, &k));
        assert!(g.visible(&Point3::new(0.1, 0.0, 0.99), &front, 0, &k));
        // Back-facing: the far box's back face.
        assert!(!g.visible(&Point3::new(0.1, 0.0, 1.01), &-front, 0, &k));
        // Outside the image: far to the side.
        assert!(!g.visible(&Point3::new(5.0, 0.0, 0.99), &front, 0, &k));
        let hit = g.cast(&Vector3::new(0.0, 0.0, 1.0)).unwrap();
        assert_eq!(hit.cuboid, 1);
        assert!((hit.point.z - 0.49).abs() < 1e-12 && (hit.normal - front).norm() < 1e-12);
        let hit = g.cast(&Vector3::new(0.1, 0.0, 1.0)).unwrap();
        assert_eq!(hit.cuboid, 0);
        assert!(g.cast(&Vector3::new(1.0, 0.0, 1.0)).is_none());
    }
}
