//! Cross-checks of the estimator's building blocks against SciPy on shared random inputs:
//! Savitzky-Golay smoothing (`scipy.signal.savgol_filter`, mode "interp") and the rotation
//! of Kabsch-Umeyama (`scipy.spatial.transform.Rotation.align_vectors`).

use nalgebra::Vector3;
use origami_core::estimator::rigid::kabsch;
use origami_core::estimator::smooth::{SavGol, SmoothConfig};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::json;

#[test]
fn savitzky_golay_matches_scipy() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut cases = Vec::new();
    let mut ours = Vec::new();
    for (window, order, len) in [(5, 2, 12), (9, 2, 40), (9, 3, 9), (11, 4, 57), (7, 1, 30)] {
        let x: Vec<f64> = (0..len)
            .map(|k| (k as f64 * 0.3).sin() + 0.1 * rng.random::<f64>())
            .collect();
        let mut y = x.clone();
        SavGol::new(SmoothConfig { window, order })
            .unwrap()
            .filter_run(&mut y, &mut Vec::new());
        cases.push(json!({"x": x, "window": window, "order": order}));
        ours.push(y);
    }
    let script = r#"
import json, sys
from scipy.signal import savgol_filter
cases = json.load(sys.stdin)
print(json.dumps([savgol_filter(c["x"], c["window"], c["order"], mode="interp").tolist() for c in cases]))
"#;
    let Some(theirs) = tests::python::run_json(script, &json!(cases)) else {
        return;
    };
    for (k, (a, b)) in ours.iter().zip(theirs.as_array().unwrap()).enumerate() {
        for (i, (x, y)) in a.iter().zip(b.as_array().unwrap()).enumerate() {
            let y = y.as_f64().unwrap();
            assert!(
                (x - y).abs() < 1e-9,
                "case {k} sample {i}: {x} vs scipy {y}"
            );
        }
    }
}

#[test]
fn kabsch_rotation_matches_scipy_align_vectors() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut cases = Vec::new();
    let mut ours = Vec::new();
    for n in [3usize, 4, 10, 50] {
        let xs: Vec<Vector3<f64>> = (0..n)
            .map(|_| Vector3::new(rng.random(), rng.random(), rng.random()) - Vector3::repeat(0.5))
            .collect();
        // An arbitrary motion plus noise, so the least-squares rotation is not exact.
        let r = nalgebra::Rotation3::new(Vector3::new(0.4, -1.1, 0.7));
        let ys: Vec<Vector3<f64>> = xs
            .iter()
            .map(|x| {
                r * x
                    + Vector3::new(0.3, 0.1, 0.9)
                    + Vector3::new(rng.random(), rng.random(), rng.random()) * 0.02
            })
            .collect();
        let pose = kabsch(&xs, &ys).unwrap();
        ours.push(pose.r);
        // align_vectors aligns vectors: hand it the centred point sets.
        let mx = xs.iter().sum::<Vector3<f64>>() / n as f64;
        let my = ys.iter().sum::<Vector3<f64>>() / n as f64;
        let a: Vec<[f64; 3]> = ys.iter().map(|y| (y - my).into()).collect();
        let b: Vec<[f64; 3]> = xs.iter().map(|x| (x - mx).into()).collect();
        cases.push(json!({"a": a, "b": b}));
    }
    let script = r#"
import json, sys
from scipy.spatial.transform import Rotation
cases = json.load(sys.stdin)
print(json.dumps([Rotation.align_vectors(c["a"], c["b"])[0].as_matrix().tolist() for c in cases]))
"#;
    let Some(theirs) = tests::python::run_json(script, &json!(cases)) else {
        return;
    };
    for (k, (r, m)) in ours.iter().zip(theirs.as_array().unwrap()).enumerate() {
        for i in 0..3 {
            for j in 0..3 {
                let v = m[i][j].as_f64().unwrap();
                assert!(
                    (r[(i, j)] - v).abs() < 1e-9,
                    "case {k} R[{i}][{j}]: {} vs scipy {v}",
                    r[(i, j)]
                );
            }
        }
    }
}
