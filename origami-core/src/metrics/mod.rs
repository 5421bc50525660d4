//! Scoring a discovered [`KinematicModel`](crate::KinematicModel) against the
//! [`Truth`](crate::Truth) of its demonstration, exactly as FORMATS.md §4 prescribes, and the
//! paper's Table I over seeds.
//!
//! - [`adjusted_rand_index`]: segmentation ARI (unassigned keypoints as one extra cluster);
//! - [`match_links`]: Hungarian matching of links on shared keypoints;
//! - [`score`]: every metric of one model ([`Scores`]), including the consistency profile of
//!   §III-F (bias across each joint's range, error against |Δq*|);
//! - [`aggregate`]: mean and sd over seeds ([`Aggregate`]), printable as a table.

mod aggregate;
mod ari;
mod axis;
mod matching;
mod q;
mod score;
#[cfg(test)]
mod tests;

pub use aggregate::{Aggregate, MetricStat, aggregate, mean_sd};
pub use ari::adjusted_rand_index;
pub use matching::match_links;
pub use q::{BiasBin, DispBin, QScores, Unit};
pub use score::{JointScore, ScoreConfig, Scores, TypeSummary, score};
