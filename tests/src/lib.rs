//! Cross-crate integration tests of origami-rs live in `tests/tests/`; this library holds the
//! harness that runs the Python cross-checks (NumPy, SciPy, scikit-learn, TensorBoard,
//! Feetech's SDK) on shared inputs.

pub mod python;
