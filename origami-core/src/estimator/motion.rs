//! Per-link rigid motion over the demonstration: denoised reference shapes, per-frame poses by
//! RANSAC Kabsch, reassignment of keypoints to the motion that explains them, and the rigidity
//! test of the relative motion of two clusters (used to merge over-segmented links).

use super::rigid::{Pose, RansacConfig, kabsch_ransac, log_so3};
use crate::tracks::Tracks;
use nalgebra::{Matrix3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// RMS residual below which a keypoint is never marked as a mistracked outlier (m).
pub const OUTLIER_FLOOR_M: f64 = 0.002;

/// The motion of one cluster of keypoints over the demonstration.
#[derive(Clone, Debug)]
pub struct LinkMotion {
    /// Keypoint indices of the cluster.
    pub members: Vec<usize>,
    /// Reference position of each member (camera frame at the reference frame), denoised.
    pub reference: Vec<Vector3<f64>>,
    /// Whether member k's reference position was estimated: it was seen in some frame where
    /// the link's pose is known. Those never aligned sit at the centroid and carry no
    /// information (they count in neither the centroid nor the size).
    pub aligned: Vec<bool>,
    /// Pose per frame mapping reference coordinates to the camera frame; None where unseen.
    pub poses: Vec<Option<Pose>>,
    /// Centroid of `reference`.
    pub centroid: Vector3<f64>,
    /// RMS distance of the reference points from their centroid (m): the link's size.
    pub size_m: f64,
}

impl LinkMotion {
    /// Inertia-like tensor of the reference points about their centroid,
    /// Σ (|d|² I - d dᵀ): a Kabsch rotation estimate has covariance σ² times its inverse (in
    /// the link's reference coordinates), so thin links are uncertain about their long axis.
    pub fn rotation_information(&self) -> Matrix3<f64> {
        rotation_information(self.reference.iter(), &self.centroid)
    }

    /// Centroid of the link in the camera frame at frame t, where its pose is known.
    pub fn centroid_at(&self, t: usize) -> Option<Vector3<f64>> {
        self.poses[t].map(|p| p.apply(&self.centroid))
    }
}

/// Settings of the motion stage.
#[derive(Clone, Copy, Debug)]
pub struct MotionConfig {
    /// Frame whose camera coordinates the reference shapes are expressed in.
    pub reference_frame: usize,
    /// RANSAC inlier threshold (m).
    pub ransac: RansacConfig,
    /// Rounds of pose / reference-shape alternation (generalised Procrustes).
    pub rounds: usize,
    /// Seed of the RANSAC samples.
    pub seed: u64,
    /// Half width (frames) of the local fit that re-anchors each reference shape at the
    /// reference frame; 0 keeps the single-frame anchor.
    pub anchor_half_window: usize,
}

#[inline]
fn v3(p: [f64; 3]) -> Vector3<f64> {
    Vector3::new(p[0], p[1], p[2])
}

/// Estimates the motion of every cluster in `clusters` (lists of keypoint indices).
pub fn link_motions(
    tracks: &Tracks,
    clusters: &[Vec<usize>],
    cfg: &MotionConfig,
) -> Vec<LinkMotion> {
    clusters
        .par_iter()
        .enumerate()
        .map(|(l, members)| {
            link_motion(
                tracks,
                members,
                cfg,
                cfg.seed ^ (l as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
            )
        })
        .collect()
}

/// The anchor frame of a cluster, whose observed positions start the reference shape: the
/// reference frame when enough of it is seen there, else the frame where most of it is seen
/// (the shape is moved to the reference frame's coordinates at the end).
fn anchor_frame(tracks: &Tracks, members: &[usize], preferred: usize) -> usize {
    let seen = |t: usize| members.iter().filter(|&&i| tracks.is_visible(t, i)).count();
    if seen(preferred) >= 3.max(members.len() / 2) {
        return preferred;
    }
    (0..tracks.num_frames())
        .max_by_key(|&t| (seen(t), std::cmp::Reverse(t)))
        .unwrap_or(preferred)
}

/// (reference, observed) pairs of the members visible at frame `t` that have a reference.
fn gather(
    tracks: &Tracks,
    members: &[usize],
    reference: &[Option<Vector3<f64>>],
    t: usize,
    xs: &mut Vec<Vector3<f64>>,
    ys: &mut Vec<Vector3<f64>>,
) {
    xs.clear();
    ys.clear();
    for (&i, x) in members.iter().zip(reference) {
        if let (true, Some(x)) = (tracks.is_visible(t, i), x) {
            xs.push(*x);
            ys.push(v3(tracks.point(t, i)));
        }
    }
}

fn link_motion(tracks: &Tracks, members: &[usize], cfg: &MotionConfig, seed: u64) -> LinkMotion {
    let nt = tracks.num_frames();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let anchor = anchor_frame(tracks, members, cfg.reference_frame);
    // Initial reference: positions at the anchor frame; members unseen there get theirs from
    // the first alignment round below.
    let mut reference: Vec<Option<Vector3<f64>>> = members
        .iter()
        .map(|&i| {
            tracks
                .is_visible(anchor, i)
                .then(|| v3(tracks.point(anchor, i)))
        })
        .collect();
    let mut poses = vec![None; nt];
    let (mut xs, mut ys, mut mask) = (Vec::new(), Vec::new(), Vec::new());
    let (mut mapped, mut scratch) = (Vec::new(), Vec::new());
    for _round in 0..cfg.rounds.max(1) {
        for (t, pose) in poses.iter_mut().enumerate() {
            gather(tracks, members, &reference, t, &mut xs, &mut ys);
            *pose = kabsch_ransac(&xs, &ys, &cfg.ransac, &mut rng, &mut mask);
        }
        // Reference update: average every member's position mapped back through the poses,
        // skipping frames where it is far from its current estimate (mistracked there, or on
        // another part while a cluster is still mixed: the anchor frame's position is then the
        // right reference). Where the median of the mapped positions gathers most frames and
        // three times as many, the estimate was the mistracked one (a point wrong at the anchor
        // frame kept its wrong position, every good frame failing the gate), so that centre
        // serves instead; likewise for members unseen at the anchor frame.
        let thr2 = (2.0 * cfg.ransac.inlier_threshold_m).powi(2);
        let mut next: Vec<Option<Vector3<f64>>> = Vec::with_capacity(members.len());
        for (k, &i) in members.iter().enumerate() {
            mapped.clear();
            for (t, pose) in poses.iter().enumerate() {
                if let (true, Some(p)) = (tracks.is_visible(t, i), pose) {
                    mapped.push(p.apply_inverse(&v3(tracks.point(t, i))));
                }
            }
            if mapped.is_empty() {
                next.push(reference[k]);
                continue;
            }
            let mut median = || {
                Vector3::from_fn(|a, _| {
                    scratch.clear();
                    scratch.extend(mapped.iter().map(|x| x[a]));
                    let mid = scratch.len() / 2;
                    *scratch.select_nth_unstable_by(mid, f64::total_cmp).1
                })
            };
            let near = |c: &Vector3<f64>| {
                mapped
                    .iter()
                    .filter(|x| (*x - c).norm_squared() < thr2)
                    .fold((Vector3::zeros(), 0usize), |(s, n), x| (s + x, n + 1))
            };
            let (sum, n) = match reference[k] {
                // The median can only win where the current estimate gathers under a third
                // of the frames: elsewhere (nearly always) it is not computed.
                Some(r) => {
                    let at_current = near(&r);
                    if 3 * at_current.1 < mapped.len() {
                        let at_median = near(&median());
                        let consensus =
                            2 * at_median.1 > mapped.len() && at_median.1 > 3 * at_current.1;
                        if consensus { at_median } else { at_current }
                    } else {
                        at_current
                    }
                }
                None => near(&median()),
            };
            next.push(if n > 0 {
                Some(sum / n as f64)
            } else {
                reference[k].or_else(|| Some(median()))
            });
        }
        // Re-anchor: the averaged shape is expressed in the anchor frame's coordinates again,
        // by a fit that points mistracked there do not tilt.
        gather(tracks, members, &next, anchor, &mut xs, &mut ys);
        if let Some(a) = kabsch_ransac(&xs, &ys, &cfg.ransac, &mut rng, &mut mask) {
            for x in next.iter_mut().flatten() {
                *x = a.apply(x);
            }
        }
        reference = next;
    }
    for (t, pose) in poses.iter_mut().enumerate() {
        gather(tracks, members, &reference, t, &mut xs, &mut ys);
        *pose = kabsch_ransac(&xs, &ys, &cfg.ransac, &mut rng, &mut mask);
    }
    let aligned: Vec<bool> = reference.iter().map(Option::is_some).collect();
    let mut reference: Vec<Vector3<f64>> = {
        let c = centroid_of(reference.iter().flatten());
        reference.into_iter().map(|x| x.unwrap_or(c)).collect()
    };
    if anchor != cfg.reference_frame {
        // The shape was built in the anchor frame's coordinates; every link's must be in the
        // reference frame's, or the relative pose of two links at the reference frame is not
        // the identity (q = 0 there) and the model's reference points mix two configurations.
        let c = centroid_of(reference.iter().zip(&aligned).filter(|a| *a.1).map(|a| a.0));
        if let Some(p0) = pose_at(&poses, cfg.reference_frame, &c) {
            for x in reference.iter_mut() {
                *x = p0.apply(x);
            }
            let inv = p0.inverse();
            for p in poses.iter_mut().flatten() {
                *p = p.compose(&inv);
            }
        }
    }
    reanchor_smoothed(
        &mut reference,
        &mut poses,
        cfg.reference_frame,
        cfg.anchor_half_window,
    );
    let used: Vec<&Vector3<f64>> = reference
        .iter()
        .zip(&aligned)
        .filter(|a| *a.1)
        .map(|a| a.0)
        .collect();
    let centroid = centroid_of(used.iter().copied());
    let size_m = (used
        .iter()
        .map(|x| (*x - centroid).norm_squared())
        .sum::<f64>()
        / used.len().max(1) as f64)
        .sqrt();
    LinkMotion {
        members: members.to_vec(),
        reference,
        aligned,
        poses,
        centroid,
        size_m,
    }
}

/// Σ (|d|² I - d dᵀ) over the offsets d of `points` from `centroid`: the information of a
/// Kabsch rotation estimate from them, σ⁻² times (see [`LinkMotion::rotation_information`]).
pub(crate) fn rotation_information<'a>(
    points: impl Iterator<Item = &'a Vector3<f64>>,
    centroid: &Vector3<f64>,
) -> Matrix3<f64> {
    points
        .map(|x| {
            let d = x - centroid;
            Matrix3::identity() * d.norm_squared() - d * d.transpose()
        })
        .sum()
}

/// Mean of the points; the origin for none.
fn centroid_of<'a>(xs: impl Iterator<Item = &'a Vector3<f64>>) -> Vector3<f64> {
    let (sum, n) = xs.fold((Vector3::zeros(), 0usize), |(s, n), x| (s + x, n + 1));
    sum / n.max(1) as f64
}

/// The link's pose at frame `t`: the estimated one, else interpolated between the nearest
/// frames with a pose on either side (the rotation along the geodesic, `centroid` on a
/// straight line), else the nearest one's; None for a link with no pose at all.
fn pose_at(poses: &[Option<Pose>], t: usize, centroid: &Vector3<f64>) -> Option<Pose> {
    if let Some(p) = poses.get(t).copied().flatten() {
        return Some(p);
    }
    let before = (0..t.min(poses.len())).rev().find(|&k| poses[k].is_some());
    let after = (t + 1..poses.len()).find(|&k| poses[k].is_some());
    match (before, after) {
        (Some(a), Some(b)) => {
            let (pa, pb) = (poses[a]?, poses[b]?);
            let s = (t - a) as f64 / (b - a) as f64;
            let r = super::rigid::exp_so3(&(log_so3(&(pb.r * pa.r.transpose())) * s)) * pa.r;
            let c = pa.apply(centroid) * (1.0 - s) + pb.apply(centroid) * s;
            Some(Pose {
                r,
                t: c - r * centroid,
            })
        }
        (Some(k), None) | (None, Some(k)) => poses[k],
        (None, None) => None,
    }
}

/// Re-expresses a link's reference shape in the camera frame of `t0` as estimated by a local
/// quadratic fit of its pose trajectory over `t0 ± half_window` frames, instead of the single
/// frame t0's pose. A thin link's orientation from one frame is uncertain (about a degree about
/// its long axis at default noise); the reported axes live in the parent's frame at t0, so
/// this single-frame error would tilt them. Poses are updated so that they still map the
/// (moved) reference shape to the observations.
fn reanchor_smoothed(
    reference: &mut [Vector3<f64>],
    poses: &mut [Option<Pose>],
    t0: usize,
    half_window: usize,
) {
    let Some(p0) = poses.get(t0).copied().flatten() else {
        return;
    };
    if half_window == 0 || reference.is_empty() {
        return;
    }
    let centroid = reference.iter().sum::<Vector3<f64>>() / reference.len() as f64;
    let lo = t0.saturating_sub(half_window);
    let hi = (t0 + half_window + 1).min(poses.len());
    // Least squares for w(t) = c0 + c1 s + c2 s^2 + c3 s^3 (s = t - t0, scaled), for the
    // rotation-vector components; a cubic follows the
    // minimum-jerk-like start and stop of hand motion through t0 without biasing c0.
    let mut ata = nalgebra::Matrix4::<f64>::zeros();
    let mut atb_w = nalgebra::Matrix4x3::<f64>::zeros();
    let mut count = 0;
    let scale = 1.0 / half_window as f64;
    for (t, pose) in poses.iter().enumerate().take(hi).skip(lo) {
        let Some(p) = pose else { continue };
        let s = (t as f64 - t0 as f64) * scale;
        let basis = nalgebra::Vector4::new(1.0, s, s * s, s * s * s);
        let w = log_so3(&(p.r * p0.r.transpose()));
        ata += basis * basis.transpose();
        atb_w += basis * w.transpose();
        count += 1;
    }
    if count < 9 {
        return;
    }
    let Some(inv) = ata.try_inverse() else { return };
    let w0: Vector3<f64> = (inv * atb_w).row(0).transpose();
    // The centroid at t0 is already precise (an average over the link's points); only the
    // orientation benefits from the neighbouring frames.
    let c0 = p0.apply(&centroid);
    let r_s = super::rigid::exp_so3(&w0) * p0.r;
    let smooth = Pose {
        r: r_s,
        t: c0 - r_s * centroid,
    };
    for x in reference.iter_mut() {
        *x = smooth.apply(x);
    }
    let inv_s = smooth.inverse();
    for p in poses.iter_mut().flatten() {
        *p = p.compose(&inv_s);
    }
}

/// Mean squared residual of keypoint `i` under one link's motion, with the point's own best
/// reference position; None where the point and the link share fewer than `min_frames` frames.
/// Allocation-free: it runs for every keypoint and link in the refinement loops.
pub fn point_residual(
    tracks: &Tracks,
    link: &LinkMotion,
    i: usize,
    min_frames: usize,
) -> Option<f64> {
    let (x, n) = position_in_link(tracks, link, i, min_frames)?;
    let mut r = 0.0;
    for (t, pose) in link.poses.iter().enumerate() {
        if let (true, Some(p)) = (tracks.is_visible(t, i), pose) {
            r += (p.apply(&x) - v3(tracks.point(t, i))).norm_squared();
        }
    }
    Some(r / n as f64)
}

/// Keypoint `i`'s mean position in `link`'s reference coordinates over the frames both are
/// seen in, and their number; None below `min_frames` (at least 1).
fn position_in_link(
    tracks: &Tracks,
    link: &LinkMotion,
    i: usize,
    min_frames: usize,
) -> Option<(Vector3<f64>, usize)> {
    let mut sum = Vector3::zeros();
    let mut n = 0usize;
    for (t, pose) in link.poses.iter().enumerate() {
        if let (true, Some(p)) = (tracks.is_visible(t, i), pose) {
            sum += p.apply_inverse(&v3(tracks.point(t, i)));
            n += 1;
        }
    }
    (n >= min_frames.max(1)).then(|| (sum / n as f64, n))
}

/// [`point_residual`] (the first value) and its part across the point's viewing rays (the
/// second; tracks in the camera frame, the eye at the origin): what the image shows of the
/// misfit. A point whose depth alone disagrees with the link (lifting 2D tracks with depth
/// gives a point near an outline the depth of the surface behind it in some frames) has a
/// small second value and a large first one.
pub fn point_residual_split(
    tracks: &Tracks,
    link: &LinkMotion,
    i: usize,
    min_frames: usize,
) -> Option<(f64, f64)> {
    let (x, n) = position_in_link(tracks, link, i, min_frames)?;
    let (mut full, mut across) = (0.0, 0.0);
    for (t, pose) in link.poses.iter().enumerate() {
        if let (true, Some(p)) = (tracks.is_visible(t, i), pose) {
            let seen = v3(tracks.point(t, i));
            let d = p.apply(&x) - seen;
            let ray = seen.try_normalize(1e-12).unwrap_or_else(Vector3::z);
            full += d.norm_squared();
            across += (d - ray * ray.dot(&d)).norm_squared();
        }
    }
    Some((full / n as f64, across / n as f64))
}

/// Reassigns every keypoint to the link whose rigid motion explains its track best.
///
/// Returns new labels (-1 where no link shares enough frames with the point, or, when
/// `outlier_factor` is set, where even the best residual exceeds that many times the median
/// best residual: a mistracked point) and each point's best mean squared residual.
pub fn reassign(
    tracks: &Tracks,
    links: &[LinkMotion],
    min_frames: usize,
    outlier_factor: Option<f64>,
) -> (Vec<i64>, Vec<f64>) {
    let best: Vec<(i64, f64)> = (0..tracks.num_points())
        .into_par_iter()
        .map(|i| {
            links
                .iter()
                .enumerate()
                .filter_map(|(l, link)| {
                    point_residual(tracks, link, i, min_frames).map(|r| (l as i64, r))
                })
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .unwrap_or((-1, f64::INFINITY))
        })
        .collect();
    let mut labels: Vec<i64> = best.iter().map(|b| b.0).collect();
    let residuals: Vec<f64> = best.iter().map(|b| b.1).collect();
    if let Some(f) = outlier_factor {
        let mut finite: Vec<f64> = residuals
            .iter()
            .copied()
            .filter(|r| r.is_finite())
            .collect();
        if !finite.is_empty() {
            let mid = finite.len() / 2;
            let (_, med, _) = finite.select_nth_unstable_by(mid, f64::total_cmp);
            // Within 2 mm RMS a track is never called an outlier, however clean the rest are.
            let limit = (*med * f).max(OUTLIER_FLOOR_M * OUTLIER_FLOOR_M);
            for (l, r) in labels.iter_mut().zip(&residuals) {
                if *r > limit {
                    *l = -1;
                }
            }
        }
    }
    (labels, residuals)
}

/// Frames where both links have a pose, with the child's relative motion in the parent's
/// reference coordinates: M(t) = T_A(t)^-1 T_B(t) (maps B's reference coordinates to A's).
pub fn relative_motions(a: &LinkMotion, b: &LinkMotion) -> Vec<(usize, Pose)> {
    a.poses
        .iter()
        .zip(&b.poses)
        .enumerate()
        .filter_map(|(t, (pa, pb))| Some((t, pa.as_ref()?.inverse().compose(pb.as_ref()?))))
        .collect()
}

/// RMS displacement (m) of one cluster's keypoints, seen from the other cluster's frame, over
/// the demonstration: ~0 when the two move as one rigid body. The reference is the cluster
/// whose pose is better determined (larger smallest eigenvalue of its rotation information):
/// a cluster whose points lie near a line has a poorly determined roll about it, which would
/// swing the other cluster's points if it were the reference, but barely moves its own points.
pub fn relative_motion_spread(a: &LinkMotion, b: &LinkMotion) -> Option<f64> {
    let conditioning = |l: &LinkMotion| {
        let e = nalgebra::SymmetricEigen::new(l.rotation_information()).eigenvalues;
        e.iter().copied().fold(f64::INFINITY, f64::min)
    };
    if conditioning(a) >= conditioning(b) {
        one_sided_spread(a, b)
    } else {
        one_sided_spread(b, a)
    }
}

/// RMS over frames and (up to 32 of) `child`'s reference points of M(t) x - mean_t M(t) x,
/// with M(t) the child's motion in the parent's reference frame.
fn one_sided_spread(parent: &LinkMotion, child: &LinkMotion) -> Option<f64> {
    let rel = relative_motions(parent, child);
    if rel.len() < 3 {
        return None;
    }
    let step = child.reference.len().div_ceil(32).max(1);
    let (mut total, mut count) = (0.0, 0usize);
    for x in child.reference.iter().step_by(step) {
        let ys: Vec<Vector3<f64>> = rel.iter().map(|(_, m)| m.apply(x)).collect();
        let mean = ys.iter().sum::<Vector3<f64>>() / ys.len() as f64;
        total += ys.iter().map(|y| (y - mean).norm_squared()).sum::<f64>();
        count += ys.len();
    }
    Some((total / count.max(1) as f64).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimator::rigid::axis_angle;

    /// Two rigid boxes of points; the second rotates about the z axis through (0.1, 0, 0.6).
    fn hinge(nt: usize) -> (Tracks, Vec<usize>) {
        let mut local = Vec::new();
        let mut labels = Vec::new();
        for k in 0..30 {
            let (u, v, w) = ((k % 5) as f64, ((k / 5) % 3) as f64, (k / 15) as f64);
            local.push(Vector3::new(0.02 * u, 0.01 * v, 0.005 * w + 0.6));
            labels.push(0);
            local.push(Vector3::new(0.1 + 0.02 * u, 0.01 * v, 0.005 * w + 0.6));
            labels.push(1);
        }
        let pivot = Vector3::new(0.1, 0.0, 0.6);
        let mut pts = Vec::new();
        for t in 0..nt {
            let r = axis_angle(&Vector3::z(), 0.8 * (t as f64 / nt as f64));
            for (x, &l) in local.iter().zip(&labels) {
                let y = if l == 0 { *x } else { r * (x - pivot) + pivot };
                pts.push([y.x, y.y, y.z]);
            }
        }
        (
            Tracks::new(nt, local.len(), pts, vec![true; nt * local.len()]).unwrap(),
            labels,
        )
    }

    /// The hinge's two links as clusters, from its labels.
    fn true_clusters(truth: &[usize]) -> Vec<Vec<usize>> {
        (0..2)
            .map(|l| (0..truth.len()).filter(|&i| truth[i] == l).collect())
            .collect()
    }

    fn cfg() -> MotionConfig {
        MotionConfig {
            reference_frame: 0,
            ransac: RansacConfig::default(),
            rounds: 2,
            seed: 0,
            anchor_half_window: 0,
        }
    }

    #[test]
    fn poses_and_reassignment_recover_a_hinge() {
        let (tr, truth) = hinge(40);
        let clusters = true_clusters(&truth);
        let links = link_motions(&tr, &clusters, &cfg());
        // The child's pose at the last frame is the known rotation about the pivot.
        let r = axis_angle(&Vector3::z(), 0.8 * 39.0 / 40.0);
        assert!((links[1].poses[39].unwrap().r - r).norm() < 1e-9);
        assert!((links[0].poses[39].unwrap().r - Matrix3::identity()).norm() < 1e-9);
        // Deliberately wrong labels are corrected by the motion residuals.
        let mut wrong = clusters.clone();
        let moved = wrong[1].pop().unwrap();
        wrong[0].push(moved);
        let links_w = link_motions(&tr, &wrong, &cfg());
        let (labels, _) = reassign(&tr, &links_w, 5, None);
        for (i, &l) in labels.iter().enumerate() {
            assert_eq!(l as usize, truth[i], "point {i}");
        }
        assert!(relative_motion_spread(&links[0], &links[1]).unwrap() > 0.01);
    }

    /// The hinge's tracks with keypoint i hidden at frame t where `hidden(t, i)`.
    fn hide(tr: &Tracks, hidden: impl Fn(usize, usize) -> bool) -> Tracks {
        let (nt, n) = (tr.num_frames(), tr.num_points());
        let pts = (0..nt)
            .flat_map(|t| (0..n).map(move |i| (t, i)))
            .map(|(t, i)| tr.point(t, i))
            .collect();
        let vis = (0..nt)
            .flat_map(|t| (0..n).map(move |i| (t, i)))
            .map(|(t, i)| !hidden(t, i))
            .collect();
        Tracks::new(nt, n, pts, vis).unwrap()
    }

    /// Largest distance of a link's reference points from the keypoints' true positions at t.
    fn reference_error(tr: &Tracks, link: &LinkMotion, t: usize) -> f64 {
        link.members
            .iter()
            .zip(&link.reference)
            .map(|(&i, x)| (x - v3(tr.point(t, i))).norm())
            .fold(0.0, f64::max)
    }

    #[test]
    fn a_link_mostly_hidden_at_the_reference_frame_is_still_expressed_there() {
        let (full, truth) = hinge(40);
        let clusters = true_clusters(&truth);
        let child = clusters[1].clone();
        let cfg = MotionConfig {
            reference_frame: 20,
            ..cfg()
        };
        // Two thirds of the child hidden around the reference frame: its shape starts from
        // another frame, 0.4 rad away, and must still come out in frame 20's coordinates,
        // hidden points included.
        let tr = hide(&full, |t, i| {
            (15..25).contains(&t) && child[..20].contains(&i)
        });
        let links = link_motions(&tr, &clusters, &cfg);
        assert!(reference_error(&full, &links[1], 20) < 1e-9);
        let p20 = links[1].poses[20].unwrap();
        assert!((p20.r - Matrix3::identity()).norm() < 1e-9 && p20.t.norm() < 1e-9);
        assert!(reference_error(&full, &links[0], 20) < 1e-9);
        // Wholly hidden there: the pose is interpolated between frames 17 and 23; the child
        // turns at a constant rate about a pivot 4-9 cm away, so the straight centroid path
        // misses the arc by r (1 - cos(0.06 rad)) < 0.2 mm.
        let tr = hide(&full, |t, i| (18..23).contains(&t) && child.contains(&i));
        let links = link_motions(&tr, &clusters, &cfg);
        assert!(links[1].poses[20].is_none());
        let err = reference_error(&full, &links[1], 20);
        assert!(err > 1e-6 && err < 2e-4, "{err}");
    }

    #[test]
    fn a_point_mistracked_at_the_anchor_frame_does_not_keep_its_bad_position() {
        let (full, truth) = hinge(40);
        let clusters = true_clusters(&truth);
        let bad = clusters[1][0];
        // 3 cm off in depth in frames 0-3 (the anchor frame among them), right elsewhere.
        let (nt, n) = (full.num_frames(), full.num_points());
        let pts = (0..nt)
            .flat_map(|t| (0..n).map(move |i| (t, i)))
            .map(|(t, i)| {
                let mut p = full.point(t, i);
                if i == bad && t < 4 {
                    p[2] += 0.03;
                }
                p
            })
            .collect();
        let tr = Tracks::new(nt, n, pts, vec![true; nt * n]).unwrap();
        let links = link_motions(&tr, &clusters, &cfg());
        // Every reference point, the mistracked one included, where the truth has it at frame
        // 0 (the shape was 1 mm off before, tilted by the bad point in the anchor's fit).
        assert!(reference_error(&full, &links[1], 0) < 1e-9);
        assert!(reference_error(&full, &links[0], 0) < 1e-9);
    }

    #[test]
    fn a_member_never_seen_beside_its_link_is_left_out_of_its_shape() {
        let (full, truth) = hinge(40);
        let clusters = true_clusters(&truth);
        let child = clusters[1].clone();
        let lone = child[29];
        // `lone` is seen only in frames 30-39, where only two other child points are: the
        // link has no pose there, so nothing places `lone` on it.
        let tr = hide(&full, |t, i| {
            if i == lone {
                t < 30
            } else {
                t >= 30 && child[2..].contains(&i)
            }
        });
        let links = link_motions(&tr, &clusters, &cfg());
        let l = &links[1];
        assert!(l.poses[30..].iter().all(Option::is_none));
        assert_eq!(l.aligned.iter().filter(|&&a| !a).count(), 1);
        assert!(!l.aligned[29]);
        let seen: Vec<Vector3<f64>> = child[..29].iter().map(|&i| v3(full.point(0, i))).collect();
        let c = seen.iter().sum::<Vector3<f64>>() / 29.0;
        let size = (seen.iter().map(|x| (x - c).norm_squared()).sum::<f64>() / 29.0).sqrt();
        assert!((l.centroid - c).norm() < 1e-9, "{:?} vs {c:?}", l.centroid);
        assert!((l.size_m - size).abs() < 1e-9);
    }

    #[test]
    fn a_split_rigid_body_has_no_relative_motion() {
        let (tr, truth) = hinge(30);
        let child: Vec<usize> = (0..truth.len()).filter(|&i| truth[i] == 1).collect();
        let halves = vec![child[..15].to_vec(), child[15..].to_vec()];
        let links = link_motions(&tr, &halves, &cfg());
        assert!(relative_motion_spread(&links[0], &links[1]).unwrap() < 1e-9);
    }
}
