//! `knife_sac --knife a|b|c`: SAC on a utility knife, with the flags of `ruler_sac`
//! (FORMATS.md §6); `--resume DIR` goes on with the run's own knife.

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
    /// Which knife [default: a; with --resume, the run's own].
    #[arg(long, value_enum)]
    knife: Option<Knife>,
    #[command(flatten)]
    train: TrainArgs,
}

fn main() {
    experiments::process_setup();
    let cli = experiments::parse_args::<Cli>("knife_sac");
    let given = cli.knife.map(|k| match k {
        Knife::A => Task::KnifeA,
        Knife::B => Task::KnifeB,
        Knife::C => Task::KnifeC,
    });
    // As typed: `--knife c`, not the task's name `knife-c`.
    let flag = |t: Task| format!("--knife {}", t.name().trim_start_matches("knife-"));
    let knives = [Task::KnifeA, Task::KnifeB, Task::KnifeC];
    let result = (|| {
        let task = cli.train.task("knife_sac", &knives, given, flag)?;
        let obs = cli.train.obs_mode()?;
        let mut expert = ScriptedDemonstrator::new(cli.train.demo_policy()?);
        train_main(
            &cli.train,
            task.name(),
            &knife_defaults(),
            |opts| make_env_with(task, obs.name(), opts),
            Some(&mut expert),
        )
    })();
    std::process::exit(exit_code(&result));
}
