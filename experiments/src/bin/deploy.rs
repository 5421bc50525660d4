//! `deploy -- --port PORT --calibration FILE --model MODEL.json --policy CHECKPOINT --goal GOAL.npz
//! [--goal-q v1,v2..] [--hand-eye FILE] [--keypoints-socket PATH] [--dry-run] [--log FILE.jsonl]
//! [--rate-hz 20] [--steps N] [--on-fault hold|torque-off] [--configure] [--on-loop-error hold|torque-off]
//! [--on-interrupt hold|torque-off] [--frame-timeout-s 1]`: a trained ORIGAMI policy on the SO-101 (FORMATS.md §6), or a dry
//! run of the same loop in simulation. Exit status: 0 done, 2 bad input, 1 other failure (one
//! line on stderr); the arm is left in its safe state and the log keeps every step.

use experiments::deploy::{Args, main_with};

fn main() {
    let args = experiments::parse_args::<Args>("deploy");
    if let Err(e) = main_with(&args) {
        eprintln!("error: {e}");
        std::process::exit(e.exit_code());
    }
}
