//! The driver against the emulator through the real serial path: `serialport` opening the
//! pseudo-terminal at 1 Mbaud. Every instruction, the bus scan, and each fault the issue names.

use origami_hw::emulator::{PtyServer, SharedBus, VirtualBus, lock};
use origami_hw::protocol::registers as reg;
use origami_hw::{Bus, BusConfig, DEFAULT_BAUD, HwError, SerialTransport};
use std::sync::{Arc, Mutex};
use std::time::Duration;

fn start(ids: &[u8]) -> (PtyServer, Bus<SerialTransport>) {
    let bus: SharedBus = Arc::new(Mutex::new(VirtualBus::new(ids).unwrap()));
    let server = PtyServer::start(bus, None).unwrap();
    let port = SerialTransport::open(server.path().to_str().unwrap(), DEFAULT_BAUD).unwrap();
    let cfg = BusConfig {
        timeout: Duration::from_millis(30),
        retries: 2,
    };
    (server, Bus::new(port, cfg))
}

#[test]
fn serialport_opens_the_pty_at_one_megabaud() {
    let (_server, bus) = start(&[1]);
    assert_eq!(bus.transport().baud_rate().unwrap(), 1_000_000);
}

#[test]
fn every_instruction_through_the_pty() {
    let (server, mut bus) = start(&[1, 2, 3, 4, 5, 6]);
    assert!(bus.ping(3).unwrap().is_ok());
    assert_eq!(bus.read_register(3, &reg::MODEL_NUMBER).unwrap(), 777);
    assert_eq!(bus.read_register(1, &reg::PRESENT_POSITION).unwrap(), 2048);
    // WRITE, then read back both through the bus and from the emulator's register file.
    bus.write_register(2, &reg::HOMING_OFFSET, -1396).unwrap();
    assert_eq!(bus.read_register(2, &reg::HOMING_OFFSET).unwrap(), -1396);
    assert_eq!(
        lock(server.bus())
            .servo(2)
            .unwrap()
            .get(&reg::HOMING_OFFSET),
        -1396
    );
    // REG_WRITE waits for ACTION.
    bus.reg_write(4, reg::ACCELERATION.address, &[50]).unwrap();
    assert_eq!(bus.read_register(4, &reg::ACCELERATION).unwrap(), 0);
    bus.action(origami_hw::protocol::BROADCAST_ID).unwrap();
    assert_eq!(bus.read_register(4, &reg::ACCELERATION).unwrap(), 50);
    // SYNC_WRITE goals, SYNC_READ them back in list order.
    let ids = [1u8, 2, 3, 4, 5, 6];
    let goals: Vec<(u8, i32)> = ids
        .iter()
        .map(|&i| (i, 1000 + 100 * i32::from(i)))
        .collect();
    bus.sync_write_register(&reg::GOAL_POSITION, &goals)
        .unwrap();
    let back = bus
        .sync_read_register(&reg::GOAL_POSITION, &[6, 1, 3])
        .unwrap();
    assert_eq!(back, vec![1600, 1100, 1300]);
    // Scan finds exactly the six.
    let found = bus.scan(0..=10).unwrap();
    assert_eq!(found, ids.iter().map(|&i| (i, 777)).collect::<Vec<_>>());
}

#[test]
fn servo_that_does_not_answer_is_a_timeout_naming_it() {
    let (server, mut bus) = start(&[1, 2]);
    lock(server.bus()).faults.silent.insert(2);
    let e = bus.ping(2).unwrap_err();
    assert!(
        matches!(
            e,
            HwError::Timeout {
                id: 2,
                attempts: 3,
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("servo 2 does not answer"), "{e}");
    // In a sync read the silent one is named, not the first.
    let e = bus.sync_read(56, 2, &[1, 2]).unwrap_err();
    assert!(matches!(e, HwError::Timeout { id: 2, .. }), "{e}");
    assert!(bus.ping(1).is_ok());
}

#[test]
fn corrupted_and_cut_replies_are_retried_then_reported() {
    let (server, mut bus) = start(&[1]);
    // One bad reply: the retry cures it.
    lock(server.bus()).faults.corrupt_replies = 1;
    assert_eq!(bus.read_register(1, &reg::MODEL_NUMBER).unwrap(), 777);
    // Every attempt bad: a checksum error.
    lock(server.bus()).faults.corrupt_replies = 3;
    let e = bus.read_register(1, &reg::MODEL_NUMBER).unwrap_err();
    assert!(matches!(e, HwError::Checksum { id: 1, .. }), "{e}");
    lock(server.bus()).faults.truncate_replies = 3;
    let e = bus.read_register(1, &reg::MODEL_NUMBER).unwrap_err();
    assert!(
        matches!(
            e,
            HwError::Truncated {
                id: 1,
                got: 6,
                expected: 8,
                ..
            }
        ),
        "{e}"
    );
    // Noise in front of every reply does not disturb the decoder.
    lock(server.bus()).faults.garbage_before_replies = 5;
    for _ in 0..5 {
        assert!(bus.ping(1).is_ok());
    }
}

#[test]
fn port_vanishing_mid_run_is_reported_as_such() {
    let (server, mut bus) = start(&[1]);
    assert!(bus.ping(1).is_ok());
    lock(server.bus()).faults.vanished = true;
    std::thread::sleep(Duration::from_millis(50));
    assert!(!server.is_running());
    let e = bus.ping(1).unwrap_err();
    assert!(matches!(e, HwError::PortVanished { .. }), "{e}");
}

#[test]
fn missing_port_is_a_clear_open_error() {
    let e = SerialTransport::open("/nonexistent/ttyACM9", DEFAULT_BAUD)
        .err()
        .unwrap();
    assert!(matches!(e, HwError::Open { .. }), "{e}");
    assert!(e.to_string().contains("/nonexistent/ttyACM9"));
}

#[test]
fn link_points_at_the_slave_and_is_removed_on_drop() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("ttyACM0");
    let bus: SharedBus = Arc::new(Mutex::new(VirtualBus::new(&[1]).unwrap()));
    let server = PtyServer::start(bus, Some(&link)).unwrap();
    assert_eq!(std::fs::read_link(&link).unwrap(), server.slave_path());
    let port = SerialTransport::open(link.to_str().unwrap(), DEFAULT_BAUD).unwrap();
    let mut b = Bus::new(port, BusConfig::default());
    assert!(b.ping(1).is_ok());
    drop(b);
    drop(server);
    assert!(std::fs::symlink_metadata(&link).is_err());
    // A regular file in the way is never replaced.
    std::fs::write(&link, b"keep").unwrap();
    let bus: SharedBus = Arc::new(Mutex::new(VirtualBus::new(&[1]).unwrap()));
    assert!(PtyServer::start(bus, Some(&link)).is_err());
    assert_eq!(std::fs::read(&link).unwrap(), b"keep");
}
