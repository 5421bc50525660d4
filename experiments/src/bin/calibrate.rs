//! `calibrate -- --port PORT --out CALIBRATION.json`: LeRobot's calibration of an SO-101 on its
//! bus (a real arm or `virtual_bus`): the arm goes limp, you put it mid-range and press Enter,
//! then move every joint but wrist_roll through its whole range and press Enter again. Writes
//! LeRobot's JSON atomically. Exit status: 0 done, 2 bad input, 1 other failure.

use clap::Parser;
use origami_core::arm::{JOINTS, NUM_JOINTS};
use origami_hw::calibrate::{CalibrateConfig, Operator, calibrate};
use origami_hw::{Bus, BusConfig, DEFAULT_BAUD, HwError, SerialTransport};
use std::io::BufRead;
use std::path::PathBuf;
use std::sync::mpsc;
use std::time::Duration;

/// Command-line arguments.
#[derive(Parser, Debug)]
#[command(name = "calibrate", about = "LeRobot calibration of an SO-101 arm")]
struct Args {
    /// Serial port of the arm's bus (e.g. /dev/ttyACM0, or a virtual_bus link).
    #[arg(long)]
    port: String,
    /// Output calibration file (LeRobot JSON).
    #[arg(long)]
    out: PathBuf,
    /// Baud rate of the bus.
    #[arg(long, default_value_t = DEFAULT_BAUD)]
    baud: u32,
}

/// A person at the terminal: Enter ends each phase.
struct Terminal {
    lines: mpsc::Receiver<()>,
    reads: usize,
}

impl Terminal {
    fn new() -> Self {
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in std::io::stdin().lock().lines() {
                if line.is_err() || tx.send(()).is_err() {
                    break;
                }
            }
        });
        Self {
            lines: rx,
            reads: 0,
        }
    }

    /// Waits for Enter; `closed` is the error when stdin ends first.
    fn wait_enter(&self, closed: &str) -> origami_hw::Result<()> {
        // The signal handler only raises a flag, so a blocking wait would never see Ctrl-C:
        // wait in short slices and look at the flag between them.
        loop {
            match self.lines.recv_timeout(Duration::from_millis(50)) {
                Ok(()) => return Ok(()),
                Err(mpsc::RecvTimeoutError::Timeout) => {
                    if origami_hw::signal::stop_requested() {
                        return Err(interrupted());
                    }
                }
                Err(mpsc::RecvTimeoutError::Disconnected) => return Err(HwError::invalid(closed)),
            }
        }
    }

    fn enter_pressed(&self) -> Result<bool, HwError> {
        match self.lines.try_recv() {
            Ok(()) => Ok(true),
            Err(mpsc::TryRecvError::Empty) => Ok(false),
            Err(mpsc::TryRecvError::Disconnected) => Err(HwError::invalid(
                "standard input closed before the calibration was confirmed",
            )),
        }
    }
}

impl Operator for Terminal {
    fn torque_goes_off(&mut self, torque_on: bool) -> origami_hw::Result<()> {
        if torque_on {
            eprintln!(
                "The arm holds itself with its torque on, which goes off next: hold the arm, then press Enter."
            );
            self.wait_enter("standard input closed before the arm was held")
        } else {
            Ok(())
        }
    }

    fn place_mid_range(&mut self) -> origami_hw::Result<()> {
        eprintln!("Move the arm to the middle of every joint's range, then press Enter.");
        self.wait_enter("standard input closed before the arm was placed")
    }

    fn sweep_step(
        &mut self,
        p: &[i32; NUM_JOINTS],
        r: &[(i32, i32); NUM_JOINTS],
    ) -> origami_hw::Result<bool> {
        if self.reads == 0 {
            eprintln!("Move every joint but wrist_roll through its whole range, then press Enter.");
        }
        self.reads += 1;
        if self.reads % 25 == 1 {
            let row: Vec<String> = (0..NUM_JOINTS)
                .map(|k| format!("{} {} [{}..{}]", JOINTS[k].name, p[k], r[k].0, r[k].1))
                .collect();
            eprintln!("{}", row.join("  "));
        }
        self.enter_pressed()
    }
}

fn main() {
    experiments::process_setup();
    let args = experiments::parse_args::<Args>("calibrate");
    std::process::exit(match run(&args) {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("calibrate: {e}");
            if e.is_bad_input() { 2 } else { 1 }
        }
    });
}

fn run(args: &Args) -> origami_hw::Result<()> {
    origami_hw::signal::install().map_err(|e| HwError::os("install signal handlers", e))?;
    // Before anything reaches the arm: the procedure resets its offsets and limits, and a
    // file that cannot be written at the end would leave it reset with nothing saved.
    origami_core::fsutil::check_output_file(&args.out)?;
    probe_writable(&args.out)?;
    let port = SerialTransport::open(&args.port, args.baud)?;
    let mut bus = Bus::new(port, BusConfig::default());
    let mut op = Interruptible {
        inner: Terminal::new(),
    };
    let cal = calibrate(&mut bus, &mut op, &CalibrateConfig::default())?;
    cal.write(&args.out)?;
    eprintln!("calibrate: wrote {}", args.out.display());
    Ok(())
}

/// Creates and removes a scratch file beside `out`: a folder that is read-only (permissions,
/// a read-only file system) is refused here, not after the arm has been reset.
fn probe_writable(out: &std::path::Path) -> origami_hw::Result<()> {
    let dir = match out.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let probe = dir.join(format!(".calibrate-probe-{}", std::process::id()));
    std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&probe)
        .map_err(|e| HwError::BadFile {
            path: out.to_path_buf(),
            msg: format!("cannot be written ({e}); nothing was sent to the arm"),
        })?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// The error of a procedure ended by Ctrl-C or SIGTERM (exit status 1).
fn interrupted() -> HwError {
    HwError::SafetyStop("interrupted; no calibration written".into())
}

/// Ends the procedure on Ctrl-C (arm left limp with its earlier settings written back, no file).
struct Interruptible {
    inner: Terminal,
}

impl Interruptible {
    fn check(&self) -> origami_hw::Result<()> {
        if origami_hw::signal::stop_requested() {
            return Err(interrupted());
        }
        Ok(())
    }
}

impl Operator for Interruptible {
    fn torque_goes_off(&mut self, torque_on: bool) -> origami_hw::Result<()> {
        // Ctrl-C before the torque goes off leaves the arm as it was: nothing has been written.
        self.check()?;
        self.inner.torque_goes_off(torque_on)?;
        self.check()
    }

    fn place_mid_range(&mut self) -> origami_hw::Result<()> {
        self.check()?;
        self.inner.place_mid_range()?;
        self.check()
    }

    fn sweep_step(
        &mut self,
        p: &[i32; NUM_JOINTS],
        r: &[(i32, i32); NUM_JOINTS],
    ) -> origami_hw::Result<bool> {
        self.check()?;
        self.inner.sweep_step(p, r)
    }
}
