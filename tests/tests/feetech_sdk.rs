//! Cross-check against Feetech's own Python SDK (`feetech-servo-sdk`, module scservo_sdk): the
//! SDK pings, reads, writes, reg-writes, sync-writes and sync-reads the emulator through its
//! pseudo-terminal; this crate's driver reads back what the SDK wrote, and the SDK reads what
//! the driver wrote (sign-magnitude words included).

use origami_hw::emulator::{PtyServer, VirtualBus, lock};
use origami_hw::protocol::registers as reg;
use origami_hw::{Bus, BusConfig, DEFAULT_BAUD, SerialTransport};
use serde_json::json;
use std::sync::{Arc, Mutex};

const SCRIPT: &str = include_str!("../python/feetech_sdk.py");

fn driver(path: &str) -> Bus<SerialTransport> {
    Bus::new(
        SerialTransport::open(path, DEFAULT_BAUD).unwrap(),
        BusConfig::default(),
    )
}

#[test]
fn feetech_sdk_and_driver_agree_through_the_pty() {
    if tests::python::python().is_none() {
        return;
    }
    let ids = [1u8, 2, 3, 4, 5, 6];
    let server =
        PtyServer::start(Arc::new(Mutex::new(VirtualBus::new(&ids).unwrap())), None).unwrap();
    let path = server.path().to_str().unwrap().to_owned();

    // The driver writes first: a negative Homing_Offset (sign bit 11), a velocity, a goal.
    {
        let mut bus = driver(&path);
        bus.write_register(2, &reg::HOMING_OFFSET, -1396).unwrap();
        bus.write_register(3, &reg::GOAL_VELOCITY, -300).unwrap();
        bus.sync_write_register(&reg::ACCELERATION, &[(4, 17), (5, 33)])
            .unwrap();
    } // port closed: the SDK opens it next

    let input = json!({
        "port": path,
        "ping": ids,
        "read": [[2, 31, 2], [3, 46, 2], [4, 41, 1], [5, 41, 1], [1, 56, 2]],
        "write": [[1, 48, 2, 777], [6, 41, 1, 99]],
        "reg_write": [5, 46, [0x2C, 0x01]],
        "sync_write": {"addr": 42, "len": 2, "values": [[1, 1111], [2, 2222], [6, 3333]]},
        "sync_read": {"addr": 3, "len": 2, "ids": ids},
    });
    let Some(out) = tests::python::run_json(SCRIPT, &input) else {
        return;
    };

    // What the SDK saw of the driver's writes: raw words, sign-magnitude as on the wire.
    let pings: Vec<(u64, u64)> = out["ping"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| (p[0].as_u64().unwrap(), p[1].as_u64().unwrap()))
        .collect();
    assert_eq!(
        pings,
        ids.iter().map(|&i| (u64::from(i), 777)).collect::<Vec<_>>()
    );
    let reads: Vec<u64> = out["read"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    assert_eq!(reads, vec![1396 | (1 << 11), 300 | (1 << 15), 17, 33, 2048]);
    let models: Vec<u64> = out["sync_read"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p[1].as_u64().unwrap())
        .collect();
    assert_eq!(models, vec![777; 6]);

    // What the driver sees of the SDK's writes.
    let mut bus = driver(&path);
    assert_eq!(bus.read_register(1, &reg::TORQUE_LIMIT).unwrap(), 777);
    assert_eq!(bus.read_register(6, &reg::ACCELERATION).unwrap(), 99);
    assert_eq!(bus.read_register(5, &reg::GOAL_VELOCITY).unwrap(), 300);
    let goals = bus
        .sync_read_register(&reg::GOAL_POSITION, &[1, 2, 6])
        .unwrap();
    assert_eq!(goals, vec![1111, 2222, 3333]);
    // And the emulator's register file agrees with both.
    let b = lock(server.bus());
    assert_eq!(b.servo(2).unwrap().get(&reg::GOAL_POSITION), 2222);
    assert_eq!(b.servo(2).unwrap().get(&reg::HOMING_OFFSET), -1396);
}
