//! Structure discovery: tracks of one demonstration in, a [`KinematicModel`] out.
//!
//! Robust rules (the default) depart from a literal reading of the paper where it fails:
//! - the affinity scale gamma is a multiple of the within-link noise floor (each keypoint's
//!   k-th smallest MAD), not the median of all MADs, which is a between-link value once L >= 4;
//! - a cluster whose internal distance MADs stay above gamma is split (spectral bipartition),
//!   so that an eigengap that picked too few links is corrected;
//! - every keypoint is reassigned to the link whose rigid motion explains its track best
//!   (refining k-means, and marking as -1 tracks that no link explains: tracker faults);
//! - over-segmentation is merged on rigidity of the relative motion of two clusters (its RMS
//!   effect on the child's points against the keypoints' own residual), not on residual < alpha
//!   x median residual, which merges true joints once L >= 4;
//! - joint fitting is invariant to the reference shapes' rotation errors (see `fit_joint`).
//!
//! [`Rules::Paper`] keeps the paper's literal gamma, merging, small-cluster absorption and joint
//! fitting, for comparison on the same data.

use super::affinity::{MadMatrix, affinity, distance_mad, noise_floor, paper_gamma};
use super::fit_joint::{FitConfig, JointFit, Rules, fit_joint, perpendicular};
use super::motion::{LinkMotion, MotionConfig, link_motions, reassign, relative_motion_spread};
use super::online::OnlineEstimator;
use super::rigid::RansacConfig;
use super::smooth::{SmoothConfig, smooth_tracks};
use super::spectral::{
    cluster_subgraph, eigengap, embedding, faer_par, kmeans, laplacian_spectrum,
};
use super::topology::{least_moving, spanning_tree};
use crate::error::{OrigamiError, Result};
use crate::model::{Joint, JointType, KinematicModel, Link, MODEL_FORMAT};
use crate::tracks::Tracks;
use nalgebra::Vector3;
use rayon::prelude::*;
use std::time::Instant;

/// Revision of discovery's output: raised whenever the same tracks and config give a
/// different model, so that caches of discovered models (origami-sim's) are rebuilt. 2: the
/// depth-only merge of outline points (2026-12-14). 3: revolute past 20 degrees of turn,
/// symmetric tree weights, q ranges unwrapped, the unassigned-keypoint warning (2026-12-23).
/// 4: reference shapes in the reference frame's coordinates for links mostly unseen there,
/// never-aligned keypoints unlabelled, nearly collinear links refused or named (2026-12-24).
/// 5: q ranges over the frames whose q the noise leaves certain enough (2026-12-24).
pub const DISCOVERY_REVISION: u32 = 5;

/// Every setting of discovery, with the defaults used for the project's figures.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct DiscoveryConfig {
    /// Robust rules or the paper's literal ones.
    pub rules: Rules,
    /// Savitzky-Golay smoothing.
    pub smooth: SmoothConfig,
    /// Pairs seen together in fewer than this fraction of frames are discarded (paper: 1/4).
    pub min_covisible_fraction: f64,
    /// Upper bound on the number of links (K_max of Eq. 3).
    pub k_max: usize,
    /// Robust: gamma = this x the within-link noise floor.
    pub gamma_scale: f64,
    /// Robust: the noise floor is the median over keypoints of their k-th smallest MAD.
    pub noise_floor_rank: usize,
    /// k-means restarts.
    pub kmeans_restarts: usize,
    /// Robust: rounds of keypoint reassignment by rigid-motion residual.
    pub refine_rounds: usize,
    /// Robust: a keypoint whose best residual exceeds this x the median is left unassigned.
    pub outlier_factor: Option<f64>,
    /// Robust: two clusters merge when their relative motion moves points by less than this x
    /// the keypoints' RMS residual.
    pub merge_factor: f64,
    /// Paper: merge when the pair's residual is below alpha x the median residual.
    pub paper_alpha: f64,
    /// Clusters with fewer keypoints are absorbed into a neighbour (paper: 3, the Kabsch
    /// minimum; robust: 6, since a pose from 3-5 points, often nearly collinear, is too
    /// unstable to tell a spurious cluster from a joint).
    pub min_link_points: usize,
    /// Joint fitting thresholds.
    pub fit: FitConfig,
    /// RANSAC hypotheses per pose.
    pub ransac_iterations: usize,
    /// A revolute joint that moved less than this in the demonstration gets a warning (rad).
    pub min_excitation_rad: f64,
    /// A prismatic joint that moved less than this gets a warning (m).
    pub min_excitation_m: f64,
    /// Robust: half width (frames) of the local pose fit that anchors reference shapes at the
    /// reference frame; the reference frame is chosen where the keypoints move least. 0 turns
    /// it off; otherwise at least 4, and a link with fewer than 9 posed frames in the window
    /// keeps its single-frame anchor.
    pub anchor_half_window: usize,
    /// Seed of k-means and RANSAC.
    pub seed: u64,
    /// Worker threads: 1 runs on the calling thread's pool of one, 0 uses every core. The
    /// model does not depend on it, but from 512 keypoints up faer's parallel eigensolver sums
    /// in another order, so the eigenvalues (in the diagnostics) differ in their last bits
    /// between thread counts, and a k-means tie that close could in principle go either way.
    pub threads: usize,
}

impl Default for DiscoveryConfig {
    fn default() -> Self {
        Self {
            rules: Rules::Robust,
            smooth: SmoothConfig::default(),
            min_covisible_fraction: 0.25,
            k_max: 10,
            gamma_scale: 4.0,
            noise_floor_rank: 5,
            kmeans_restarts: 10,
            refine_rounds: 2,
            outlier_factor: Some(25.0),
            merge_factor: 2.0,
            paper_alpha: 0.1,
            min_link_points: 6,
            fit: FitConfig::default(),
            ransac_iterations: 24,
            min_excitation_rad: 10f64.to_radians(),
            min_excitation_m: 0.005,
            anchor_half_window: 12,
            seed: 0,
            threads: 1,
        }
    }
}

impl DiscoveryConfig {
    /// Checks every setting's range (a config read from a file may hold anything): an error
    /// naming the first field out of range.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &str, want: &str, got: String| {
            Err(OrigamiError::invalid(format!(
                "discovery config: {field} must be {want} (got {got})"
            )))
        };
        let counts = [
            ("k_max", self.k_max),
            ("noise_floor_rank", self.noise_floor_rank),
            ("kmeans_restarts", self.kmeans_restarts),
        ];
        for (field, v) in counts {
            if v == 0 {
                return bad(field, "at least 1", v.to_string());
            }
        }
        let f = &self.fit;
        let positive = [
            ("gamma_scale", self.gamma_scale),
            ("fit.rho", f.rho),
            ("fit.rho_paper_rad_per_m", f.rho_paper_rad_per_m),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, "a positive number", v.to_string());
            }
        }
        let non_negative = [
            ("merge_factor", self.merge_factor),
            ("paper_alpha", self.paper_alpha),
            ("min_excitation_rad", self.min_excitation_rad),
            ("min_excitation_m", self.min_excitation_m),
            ("fit.min_turn_rad", f.min_turn_rad),
            ("fit.eps_theta_rad", f.eps_theta_rad),
        ];
        for (field, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return bad(field, "a number >= 0", v.to_string());
            }
        }
        if let Some(v) = self.outlier_factor
            && !(v.is_finite() && v > 0.0)
        {
            return bad("outlier_factor", "a positive number or none", v.to_string());
        }
        if (1..4).contains(&self.anchor_half_window) {
            return bad(
                "anchor_half_window",
                "0 (off) or at least 4 (its local cubic needs 9 posed frames)",
                self.anchor_half_window.to_string(),
            );
        }
        let c = self.min_covisible_fraction;
        if !(c > 0.0 && c <= 1.0) {
            return bad("min_covisible_fraction", "in (0, 1]", c.to_string());
        }
        Ok(())
    }

    /// The paper's literal rules (§III), everything else as default.
    pub fn paper() -> Self {
        Self {
            rules: Rules::Paper,
            outlier_factor: None,
            refine_rounds: 0,
            anchor_half_window: 0,
            min_link_points: 3,
            ..Self::default()
        }
    }
}

/// Wall time of each stage, milliseconds.
#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct StageTimings {
    /// Savitzky-Golay smoothing.
    pub smooth_ms: f64,
    /// Pairwise distance MAD and affinity.
    pub affinity_ms: f64,
    /// Laplacian eigen-decomposition, eigengap, k-means, rigidity splits.
    pub segment_ms: f64,
    /// Per-link motions, keypoint reassignment, merging.
    pub motion_ms: f64,
    /// Joint fitting of every pair and the spanning tree.
    pub joints_ms: f64,
    /// q over the demonstration (ranges, excitation check).
    pub ranges_ms: f64,
    /// Everything.
    pub total_ms: f64,
}

/// The result of discovery: the model and what led to it.
#[derive(Clone, Debug)]
pub struct Discovery {
    /// The discovered mechanism.
    pub model: KinematicModel,
    /// Time per stage.
    pub timings: StageTimings,
    /// The smallest Laplacian eigenvalues (up to K_max + 1).
    pub eigenvalues: Vec<f64>,
    /// Number of links the eigengap chose, before splits and merges.
    pub eigengap_links: usize,
    /// The affinity scale gamma (m).
    pub gamma_m: f64,
    /// The within-link noise floor of the MADs (m).
    pub noise_floor_m: f64,
    /// The pairwise distance-MAD matrix (for figures).
    pub mad: MadMatrix,
    /// q of every demonstration frame under the model (T x J), NaN where invalid.
    pub q_demo: Vec<Vec<f64>>,
}

/// Noise floor assumed even for exact data (m): far below any depth camera's noise, it keeps
/// the noise-relative thresholds from collapsing to zero on synthetic, noise-free tracks.
const MIN_NOISE_M: f64 = 1e-4;

fn ms(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}

fn check_input(tracks: &Tracks) -> Result<()> {
    let (t, n) = (tracks.num_frames(), tracks.num_points());
    if t < 10 {
        return Err(OrigamiError::invalid(format!(
            "the demonstration has {t} frames; at least 10 are needed"
        )));
    }
    if n < 6 {
        return Err(OrigamiError::invalid(format!(
            "the demonstration has {n} keypoints; at least 6 are needed"
        )));
    }
    if n > MAX_KEYPOINTS {
        return Err(OrigamiError::invalid(format!(
            "the demonstration has {n} keypoints; at most {MAX_KEYPOINTS} (the pairwise matrices grow as N squared, {} MB each at the limit): keep a subset of the tracks",
            MAX_KEYPOINTS * MAX_KEYPOINTS * 4 / 1_000_000
        )));
    }
    if !tracks.visible().iter().any(|&v| v) {
        return Err(OrigamiError::invalid("no keypoint is visible in any frame"));
    }
    Ok(())
}

/// Most keypoints one discovery takes (its N x N matrices must fit in memory).
pub const MAX_KEYPOINTS: usize = 8192;

/// A demonstration in which no keypoint moves further than this, metres, shows nothing to
/// discover (a tracker's noise alone moves points by more).
const MIN_MOTION_M: f64 = 1e-4;

/// The largest distance any keypoint lies from where it was first seen, metres.
fn largest_displacement_m(tracks: &Tracks) -> f64 {
    let mut first: Vec<Option<[f64; 3]>> = vec![None; tracks.num_points()];
    let mut largest = 0.0f64;
    for t in 0..tracks.num_frames() {
        let (pts, vis) = (tracks.frame_points(t), tracks.frame_visible(t));
        for i in 0..pts.len() {
            if !vis[i] {
                continue;
            }
            match first[i] {
                None => first[i] = Some(pts[i]),
                Some(f) => {
                    let d2: f64 = (0..3).map(|k| (pts[i][k] - f[k]).powi(2)).sum();
                    largest = largest.max(d2.sqrt());
                }
            }
        }
    }
    largest
}

/// Discovers links, joints and the kinematic tree from one demonstration.
pub fn discover(tracks: &Tracks, cfg: &DiscoveryConfig) -> Result<Discovery> {
    cfg.validate()?;
    check_input(tracks)?;
    let threads = if cfg.threads == 0 {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    } else {
        cfg.threads
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| {
            OrigamiError::Numerical(format!("cannot start {threads} worker threads: {e}"))
        })?;
    pool.install(|| run(tracks, cfg, threads))
}

fn run(tracks: &Tracks, cfg: &DiscoveryConfig, threads: usize) -> Result<Discovery> {
    let start = Instant::now();
    let mut timings = StageTimings::default();
    let (nt, n) = (tracks.num_frames(), tracks.num_points());

    let stage = Instant::now();
    let mut smoothed = tracks.clone();
    smooth_tracks(&mut smoothed, cfg.smooth)?;
    timings.smooth_ms = ms(stage);

    let stage = Instant::now();
    let min_co = ((nt as f64 * cfg.min_covisible_fraction).floor() as usize).max(2);
    let mad = distance_mad(&smoothed, min_co);
    if mad.valid_pairs() == 0 {
        return Err(OrigamiError::invalid(format!(
            "no pair of keypoints is visible together in at least {min_co} of the {nt} frames"
        )));
    }
    let moved_m = largest_displacement_m(tracks);
    if moved_m < MIN_MOTION_M {
        return Err(OrigamiError::invalid(format!(
            "no motion: no keypoint moves more than {:.3} mm from where it is first seen, in {nt} frames; record a demonstration that moves every joint",
            moved_m * 1e3
        )));
    }
    let floor = noise_floor(&mad, cfg.noise_floor_rank) as f64;
    let gamma = match cfg.rules {
        Rules::Robust => cfg.gamma_scale * floor.max(MIN_NOISE_M),
        Rules::Paper => (paper_gamma(&mad) as f64).max(1e-9),
    };
    // Keypoints with no valid pair cannot be clustered; they stay unassigned (-1) unless the
    // motion stage finds a link that explains them.
    let included: Vec<usize> = (0..n)
        .filter(|&i| (0..n).any(|j| j != i && mad.get(i, j).is_some()))
        .collect();
    let w_full = affinity(&mad, gamma as f32);
    let m = included.len();
    let w: Vec<f64> = included
        .iter()
        .flat_map(|&i| included.iter().map(move |&j| (i, j)))
        .map(|(i, j)| w_full[i * n + j])
        .collect();
    timings.affinity_ms = ms(stage);

    let stage = Instant::now();
    // Below a few hundred keypoints the parallel eigen-solver costs more than it saves.
    let spec = laplacian_spectrum(&w, m, faer_par(if m < 512 { 1 } else { threads }))?;
    let eigenvalues: Vec<f64> = spec.values.iter().take(cfg.k_max + 1).copied().collect();
    let l0 = eigengap(&spec.values, cfg.k_max.min(m.saturating_sub(1)).max(1));
    let emb = embedding(&spec, l0);
    let sub_labels = kmeans(&emb, m, l0, l0, cfg.kmeans_restarts, cfg.seed);
    let mut clusters: Vec<Vec<usize>> = (0..l0)
        .map(|c| {
            (0..m)
                .filter(|&k| sub_labels[k] == c)
                .map(|k| included[k])
                .collect()
        })
        .collect();
    clusters.retain(|c| !c.is_empty());
    let mut stages = vec![(
        "kmeans",
        clusters.iter().map(|c| c.len()).collect::<Vec<_>>(),
    )];
    if cfg.rules == Rules::Robust {
        clusters = split_non_rigid(clusters, &mad, &w_full, n, gamma, cfg)?;
        stages.push((
            "mad_split",
            clusters.iter().map(|c| c.len()).collect::<Vec<_>>(),
        ));
    }
    timings.segment_ms = ms(stage);

    let stage = Instant::now();
    let reference_frame = choose_reference_frame(&smoothed, cfg);
    let mcfg = MotionConfig {
        reference_frame,
        ransac: RansacConfig {
            iterations: cfg.ransac_iterations,
            ..RansacConfig::default()
        },
        rounds: 2,
        seed: cfg.seed,
        anchor_half_window: cfg.anchor_half_window,
    };
    let mut links = link_motions(&smoothed, &clusters, &mcfg);
    check_degenerate(&links, cfg.min_link_points.max(3))?;
    let mcfg = calibrate_ransac(&smoothed, &links, mcfg);
    let mut point_rms = 0.0;
    for _ in 0..cfg.refine_rounds {
        let (new_labels, residuals) = reassign(&smoothed, &links, min_co, cfg.outlier_factor);
        point_rms = median_sqrt(&residuals);
        clusters = clusters_of(&new_labels, links.len(), cfg.min_link_points.max(3));
        links = link_motions(&smoothed, &clusters, &mcfg);
    }
    stages.push((
        "reassigned",
        clusters.iter().map(|c| c.len()).collect::<Vec<_>>(),
    ));
    let labels;
    match cfg.rules {
        Rules::Robust => {
            if point_rms == 0.0 {
                point_rms = median_sqrt(&reassign(&smoothed, &links, min_co, None).1);
            }
            let ctx = RefineContext {
                tracks: &smoothed,
                mcfg: &mcfg,
                cfg,
                min_co,
                w: &w_full,
                n,
            };
            point_rms = split_and_adopt(&ctx, &mut clusters, &mut links, point_rms);
            stages.push((
                "motion_split",
                clusters.iter().map(|c| c.len()).collect::<Vec<_>>(),
            ));
            merge_rigid(
                &smoothed,
                &mut clusters,
                &mut links,
                &mcfg,
                cfg.merge_factor * point_rms.max(MIN_NOISE_M),
                min_co,
            );
            dissolve_non_rigid(&smoothed, &mut clusters, &mut links, min_co, point_rms);
            stages.push((
                "merged",
                clusters.iter().map(|c| c.len()).collect::<Vec<_>>(),
            ));
            if cfg.refine_rounds > 0 {
                let (new_labels, _) = reassign(&smoothed, &links, min_co, cfg.outlier_factor);
                clusters = clusters_of(&new_labels, links.len(), cfg.min_link_points.max(3));
                links = link_motions(&smoothed, &clusters, &mcfg);
            }
            labels = labels_of(&clusters, n);
        }
        Rules::Paper => {
            merge_paper(&smoothed, &mut clusters, &mut links, &mcfg, cfg);
            absorb_nearest(
                &smoothed,
                &mut clusters,
                &mut links,
                &mcfg,
                cfg.min_link_points.max(3),
            );
            labels = labels_of(&clusters, n);
        }
    }
    if point_rms == 0.0 {
        point_rms = median_sqrt(&reassign(&smoothed, &links, min_co, None).1);
    }
    timings.motion_ms = ms(stage);

    let stage = Instant::now();
    let (model, fits) = build_model(&links, &labels, cfg, reference_frame, n)?;
    timings.joints_ms = ms(stage);

    let stage = Instant::now();
    let mut model = model;
    check_thin_links(&mut model, point_rms)?;
    let q_demo = finish_ranges(&mut model, &smoothed, cfg, point_rms)?;
    timings.ranges_ms = ms(stage);
    timings.total_ms = ms(start);
    model.diagnostics = Some(serde_json::json!({
        "eigenvalues": eigenvalues,
        "cluster_sizes_by_stage": stages.iter().map(|(k, v)| serde_json::json!({"stage": k, "sizes": v})).collect::<Vec<_>>(),
        "eigengap_links": l0,
        "gamma_m": gamma,
        "noise_floor_m": floor,
        "point_rms_m": point_rms,
        "rules": cfg.rules,
        "timings_ms": timings,
        "type_ratio": fits.iter().map(|f| f.type_ratio).collect::<Vec<_>>(),
    }));
    Ok(Discovery {
        model,
        timings,
        eigenvalues,
        eigengap_links: l0,
        gamma_m: gamma,
        noise_floor_m: floor,
        mad,
        q_demo,
    })
}

/// The reference frame: where the most keypoints are seen (paper rules); robust rules take,
/// among frames that see at least 90% of that, the one where the keypoints move least, so that
/// the local pose fit of the re-anchoring is most accurate there.
fn choose_reference_frame(tracks: &Tracks, cfg: &DiscoveryConfig) -> usize {
    let nt = tracks.num_frames();
    let seen: Vec<usize> = (0..nt)
        .map(|t| tracks.frame_visible(t).iter().filter(|&&v| v).count())
        .collect();
    let best = (0..nt)
        .max_by_key(|&t| (seen[t], std::cmp::Reverse(t)))
        .unwrap_or(0);
    if cfg.rules == Rules::Paper || nt < 3 {
        return best;
    }
    let h = cfg.anchor_half_window.min(nt / 4);
    let speed = |t: usize| {
        let mut v: Vec<f64> = (0..tracks.num_points())
            .filter(|&i| tracks.is_visible(t - 1, i) && tracks.is_visible(t + 1, i))
            .map(|i| {
                let (a, b) = (tracks.point(t - 1, i), tracks.point(t + 1, i));
                ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
            })
            .collect();
        if v.is_empty() {
            return f64::INFINITY;
        }
        let mid = v.len() / 2;
        *v.select_nth_unstable_by(mid, f64::total_cmp).1
    };
    (h.max(1)..nt - h.max(1))
        .filter(|&t| seen[t] * 10 >= seen[best] * 9)
        .min_by(|&a, &b| speed(a).total_cmp(&speed(b)).then(a.cmp(&b)))
        .unwrap_or(best)
}

fn median_sqrt(residuals: &[f64]) -> f64 {
    let mut v: Vec<f64> = residuals
        .iter()
        .copied()
        .filter(|r| r.is_finite())
        .collect();
    if v.is_empty() {
        return 0.0;
    }
    let mid = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable_by(mid, f64::total_cmp);
    m.sqrt()
}

fn labels_of(clusters: &[Vec<usize>], n: usize) -> Vec<i64> {
    let mut labels = vec![-1i64; n];
    for (c, members) in clusters.iter().enumerate() {
        for &i in members {
            labels[i] = c as i64;
        }
    }
    labels
}

/// Clusters from labels; clusters below `min_points` are dropped (their points become -1 and
/// are picked up by the next reassignment).
fn clusters_of(labels: &[i64], num: usize, min_points: usize) -> Vec<Vec<usize>> {
    let mut clusters: Vec<Vec<usize>> = vec![Vec::new(); num];
    for (i, &l) in labels.iter().enumerate() {
        if l >= 0 {
            clusters[l as usize].push(i);
        }
    }
    clusters.retain(|c| c.len() >= min_points);
    clusters
}

/// A cluster whose keypoints lie on a line has no pose in any frame (its rotation about the
/// line is undetermined): an error naming it, rather than a model that silently drops it.
fn check_degenerate(links: &[LinkMotion], min_points: usize) -> Result<()> {
    for l in links {
        if l.members.len() >= min_points && l.poses.iter().all(Option::is_none) {
            let shown: Vec<String> = l.members.iter().take(6).map(|i| i.to_string()).collect();
            return Err(OrigamiError::invalid(format!(
                "a rigid group of {} keypoints (keypoints {}{}) is degenerate: its points are collinear, so its rotation cannot be estimated",
                l.members.len(),
                shown.join(", "),
                if l.members.len() > 6 { ", ..." } else { "" }
            )));
        }
    }
    Ok(())
}

/// Sets the RANSAC inlier threshold from the data: a few times the median point residual of
/// the first pose estimates, so that it scales with the noise of the tracker.
fn calibrate_ransac(tracks: &Tracks, links: &[LinkMotion], mut mcfg: MotionConfig) -> MotionConfig {
    let mut res = Vec::new();
    for l in links {
        for (t, pose) in l.poses.iter().enumerate().step_by(5) {
            let Some(p) = pose else { continue };
            for (k, &i) in l.members.iter().enumerate() {
                if tracks.is_visible(t, i) && l.aligned[k] {
                    let y = Vector3::from(tracks.point(t, i));
                    res.push((p.apply(&l.reference[k]) - y).norm());
                }
            }
        }
    }
    if !res.is_empty() {
        let mid = res.len() / 2;
        let (_, m, _) = res.select_nth_unstable_by(mid, f64::total_cmp);
        mcfg.ransac.inlier_threshold_m = (4.0 * *m).clamp(5e-4, 0.02);
    }
    mcfg
}

/// Splits clusters whose internal distance MADs are not rigid (their 90th percentile above
/// gamma) by spectral bipartition, recursively, up to K_max clusters.
fn split_non_rigid(
    clusters: Vec<Vec<usize>>,
    mad: &MadMatrix,
    w: &[f64],
    n: usize,
    gamma: f64,
    cfg: &DiscoveryConfig,
) -> Result<Vec<Vec<usize>>> {
    let mut done = Vec::new();
    let mut todo = clusters;
    while let Some(c) = todo.pop() {
        if c.len() < 2 * cfg.min_link_points.max(3) || done.len() + todo.len() + 1 >= cfg.k_max {
            done.push(c);
            continue;
        }
        let mut within: Vec<f32> = Vec::new();
        for (a, &i) in c.iter().enumerate() {
            within.extend(c[a + 1..].iter().filter_map(|&j| mad.get(i, j)));
        }
        if within.is_empty() {
            done.push(c);
            continue;
        }
        let k = ((within.len() - 1) as f64 * 0.9) as usize;
        let (_, p90, _) = within.select_nth_unstable_by(k, f32::total_cmp);
        if (*p90 as f64) <= gamma {
            done.push(c);
            continue;
        }
        let halves = cluster_subgraph(w, n, &c, 2, cfg.seed)?;
        let a: Vec<usize> = c
            .iter()
            .zip(&halves)
            .filter(|(_, h)| **h == 0)
            .map(|(i, _)| *i)
            .collect();
        let b: Vec<usize> = c
            .iter()
            .zip(&halves)
            .filter(|(_, h)| **h == 1)
            .map(|(i, _)| *i)
            .collect();
        if a.is_empty() || b.is_empty() {
            done.push(c);
        } else {
            todo.push(a);
            todo.push(b);
        }
    }
    done.sort_by_key(|c| c.first().copied());
    Ok(done)
}

/// What the motion-stage refinements share.
struct RefineContext<'a> {
    tracks: &'a Tracks,
    mcfg: &'a MotionConfig,
    cfg: &'a DiscoveryConfig,
    min_co: usize,
    w: &'a [f64],
    n: usize,
}

/// Rigid-motion checks after k-means (robust rules), repeated until nothing changes:
/// - a cluster whose own rigid motion leaves its keypoints with large residuals (90th
///   percentile above 3 x the median RMS of all keypoints) holds two links moving relative to
///   each other, even when their distance MADs near the joint stay small: it is split by
///   spectral bipartition and the parts refined by reassignment;
/// - keypoints that no link explains (-1) but that move rigidly together form a new link (a
///   thin link absorbed into others by k-means leaves exactly such a group behind).
///
/// Spurious splits are undone by [`merge_rigid`]. Returns the updated median point RMS.
fn split_and_adopt(
    ctx: &RefineContext,
    clusters: &mut Vec<Vec<usize>>,
    links: &mut Vec<LinkMotion>,
    mut point_rms: f64,
) -> f64 {
    let min_pts = ctx.cfg.min_link_points.max(3);
    for _ in 0..ctx.cfg.k_max {
        let (labels, residuals) = reassign(ctx.tracks, links, ctx.min_co, ctx.cfg.outlier_factor);
        point_rms = median_sqrt(&residuals).max(MIN_NOISE_M * 0.1);
        let mut changed = false;
        // Adopt: unassigned points seen long enough, rigid among themselves.
        let orphans: Vec<usize> = (0..ctx.n)
            .filter(|&i| labels[i] < 0 && ctx.tracks.visible_count(i) >= ctx.min_co)
            .collect();
        if orphans.len() >= 2 * min_pts && clusters.len() < ctx.cfg.k_max {
            let candidate =
                link_motions(ctx.tracks, std::slice::from_ref(&orphans), ctx.mcfg).remove(0);
            let own = reassign(
                ctx.tracks,
                std::slice::from_ref(&candidate),
                ctx.min_co,
                None,
            )
            .1;
            if median_sqrt(&orphans.iter().map(|&i| own[i]).collect::<Vec<_>>()) < 3.0 * point_rms {
                clusters.push(orphans);
                links.push(candidate);
                changed = true;
            }
        }
        // Split: the cluster whose keypoints its motion explains worst.
        if !changed && clusters.len() < ctx.cfg.k_max {
            let worst = clusters
                .iter()
                .enumerate()
                .filter(|(_, c)| c.len() >= 2 * min_pts)
                .map(|(k, c)| {
                    let mut r: Vec<f64> = c
                        .iter()
                        .map(|&i| residuals[i].sqrt())
                        .filter(|r| r.is_finite())
                        .collect();
                    let q = ((r.len().max(1) - 1) as f64 * 0.9) as usize;
                    let p90 = if r.is_empty() {
                        0.0
                    } else {
                        *r.select_nth_unstable_by(q, f64::total_cmp).1
                    };
                    (k, p90)
                })
                .max_by(|a, b| a.1.total_cmp(&b.1));
            if let Some((k, _)) = worst.filter(|w| w.1 > 3.0 * point_rms) {
                let halves = cluster_subgraph(ctx.w, ctx.n, &clusters[k], 2, ctx.cfg.seed)
                    .unwrap_or_default();
                let a: Vec<usize> = clusters[k]
                    .iter()
                    .zip(&halves)
                    .filter(|(_, h)| **h == 0)
                    .map(|(i, _)| *i)
                    .collect();
                let b: Vec<usize> = clusters[k]
                    .iter()
                    .zip(&halves)
                    .filter(|(_, h)| **h == 1)
                    .map(|(i, _)| *i)
                    .collect();
                if a.len() >= min_pts && b.len() >= min_pts {
                    clusters[k] = a;
                    clusters.push(b);
                    changed = true;
                }
            }
        }
        if !changed && clusters.len() < ctx.cfg.k_max {
            changed = sequential_ransac_split(ctx, clusters, links, &residuals, point_rms);
        }
        if !changed {
            break;
        }
        for _ in 0..2 {
            *links = link_motions(ctx.tracks, clusters, ctx.mcfg);
            let (new_labels, _) = reassign(ctx.tracks, links, ctx.min_co, ctx.cfg.outlier_factor);
            *clusters = clusters_of(&new_labels, links.len(), min_pts);
        }
        *links = link_motions(ctx.tracks, clusters, ctx.mcfg);
    }
    point_rms
}

/// Multi-body split by sequential RANSAC: inside each cluster, the keypoints its motion
/// explains worst seed hypotheses (a seed and its nearest neighbours in the reference shape,
/// likely on one rigid part); a hypothesis's own motion is fitted and the cluster's keypoints
/// that it explains at least twice as well (and better than the noise by a margin) support
/// it. The best-supported hypothesis with enough keypoints becomes a cluster of its own. This
/// finds a thin link that spectral clustering left inside a neighbour, where the link's
/// keypoints near the joint keep the cluster's residual percentiles low.
fn sequential_ransac_split(
    ctx: &RefineContext,
    clusters: &mut Vec<Vec<usize>>,
    links: &mut Vec<LinkMotion>,
    residuals: &[f64],
    point_rms: f64,
) -> bool {
    let min_pts = ctx.cfg.min_link_points.max(3).max(6);
    let margin = point_rms.powi(2);
    // Hypotheses first (cheap), then their evaluation in parallel; the best is chosen in the
    // hypotheses' order, so the result does not depend on the thread count.
    let mut hypotheses: Vec<(usize, Vec<usize>)> = Vec::new();
    for (k, (members, motion)) in clusters.iter().zip(links.iter()).enumerate() {
        if members.len() < 2 * min_pts {
            continue;
        }
        let mut order: Vec<usize> = (0..members.len()).collect();
        order.sort_by(|&a, &b| residuals[members[b]].total_cmp(&residuals[members[a]]));
        // Only keypoints explained clearly worse than the typical one can seed a hypothesis;
        // a rigid cluster has none, and costs nothing here.
        for &seed in order
            .iter()
            .take(8)
            .filter(|&&m| residuals[members[m]] > 4.0 * point_rms * point_rms)
            .filter(|&&m| motion.aligned[m])
        {
            let x0 = motion.reference[seed];
            let mut near: Vec<usize> = (0..members.len()).filter(|&m| motion.aligned[m]).collect();
            near.sort_by(|&a, &b| {
                (motion.reference[a] - x0)
                    .norm_squared()
                    .total_cmp(&(motion.reference[b] - x0).norm_squared())
            });
            hypotheses.push((k, near.iter().take(min_pts).map(|&m| members[m]).collect()));
        }
    }
    let supports: Vec<Vec<usize>> = hypotheses
        .par_iter()
        .map(|(k, subset)| {
            let candidate =
                link_motions(ctx.tracks, std::slice::from_ref(subset), ctx.mcfg).remove(0);
            clusters[*k]
                .iter()
                .copied()
                .filter(|&i| {
                    let own = residuals[i];
                    super::motion::point_residual(ctx.tracks, &candidate, i, ctx.min_co)
                        .is_some_and(|r| r < 0.5 * own && r + margin < own)
                })
                .collect()
        })
        .collect();
    let mut best: Option<(usize, Vec<usize>)> = None;
    for ((k, _), support) in hypotheses.iter().zip(supports) {
        if support.len() >= min_pts
            && clusters[*k].len() - support.len() >= min_pts
            && best.as_ref().is_none_or(|(_, b)| support.len() > b.len())
        {
            best = Some((*k, support));
        }
    }
    let Some((k, support)) = best else {
        return false;
    };
    clusters[k].retain(|i| !support.contains(i));
    clusters.push(support);
    *links = link_motions(ctx.tracks, clusters, ctx.mcfg);
    true
}

/// Removes clusters that no rigid motion explains (their keypoints' median RMS residual under
/// the cluster's own motion above 3 x the typical one): groups of mistracked points, e.g.
/// tracks that swapped links at different times. Their keypoints go back to the reassignment,
/// which gives them to a link that explains them or leaves them unassigned.
fn dissolve_non_rigid(
    tracks: &Tracks,
    clusters: &mut Vec<Vec<usize>>,
    links: &mut Vec<LinkMotion>,
    min_co: usize,
    point_rms: f64,
) {
    let mut k = 0;
    while k < clusters.len() && clusters.len() > 1 {
        let own: Vec<f64> = clusters[k]
            .par_iter()
            .filter_map(|&i| super::motion::point_residual(tracks, &links[k], i, min_co))
            .collect();
        if median_sqrt(&own) > 3.0 * point_rms.max(MIN_NOISE_M) {
            clusters.remove(k);
            links.remove(k);
        } else {
            k += 1;
        }
    }
}

/// Robust merging: repeatedly joins the pair of clusters whose relative motion is the most
/// rigid while that motion moves the child's points by less than `limit_m` (RMS), or while
/// one cluster's points misfit the other's motion only in depth ([`depth_only_misfit`]).
fn merge_rigid(
    tracks: &Tracks,
    clusters: &mut Vec<Vec<usize>>,
    links: &mut Vec<LinkMotion>,
    mcfg: &MotionConfig,
    limit_m: f64,
    min_co: usize,
) {
    loop {
        let mut best: Option<(usize, usize, f64)> = None;
        for a in 0..links.len() {
            for b in a + 1..links.len() {
                let misfit = |x: usize, y: usize| {
                    depth_only_misfit(tracks, &links[x], &links[y], &clusters[y], min_co, limit_m)
                };
                let spread = relative_motion_spread(&links[a], &links[b])
                    .unwrap_or(f64::INFINITY)
                    .min(misfit(a, b))
                    .min(misfit(b, a));
                if spread < limit_m && best.is_none_or(|(_, _, s)| spread < s) {
                    best = Some((a, b, spread));
                }
            }
        }
        let Some((a, b, _)) = best else { return };
        join(tracks, clusters, links, mcfg, b, a);
    }
}

/// How far `other`'s motion misses `points` (of the link `own`) across the viewing rays, RMS,
/// when that misfit is what depth errors make: below `limit_m`, no worse than twice the
/// points' misfit across the rays under their own motion, and at most half the misfit along
/// the rays (within 27 degrees of them). Infinity otherwise. Lifting 2D tracks with depth
/// gives points near a link's outline the depth of the surface behind in some frames: they
/// form a cluster of their own whose "joint" moves only along the rays, which a 2D tracker
/// cannot see and no joint of the mechanism makes.
fn depth_only_misfit(
    tracks: &Tracks,
    other: &LinkMotion,
    own: &LinkMotion,
    points: &[usize],
    min_co: usize,
    limit_m: f64,
) -> f64 {
    let rms = |link: &LinkMotion| {
        let r: Vec<(f64, f64)> = points
            .par_iter()
            .filter_map(|&i| super::motion::point_residual_split(tracks, link, i, min_co))
            .collect();
        if r.is_empty() || r.len() * 2 < points.len() {
            return None;
        }
        let n = r.len() as f64;
        let (full, across) = r.iter().fold((0.0, 0.0), |(f, a), (x, y)| (f + x, a + y));
        Some(((full / n).sqrt(), (across / n).sqrt()))
    };
    let (Some((full, across)), Some((_, own_across))) = (rms(other), rms(own)) else {
        return f64::INFINITY;
    };
    let along = (full * full - across * across).max(0.0).sqrt();
    if across < limit_m && across <= 2.0 * own_across && along >= 2.0 * across {
        across
    } else {
        f64::INFINITY
    }
}

/// Moves cluster `from` into cluster `into` and refits the joined motion.
fn join(
    tracks: &Tracks,
    clusters: &mut Vec<Vec<usize>>,
    links: &mut Vec<LinkMotion>,
    mcfg: &MotionConfig,
    from: usize,
    into: usize,
) {
    let moved = clusters.remove(from);
    links.remove(from);
    let into = if into > from { into - 1 } else { into };
    clusters[into].extend(moved);
    clusters[into].sort_unstable();
    links[into] = link_motions(tracks, &clusters[into..=into], mcfg).remove(0);
}

/// The paper's merging: join the pair with the lowest residual while it is below alpha x the
/// median residual over all pairs.
fn merge_paper(
    tracks: &Tracks,
    clusters: &mut Vec<Vec<usize>>,
    links: &mut Vec<LinkMotion>,
    mcfg: &MotionConfig,
    cfg: &DiscoveryConfig,
) {
    while links.len() > 1 {
        let mut pairs = Vec::new();
        for a in 0..links.len() {
            for b in a + 1..links.len() {
                if let Some(f) = fit_joint(&links[a], &links[b], Rules::Paper, &cfg.fit) {
                    pairs.push((a, b, f.residual));
                }
            }
        }
        if pairs.is_empty() {
            return;
        }
        let mut rs: Vec<f64> = pairs.iter().map(|p| p.2).collect();
        let mid = rs.len() / 2;
        let (_, med, _) = rs.select_nth_unstable_by(mid, f64::total_cmp);
        let limit = cfg.paper_alpha * *med;
        let Some(&(a, b, r)) = pairs.iter().min_by(|x, y| x.2.total_cmp(&y.2)) else {
            return;
        };
        if r >= limit {
            return;
        }
        join(tracks, clusters, links, mcfg, b, a);
    }
}

/// The paper's rule for tiny clusters: absorb into the spatially nearest cluster.
fn absorb_nearest(
    tracks: &Tracks,
    clusters: &mut Vec<Vec<usize>>,
    links: &mut Vec<LinkMotion>,
    mcfg: &MotionConfig,
    min_points: usize,
) {
    while let Some(small) = (0..clusters.len()).find(|&c| clusters[c].len() < min_points) {
        if clusters.len() == 1 {
            return;
        }
        let c0 = links[small].centroid;
        let target = (0..clusters.len())
            .filter(|&c| c != small)
            .min_by(|&a, &b| {
                (links[a].centroid - c0)
                    .norm()
                    .total_cmp(&(links[b].centroid - c0).norm())
            })
            .unwrap_or(0);
        join(tracks, clusters, links, mcfg, small, target);
    }
}

/// Fits every pair, builds the spanning tree and the model with links numbered breadth-first
/// from the root (root = link 0).
fn build_model(
    links: &[LinkMotion],
    labels: &[i64],
    cfg: &DiscoveryConfig,
    reference_frame: usize,
    n: usize,
) -> Result<(KinematicModel, Vec<JointFit>)> {
    let l = links.len();
    if l == 0 {
        return Err(OrigamiError::invalid(
            "no link could be formed: too few keypoints are tracked long enough",
        ));
    }
    // A fit's residual is measured on its child (centroid and size), so a pair is fitted both
    // ways and weighs by the better fit: the tree must not depend on the order of the
    // clusters. (The mean of the two lost a hard-noise tree topology of `origami demo` that
    // the smaller keeps.) The tree's edges then take their fits from here.
    let mut fit_of: Vec<Vec<Option<JointFit>>> = (0..l)
        .map(|p| {
            (0..l)
                .map(|c| (p != c).then(|| fit_joint(&links[p], &links[c], cfg.rules, &cfg.fit)))
                .map(Option::flatten)
                .collect()
        })
        .collect();
    let residual: Vec<Vec<Option<f64>>> = (0..l)
        .map(|a| {
            (0..l)
                .map(|b| {
                    let (x, y) = (&fit_of[a][b], &fit_of[b][a]);
                    match (
                        x.as_ref().map(|f| f.residual),
                        y.as_ref().map(|f| f.residual),
                    ) {
                        (Some(x), Some(y)) => Some(x.min(y)),
                        (x, y) => x.or(y),
                    }
                })
                .collect()
        })
        .collect();
    let paths: Vec<Vec<Option<[f64; 3]>>> = links
        .iter()
        .map(|lm| {
            (0..lm.poses.len())
                .map(|t| lm.centroid_at(t).map(|c| [c.x, c.y, c.z]))
                .collect()
        })
        .collect();
    let root = least_moving(&paths);
    let tree = spanning_tree(&residual, root);
    if tree.edges.len() + 1 != l {
        return Err(OrigamiError::invalid(format!(
            "the links cannot be connected into one tree: {} of {l} links share no frames with the rest",
            l - 1 - tree.edges.len()
        )));
    }
    // New numbering: root 0, then children in breadth-first order.
    let mut order = vec![root];
    order.extend(tree.edges.iter().map(|&(_, c)| c));
    let mut new_id = vec![0usize; l];
    for (k, &old) in order.iter().enumerate() {
        new_id[old] = k;
    }
    let mut joints = Vec::with_capacity(l - 1);
    let mut fits = Vec::with_capacity(l - 1);
    for &(p, c) in &tree.edges {
        let fit = fit_of[p][c].take().ok_or_else(|| {
            OrigamiError::invalid(format!(
                "links {p} and {c} are never seen in the same frame"
            ))
        })?;

        joints.push(joint_from_fit(
            &fit, &links[p], &links[c], new_id[p], new_id[c],
        ));
        fits.push(fit);
    }
    let mut reference_points = vec![None; n];
    for lm in links {
        for (k, &i) in lm.members.iter().enumerate() {
            let x = lm.reference[k];
            reference_points[i] = lm.aligned[k].then_some([x.x, x.y, x.z]);
        }
    }
    // A keypoint the motion never aligned has no position on its link: it belongs to none.
    let labels: Vec<i64> = labels
        .iter()
        .zip(&reference_points)
        .map(|(&x, r)| {
            if x < 0 || r.is_none() {
                -1
            } else {
                new_id[x as usize] as i64
            }
        })
        .collect();
    let mut link_list: Vec<Link> = (0..l)
        .map(|id| Link {
            id,
            num_keypoints: 0,
        })
        .collect();
    for &x in &labels {
        if x >= 0 {
            link_list[x as usize].num_keypoints += 1;
        }
    }
    for (i, r) in reference_points.iter_mut().enumerate() {
        if labels[i] < 0 {
            *r = None;
        }
    }
    let model = KinematicModel {
        format: MODEL_FORMAT.into(),
        num_keypoints: n,
        labels,
        root: 0,
        links: link_list,
        joints,
        reference_frame,
        reference_points,
        warnings: Vec::new(),
        diagnostics: None,
    };
    Ok((model, fits))
}

/// A model joint from a fit, with the sign conventions: a revolute axis points towards the
/// camera (negative z, the OpenCV optical axis), its reference vector from the axis to the
/// child's centroid; a prismatic axis points from the parent's centroid towards the child's.
fn joint_from_fit(
    fit: &JointFit,
    parent: &LinkMotion,
    child: &LinkMotion,
    p: usize,
    c: usize,
) -> Joint {
    let mut axis = fit.axis.normalize();
    let arr = |v: Vector3<f64>| [v.x, v.y, v.z];
    match fit.joint_type {
        JointType::Revolute => {
            let key = if axis.z.abs() > 1e-6 {
                axis.z
            } else if axis.y.abs() > 1e-6 {
                axis.y
            } else {
                axis.x
            };
            if key > 0.0 {
                axis = -axis;
            }
            let o = fit.origin.unwrap_or(child.centroid);
            let d = child.centroid - o;
            let perp = d - axis * d.dot(&axis);
            let v = if perp.norm() > 1e-9 {
                perp.normalize()
            } else {
                perpendicular(&axis)
            };
            Joint {
                parent: p,
                child: c,
                joint_type: JointType::Revolute,
                axis: arr(axis),
                origin: Some(arr(o)),
                reference_vector: Some(arr(v)),
                residual: fit.residual,
                q_range: [0.0, 0.0],
                warning: None,
            }
        }
        JointType::Prismatic => {
            if axis.dot(&(child.centroid - parent.centroid)) < 0.0 {
                axis = -axis;
            }
            Joint {
                parent: p,
                child: c,
                joint_type: JointType::Prismatic,
                axis: arr(axis),
                origin: None,
                reference_vector: None,
                residual: fit.residual,
                q_range: [0.0, 0.0],
                warning: None,
            }
        }
    }
}

/// A link whose keypoints' RMS distance from a line is below this many times the point noise
/// is refused: its width cannot be told from the noise (exactly collinear points, after
/// tracking noise, fit a reference shape about 0.4 sigma wide), its poses' roll about the line
/// is noise, and the axes fitted to it are tens of degrees off.
const MIN_WIDTH_SIGMAS: f64 = 1.0;
/// Below this many sigmas a link gets a warning (axes off by several degrees in tests).
const WARN_WIDTH_SIGMAS: f64 = 1.5;
/// Per-frame rotation uncertainty about a link's least-determined axis above which it gets
/// the same warning (rad).
const WARN_ROLL_STD_RAD: f64 = 0.1;

/// Refuses or warns about links whose keypoints lie (nearly) on a line at the tracking noise.
/// Kabsch's rotation about a link's least-determined axis has standard deviation
/// σ / sqrt(λmin(J)), J = Σ (|d|² I - d dᵀ) over its points' offsets d from their centroid and
/// σ the per-axis point noise (from `point_rms_m`, the RMS 3D residual: √3 σ); sqrt(λmin / n)
/// is the points' RMS distance from that axis, their width. Exactly collinear links are
/// refused earlier, as they have no pose at all.
fn check_thin_links(model: &mut KinematicModel, point_rms_m: f64) -> Result<()> {
    let sigma = point_rms_m / 3f64.sqrt();
    for link in 0..model.num_links() {
        let pts: Vec<(usize, Vector3<f64>)> = (0..model.num_keypoints)
            .filter(|&i| model.labels[i] == link as i64)
            .filter_map(|i| model.reference_points[i].map(|p| (i, Vector3::from(p))))
            .collect();
        if pts.len() < 3 || sigma <= 0.0 {
            continue;
        }
        let c = pts.iter().map(|(_, p)| p).sum::<Vector3<f64>>() / pts.len() as f64;
        let j = super::motion::rotation_information(pts.iter().map(|(_, p)| p), &c);
        let lmin = nalgebra::SymmetricEigen::new(j).eigenvalues.min().max(0.0);
        let width = (lmin / pts.len() as f64).sqrt();
        let roll = sigma / lmin.sqrt().max(f64::MIN_POSITIVE);
        let what = || {
            let shown: Vec<String> = pts.iter().take(6).map(|(i, _)| i.to_string()).collect();
            format!(
                "link {link}'s {} keypoints ({}{}) lie within {:.2} mm (RMS) of a line, {:.1} times the tracking noise (about {:.2} mm): its rotation about that line is uncertain by {:.0} deg per frame",
                pts.len(),
                shown.join(", "),
                if pts.len() > 6 { ", ..." } else { "" },
                width * 1e3,
                width / sigma,
                sigma * 1e3,
                roll.to_degrees()
            )
        };
        if width < MIN_WIDTH_SIGMAS * sigma {
            return Err(OrigamiError::invalid(format!(
                "{}, so no joint axis can be fitted to it (its points are nearly collinear); track keypoints across its width",
                what()
            )));
        }
        if width < WARN_WIDTH_SIGMAS * sigma || roll > WARN_ROLL_STD_RAD {
            model.warnings.push(format!(
                "{}; the axes of its joints may be off by degrees: track keypoints across its width",
                what()
            ));
        }
    }
    Ok(())
}

/// Runs the online estimator over the demonstration for q ranges and excitation warnings.
fn finish_ranges(
    model: &mut KinematicModel,
    tracks: &Tracks,
    cfg: &DiscoveryConfig,
    point_rms_m: f64,
) -> Result<Vec<Vec<f64>>> {
    let unassigned = model.labels.iter().filter(|&&l| l < 0).count();
    if unassigned * 10 > model.num_keypoints {
        model.warnings.push(format!(
            "{unassigned} of the {} keypoints belong to no link: no link's rigid motion explains their tracks (identity swaps, drifting or mistracked points, or a part with fewer than {} tracked keypoints)",
            model.num_keypoints,
            cfg.min_link_points
        ));
    }
    if model.joints.is_empty() {
        // One rigid link is an answer, not an error (a rigid object is one), but it is seldom
        // what a demonstration was recorded for: say so where the user looks.
        model.warnings.push(format!(
            "no joint found: the {} keypoints moved as one rigid body (or not at all) in the demonstration; record one that moves every joint",
            model.num_keypoints
        ));
        return Ok(vec![Vec::new(); tracks.num_frames()]);
    }
    let mut est = OnlineEstimator::new(model)?;
    // The model's diagnostics, where the estimator reads the noise from, come after this.
    // Its warnings are not added: a joint over their bound has a parent whose roll is at
    // least as uncertain, which check_thin_links has named already.
    est.set_point_noise(Some(point_rms_m / 3f64.sqrt()).filter(|s| *s > 0.0))?;
    let (qs, valid) = est.estimate_tracks(tracks)?;
    for (k, joint) in model.joints.iter_mut().enumerate() {
        let mut vals: Vec<f64> = qs
            .iter()
            .zip(&valid)
            .filter(|(_, v)| v[k])
            .map(|(q, _)| q[k])
            .collect();
        // A hinge that turned through ±π from the reference frame reads as a jump of 2π:
        // its range is the arc it swept, not the whole circle.
        if joint.joint_type == JointType::Revolute && !vals.is_empty() {
            vals = crate::unwrap_circular(&vals);
        }
        let lo = vals.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = vals.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        joint.q_range = if lo.is_finite() { [lo, hi] } else { [0.0, 0.0] };
        let range = joint.q_range[1] - joint.q_range[0];
        let (limit, unit, shown) = match joint.joint_type {
            JointType::Revolute => (cfg.min_excitation_rad, "deg", range.to_degrees()),
            JointType::Prismatic => (cfg.min_excitation_m, "mm", range * 1e3),
        };
        if range < limit {
            let msg = format!(
                "joint {} -> {} ({}) moved only {shown:.1} {unit} in the demonstration: its axis is not trustworthy; record a demonstration that moves it more",
                joint.parent,
                joint.child,
                joint.joint_type.name()
            );
            joint.warning = Some(msg.clone());
            model.warnings.push(msg);
        }
    }
    Ok(qs)
}
