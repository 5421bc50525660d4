//! `evaluate CHECKPOINT --episodes 100 --seed S --json`: the paper's evaluation protocol
//! (deterministic policy, fresh seeded episodes) on a saved SAC policy, on its own.

use clap::Parser;
use experiments::tasks::{make_env_with, saved_env_options};
use experiments::train_cli::{EvaluateArgs, evaluate_main, exit_code};
use origami_core::OrigamiError;
use origami_sim::Task;

/// Evaluates a saved policy on the task and observation mode it was trained on.
#[derive(Parser, Debug)]
#[command(name = "evaluate", about = "Evaluate a SAC checkpoint on its task")]
struct Cli {
    #[command(flatten)]
    eval: EvaluateArgs,
}

fn main() {
    experiments::process_setup();
    let cli = experiments::parse_args::<Cli>("evaluate");
    let result = evaluate_main(&cli.eval, |extra| {
        let field = |k: &str| {
            extra.get(k).and_then(|v| v.as_str()).ok_or_else(|| {
                OrigamiError::bad_file(
                    &cli.eval.checkpoint,
                    Some(k),
                    "the checkpoint does not name its task and observation mode",
                )
            })
        };
        let task = Task::parse(field("task")?)?;
        // The paper's reward always; the observation and root placement the policy was
        // trained on.
        let opts = saved_env_options(extra, &cli.eval.checkpoint)?;
        make_env_with(task, field("obs")?, opts)
    });
    std::process::exit(exit_code(&result));
}
