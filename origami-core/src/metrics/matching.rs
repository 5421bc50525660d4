//! Correspondence between a model's links and joints and the true ones.

use crate::error::{OrigamiError, Result};
use crate::model::KinematicModel;
use crate::truth::Truth;
use pathfinding::prelude::{Matrix, kuhn_munkres};

/// Matches estimated links to true links by the Hungarian method on shared keypoint counts.
///
/// Returns, for every estimated link, the true link it stands for. Keypoints labelled -1 take
/// no part. Where the two numbers of links differ, the surplus links on the larger side stay
/// unmatched; a pair that shares no keypoint is never a match (the Hungarian method has to
/// assign every row somewhere, but a zero-overlap assignment says nothing about the link).
///
/// # Errors
/// [`OrigamiError::InvalidInput`] when the labelings differ in length or a label is not a
/// link id (nor -1 on the estimated side).
pub fn match_links(
    truth_labels: &[usize],
    num_true: usize,
    est_labels: &[i64],
    num_est: usize,
) -> Result<Vec<Option<usize>>> {
    if truth_labels.len() != est_labels.len() {
        return Err(OrigamiError::invalid(format!(
            "link matching: {} true labels but {} estimated ones",
            truth_labels.len(),
            est_labels.len()
        )));
    }
    let mut shared = vec![vec![0i64; num_true]; num_est];
    for (&t, &e) in truth_labels.iter().zip(est_labels) {
        if t >= num_true {
            return Err(OrigamiError::invalid(format!(
                "true label {t} is not a link (L = {num_true})"
            )));
        }
        match usize::try_from(e) {
            Ok(e) if e < num_est => shared[e][t] += 1,
            _ if e == -1 => {}
            _ => {
                return Err(OrigamiError::invalid(format!(
                    "estimated label {e} is not a link id nor -1 (L = {num_est})"
                )));
            }
        }
    }
    let mut est_to_true = vec![None; num_est];
    if num_est == 0 || num_true == 0 {
        return Ok(est_to_true);
    }
    // kuhn_munkres needs rows <= columns: put the smaller side on the rows.
    if num_est <= num_true {
        let w = Matrix::from_rows(shared.iter().cloned()).expect("rows of equal length");
        for (e, t) in kuhn_munkres(&w).1.into_iter().enumerate() {
            est_to_true[e] = (shared[e][t] > 0).then_some(t);
        }
    } else {
        let w = Matrix::from_rows((0..num_true).map(|t| shared.iter().map(move |row| row[t])))
            .expect("rows of equal length");
        for (t, e) in kuhn_munkres(&w).1.into_iter().enumerate() {
            if shared[e][t] > 0 {
                est_to_true[e] = Some(t);
            }
        }
    }
    Ok(est_to_true)
}

/// For every true joint, the model joint whose two links match the true joint's two links
/// (in either order: the model may have chosen the other link as the parent).
pub(crate) fn map_joints(
    model: &KinematicModel,
    truth: &Truth,
    links: &[Option<usize>],
) -> Vec<Option<usize>> {
    truth
        .joints
        .iter()
        .map(|tj| {
            model
                .joints
                .iter()
                .position(|mj| match (links[mj.parent], links[mj.child]) {
                    (Some(p), Some(c)) => {
                        (p, c) == (tj.parent, tj.child) || (c, p) == (tj.parent, tj.child)
                    }
                    _ => false,
                })
        })
        .collect()
}

/// Whether the model has the true number of links and its joint edges map exactly onto the
/// true edges (undirected). `joint_map` is the output of [`map_joints`].
pub(crate) fn topology_matches(
    model: &KinematicModel,
    truth: &Truth,
    joint_map: &[Option<usize>],
) -> bool {
    // The link matching is injective, so distinct model edges land on distinct true edges:
    // equal counts and every true edge hit means the two edge sets are the same.
    model.num_links() == truth.links.len()
        && model.joints.len() == truth.joints.len()
        && joint_map.iter().all(Option::is_some)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn permuted_numbering_is_undone() {
        let t = [0, 0, 0, 1, 1, 2, 2, 2];
        let e = [2, 2, 2, 0, 0, 1, 1, -1];
        assert_eq!(
            match_links(&t, 3, &e, 3).unwrap(),
            vec![Some(1), Some(2), Some(0)]
        );
    }

    #[test]
    fn majority_overlap_wins_over_first_come() {
        // Estimated link 0 holds one keypoint of true 0 and three of true 1.
        let t = [0, 1, 1, 1, 0, 0];
        let e = [0, 0, 0, 0, 1, 1];
        assert_eq!(match_links(&t, 2, &e, 2).unwrap(), vec![Some(1), Some(0)]);
    }

    #[test]
    fn more_estimated_links_than_true_ones() {
        // True link 1 split in two: the larger half matches, the smaller one stays unmatched.
        let t = [0, 0, 1, 1, 1, 1, 1];
        let e = [0, 0, 1, 1, 1, 2, 2];
        assert_eq!(
            match_links(&t, 2, &e, 3).unwrap(),
            vec![Some(0), Some(1), None]
        );
    }

    #[test]
    fn fewer_estimated_links_than_true_ones() {
        let t = [0, 0, 1, 1, 2, 2, 2];
        let e = [0, 0, 1, 1, 1, 1, 1];
        assert_eq!(match_links(&t, 3, &e, 2).unwrap(), vec![Some(0), Some(2)]);
    }

    #[test]
    fn zero_overlap_is_no_match() {
        // Estimated link 1 has no keypoint at all (all its keypoints went to -1).
        let t = [0, 0, 1, 1];
        let e = [0, 0, -1, -1];
        assert_eq!(match_links(&t, 2, &e, 2).unwrap(), vec![Some(0), None]);
    }

    #[test]
    fn bad_labels_are_invalid_input() {
        for (t, e) in [
            (&[0, 3][..], &[0, 0][..]),
            (&[0, 1], &[0, 2]),
            (&[0, 1], &[0, -2]),
            (&[0], &[0, 1]),
        ] {
            let err = match_links(t, 2, e, 2).unwrap_err();
            assert!(matches!(err, OrigamiError::InvalidInput(_)), "{t:?} {e:?}");
        }
    }
}
