//! `knife_sac --knife a|b|c`: SAC on a utility knife, with the flags of `ruler_sac`
//! (FORMATS.md §6).

use clap::{Parser, ValueEnum};
use experiments::tasks::{ScriptedDemonstrator, knife_defaults, make_env_with};
use experiments::train_cli::{TrainArgs, exit_code, train_main};
use origami_sim::Task;

/// The three knives.
#[derive(Clone, Copy, Debug, ValueEnum)]
enum Knife {
    /// knife-a (stands in for PartNet-Mobility 101057).
    A,
    /// knife-b (101062).
    B,
    /// knife-c (101085).
    C,
}

/// SAC on a utility knife of origami-sim.
#[derive(Parser, Debug)]
#[command(
    name = "knife_sac",
    about = "SAC on a simulated utility knife (ORIGAMI §IV-A)"
)]
struct Cli {
    /// Which knife.
    #[arg(long, value_enum, default_value_t = Knife::A)]
    knife: Knife,
    #[command(flatten)]
    train: TrainArgs,
}

fn main() {
    experiments::process_setup();
    let cli = Cli::parse();
    let task = match cli.knife {
        Knife::A => Task::KnifeA,
        Knife::B => Task::KnifeB,
        Knife::C => Task::KnifeC,
    };
    let result = cli.train.obs_mode().and_then(|obs| {
        let mut expert = ScriptedDemonstrator::new(cli.train.demo_policy()?);
        train_main(
            &cli.train,
            task.name(),
            &knife_defaults(),
            |opts| make_env_with(task, obs.name(), opts),
            Some(&mut expert),
        )
    });
    std::process::exit(exit_code(&result));
}
