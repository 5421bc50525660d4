//! Scoring one discovered model against the truth (FORMATS.md §4): the per-model [`Scores`].

use super::ari::adjusted_rand_index;
use super::axis::{
    Line, child_centroid, direction_error_deg, distance_to_line, nearest_point, true_axis,
};
use super::matching::{map_joints, match_links, topology_matches};
use super::q::{QScores, Unit, score_q};
use crate::error::{OrigamiError, Result};
use crate::model::{JointType, KinematicModel};
use crate::truth::Truth;
use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// How the q metrics are sampled and binned.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScoreConfig {
    /// Random test pairs (start, goal) for the displacement RMSE; the paper uses 500.
    pub pairs: usize,
    /// Seed of the pair draw, so that two runs score the same pairs.
    pub seed: u64,
    /// Equal-width bins of q* for the absolute-bias profile.
    pub bias_bins: usize,
    /// Quantile bins of |Δq*| for the displacement-error profile.
    pub disp_bins: usize,
}

impl Default for ScoreConfig {
    fn default() -> Self {
        Self {
            pairs: 500,
            seed: 0,
            bias_bins: 8,
            disp_bins: 4,
        }
    }
}

/// The scores of one true joint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JointScore {
    /// Index of the true joint.
    pub true_joint: usize,
    /// The true joint's type.
    pub joint_type: JointType,
    /// The model joint matched to it, if any.
    pub model_joint: Option<usize>,
    /// The matched model joint's type.
    pub model_type: Option<JointType>,
    /// Whether a model joint was matched and has the true type.
    pub type_correct: bool,
    /// Axis direction error (degrees, sign-free) of the matched joint.
    pub axis_dir_err_deg: Option<f64>,
    /// Axis position error (mm), for a true revolute joint matched by a revolute one.
    pub axis_pos_err_mm: Option<f64>,
    /// q metrics; None when unmatched, of the wrong type (its q is in other units), or
    /// estimated in fewer than two test configurations.
    pub q: Option<QScores>,
}

/// Means over the matched joints of one true type, in that type's display unit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TypeSummary {
    /// Degrees for revolute, millimetres for prismatic (the axis direction is always degrees).
    pub unit: Unit,
    /// True joints of this type.
    pub joints: usize,
    /// Of those, matched to a model joint.
    pub matched: usize,
    /// Of those, matched with the right type.
    pub type_correct: usize,
    /// Mean axis direction error (degrees).
    pub axis_dir_err_deg: Option<f64>,
    /// Mean axis position error (mm); revolute only.
    pub axis_pos_err_mm: Option<f64>,
    /// Mean range error.
    pub range_err: Option<f64>,
    /// Mean displacement RMSE.
    pub disp_rmse: Option<f64>,
    /// Mean of the joints' largest |binned bias|.
    pub max_abs_bias: Option<f64>,
    /// Mean absolute error after the offset (RMS).
    pub abs_rms: Option<f64>,
}

/// Everything Table I reports about one discovered model, and the detail behind it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scores {
    /// The truth's kind (generator or task name).
    pub kind: String,
    /// Segmentation ARI (unassigned keypoints as one extra cluster).
    pub ari: f64,
    /// Links the model found.
    pub links_est: usize,
    /// True links.
    pub links_true: usize,
    /// links_est == links_true.
    pub links_right: bool,
    /// Same number of links and the joint edges map exactly onto the true ones.
    pub topology_right: bool,
    /// For each model link, the true link it was matched to.
    pub link_match: Vec<Option<usize>>,
    /// Fraction of matched joints with the right type; None when no joint matched.
    pub type_accuracy: Option<f64>,
    /// One entry per true joint, in the truth's order.
    pub joints: Vec<JointScore>,
    /// Summary of the true revolute joints; None when the truth has none.
    pub revolute: Option<TypeSummary>,
    /// Summary of the true prismatic joints; None when the truth has none.
    pub prismatic: Option<TypeSummary>,
}

fn check_inputs(
    model: &KinematicModel,
    truth: &Truth,
    q: &[Vec<f64>],
    valid: &[Vec<bool>],
    cfg: &ScoreConfig,
) -> Result<()> {
    model.validate()?;
    truth.validate()?;
    let bad = |m: String| Err(OrigamiError::invalid(m));
    if model.num_keypoints != truth.n {
        return bad(format!(
            "the model has {} keypoints, the truth N = {}",
            model.num_keypoints, truth.n
        ));
    }
    if model.reference_frame >= truth.t {
        return bad(format!(
            "reference_frame {} is not a demo frame (T = {})",
            model.reference_frame, truth.t
        ));
    }
    let j = model.joints.len();
    if q.len() != truth.m || valid.len() != truth.m {
        return bad(format!(
            "q-hat has {} rows and validity {}, the test set M = {}",
            q.len(),
            valid.len(),
            truth.m
        ));
    }
    if let Some(i) = (0..truth.m).find(|&i| q[i].len() != j || valid[i].len() != j) {
        return bad(format!(
            "test row {i}: q-hat has {} and validity {} entries, the model J = {j}",
            q[i].len(),
            valid[i].len()
        ));
    }
    if truth
        .joints
        .iter()
        .any(|tj| tj.q_test.iter().any(|x| !x.is_finite()))
    {
        return bad("the truth's q_test holds a non-finite value".into());
    }
    if cfg.bias_bins == 0 || cfg.disp_bins == 0 {
        return bad("bias_bins and disp_bins must be at least 1".into());
    }
    Ok(())
}

/// `n` random ordered pairs of distinct test configurations, reproducible from `seed`.
fn draw_pairs(m: usize, n: usize, seed: u64) -> Vec<(usize, usize)> {
    if m < 2 {
        return Vec::new();
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let a = rng.random_range(0..m);
            let b = rng.random_range(0..m - 1);
            (a, if b >= a { b + 1 } else { b })
        })
        .collect()
}

/// Joint-level inputs that stay the same for every true joint.
struct Ctx<'a> {
    model: &'a KinematicModel,
    truth: &'a Truth,
    q: &'a [Vec<f64>],
    valid: &'a [Vec<bool>],
    pairs: &'a [(usize, usize)],
    cfg: &'a ScoreConfig,
}

fn score_joint(cx: &Ctx, k: usize, model_joint: Option<usize>) -> Result<JointScore> {
    let tj = &cx.truth.joints[k];
    let mut s = JointScore {
        true_joint: k,
        joint_type: tj.joint_type,
        model_joint,
        model_type: None,
        type_correct: false,
        axis_dir_err_deg: None,
        axis_pos_err_mm: None,
        q: None,
    };
    let Some(mk) = model_joint else { return Ok(s) };
    let mj = &cx.model.joints[mk];
    let frame = cx.model.reference_frame;
    let axis = true_axis(cx.truth, tj, frame)?;
    let est_dir = Vector3::from(mj.axis);
    s.model_type = Some(mj.joint_type);
    s.type_correct = mj.joint_type == tj.joint_type;
    s.axis_dir_err_deg = Some(direction_error_deg(&axis.dir, &est_dir));
    if let (JointType::Revolute, JointType::Revolute, Some(o)) =
        (tj.joint_type, mj.joint_type, mj.origin)
    {
        let foot = nearest_point(&axis, &child_centroid(cx.truth, tj, frame));
        let est = Line {
            point: Vector3::from(o),
            dir: est_dir.normalize(),
        };
        s.axis_pos_err_mm = Some(distance_to_line(&est, &foot) * 1000.0);
    }
    if s.type_correct {
        let est: Vec<Option<f64>> = (0..cx.truth.m)
            .map(|i| (cx.valid[i][mk] && cx.q[i][mk].is_finite()).then_some(cx.q[i][mk]))
            .collect();
        s.q = score_q(
            &est,
            &tj.q_test,
            tj.joint_type,
            cx.pairs,
            (cx.cfg.bias_bins, cx.cfg.disp_bins),
        );
    }
    Ok(s)
}

fn mean_of(v: impl Iterator<Item = f64>) -> Option<f64> {
    let (n, sum) = v.fold((0usize, 0.0), |(n, s), x| (n + 1, s + x));
    (n > 0).then(|| sum / n as f64)
}

fn summarize(joints: &[JointScore], t: JointType) -> Option<TypeSummary> {
    let of: Vec<&JointScore> = joints.iter().filter(|j| j.joint_type == t).collect();
    if of.is_empty() {
        return None;
    }
    let qs = || of.iter().filter_map(|j| j.q.as_ref());
    Some(TypeSummary {
        unit: Unit::of(t),
        joints: of.len(),
        matched: of.iter().filter(|j| j.model_joint.is_some()).count(),
        type_correct: of.iter().filter(|j| j.type_correct).count(),
        axis_dir_err_deg: mean_of(of.iter().filter_map(|j| j.axis_dir_err_deg)),
        axis_pos_err_mm: mean_of(of.iter().filter_map(|j| j.axis_pos_err_mm)),
        range_err: mean_of(qs().map(|q| q.range_err)),
        disp_rmse: mean_of(qs().filter_map(|q| q.disp_rmse)),
        max_abs_bias: mean_of(qs().map(|q| q.max_abs_bias)),
        abs_rms: mean_of(qs().map(|q| q.abs_rms)),
    })
}

/// Scores a discovered model against the truth of its demonstration.
///
/// `q_test[i][j]` is the model's estimate of its joint j in test configuration i (M x J, in
/// the model's joint order) and `valid[i][j]` whether it could be estimated; the estimates
/// are an input so that scoring does not depend on the estimator. Links are matched by the
/// Hungarian method on shared keypoints, the true axes are taken at the model's
/// `reference_frame`, and q is compared up to a sign and an offset per joint.
///
/// # Errors
/// [`OrigamiError::InvalidInput`] when the model or truth is inconsistent, or the shapes of
/// `q_test` and `valid` are not M x J.
pub fn score(
    model: &KinematicModel,
    truth: &Truth,
    q_test: &[Vec<f64>],
    valid: &[Vec<bool>],
    cfg: &ScoreConfig,
) -> Result<Scores> {
    check_inputs(model, truth, q_test, valid, cfg)?;
    let ari = adjusted_rand_index(&truth.labels, &model.labels)?;
    let links = match_links(
        &truth.labels,
        truth.links.len(),
        &model.labels,
        model.num_links(),
    )?;
    let joint_map = map_joints(model, truth, &links);
    let pairs = draw_pairs(truth.m, cfg.pairs, cfg.seed);
    let cx = Ctx {
        model,
        truth,
        q: q_test,
        valid,
        pairs: &pairs,
        cfg,
    };
    let joints = (0..truth.joints.len())
        .map(|k| score_joint(&cx, k, joint_map[k]))
        .collect::<Result<Vec<_>>>()?;
    let matched = joints.iter().filter(|j| j.model_joint.is_some()).count();
    let correct = joints.iter().filter(|j| j.type_correct).count();
    Ok(Scores {
        kind: truth.kind.clone(),
        ari,
        links_est: model.num_links(),
        links_true: truth.links.len(),
        links_right: model.num_links() == truth.links.len(),
        topology_right: topology_matches(model, truth, &joint_map),
        link_match: links,
        type_accuracy: (matched > 0).then(|| correct as f64 / matched as f64),
        revolute: summarize(&joints, JointType::Revolute),
        prismatic: summarize(&joints, JointType::Prismatic),
        joints,
    })
}
