//! Tracker faults for robustness tests: identity swaps, slow drift, long occlusions.
//!
//! Faults act on the demonstration only (a tracker's errors accumulate along a video); the test
//! set's configurations are unrelated frames and are observed cleanly. `truth.json` keeps each
//! track's frame-0 link and position: the faults are what the estimator must survive.

use super::keypoints::Keypoint;
use super::observe::{BoxTable, FrameGeometry, SurfacePoint};
use crate::camera::Intrinsics;
use crate::error::{OrigamiError, Result};
use nalgebra::{Isometry3, Point3, Vector2};
use rand::RngExt;
use rand::seq::index;
use rand_chacha::ChaCha8Rng;

/// Shares of the tracks hit by each fault; all zero (no faults) by default.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FaultConfig {
    /// Share of tracks that jump, at a random frame, to a nearby point of another link and follow
    /// that point from then on.
    pub swap_fraction: f64,
    /// Share of tracks that slide across their link's surface.
    pub drift_fraction: f64,
    /// Sliding speed of drifting tracks (m per frame).
    pub drift_speed: f64,
    /// Share of tracks lost for one long run of 30% to 60% of the demo.
    pub long_occlusion_fraction: f64,
}

impl FaultConfig {
    /// Checks that the shares lie in [0, 1] and the speed is finite and not negative.
    pub fn validate(&self) -> Result<()> {
        for (key, v) in [
            ("swap_fraction", self.swap_fraction),
            ("drift_fraction", self.drift_fraction),
            ("long_occlusion_fraction", self.long_occlusion_fraction),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(OrigamiError::invalid(format!(
                    "fault {key} = {v}: a share must lie in [0, 1]"
                )));
            }
        }
        if !(self.drift_speed.is_finite() && self.drift_speed >= 0.0) {
            return Err(OrigamiError::invalid(format!(
                "fault drift_speed = {}: must be finite and >= 0",
                self.drift_speed
            )));
        }
        Ok(())
    }
}

/// One identity swap.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TrackSwap {
    /// The track that swaps.
    pub track: usize,
    /// The first frame at which it follows the other point.
    pub frame: usize,
    /// The keypoint it follows from then on.
    pub target: usize,
    /// That keypoint's link (never the track's own).
    pub target_link: usize,
}

/// One long occlusion: the track is invisible in frames `start..start + len`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LongOcclusion {
    /// The track.
    pub track: usize,
    /// First invisible frame.
    pub start: usize,
    /// Number of invisible frames.
    pub len: usize,
}

/// Which tracks the faults hit, so that tests and benchmarks can tell.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FaultReport {
    /// Identity swaps, by track.
    pub swaps: Vec<TrackSwap>,
    /// Tracks that drift.
    pub drifting: Vec<usize>,
    /// Long occlusions, by track.
    pub long_occlusions: Vec<LongOcclusion>,
}

/// A drifting track's slide over its face: in-face coordinates bounce between the face's edges.
#[derive(Clone, Debug)]
struct Drift {
    /// Pose of the box in its link's frame.
    box_pose: Isometry3<f64>,
    /// The two box axes spanning the face, their half-extents, start and velocity (m/frame).
    axes: [usize; 2],
    half: [f64; 2],
    start: Vector2<f64>,
    velocity: Vector2<f64>,
    /// The fixed coordinate on the face's normal axis.
    normal_axis: usize,
    normal_coord: f64,
}

impl Drift {
    fn new(kp: &Keypoint, table: &BoxTable, speed: f64, rng: &mut ChaCha8Rng) -> Self {
        let entry = &table.boxes[table.index(kp.link, kp.cuboid)];
        let p = entry.pose.inverse() * kp.local;
        let n = entry.pose.rotation.inverse() * kp.normal;
        let normal_axis = n.iamax();
        let axes = [(normal_axis + 1) % 3, (normal_axis + 2) % 3];
        let angle = rng.random_range(0.0..std::f64::consts::TAU);
        Self {
            box_pose: entry.pose,
            axes,
            half: [entry.half[axes[0]], entry.half[axes[1]]],
            start: Vector2::new(p[axes[0]], p[axes[1]]),
            velocity: speed * Vector2::new(angle.cos(), angle.sin()),
            normal_axis,
            normal_coord: p[normal_axis],
        }
    }

    /// Reflects `x` into [-h, h], as a point bouncing off the face's edges.
    fn fold(x: f64, h: f64) -> f64 {
        let y = (x + h).rem_euclid(4.0 * h);
        if y <= 2.0 * h { y - h } else { 3.0 * h - y }
    }

    /// Position in the link's frame at frame `t`.
    fn at(&self, t: usize) -> Point3<f64> {
        let s = self.start + self.velocity * t as f64;
        let mut p = Point3::origin();
        p[self.normal_axis] = self.normal_coord;
        p[self.axes[0]] = Self::fold(s.x, self.half[0]);
        p[self.axes[1]] = Self::fold(s.y, self.half[1]);
        self.box_pose * p
    }
}

/// Per-track plan of what each track follows at each frame.
#[derive(Clone, Debug)]
pub(crate) struct TrackPlan {
    swaps: Vec<Option<(usize, usize)>>,
    drifts: Vec<Option<Drift>>,
    occlusions: Vec<Option<(usize, usize)>>,
}

impl TrackPlan {
    /// Every track follows its own keypoint, always.
    pub fn clean(n: usize) -> Self {
        Self {
            swaps: vec![None; n],
            drifts: vec![None; n],
            occlusions: vec![None; n],
        }
    }

    /// The surface point track `i` follows at frame `t`.
    pub fn surface(
        &self,
        keypoints: &[Keypoint],
        table: &BoxTable,
        i: usize,
        t: usize,
    ) -> SurfacePoint {
        if let Some((frame, target)) = self.swaps[i]
            && t >= frame
        {
            return keypoints[target].surface(table);
        }
        let mut s = keypoints[i].surface(table);
        if let Some(d) = &self.drifts[i] {
            s.local = d.at(t);
        }
        s
    }

    /// Whether track `i` is inside its long occlusion at frame `t`.
    pub fn hidden(&self, i: usize, t: usize) -> bool {
        self.occlusions[i].is_some_and(|(start, len)| t >= start && t < start + len)
    }
}

/// `round(share * n)` distinct tracks at random.
fn pick(n: usize, share: f64, rng: &mut ChaCha8Rng) -> Vec<usize> {
    let count = ((share * n as f64).round() as usize).min(n);
    let mut v = index::sample(rng, n, count).into_vec();
    v.sort_unstable();
    v
}

/// The keypoint of another link nearest to track `i` in the image at frame `t`, preferring
/// points the camera sees then (a tracker jumps to what it sees).
fn swap_target(
    keypoints: &[Keypoint],
    table: &BoxTable,
    geom: &FrameGeometry,
    k: &Intrinsics,
    i: usize,
) -> Option<usize> {
    let pixel = |j: usize| {
        let (p, n) = geom.place(&keypoints[j].surface(table));
        let seen = geom.visible(
            &p,
            &n,
            table.index(keypoints[j].link, keypoints[j].cuboid),
            k,
        );
        (k.project(p.coords.into()), seen)
    };
    let (Some(me), _) = pixel(i) else { return None };
    let mut best: Option<(bool, f64, usize)> = None;
    for j in (0..keypoints.len()).filter(|&j| keypoints[j].link != keypoints[i].link) {
        let (Some(uv), seen) = pixel(j) else { continue };
        let d = (uv[0] - me[0]).hypot(uv[1] - me[1]);
        // Seen points first, then the nearest.
        if best.is_none_or(|(bs, bd, _)| (seen && !bs) || (seen == bs && d < bd)) {
            best = Some((seen, d, j));
        }
    }
    best.map(|(_, _, j)| j)
}

/// Draws the faults of `cfg` over a demo with camera-frame link poses `poses[t][link]`.
pub(crate) fn plan_faults(
    cfg: &FaultConfig,
    keypoints: &[Keypoint],
    table: &BoxTable,
    poses: &[Vec<Isometry3<f64>>],
    k: &Intrinsics,
    rng: &mut ChaCha8Rng,
) -> (TrackPlan, FaultReport) {
    let (n, t_len) = (keypoints.len(), poses.len());
    let mut plan = TrackPlan::clean(n);
    let mut report = FaultReport::default();
    for i in pick(n, cfg.swap_fraction, rng) {
        // Swaps happen in the middle three fifths, so both identities are seen for a while.
        let frame = rng.random_range(t_len / 5..(4 * t_len / 5).max(t_len / 5 + 1));
        let geom = FrameGeometry::new(table, &poses[frame]);
        if let Some(target) = swap_target(keypoints, table, &geom, k, i) {
            plan.swaps[i] = Some((frame, target));
            report.swaps.push(TrackSwap {
                track: i,
                frame,
                target,
                target_link: keypoints[target].link,
            });
        }
    }
    if cfg.drift_speed > 0.0 {
        for i in pick(n, cfg.drift_fraction, rng) {
            plan.drifts[i] = Some(Drift::new(&keypoints[i], table, cfg.drift_speed, rng));
            report.drifting.push(i);
        }
    }
    for i in pick(n, cfg.long_occlusion_fraction, rng) {
        let len = ((rng.random_range(0.3..0.6) * t_len as f64).round() as usize)
            .clamp(1, t_len.saturating_sub(1).max(1));
        // Never at frame 0, the tracker's query frame.
        let start = rng.random_range(1..=(t_len - len).max(1));
        plan.occlusions[i] = Some((start, len));
        report.long_occlusions.push(LongOcclusion {
            track: i,
            start,
            len,
        });
    }
    (plan, report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;
    use rand::SeedableRng;

    #[test]
    fn fold_bounces_between_edges() {
        let h = 0.01;
        for (x, want) in [
            (0.0, 0.0),
            (0.005, 0.005),
            (0.012, 0.008),
            (0.03, -0.01),
            (-0.012, -0.008),
            (0.04, 0.0),
        ] {
            assert!(
                (Drift::fold(x, h) - want).abs() < 1e-12,
                "fold({x}) = {}",
                Drift::fold(x, h)
            );
        }
    }

    #[test]
    fn drift_stays_on_its_face_and_moves_at_speed() {
        let m = crate::synth::MechanismKind::Ruler.mechanism();
        let table = BoxTable::new(&m);
        let kp = Keypoint {
            link: 1,
            cuboid: 0,
            local: Point3::new(0.1, 0.0, 0.004),
            normal: Vector3::z(),
        };
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let d = Drift::new(&kp, &table, 0.0001, &mut rng);
        assert!((d.at(0) - kp.local).norm() < 1e-12);
        assert!(((d.at(10) - kp.local).norm() - 0.001).abs() < 1e-9);
        for t in 0..2000 {
            let p = d.at(t);
            assert!(
                (p.z - 0.004).abs() < 1e-12
                    && p.y.abs() <= 0.008 + 1e-12
                    && (-0.008..=0.208).contains(&p.x)
            );
        }
    }

    #[test]
    fn config_validation() {
        FaultConfig::default().validate().unwrap();
        assert!(
            FaultConfig {
                swap_fraction: 1.5,
                ..Default::default()
            }
            .validate()
            .is_err()
        );
        assert!(
            FaultConfig {
                drift_speed: f64::NAN,
                ..Default::default()
            }
            .validate()
            .is_err()
        );
    }
}
