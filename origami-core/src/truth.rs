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
        if self.link_poses_demo.len() != self.t || self.link_poses_demo.iter().any(|p| p.len() != l)
        {
            return bad(format!("link_poses_demo must be T x L = {} x {l}", self.t));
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

    /// Writes `truth.json` atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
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
