//! `evaluate CHECKPOINT --episodes 100 --seed S --json`: the paper's evaluation protocol
//! (deterministic policy, fresh seeded episodes) on a saved SAC policy, on its own.

use clap::Parser;
use experiments::tasks::{EnvOptions, make_env_with, saved_placement};
use experiments::train_cli::{EvaluateArgs, evaluate_main, exit_code, extra_flag};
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
    let cli = Cli::parse();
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
        let root_pose_obs = extra_flag(
            extra.get("root_pose_obs"),
            &cli.eval.checkpoint,
            "root_pose_obs",
        )?;
        let link_obs = extra_flag(extra.get("link_obs"), &cli.eval.checkpoint, "link_obs")?;
        let placement = saved_placement(extra, &cli.eval.checkpoint)?;
        let opts = EnvOptions {
            root_pose_obs,
            link_obs,
            placement,
            ..EnvOptions::PAPER
        };
        make_env_with(task, field("obs")?, opts)
    });
    std::process::exit(exit_code(&result));
}
