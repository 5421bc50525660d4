//! The `calibrate` binary against the emulator on a pseudo-terminal, operated as a person would:
//! Enter after placing the arm mid-range, the joints swept by hand, Enter again; and stdin
//! closing before the confirmation (exit 2, nothing written).

use origami_core::arm::{ArmCalibration, JOINTS, NUM_JOINTS};
use origami_hw::emulator::{PtyServer, SharedBus, VirtualBus, lock};
use std::io::{BufRead, Write};
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex, mpsc};
use std::time::Duration;

const MID_ENCODER: [f64; NUM_JOINTS] = [1000.0, 3000.0, 2500.0, 700.0, 2048.0, 3500.0];
const SWEEP: [(f64, f64); NUM_JOINTS] = [
    (1300.0, 1250.0),
    (1100.0, 1200.0),
    (1000.0, 1050.0),
    (950.0, 900.0),
    (300.0, 300.0),
    (150.0, 1500.0),
];

fn place(bus: &SharedBus, offset: impl Fn(usize) -> f64) {
    let mut b = lock(bus);
    for (k, j) in JOINTS.iter().enumerate() {
        b.servo_mut(j.motor_id)
            .unwrap()
            .place_encoder(MID_ENCODER[k] + offset(k));
    }
}

/// Waits for a stderr line containing `needle`.
fn wait_for(rx: &mpsc::Receiver<String>, needle: &str) {
    loop {
        match rx.recv_timeout(Duration::from_secs(20)) {
            Ok(l) if l.contains(needle) => return,
            Ok(_) => {}
            Err(e) => panic!("no {needle:?} from calibrate: {e}"),
        }
    }
}

/// A virtual bus of motors `ids` served on a pty, their torque on (an arm holding, as one
/// would be), and `calibrate` started on it writing `out`, its stdin (the operator's Enter)
/// and stderr piped.
fn start_calibrate(
    ids: &[u8],
    out: &std::path::Path,
    prepare: impl Fn(&mut origami_hw::emulator::Servo),
) -> (SharedBus, PtyServer, std::process::Child) {
    let bus: SharedBus = Arc::new(Mutex::new(VirtualBus::new(ids).unwrap()));
    {
        let mut b = lock(&bus);
        for &id in ids {
            let s = b.servo_mut(id).unwrap();
            s.set(&origami_hw::protocol::registers::TORQUE_ENABLE, 1);
            prepare(s);
        }
    }
    let server = PtyServer::start(bus.clone(), None).unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_calibrate"))
        .args(["--port", server.path().to_str().unwrap(), "--out"])
        .arg(out)
        .stdin(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    (bus, server, child)
}

/// Reads `child`'s stderr on a thread: each line is sent on the channel as it comes, and the
/// thread returns them all when the stream ends.
fn read_stderr(
    child: &mut std::process::Child,
) -> (mpsc::Receiver<String>, std::thread::JoinHandle<String>) {
    let (tx, rx) = mpsc::channel();
    let err = child.stderr.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut all = String::new();
        for l in std::io::BufReader::new(err).lines().map_while(Result::ok) {
            all.push_str(&l);
            all.push('\n');
            let _ = tx.send(l);
        }
        all
    });
    (rx, reader)
}

#[test]
fn calibrate_runs_lerobots_procedure_with_an_operator_at_the_keyboard() {
    let ids: Vec<u8> = JOINTS.iter().map(|j| j.motor_id).collect();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("cal.json");
    let (bus, server, mut child) = start_calibrate(&ids, &out, |_| {});
    let (rx, reader) = read_stderr(&mut child);
    let mut stdin = child.stdin.take().unwrap();
    // The arm holds itself: the operator takes hold of it before its torque goes off.
    wait_for(&rx, "hold the arm");
    assert!(ids.iter().all(|&id| {
        lock(&bus)
            .servo(id)
            .unwrap()
            .get(&origami_hw::protocol::registers::TORQUE_ENABLE)
            == 1
    }));
    writeln!(stdin).unwrap();
    wait_for(&rx, "middle of every joint");
    place(&bus, |_| 0.0);
    writeln!(stdin).unwrap();
    wait_for(&rx, "whole range");
    // Down, hold, up, hold, back: each extreme held long enough for several reads.
    for s in [-1.0, 1.0, 0.0] {
        place(&bus, |k| if s < 0.0 { -SWEEP[k].0 } else { s * SWEEP[k].1 });
        std::thread::sleep(Duration::from_millis(300));
    }
    writeln!(stdin).unwrap();
    let status = child.wait().unwrap();
    let log = reader.join().unwrap();
    assert!(status.success(), "{log}");
    let cal = ArmCalibration::read(&out).unwrap();
    for (k, m) in cal.motors.iter().enumerate() {
        let name = JOINTS[k].name;
        assert_eq!(m.homing_offset, MID_ENCODER[k] as i32 - 2047, "{name}");
        if name == "wrist_roll" {
            assert_eq!((m.range_min, m.range_max), (0, 4095));
        } else {
            assert_eq!(f64::from(m.range_min), 2047.0 - SWEEP[k].0, "{name}");
            assert_eq!(f64::from(m.range_max), 2047.0 + SWEEP[k].1, "{name}");
        }
    }
    drop(server);

    // The operator walks away: stdin closes before the arm was placed. Exit 2, no file.
    let bus: SharedBus = Arc::new(Mutex::new(VirtualBus::new(&ids).unwrap()));
    let server = PtyServer::start(bus, None).unwrap();
    let out2 = dir.path().join("cal2.json");
    let o = Command::new(env!("CARGO_BIN_EXE_calibrate"))
        .args(["--port", server.path().to_str().unwrap(), "--out"])
        .arg(&out2)
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(String::from_utf8_lossy(&o.stderr).contains("standard input closed"));
    assert!(!out2.exists());
}

#[test]
fn ctrl_c_at_the_mid_range_prompt_ends_calibrate_and_missing_motors_exit_1() {
    let ids: Vec<u8> = JOINTS.iter().map(|j| j.motor_id).collect();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("cal.json");
    // An arm calibrated before (offsets, limits, Lock 1), whose calibration an aborted run
    // must not cost it.
    use origami_hw::protocol::registers as reg;
    let calibrated = |s: &mut origami_hw::emulator::Servo| {
        let id = i32::from(s.id());
        s.set(&reg::HOMING_OFFSET, -300 + 100 * id);
        s.set(&reg::MIN_POSITION_LIMIT, 700 + id);
        s.set(&reg::MAX_POSITION_LIMIT, 3300 - id);
        s.set(&reg::LOCK, 1);
    };
    let (bus, server, mut child) = start_calibrate(&ids, &out, calibrated);
    let eeprom_and_lock = |bus: &SharedBus| -> Vec<(Vec<u8>, i32)> {
        let b = lock(bus);
        ids.iter()
            .map(|&id| {
                let s = b.servo(id).unwrap();
                (s.registers()[..40].to_vec(), s.get(&reg::LOCK))
            })
            .collect()
    };
    let before = eeprom_and_lock(&bus);
    // The operator holds the arm (Enter), then never presses Enter again.
    let mut stdin = child.stdin.take().unwrap();
    let (rx, reader) = read_stderr(&mut child);
    wait_for(&rx, "hold the arm");
    writeln!(stdin).unwrap();
    wait_for(&rx, "middle of every joint");
    let pid = libc::pid_t::try_from(child.id()).unwrap();
    // SAFETY: kill(2) on the child this test started, which has not been waited for yet.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGINT) }, 0);
    // It must end by itself within a few seconds; otherwise the test stops it and fails.
    let start = std::time::Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break Some(s);
        }
        if start.elapsed() > Duration::from_secs(10) {
            child.kill().unwrap();
            child.wait().unwrap();
            break None;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let log = reader.join().unwrap();
    let status = status.unwrap_or_else(|| panic!("Ctrl-C did not end calibrate: {log}"));
    assert_eq!(status.code(), Some(1), "{log}");
    assert!(
        log.contains("interrupted; no calibration written") && log.contains("were written back"),
        "{log}"
    );
    assert!(!out.exists());
    assert!(
        eeprom_and_lock(&bus) == before,
        "the old calibration was lost"
    );
    // The arm was left limp.
    let b = lock(&bus);
    assert!(ids.iter().all(|&id| {
        b.servo(id)
            .unwrap()
            .get(&origami_hw::protocol::registers::TORQUE_ENABLE)
            == 0
    }));
    drop(b);
    drop(server);

    // An output that cannot be written is bad input before anything reaches the arm: its
    // torque (on here) stays on.
    let bus: SharedBus = Arc::new(Mutex::new(VirtualBus::new(&ids).unwrap()));
    {
        let mut b = lock(&bus);
        for &id in &ids {
            b.servo_mut(id)
                .unwrap()
                .set(&origami_hw::protocol::registers::TORQUE_ENABLE, 1);
        }
    }
    let server = PtyServer::start(bus.clone(), None).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_calibrate"))
        .args(["--port", server.path().to_str().unwrap(), "--out"])
        .arg(dir.path().join("no-such-folder").join("cal.json"))
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("no-such-folder") && err.lines().count() == 1,
        "{err}"
    );
    let b = lock(&bus);
    assert!(ids.iter().all(|&id| {
        b.servo(id)
            .unwrap()
            .get(&origami_hw::protocol::registers::TORQUE_ENABLE)
            == 1
    }));
    drop(b);
    drop(server);

    // A motor missing: hardware, not bad input: exit 1, one line naming it, no file.
    let bus: SharedBus = Arc::new(Mutex::new(VirtualBus::new(&ids[..5]).unwrap()));
    let server = PtyServer::start(bus, None).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_calibrate"))
        .args(["--port", server.path().to_str().unwrap(), "--out"])
        .arg(&out)
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("gripper (id 6)"), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(!out.exists());
}
