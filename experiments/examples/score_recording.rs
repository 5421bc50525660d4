//! Scores a discovered model against a recording's ground truth, as the accuracy tables do:
//! q estimated on the recording's `test.npz`, scored with `origami_core::metrics::score`
//! against its `truth.json`; prints one JSON line (ARI, links, topology, per-joint errors).
//!
//! `cargo run --release -p experiments --example score_recording -- MODEL.json RECORDING_DIR`

use origami_core::estimator::OnlineEstimator;
use origami_core::{KinematicModel, Result};
use std::path::PathBuf;

fn score(model: &str, dir: &str) -> Result<serde_json::Value> {
    let dir = PathBuf::from(dir);
    let model = KinematicModel::load(std::path::Path::new(model))?;
    let truth = origami_core::truth::Truth::load(&dir.join("truth.json"))?;
    let test = origami_core::npz::read_tracks(&dir.join("test.npz"))?;
    let (q, valid) = OnlineEstimator::new(&model)?.estimate_tracks(&test)?;
    let s = origami_core::metrics::score(&model, &truth, &q, &valid, &Default::default())?;
    Ok(serde_json::to_value(&s).unwrap_or_default())
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [model, dir] = &args[..] else {
        eprintln!("usage: score_recording MODEL.json RECORDING_DIR");
        std::process::exit(2);
    };
    match score(model, dir) {
        Ok(v) => println!("{v}"),
        Err(e) => {
            eprintln!("score_recording: {e}");
            std::process::exit(1);
        }
    }
}
