//! `origami`: discover, estimate, lift, generate and demo (FORMATS.md §6).

use clap::Parser;

fn main() {
    experiments::restore_sigpipe();
    let cli = experiments::cli::Cli::parse();
    std::process::exit(experiments::cli::main_with(cli));
}
