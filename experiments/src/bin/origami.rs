//! `origami`: discover, estimate, lift, generate and demo (FORMATS.md §6).

fn main() {
    experiments::process_setup();
    let cli = experiments::parse_args::<experiments::cli::Cli>("origami");
    std::process::exit(experiments::cli::main_with(cli));
}
