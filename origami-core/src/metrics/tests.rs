//! End-to-end checks of [`score`] on a hand-built three-link truth whose true axes at the
//! reference frame are worked out by hand below, not by the code under test.
//!
//! The mechanism: link 0 (root) -- revolute about its local z through (0.1, 0, 0) -- link 1
//! -- prismatic along link 1's local x -- link 2. At demo frame f the root is rotated by
//! f * 45 degrees about the camera x axis, so at the models' reference frame 2 it is rotated
//! by exactly 90 degrees: local (x, y, z) -> camera (x, -z, y).

use super::*;
use crate::error::OrigamiError;
use crate::model::{Joint, JointType, KinematicModel, Link, MODEL_FORMAT};
use crate::truth::{Truth, TruthJoint, TruthLink};
use nalgebra::{Matrix3, Vector3};
use std::f64::consts::FRAC_PI_4;

const M: usize = 40;
const REV_AXIS_AT_2: [f64; 3] = [0.0, -1.0, 0.0];
const REV_ORIGIN_AT_2: [f64; 3] = [0.1, 0.0, 1.2];
/// q of the revolute joint at frame 2 is 0.5 rad, so the prismatic axis, link 1's local x,
/// is R_x(90°) (cos 0.5, sin 0.5, 0).
fn pris_axis_at_2() -> [f64; 3] {
    [0.5f64.cos(), 0.0, 0.5f64.sin()]
}

fn rot_x(a: f64) -> Matrix3<f64> {
    Matrix3::new(1.0, 0.0, 0.0, 0.0, a.cos(), -a.sin(), 0.0, a.sin(), a.cos())
}

fn rot_z(a: f64) -> Matrix3<f64> {
    Matrix3::new(a.cos(), -a.sin(), 0.0, a.sin(), a.cos(), 0.0, 0.0, 0.0, 1.0)
}

fn rows(r: &Matrix3<f64>, t: &Vector3<f64>) -> [[f64; 4]; 3] {
    std::array::from_fn(|i| [r[(i, 0)], r[(i, 1)], r[(i, 2)], t[i]])
}

fn q0_test(i: usize) -> f64 {
    -0.8 + 2.0 * i as f64 / (M - 1) as f64
}

fn q1_test(i: usize) -> f64 {
    // 7 and 40 are coprime: a shuffled 0..0.05, uncorrelated with the revolute joint.
    0.05 * ((i * 7) % M) as f64 / (M - 1) as f64
}

fn truth_joint(
    parent: usize,
    joint_type: JointType,
    axis: [f64; 3],
    origin: [f64; 3],
) -> TruthJoint {
    TruthJoint {
        parent,
        child: parent + 1,
        joint_type,
        axis_local: axis,
        origin_local: origin,
        axis,
        origin: [origin[0], origin[1], origin[2] + 1.0],
        limits: [-2.0, 2.0],
        q_demo: Vec::new(),
        q_test: Vec::new(),
    }
}

fn truth() -> Truth {
    let (q0_demo, q1_demo) = ([0.0, 0.25, 0.5], [0.0, 0.01, 0.02]);
    let o0 = Vector3::new(0.1, 0.0, 0.0);
    let poses = (0..3)
        .map(|f| {
            let (r0, p0) = (
                rot_x(f as f64 * FRAC_PI_4),
                Vector3::new(0.0, 0.0, 1.0 + 0.1 * f as f64),
            );
            let r1 = r0 * rot_z(q0_demo[f]);
            let p1 = p0 + r0 * (o0 - rot_z(q0_demo[f]) * o0);
            let p2 = p1 + r1 * Vector3::new(q1_demo[f], 0.0, 0.0);
            vec![rows(&r0, &p0), rows(&r1, &p1), rows(&r1, &p2)]
        })
        .collect();
    let mut rev = truth_joint(0, JointType::Revolute, [0.0, 0.0, 1.0], [0.1, 0.0, 0.0]);
    let mut pris = truth_joint(1, JointType::Prismatic, [1.0, 0.0, 0.0], [0.2, 0.0, 0.0]);
    (rev.q_demo, rev.q_test) = (q0_demo.to_vec(), (0..M).map(q0_test).collect());
    (pris.q_demo, pris.q_test) = (q1_demo.to_vec(), (0..M).map(q1_test).collect());
    let centroids = [[0.05, 0.02, 0.0], [0.2, 0.0, 0.05], [0.3, 0.01, 0.0]];
    Truth {
        n: 30,
        t: 3,
        m: M,
        kind: "test".into(),
        labels: (0..30).map(|i| i / 10).collect(),
        root: 0,
        links: (0..3)
            .map(|id| TruthLink {
                id,
                centroid_local: centroids[id],
            })
            .collect(),
        joints: vec![rev, pris],
        link_poses_demo: poses,
    }
}

fn joint(
    parent: usize,
    child: usize,
    joint_type: JointType,
    axis: [f64; 3],
    origin: Option<[f64; 3]>,
) -> Joint {
    Joint {
        parent,
        child,
        joint_type,
        axis,
        origin,
        reference_vector: origin.map(|_| normal_to(axis)),
        residual: 0.0,
        q_range: [0.0, 1.0],
        warning: None,
    }
}

/// A unit vector normal to `axis`, any one: scoring takes q as given.
fn normal_to(axis: [f64; 3]) -> [f64; 3] {
    let a = Vector3::from(axis);
    let e = if a.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    (e - a * e.dot(&a)).normalize().into()
}

fn model(labels: Vec<i64>, root: usize, joints: Vec<Joint>) -> KinematicModel {
    let links = (0..joints.len() + 1)
        .map(|id| Link {
            id,
            num_keypoints: labels.iter().filter(|&&l| l == id as i64).count(),
        })
        .collect();
    KinematicModel {
        format: MODEL_FORMAT.into(),
        num_keypoints: labels.len(),
        reference_points: vec![None; labels.len()],
        labels,
        root,
        links,
        joints,
        reference_frame: 2,
        warnings: Vec::new(),
        diagnostics: None,
    }
}

fn perfect_model() -> KinematicModel {
    model(
        (0..30).map(|i| i / 10).collect(),
        0,
        vec![
            joint(
                0,
                1,
                JointType::Revolute,
                REV_AXIS_AT_2,
                Some(REV_ORIGIN_AT_2),
            ),
            joint(1, 2, JointType::Prismatic, pris_axis_at_2(), None),
        ],
    )
}

/// q-hat rows from per-joint functions of the test index; every entry valid.
fn q_from(cols: &[&dyn Fn(usize) -> f64]) -> (Vec<Vec<f64>>, Vec<Vec<bool>>) {
    let q = (0..M)
        .map(|i| cols.iter().map(|f| f(i)).collect())
        .collect();
    (q, vec![vec![true; cols.len()]; M])
}

fn run(m: &KinematicModel, q: &(Vec<Vec<f64>>, Vec<Vec<bool>>)) -> Scores {
    score(m, &truth(), &q.0, &q.1, &ScoreConfig::default()).unwrap()
}

fn tilted(a: [f64; 3], about: Vector3<f64>, deg: f64) -> [f64; 3] {
    let r = nalgebra::Rotation3::from_axis_angle(
        &nalgebra::Unit::new_normalize(about),
        deg.to_radians(),
    );
    (r * Vector3::from(a)).into()
}

fn assert_q_perfect(q: &QScores) {
    assert!(q.range_err < 1e-9 && q.disp_rmse.unwrap() < 1e-9, "{q:?}");
    assert!(q.max_abs_bias < 1e-9 && q.abs_rms < 1e-9, "{q:?}");
}

#[test]
fn the_truth_itself_scores_perfectly() {
    let s = run(&perfect_model(), &q_from(&[&q0_test, &q1_test]));
    assert_eq!(s.ari, 1.0);
    assert!(s.links_right && s.topology_right);
    assert_eq!(s.type_accuracy, Some(1.0));
    for j in &s.joints {
        assert!(j.type_correct);
        assert!(j.axis_dir_err_deg.unwrap() < 1e-9, "{j:?}");
        let q = j.q.as_ref().unwrap();
        assert_eq!((q.sign, q.valid_rows, q.pairs), (1, M, 500));
        assert_q_perfect(q);
    }
    assert!(s.joints[0].axis_pos_err_mm.unwrap() < 1e-9);
    assert_eq!(s.joints[1].axis_pos_err_mm, None);
    let rev = s.revolute.as_ref().unwrap();
    assert_eq!(
        (rev.unit, rev.joints, rev.matched, rev.type_correct),
        (Unit::Deg, 1, 1, 1)
    );
    assert_eq!(s.prismatic.as_ref().unwrap().unit, Unit::Mm);
}

#[test]
fn axes_are_compared_at_the_models_reference_frame() {
    // The truth's `axis` field is the camera axis at frame 0, 90 degrees off at frame 2.
    let mut m = perfect_model();
    m.joints[0].axis = truth().joints[0].axis;
    let s = run(&m, &q_from(&[&q0_test, &q1_test]));
    assert!((s.joints[0].axis_dir_err_deg.unwrap() - 90.0).abs() < 1e-9);
    // At frame 0 the root is unrotated and q = 0: the frame-0 axes are exactly right.
    m.reference_frame = 0;
    m.joints[0].origin = Some(truth().joints[0].origin);
    m.joints[1].axis = [1.0, 0.0, 0.0];
    let s = run(&m, &q_from(&[&q0_test, &q1_test]));
    assert!(s.joints.iter().all(|j| j.axis_dir_err_deg.unwrap() < 1e-9));
    assert!(s.joints[0].axis_pos_err_mm.unwrap() < 1e-9);
}

#[test]
fn a_tilted_axis_reports_its_tilt() {
    let mut m = perfect_model();
    m.joints[0].axis = tilted(REV_AXIS_AT_2, Vector3::x(), 5.0);
    m.joints[1].axis = tilted(pris_axis_at_2(), Vector3::y(), -2.0).map(|a| -a);
    let s = run(&m, &q_from(&[&q0_test, &q1_test]));
    assert!((s.joints[0].axis_dir_err_deg.unwrap() - 5.0).abs() < 1e-9);
    assert!((s.joints[1].axis_dir_err_deg.unwrap() - 2.0).abs() < 1e-9);
    // The tilted line still passes through the true origin; the foot of the child centroid
    // on the true axis is 5 cm along it, (0.1, -0.05, 1.2), so it is 50 sin 5° mm away.
    let expect = 50.0 * 5f64.to_radians().sin();
    assert!((s.joints[0].axis_pos_err_mm.unwrap() - expect).abs() < 1e-9);
}

#[test]
fn an_offset_axis_reports_its_offset() {
    let mut m = perfect_model();
    m.joints[0].origin = Some([0.103, 0.0, 1.2]);
    let s = run(&m, &q_from(&[&q0_test, &q1_test]));
    assert!((s.joints[0].axis_pos_err_mm.unwrap() - 3.0).abs() < 1e-9);
    assert!(s.joints[0].axis_dir_err_deg.unwrap() < 1e-9);
    // Moving the origin along the axis names the same line.
    m.joints[0].origin = Some([0.1, 0.4, 1.2]);
    let s = run(&m, &q_from(&[&q0_test, &q1_test]));
    assert!(s.joints[0].axis_pos_err_mm.unwrap() < 1e-9);
}

#[test]
fn sign_flips_offsets_and_wrapping_do_not_count() {
    let s = run(
        &perfect_model(),
        &q_from(&[&|i| 0.7 - q0_test(i), &|i| 0.01 - q1_test(i)]),
    );
    for j in &s.joints {
        let q = j.q.as_ref().unwrap();
        assert_eq!(q.sign, -1);
        assert_q_perfect(q);
    }
    let q = s.joints[0].q.as_ref().unwrap();
    assert!((q.offset - 0.7f64.to_degrees()).abs() < 1e-9);
    // q-hat = q* + 2.5 as atan2 reports it: the upper part of the range wraps to -π.
    let wrapped = |i: usize| (q0_test(i) + 2.5).sin().atan2((q0_test(i) + 2.5).cos());
    assert!((0..M).any(|i| wrapped(i) < 0.0));
    let s = run(&perfect_model(), &q_from(&[&wrapped, &q1_test]));
    assert_q_perfect(s.joints[0].q.as_ref().unwrap());
}

#[test]
fn known_q_errors_over_the_valid_rows_only() {
    // Only rows 3 and 30 are estimated: range and every displacement are 1.1 x the truth's.
    // Enough pairs that some (1 in 780 on average) join the two.
    let (q, mut valid) = q_from(&[&|i| 1.1 * q0_test(i), &q1_test]);
    valid
        .iter_mut()
        .enumerate()
        .filter(|(i, _)| *i != 3 && *i != 30)
        .for_each(|(_, v)| v[0] = false);
    let cfg = ScoreConfig {
        pairs: 20_000,
        ..ScoreConfig::default()
    };
    let s = score(&perfect_model(), &truth(), &q, &valid, &cfg).unwrap();
    let j = s.joints[0].q.as_ref().unwrap();
    let expect = 0.1 * (q0_test(30) - q0_test(3)).to_degrees();
    assert_eq!(j.valid_rows, 2);
    assert!(j.pairs > 0 && j.pairs < 200, "{}", j.pairs);
    assert!((j.range_err - expect).abs() < 1e-9 && (j.disp_rmse.unwrap() - expect).abs() < 1e-9);
    assert_q_perfect(s.joints[1].q.as_ref().unwrap());
}

#[test]
fn a_step_bias_shows_in_the_profile_and_in_large_displacements() {
    // +-0.02 rad either side of q* = 0.2, the edge between bias bins 3 and 4 of 8.
    let step = |i: usize| q0_test(i) + if q0_test(i) > 0.2 { 0.02 } else { -0.02 };
    let s = run(&perfect_model(), &q_from(&[&step, &q1_test]));
    let q = s.joints[0].q.as_ref().unwrap();
    let b = 0.02f64.to_degrees();
    assert!(q.offset.abs() < 1e-9);
    assert!((q.max_abs_bias - b).abs() < 1e-9 && (q.abs_rms - b).abs() < 1e-9);
    assert_eq!(q.bias.len(), 8);
    assert!(
        q.bias
            .iter()
            .all(|bin| bin.count > 0 && (bin.mean.unwrap().abs() - b).abs() < 1e-9)
    );
    // Small displacements mostly stay on one side of the step, where the bias cancels.
    let (first, last) = (&q.disp_error[0], &q.disp_error[q.disp_error.len() - 1]);
    assert_eq!(q.disp_error.len(), 4);
    assert!(first.mean_abs_err < last.mean_abs_err, "{:?}", q.disp_error);
    assert!(last.mean_abs_err <= 2.0 * b + 1e-9);
}

#[test]
fn a_permuted_and_reversed_model_still_matches() {
    // Model link 0 = true 1, 1 = true 2, 2 = true 0; rooted at the true link 2; both joints
    // point the other way and come in the other order.
    let perm = [2i64, 0, 1];
    let m = model(
        (0..30).map(|i| perm[i / 10]).collect(),
        1,
        vec![
            joint(
                1,
                0,
                JointType::Prismatic,
                pris_axis_at_2().map(|a| -a),
                None,
            ),
            joint(
                0,
                2,
                JointType::Revolute,
                REV_AXIS_AT_2.map(|a| -a),
                Some([0.1, 0.3, 1.2]),
            ),
        ],
    );
    let s = run(&m, &q_from(&[&|i| -q1_test(i), &|i| -q0_test(i)]));
    assert_eq!(s.link_match, vec![Some(1), Some(2), Some(0)]);
    assert_eq!(s.ari, 1.0);
    assert!(s.topology_right);
    assert_eq!(
        (s.joints[0].model_joint, s.joints[1].model_joint),
        (Some(1), Some(0))
    );
    for j in &s.joints {
        assert!(j.type_correct && j.axis_dir_err_deg.unwrap() < 1e-9);
        assert_q_perfect(j.q.as_ref().unwrap());
    }
    assert!(s.joints[0].axis_pos_err_mm.unwrap() < 1e-9);
}

#[test]
fn a_wrong_topology_is_reported() {
    // A star (0-1, 0-2) instead of the chain 0-1-2: right links, wrong edges.
    let m = model(
        (0..30).map(|i| i / 10).collect(),
        0,
        vec![
            joint(
                0,
                1,
                JointType::Revolute,
                REV_AXIS_AT_2,
                Some(REV_ORIGIN_AT_2),
            ),
            joint(0, 2, JointType::Prismatic, pris_axis_at_2(), None),
        ],
    );
    let s = run(&m, &q_from(&[&q0_test, &q1_test]));
    assert!(s.links_right && !s.topology_right);
    assert_eq!(s.joints[1].model_joint, None);
    assert!(!s.joints[1].type_correct && s.joints[1].q.is_none());
    assert_eq!(s.prismatic.as_ref().unwrap().matched, 0);
    assert_eq!(s.type_accuracy, Some(1.0));
}

#[test]
fn split_and_merged_links_are_scored_without_panics() {
    // True link 2 split in two halves: four model links.
    let split = model(
        (0..30)
            .map(|i| if i < 25 { (i / 10) as i64 } else { 3 })
            .collect(),
        0,
        vec![
            joint(
                0,
                1,
                JointType::Revolute,
                REV_AXIS_AT_2,
                Some(REV_ORIGIN_AT_2),
            ),
            joint(1, 2, JointType::Prismatic, pris_axis_at_2(), None),
            joint(2, 3, JointType::Prismatic, pris_axis_at_2(), None),
        ],
    );
    let s = run(&split, &q_from(&[&q0_test, &q1_test, &q1_test]));
    assert!(!s.links_right && !s.topology_right && s.ari < 1.0);
    assert_eq!((s.links_est, s.links_true), (4, 3));
    assert_eq!(s.link_match.iter().filter(|l| l.is_none()).count(), 1);
    assert_eq!(s.joints[0].model_joint, Some(0));
    // Links 1 and 2 merged (one keypoint of link 1 left unassigned, so link 2 dominates).
    let labels = (0..30)
        .map(|i| if i == 10 { -1 } else { (i / 10).min(1) as i64 })
        .collect();
    let merged = model(
        labels,
        0,
        vec![joint(
            0,
            1,
            JointType::Revolute,
            REV_AXIS_AT_2,
            Some(REV_ORIGIN_AT_2),
        )],
    );
    let s = run(&merged, &q_from(&[&q0_test]));
    assert!(!s.links_right && !s.topology_right);
    assert_eq!(s.link_match, vec![Some(0), Some(2)]);
    assert!(s.joints.iter().all(|j| j.model_joint.is_none()));
    assert_eq!(s.type_accuracy, None);
}

#[test]
fn mismatched_shapes_are_invalid_input() {
    let t = truth();
    let good = q_from(&[&q0_test, &q1_test]);
    let check = |m: &KinematicModel, q: &[Vec<f64>], v: &[Vec<bool>], cfg: &ScoreConfig| {
        let e = score(m, &t, q, v, cfg).unwrap_err();
        assert!(matches!(e, OrigamiError::InvalidInput(_)), "{e}");
    };
    let cfg = ScoreConfig::default();
    let pm = perfect_model();
    check(&pm, &good.0[1..], &good.1[1..], &cfg);
    check(&pm, &good.0, &good.1[1..], &cfg);
    let mut short_row = good.0.clone();
    short_row[7].pop();
    check(&pm, &short_row, &good.1, &cfg);
    let mut far = perfect_model();
    far.reference_frame = 3;
    check(&far, &good.0, &good.1, &cfg);
    let mut more = perfect_model();
    more.labels.push(0);
    more.reference_points.push(None);
    more.num_keypoints = 31;
    check(&more, &good.0, &good.1, &cfg);
    check(
        &pm,
        &good.0,
        &good.1,
        &ScoreConfig {
            bias_bins: 0,
            ..ScoreConfig::default()
        },
    );
}

#[test]
fn aggregation_over_seeds_and_the_table() {
    let scores: Vec<Scores> = [0.0, 5.0, 10.0]
        .iter()
        .map(|&deg| {
            let mut m = perfect_model();
            m.joints[0].axis = tilted(REV_AXIS_AT_2, Vector3::z(), deg);
            m.joints[0].reference_vector = Some(normal_to(m.joints[0].axis));
            run(&m, &q_from(&[&q0_test, &q1_test]))
        })
        .collect();
    let json = serde_json::to_string(&scores[1]).unwrap();
    assert_eq!(serde_json::from_str::<Scores>(&json).unwrap(), scores[1]);
    let agg = aggregate(&scores);
    assert_eq!(
        (
            agg.kind.as_str(),
            agg.seeds,
            agg.links_right,
            agg.topology_right
        ),
        ("test", 3, 3, 3)
    );
    let row = |name: &str| agg.metrics.iter().find(|m| m.metric == name).unwrap();
    let dir = row("Axis direction error (rev.)");
    assert!((dir.mean - 5.0).abs() < 1e-9 && (dir.sd.unwrap() - 5.0).abs() < 1e-9);
    assert_eq!(
        (dir.unit.as_str(), dir.n, dir.paper_ruler),
        ("deg", 3, Some(1.71))
    );
    assert_eq!(row("Range error (pris.)").unit, "mm");
    assert_eq!(row("Segmentation ARI").sd, Some(0.0));
    let table = agg.table();
    assert!(
        table.contains("Segmentation ARI") && table.contains("0.874") && table.contains("0.792")
    );
    assert!(table.contains("topology right: 3/3"));
    assert_eq!(
        serde_json::from_str::<Aggregate>(&serde_json::to_string(&agg).unwrap()).unwrap(),
        agg
    );
}
