//! Round-trip latency of the driver against the emulator over its pseudo-terminal (the real
//! serial path): SYNC_READ of Present_Position from 6 servos, the 15-byte telemetry block, and
//! a SYNC_WRITE of goals followed by that read (one control step).
//!
//! `cargo run --release -p origami-hw --example bus_latency [-- N]`

use origami_core::arm::ArmCalibration;
use origami_hw::arm::{So101Arm, motor_ids};
use origami_hw::emulator::{PtyServer, VirtualBus};
use origami_hw::protocol::registers as reg;
use origami_hw::{Bus, BusConfig, DEFAULT_BAUD, SerialTransport};
use std::sync::{Arc, Mutex};
use std::time::Instant;

fn summary(name: &str, mut us: Vec<f64>) {
    us.sort_by(f64::total_cmp);
    let q = |p: f64| us[((us.len() - 1) as f64 * p).round() as usize];
    let mean = us.iter().sum::<f64>() / us.len() as f64;
    println!(
        "{name:<40} n={:<6} median {:>7.1} us  p90 {:>7.1} us  p99 {:>7.1} us  mean {:>7.1} us",
        us.len(),
        q(0.5),
        q(0.9),
        q(0.99),
        mean
    );
}

fn main() -> origami_hw::Result<()> {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(2000);
    let server = PtyServer::start(Arc::new(Mutex::new(VirtualBus::new(&motor_ids())?)), None)?;
    let port = SerialTransport::open(
        server.path().to_str().expect("pty paths are UTF-8"),
        DEFAULT_BAUD,
    )?;
    let mut arm = So101Arm::connect(
        Bus::new(port, BusConfig::default()),
        ArmCalibration::nominal(),
    )?;
    let ids = motor_ids();
    for _ in 0..100 {
        arm.positions_raw()?;
    }
    let mut t = Vec::with_capacity(n);
    for _ in 0..n {
        let s = Instant::now();
        arm.bus().sync_read_register(&reg::PRESENT_POSITION, &ids)?;
        t.push(s.elapsed().as_secs_f64() * 1e6);
    }
    summary("sync read Present_Position x6", t);
    let mut t = Vec::with_capacity(n);
    for _ in 0..n {
        let s = Instant::now();
        arm.telemetry()?;
        t.push(s.elapsed().as_secs_f64() * 1e6);
    }
    summary("sync read telemetry (15 bytes) x6", t);
    let goal = [2048u16; 6];
    let mut t = Vec::with_capacity(n);
    for _ in 0..n {
        let s = Instant::now();
        arm.write_goals_raw(&goal)?;
        arm.positions_raw()?;
        t.push(s.elapsed().as_secs_f64() * 1e6);
    }
    summary("sync write goals + sync read positions", t);
    Ok(())
}
