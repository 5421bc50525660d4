//! `ruler_sac`: SAC on the folding ruler, ORIGAMI observations by default (the project's main
//! job; FORMATS.md §6). Prints the final table and writes `summary.json` in the run directory.

use clap::Parser;
use experiments::tasks::{ScriptedDemonstrator, make_env_with, ruler_defaults};
use experiments::train_cli::{TrainArgs, exit_code, train_main};
use origami_sim::Task;

/// SAC on the folding ruler of origami-sim.
#[derive(Parser, Debug)]
#[command(
    name = "ruler_sac",
    about = "SAC on the simulated folding ruler (ORIGAMI §IV-A)"
)]
struct Cli {
    #[command(flatten)]
    train: TrainArgs,
}

fn main() {
    experiments::process_setup();
    let cli = experiments::parse_args::<Cli>("ruler_sac");
    let result = (|| {
        // A knife's run given to --resume is refused here, not after it has loaded.
        let task = cli
            .train
            .task("ruler_sac", &[Task::Ruler], None, |t| t.name().to_owned())?;
        let obs = cli.train.obs_mode()?;
        let mut expert = ScriptedDemonstrator::new(cli.train.demo_policy()?);
        train_main(
            &cli.train,
            task.name(),
            &ruler_defaults(),
            |opts| make_env_with(task, obs.name(), opts),
            Some(&mut expert),
        )
    })();
    std::process::exit(exit_code(&result));
}
