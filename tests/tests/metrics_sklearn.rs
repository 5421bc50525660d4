//! Cross-check of `origami_core::metrics::adjusted_rand_index` against scikit-learn's
//! `adjusted_rand_score` on shared labelings: random ones of several sizes and cluster
//! counts, with unassigned (-1) keypoints, and the degenerate cases where the formula's
//! special conventions decide (one cluster, all singletons, a single point).

use origami_core::metrics::adjusted_rand_index;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::json;

const SCRIPT: &str = r#"
import json, sys
from sklearn.metrics import adjusted_rand_score
cases = json.load(sys.stdin)
print(json.dumps([float(adjusted_rand_score(c["truth"], c["est"])) for c in cases]))
"#;

/// (true labels, estimated labels) pairs to compare.
fn cases() -> Vec<(Vec<usize>, Vec<i64>)> {
    let mut rng = ChaCha8Rng::seed_from_u64(20240611);
    let mut out = Vec::new();
    for &(n, k_true, k_est) in &[
        (10, 2, 2),
        (50, 3, 4),
        (256, 3, 3),
        (257, 5, 2),
        (1000, 8, 12),
        (7, 1, 3),
    ] {
        for (unassigned, copy) in [(0.0, 0.5), (0.1, 0.95), (0.3, 0.8)] {
            let truth: Vec<usize> = (0..n).map(|_| rng.random_range(0..k_true)).collect();
            // Some estimates copy the truth, so that high ARIs are tested as well as chance-level ones.
            let est: Vec<i64> = truth
                .iter()
                .map(|&t| {
                    if rng.random::<f64>() < unassigned {
                        -1
                    } else if rng.random::<f64>() < copy {
                        (t % k_est) as i64
                    } else {
                        rng.random_range(0..k_est) as i64
                    }
                })
                .collect();
            out.push((truth, est));
        }
    }
    let n = 40;
    let ones = vec![0usize; n];
    let singles: Vec<usize> = (0..n).collect();
    out.push((ones.clone(), vec![0; n]));
    out.push((ones.clone(), (0..n as i64).collect()));
    out.push((singles.clone(), vec![-1; n]));
    out.push((singles.clone(), (0..n as i64).rev().collect()));
    out.push((ones, vec![-1; n]));
    out.push((vec![0, 0, 1, 1], vec![-1, -1, -1, 5]));
    out.push((vec![3], vec![-1]));
    out.push((vec![0, 1], vec![0, 0]));
    out
}

#[test]
fn ari_matches_scikit_learn() {
    let cases = cases();
    let input = json!(
        cases
            .iter()
            .map(|(t, e)| json!({"truth": t, "est": e}))
            .collect::<Vec<_>>()
    );
    let Some(out) = tests::python::run_json(SCRIPT, &input) else {
        return;
    };
    let expected = out.as_array().expect("a list of scores");
    assert_eq!(expected.len(), cases.len());
    for ((t, e), want) in cases.iter().zip(expected) {
        let want = want.as_f64().expect("a number");
        let got = adjusted_rand_index(t, e).unwrap();
        assert!(
            (got - want).abs() < 1e-12,
            "n = {}: ours {got}, scikit-learn {want}",
            t.len()
        );
    }
}
