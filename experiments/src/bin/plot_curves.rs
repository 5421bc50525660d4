//! `plot_curves`: learning curves (success rate and return of the periodic evaluations against
//! environment steps, mean and one sample standard deviation over seeds per task and observation
//! mode) from run directories.

use clap::Parser;
use experiments::train_cli::{exit_code, plot};
use std::path::PathBuf;

/// Draws learning curves from SAC run directories into a PNG.
#[derive(Parser)]
#[command(
    about = "Learning curves of SAC runs (periodic evaluations, mean +- 1 sample s.d. over seeds) as a PNG"
)]
struct Args {
    /// Run directories (each with eval.csv and run.json).
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    /// Output PNG.
    #[arg(long)]
    out: PathBuf,
    /// Image width in pixels.
    #[arg(long, default_value_t = 1200)]
    width: u32,
    /// Image height in pixels.
    #[arg(long, default_value_t = 480)]
    height: u32,
}

fn main() {
    experiments::process_setup();
    let args = experiments::parse_args::<Args>("plot_curves");
    let result = plot::load_curves(&args.runs)
        .and_then(|c| plot::plot(&c, &args.out, (args.width, args.height)));
    std::process::exit(exit_code(&result));
}
