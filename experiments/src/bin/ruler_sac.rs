//! `ruler_sac`: SAC on the folding ruler, ORIGAMI observations by default (the project's main
//! job; FORMATS.md §6). Prints the final table and writes `summary.json` in the run directory.

use clap::Parser;
use experiments::tasks::{make_env, sac_defaults};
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
    let cli = Cli::parse();
    let result = cli.train.obs_mode().and_then(|obs| {
        train_main(&cli.train, Task::Ruler.name(), sac_defaults(), |_seed| {
            make_env(Task::Ruler, obs.name())
        })
    });
    std::process::exit(exit_code(&result));
}
