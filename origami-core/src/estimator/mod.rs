//! The ORIGAMI estimator: one stage per module (§III-B to §III-F), wired by [`discover`].
//!
//! Stages: [`smooth`] (Savitzky-Golay) -> [`affinity`] (distance MAD, Eq. 2) -> [`spectral`]
//! (Laplacian eigengap and k-means, Eq. 3) -> [`motion`] (per-link RANSAC Kabsch, keypoint
//! reassignment, merging) -> [`fit_joint`] (Eq. 4-8) -> [`topology`] (spanning tree, root) ->
//! [`online`] (Eq. 9-10). [`discover`] documents where the robust rules depart from the paper.

pub mod affinity;
mod discover;
pub mod fit_joint;
pub mod motion;
pub mod online;
pub mod rigid;
pub mod smooth;
pub mod spectral;
pub mod topology;

pub use discover::{
    DISCOVERY_REVISION, Discovery, DiscoveryConfig, MAX_KEYPOINTS, StageTimings, discover,
};
pub use fit_joint::{FitConfig, JointFit, Rules};
pub use online::{OnlineEstimator, OnlineMethod};
pub use smooth::SmoothConfig;
