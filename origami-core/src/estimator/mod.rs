//! The ORIGAMI estimator: one stage per module (§III-B to §III-F).

pub mod affinity;
pub mod fit_joint;
pub mod motion;
pub mod rigid;
pub mod smooth;
pub mod spectral;
