//! Shared pieces of the experiments binaries: the `origami` command line, the perf report's
//! registry of sections, what the SAC binaries share (`train_cli`), and the `deploy` loop.

#![warn(missing_docs)]
pub mod cli;
pub mod deploy;
pub mod figures;
pub mod perf;
pub mod tasks;
pub mod train_cli;

/// The process settings every binary starts with (call first thing in `main`, before any
/// thread starts). A binary whose output goes into a closed pipe (`rollout --json | head`)
/// ends quietly, as Unix tools do, instead of panicking in `println!` (Rust ignores SIGPIPE by
/// default, so every write to the closed pipe fails with an error that `println!` turns into
/// a panic); and Mesa's software rasterizer draws on the submitting thread
/// (`origami_sim::render::prefer_inline_software_rasterizer`, faster for the small frames
/// rendered here).
pub fn process_setup() {
    // SAFETY: resetting one signal's disposition and setting one environment variable, both
    // before any thread starts (this function's contract).
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
        origami_sim::render::prefer_inline_software_rasterizer();
    }
}

/// Parses the command line of binary `name`: help and version go to stdout (exit 0); a bad
/// flag is one line on stderr naming it, `name: <clap's first line> (see --help)`, exit 2,
/// as every other bad input (clap's own message adds usage and tips over several lines).
pub fn parse_args<T: clap::Parser>(name: &str) -> T {
    match T::try_parse() {
        Ok(a) => a,
        Err(e) if !e.use_stderr() => {
            let _ = e.print();
            std::process::exit(0);
        }
        Err(e) => {
            eprintln!("{name}: {}", one_line_clap_error(&e));
            std::process::exit(2);
        }
    }
}

/// Clap's error as one line: its first paragraph (the message, with the missing arguments'
/// names where it lists them) without the `error: ` prefix, and a pointer to `--help`.
pub fn one_line_clap_error(e: &clap::Error) -> String {
    let text = e.render().to_string();
    let first: Vec<&str> = text
        .lines()
        .skip_while(|l| l.trim().is_empty())
        .take_while(|l| !l.trim().is_empty())
        .map(str::trim)
        .collect();
    let msg = first.join(" ");
    let msg = msg.trim_start_matches("error: ");
    format!(
        "{} (see --help)",
        if msg.is_empty() {
            "bad command line"
        } else {
            msg
        }
    )
}
