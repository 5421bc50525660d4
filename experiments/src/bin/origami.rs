//! `origami`: discover, estimate, lift, generate and demo (FORMATS.md §6).

use clap::Parser;

fn main() {
    experiments::process_setup();
    let cli = experiments::cli::Cli::parse();
    std::process::exit(experiments::cli::main_with(cli));
}
