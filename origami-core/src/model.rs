//! The discovered kinematic model (`origami-model/1`) and joint-position estimates (`origami-q/1`).

use crate::error::{OrigamiError, Result};
use crate::fsutil;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Format tag of model files.
pub const MODEL_FORMAT: &str = "origami-model/1";
/// Format tag of joint-position files.
pub const Q_FORMAT: &str = "origami-q/1";

/// A 1-DOF joint type.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JointType {
    /// Rotation about an axis line; q in radians.
    Revolute,
    /// Translation along an axis direction; q in metres.
    Prismatic,
}

impl JointType {
    /// The lowercase name used in files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Revolute => "revolute",
            Self::Prismatic => "prismatic",
        }
    }
}

/// One discovered link.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Link {
    /// Link index (equals its position in `links`).
    pub id: usize,
    /// Number of keypoints labelled with this link.
    pub num_keypoints: usize,
}

/// One discovered joint, in the camera frame at the model's reference frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Joint {
    /// Parent link (towards the root).
    pub parent: usize,
    /// Child link.
    pub child: usize,
    /// Revolute or prismatic.
    #[serde(rename = "type")]
    pub joint_type: JointType,
    /// Unit axis direction.
    pub axis: [f64; 3],
    /// A point on a revolute axis (the one nearest the two links' centroid); None for prismatic.
    pub origin: Option<[f64; 3]>,
    /// Unit vector perpendicular to `axis` that defines q = 0 of a revolute joint (Eq. 9).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference_vector: Option<[f64; 3]>,
    /// Fitting residual of the 1-DOF model (m^2).
    pub residual: f64,
    /// Range of q seen in the demonstration, [min, max].
    pub q_range: [f64; 2],
    /// Set when the demonstration moved this joint too little to trust its axis.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub warning: Option<String>,
}

/// A discovered articulated mechanism: partition, tree and joint parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct KinematicModel {
    /// Always [`MODEL_FORMAT`].
    pub format: String,
    /// Number of keypoints N of the tracks it was discovered from.
    pub num_keypoints: usize,
    /// Link of each keypoint, -1 where unassigned.
    pub labels: Vec<i64>,
    /// The root (base) link.
    pub root: usize,
    /// The links, indexed by id.
    pub links: Vec<Link>,
    /// The joints; their order is the order of q everywhere.
    pub joints: Vec<Joint>,
    /// The demonstration frame whose camera coordinates the axes are given in.
    pub reference_frame: usize,
    /// Each keypoint's position in the reference frame (denoised); null where unknown.
    pub reference_points: Vec<Option<[f64; 3]>>,
    /// Human-readable warnings (under-excited joints and the like).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
    /// Diagnostics of the discovery run (eigenvalues, timings); free-form.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub diagnostics: Option<serde_json::Value>,
}

impl KinematicModel {
    /// Number of links L.
    pub fn num_links(&self) -> usize {
        self.links.len()
    }

    /// Checks internal consistency (indices in range, unit axes, a tree rooted at `root`).
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(OrigamiError::invalid(m));
        if self.format != MODEL_FORMAT {
            return bad(format!(
                "format is {:?}, expected {MODEL_FORMAT:?}",
                self.format
            ));
        }
        if self.labels.len() != self.num_keypoints
            || self.reference_points.len() != self.num_keypoints
        {
            return bad(format!(
                "labels ({}) and reference_points ({}) must both have num_keypoints = {} entries",
                self.labels.len(),
                self.reference_points.len(),
                self.num_keypoints
            ));
        }
        let l = self.links.len();
        if l == 0 {
            return bad("the model has no links".into());
        }
        if self.root >= l {
            return bad(format!("root {} is not a link (L = {l})", self.root));
        }
        if let Some(&x) = self.labels.iter().find(|&&x| x < -1 || x >= l as i64) {
            return bad(format!("label {x} is not a link id nor -1 (L = {l})"));
        }
        for (k, link) in self.links.iter().enumerate() {
            // Joints, labels and truth matching index links by position.
            if link.id != k {
                return bad(format!("links[{k}] has id {}, expected {k}", link.id));
            }
            let labelled = self.labels.iter().filter(|&&x| x == k as i64).count();
            if link.num_keypoints != labelled {
                return bad(format!(
                    "link {k} says num_keypoints = {}, but {labelled} keypoints are labelled with it",
                    link.num_keypoints
                ));
            }
        }
        if let Some(i) = self
            .reference_points
            .iter()
            .position(|p| p.is_some_and(|p| !p.iter().all(|v| v.is_finite())))
        {
            return bad(format!("reference_points[{i}] is not finite"));
        }
        if self.joints.len() + 1 != l {
            return bad(format!(
                "a tree of {l} links needs {} joints, found {}",
                l - 1,
                self.joints.len()
            ));
        }
        let mut has_parent = vec![false; l];
        has_parent[self.root] = true;
        for (k, j) in self.joints.iter().enumerate() {
            if j.parent >= l || j.child >= l || j.parent == j.child {
                return bad(format!(
                    "joint {k} links {} -> {}, not two distinct links",
                    j.parent, j.child
                ));
            }
            if has_parent[j.child] {
                return bad(format!(
                    "joint {k}: link {} has two parents or is the root",
                    j.child
                ));
            }
            has_parent[j.child] = true;
            let n = (j.axis.iter().map(|a| a * a).sum::<f64>()).sqrt();
            if !(n - 1.0).abs().lt(&1e-6) {
                return bad(format!("joint {k}: axis {:?} is not a unit vector", j.axis));
            }
            if j.joint_type == JointType::Revolute
                && (j.origin.is_none() || j.reference_vector.is_none())
            {
                return bad(format!(
                    "joint {k}: a revolute joint needs origin and reference_vector"
                ));
            }
            if j.origin.is_some_and(|o| !o.iter().all(|v| v.is_finite())) {
                return bad(format!("joint {k}: origin {:?} is not finite", j.origin));
            }
            if let Some(v) = j
                .reference_vector
                .filter(|_| j.joint_type == JointType::Revolute)
            {
                // q = 0 of Eq. 9 is measured from it in the plane normal to the axis.
                let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
                let along = v.iter().zip(&j.axis).map(|(a, b)| a * b).sum::<f64>();
                if !((norm - 1.0).abs() < 1e-6 && along.abs() < 1e-6) {
                    return bad(format!(
                        "joint {k}: reference_vector {v:?} is not a unit vector perpendicular to the axis"
                    ));
                }
            }
            if !(j.q_range.iter().all(|v| v.is_finite()) && j.q_range[0] <= j.q_range[1]) {
                return bad(format!(
                    "joint {k}: q_range {:?} is not a finite [min, max]",
                    j.q_range
                ));
            }
            if !j.residual.is_finite() {
                return bad(format!("joint {k}: residual {} is not finite", j.residual));
            }
        }
        // One parent per link is not yet a tree: joints 1 -> 2 and 2 -> 1 pass it as a cycle
        // cut off from the root. Every link must be reached from the root.
        let mut reached = vec![false; l];
        reached[self.root] = true;
        let mut stack = vec![self.root];
        while let Some(p) = stack.pop() {
            for j in self.joints.iter().filter(|j| j.parent == p) {
                if !reached[j.child] {
                    reached[j.child] = true;
                    stack.push(j.child);
                }
            }
        }
        if let Some(lost) = reached.iter().position(|r| !r) {
            return bad(format!(
                "link {lost} is not reached from the root {} (the joints form a cycle)",
                self.root
            ));
        }
        Ok(())
    }

    /// Writes the model as JSON, atomically, after [`validate`](Self::validate): JSON has no
    /// NaN (serde_json writes null), so a model the loader would refuse is never saved.
    pub fn save(&self, path: &Path) -> Result<()> {
        self.validate()?;
        fsutil::write_json_atomic(path, self)
    }

    /// Reads and validates a model file.
    pub fn load(path: &Path) -> Result<Self> {
        let m: Self = fsutil::read_json(path)?;
        m.validate()
            .map_err(|e| OrigamiError::bad_file(path, None, e.to_string()))?;
        Ok(m)
    }
}

/// Names a joint in a q file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JointRef {
    /// Parent link.
    pub parent: usize,
    /// Child link.
    pub child: usize,
    /// Joint type.
    #[serde(rename = "type")]
    pub joint_type: JointType,
}

/// Joint-position estimates of a sequence of frames (`origami-q/1`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct QEstimates {
    /// Always [`Q_FORMAT`].
    pub format: String,
    /// The model's joints, in q order.
    pub joints: Vec<JointRef>,
    /// One row per frame; None where a joint could not be estimated.
    pub q: Vec<Vec<Option<f64>>>,
    /// Whether every joint of the frame was estimated.
    pub valid: Vec<bool>,
    /// Per-joint validity, T x J (optional in files: [`load`](Self::load) derives it from
    /// the nulls of `q` where it is absent).
    #[serde(default)]
    pub valid_joints: Vec<Vec<bool>>,
}

impl QEstimates {
    /// Builds the file content from per-frame q rows and per-joint validity.
    pub fn new(model: &KinematicModel, q: &[Vec<f64>], valid_joints: &[Vec<bool>]) -> Self {
        let joints = model
            .joints
            .iter()
            .map(|j| JointRef {
                parent: j.parent,
                child: j.child,
                joint_type: j.joint_type,
            })
            .collect();
        let q = q
            .iter()
            .zip(valid_joints)
            .map(|(row, v)| {
                row.iter()
                    .zip(v)
                    .map(|(&x, &ok)| (ok && x.is_finite()).then_some(x))
                    .collect()
            })
            .collect::<Vec<Vec<Option<f64>>>>();
        let valid_joints: Vec<Vec<bool>> = q
            .iter()
            .map(|row| row.iter().map(Option::is_some).collect())
            .collect();
        let valid = valid_joints.iter().map(|v| v.iter().all(|&b| b)).collect();
        Self {
            format: Q_FORMAT.into(),
            joints,
            q,
            valid,
            valid_joints,
        }
    }

    /// Writes the estimates as JSON, atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        fsutil::write_json_atomic(path, self)
    }

    /// Reads an estimates file, checking its shapes (one row of J values per frame).
    pub fn load(path: &Path) -> Result<Self> {
        let mut e: Self = fsutil::read_json(path)?;
        let bad = |m: String| Err(OrigamiError::bad_file(path, None, m));
        if e.format != Q_FORMAT {
            return bad(format!("format is {:?}, expected {Q_FORMAT:?}", e.format));
        }
        let (t, j) = (e.q.len(), e.joints.len());
        if let Some(r) = e.q.iter().position(|row| row.len() != j) {
            return bad(format!("q[{r}] has {} values for {j} joints", e.q[r].len()));
        }
        if e.q.iter().flatten().flatten().any(|x| !x.is_finite()) {
            return bad("q holds a value that is not finite".into());
        }
        if e.valid.len() != t {
            return bad(format!(
                "valid has {} entries for {t} frames",
                e.valid.len()
            ));
        }
        if e.valid_joints.is_empty() && t > 0 {
            e.valid_joints =
                e.q.iter()
                    .map(|row| row.iter().map(Option::is_some).collect())
                    .collect();
        }
        if e.valid_joints.len() != t || e.valid_joints.iter().any(|v| v.len() != j) {
            return bad(format!("valid_joints is not {t} x {j}"));
        }
        Ok(e)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn prismatic(parent: usize, child: usize) -> Joint {
        Joint {
            parent,
            child,
            joint_type: JointType::Prismatic,
            axis: [1.0, 0.0, 0.0],
            origin: None,
            reference_vector: None,
            residual: 0.0,
            q_range: [0.0, 0.1],
            warning: None,
        }
    }

    /// Three links with one keypoint each, joined by `joints`.
    fn three_links(joints: Vec<Joint>) -> KinematicModel {
        KinematicModel {
            format: MODEL_FORMAT.into(),
            num_keypoints: 3,
            labels: vec![0, 1, 2],
            root: 0,
            links: (0..3)
                .map(|id| Link {
                    id,
                    num_keypoints: 1,
                })
                .collect(),
            joints,
            reference_frame: 0,
            reference_points: vec![Some([0.0; 3]); 3],
            warnings: Vec::new(),
            diagnostics: None,
        }
    }

    #[test]
    fn a_cycle_cut_off_from_the_root_is_not_a_tree() {
        assert!(
            three_links(vec![prismatic(0, 1), prismatic(1, 2)])
                .validate()
                .is_ok()
        );
        assert!(
            three_links(vec![prismatic(0, 2), prismatic(0, 1)])
                .validate()
                .is_ok()
        );
        // Each of links 1 and 2 has one parent, yet neither hangs from the root.
        let e = three_links(vec![prismatic(1, 2), prismatic(2, 1)])
            .validate()
            .unwrap_err();
        assert!(
            e.is_bad_input() && e.to_string().contains("not reached from the root"),
            "{e}"
        );
        let e = three_links(vec![prismatic(0, 1), prismatic(1, 1)])
            .validate()
            .unwrap_err();
        assert!(e.to_string().contains("not two distinct links"), "{e}");
    }

    #[test]
    fn a_model_breaking_its_own_rules_is_refused_naming_the_rule() {
        let refused = |m: KinematicModel, what: &str| {
            let e = m.validate().unwrap_err();
            assert!(
                e.is_bad_input() && e.to_string().contains(what),
                "{what}: {e}"
            );
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("model.json");
            assert!(m.save(&path).is_err() && !path.exists(), "{what}: saved");
        };
        let ok = || three_links(vec![prismatic(0, 1), prismatic(1, 2)]);
        let mut m = ok();
        m.links[1].id = 7;
        refused(m, "links[1] has id 7");
        let mut m = ok();
        m.links[2].num_keypoints = 99;
        refused(m, "but 1 keypoints are labelled");
        let mut m = ok();
        m.joints[0].q_range = [5.0, -5.0];
        refused(m, "q_range [5.0, -5.0]");
        let mut m = ok();
        m.joints[1].residual = f64::NAN;
        refused(m, "residual NaN");
        let mut m = ok();
        m.reference_points[0] = Some([f64::NAN, 0.0, 0.0]);
        refused(m, "reference_points[0]");
        let revolute = |v: [f64; 3]| {
            let mut m = ok();
            m.joints[0].joint_type = JointType::Revolute;
            m.joints[0].origin = Some([0.0; 3]);
            m.joints[0].reference_vector = Some(v);
            m
        };
        // The axis is x: a reference along it, or of zero length, defines no angle.
        revolute([0.0, 1.0, 0.0]).validate().unwrap();
        refused(revolute([0.6, 0.8, 0.0]), "not a unit vector perpendicular");
        refused(revolute([0.0; 3]), "not a unit vector perpendicular");
    }

    #[test]
    fn estimates_without_the_optional_valid_joints_read_it_from_the_nulls() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("q.json");
        let text = r#"{"format": "origami-q/1",
            "joints": [{"parent": 0, "child": 1, "type": "revolute"},
                       {"parent": 1, "child": 2, "type": "prismatic"}],
            "q": [[0.12, null], [0.15, 0.01]],
            "valid": [false, true]}"#;
        std::fs::write(&path, text).unwrap();
        let e = QEstimates::load(&path).unwrap();
        assert_eq!(e.valid_joints, [[true, false], [true, true]]);
        assert_eq!(e.q[1], [Some(0.15), Some(0.01)]);
        // Written and read again: the same estimates.
        e.save(&path).unwrap();
        assert_eq!(QEstimates::load(&path).unwrap(), e);
        std::fs::write(&path, text.replace("[0.15, 0.01]", "[0.15]")).unwrap();
        let err = QEstimates::load(&path).unwrap_err();
        assert!(
            err.to_string().contains("q[1] has 1 values for 2 joints"),
            "{err}"
        );
    }
}
