//! Scoring a discovered [`KinematicModel`](crate::KinematicModel) against the
//! [`Truth`](crate::Truth) of its demonstration, exactly as FORMATS.md §4 prescribes.
//!
//! - [`adjusted_rand_index`]: segmentation ARI (unassigned keypoints as one extra cluster).

mod ari;

pub use ari::adjusted_rand_index;
