//! `perf`: the throughput report. `--json` prints one JSON object (FORMATS.md §5); without it,
//! a readable table.

use clap::Parser;
use experiments::perf::{PerfOptions, run_all};

/// Measures the project's throughput figures on this machine.
#[derive(Parser)]
#[command(about = "Throughput report of origami-rs (FORMATS.md §5)")]
struct Args {
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
    /// Fewer repetitions (a smoke run; figures are noisier).
    #[arg(long)]
    quick: bool,
}

fn main() {
    experiments::process_setup();
    let args = experiments::parse_args::<Args>("perf");
    let report = run_all(&PerfOptions { quick: args.quick });
    if args.json {
        println!("{}", report.json());
    } else {
        print!("{}", report.table());
    }
}
