//! Ground truth of a generated or simulated demonstration (`truth.json`, FORMATS.md §4).

use crate::error::{OrigamiError, Result};
use crate::fsutil;
use crate::model::JointType;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A true link: its keypoints' centroid in the link's local frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TruthLink {
    /// Link index.
    pub id: usize,
    /// Centroid of the link's keypoints in its local frame (m).
    pub centroid_local: [f64; 3],
}

/// A true joint with its motion in the demonstration and the test set.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TruthJoint {
    /// Parent link.
    pub parent: usize,
    /// Child link.
    pub child: usize,
    /// Revolute or prismatic.
    #[serde(rename = "type")]
    pub joint_type: JointType,
    /// Axis direction in the parent's local frame.
    pub axis_local: [f64; 3],
    /// A point on the axis in the parent's local frame.
    pub origin_local: [f64; 3],
    /// Axis direction in the camera frame at demo frame 0.
    pub axis: [f64; 3],
    /// A point on the axis in the camera frame at demo frame 0.
    pub origin: [f64; 3],
    /// Joint limits [min, max] (rad or m).
    pub limits: [f64; 2],
    /// True q at every demo frame.
    pub q_demo: Vec<f64>,
    /// True q at every test configuration.
    pub q_test: Vec<f64>,
}

/// The whole `truth.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    /// Number of keypoints.
    #[serde(rename = "N")]
    pub n: usize,
    /// Number of demo frames.
    #[serde(rename = "T")]
    pub t: usize,
    /// Number of test configurations.
    #[serde(rename = "M")]
    pub m: usize,
    /// Generator kind or task name.
    pub kind: String,
    /// True link of every keypoint.
    pub labels: Vec<usize>,
    /// The root link.
    pub root: usize,
    /// True links.
    pub links: Vec<TruthLink>,
    /// True joints.
    pub joints: Vec<TruthJoint>,
    /// `link_poses_demo[t][l]`: 3x4 [R | t] mapping link l's local frame to the camera at frame t.
    pub link_poses_demo: Vec<Vec<[[f64; 4]; 3]>>,
}

impl Truth {
    /// Checks shapes against N, T, M and the number of links.
    pub fn validate(&self) -> Result<()> {
        let l = self.links.len();
        let bad = |m: String| Err(OrigamiError::invalid(m));
        if self.labels.len() != self.n {
            return bad(format!(
                "labels has {} entries, N = {}",
                self.labels.len(),
                self.n
            ));
        }
        if self.labels.iter().any(|&x| x >= l) || self.root >= l {
            return bad("a label or the root is not a link".into());
        }
        // Scoring looks links up by position.
        if let Some((k, link)) = self.links.iter().enumerate().find(|(k, l)| l.id != *k) {
            return bad(format!("links[{k}] has id {}, expected {k}", link.id));
        }
        if self.link_poses_demo.len() != self.t || self.link_poses_demo.iter().any(|p| p.len() != l)
        {
            return bad(format!("link_poses_demo must be T x L = {} x {l}", self.t));
        }
        for (t, poses) in self.link_poses_demo.iter().enumerate() {
            for (k, p) in poses.iter().enumerate() {
                if !is_pose(p) {
                    return bad(format!(
                        "link_poses_demo[{t}][{k}] is not a rotation and a finite translation"
                    ));
                }
            }
        }
        for (k, j) in self.joints.iter().enumerate() {
            if j.q_demo.len() != self.t || j.q_test.len() != self.m {
                return bad(format!(
                    "joint {k}: q_demo must have T and q_test M entries"
                ));
            }
            if j.parent >= l || j.child >= l {
                return bad(format!("joint {k} names a link that does not exist"));
            }
        }
        Ok(())
    }

    /// Writes `truth.json` atomically, after [`validate`](Self::validate) (JSON has no NaN:
    /// a file the loader would refuse is never written).
    pub fn save(&self, path: &Path) -> Result<()> {
        self.validate()?;
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        let all_finite = self.links.iter().all(|l| finite(&l.centroid_local))
            && self.joints.iter().all(|j| {
                [
                    &j.axis_local[..],
                    &j.origin_local,
                    &j.axis,
                    &j.origin,
                    &j.limits,
                    &j.q_demo,
                    &j.q_test,
                ]
                .iter()
                .all(|v| finite(v))
            });
        if !all_finite {
            return Err(OrigamiError::Numerical(format!(
                "{}: the ground truth holds a value that is not finite",
                path.display()
            )));
        }
        fsutil::write_json_atomic(path, self)
    }

    /// Reads and validates a `truth.json`.
    pub fn load(path: &Path) -> Result<Self> {
        let t: Self = fsutil::read_json(path)?;
        t.validate()
            .map_err(|e| OrigamiError::bad_file(path, None, e.to_string()))?;
        Ok(t)
    }
}

/// Whether a 3x4 [R | t] has an orthonormal, right-handed R (within simulation precision, f32
/// physics) and a finite t.
fn is_pose(p: &[[f64; 4]; 3]) -> bool {
    const TOL: f64 = 1e-5;
    let col = |c: usize| [p[0][c], p[1][c], p[2][c]];
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let (x, y, z) = (col(0), col(1), col(2));
    let cross = [
        x[1] * y[2] - x[2] * y[1],
        x[2] * y[0] - x[0] * y[2],
        x[0] * y[1] - x[1] * y[0],
    ];
    let unit = |a| (dot(a, a) - 1.0).abs() < TOL;
    p.iter().flatten().all(|v| v.is_finite())
        && unit(x)
        && unit(y)
        && dot(x, y).abs() < TOL
        && (dot(cross, z) - 1.0).abs() < TOL
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::{GenerateConfig, MechanismKind, generate};

    #[test]
    fn a_truth_breaking_its_rules_is_refused_and_never_saved() {
        let cfg = GenerateConfig {
            num_frames: 10,
            num_test: 2,
            ..GenerateConfig::new(MechanismKind::Ruler, 0)
        };
        let good = generate(&cfg).unwrap().truth;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("truth.json");
        good.save(&path).unwrap();
        assert_eq!(Truth::load(&path).unwrap(), good);
        let refused = |t: Truth, what: &str| {
            let p = dir.path().join("refused.json");
            let e = t.save(&p).unwrap_err();
            assert!(e.to_string().contains(what), "{what}: {e}");
            assert!(!p.exists());
        };
        let mut t = good.clone();
        t.links.swap(0, 1);
        refused(t, "links[0] has id 1");
        let mut t = good.clone();
        t.link_poses_demo[3][1][0][0] = 2.0;
        refused(t, "link_poses_demo[3][1] is not a rotation");
        // A mirror is orthonormal but not a rotation.
        let mut t = good.clone();
        for row in &mut t.link_poses_demo[0][0] {
            row[2] = -row[2];
        }
        refused(t, "link_poses_demo[0][0] is not a rotation");
        let mut t = good.clone();
        t.joints[0].q_test[1] = f64::NAN;
        refused(t, "not finite");
    }
}
