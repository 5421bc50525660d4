//! Cross-crate integration tests of origami-rs live in `tests/tests/`; this library holds the
//! harness that runs the Python cross-checks (SciPy, scikit-learn, NumPy) on shared inputs.

pub mod python;
