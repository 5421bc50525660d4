//! `virtual_bus -- --link PATH [--ids 1,2,3,4,5,6]`: an emulated SO-101 servo bus (STS3215,
//! model 777 at each id, positions mid-range) on a pseudo-terminal; PATH becomes a symbolic
//! link to its slave side, usable by any client as if it were `/dev/ttyACM0`. Runs until
//! SIGINT or SIGTERM, then removes the link. Exit status: 0 done, 2 bad input, 1 other failure.

use clap::Parser;
use origami_hw::emulator::{PtyServer, VirtualBus};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

/// Command-line arguments.
#[derive(Parser, Debug)]
#[command(
    name = "virtual_bus",
    about = "Emulated Feetech STS3215 bus on a pseudo-terminal"
)]
struct Args {
    /// Symbolic link to create, pointing at the pty slave (e.g. /tmp/ttyACM0).
    #[arg(long)]
    link: PathBuf,
    /// Servo ids, comma separated.
    #[arg(long, value_delimiter = ',', default_value = "1,2,3,4,5,6")]
    ids: Vec<u8>,
}

fn main() {
    experiments::process_setup();
    let args = experiments::parse_args::<Args>("virtual_bus");
    std::process::exit(match run(&args) {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("virtual_bus: {e}");
            if e.is_bad_input() { 2 } else { 1 }
        }
    });
}

fn run(args: &Args) -> origami_hw::Result<()> {
    origami_hw::signal::install()
        .map_err(|e| origami_hw::HwError::os("install signal handlers", e))?;
    let bus = Arc::new(Mutex::new(VirtualBus::new(&args.ids)?));
    let server = PtyServer::start(bus, Some(&args.link))?;
    eprintln!(
        "virtual_bus: servos {:?} (STS3215, model 777) on {} -> {}; Ctrl-C to stop",
        args.ids,
        args.link.display(),
        server.slave_path().display()
    );
    while !origami_hw::signal::stop_requested() && server.is_running() {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    drop(server);
    eprintln!("virtual_bus: stopped, {} removed", args.link.display());
    Ok(())
}
