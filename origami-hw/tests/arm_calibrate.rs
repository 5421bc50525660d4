//! The SO-101 over the emulated bus: calibration by LeRobot's procedure with a scripted
//! operator moving the limp joints, then positions in radians, goals, speed, telemetry.

use origami_core::arm::{ArmCalibration, JOINTS, NUM_JOINTS};
use origami_hw::arm::{So101Arm, motor_ids};
use origami_hw::calibrate::{CalibrateConfig, Operator, calibrate};
use origami_hw::emulator::{PtyServer, SharedBus, VirtualBus, lock};
use origami_hw::protocol::registers as reg;
use origami_hw::{Bus, BusConfig, DEFAULT_BAUD, HwError, SerialTransport};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Encoder readings where the script puts each joint's middle, and how far it sweeps down/up.
const MID_ENCODER: [f64; NUM_JOINTS] = [1000.0, 3000.0, 2500.0, 700.0, 2048.0, 3500.0];
const SWEEP: [(i32, i32); NUM_JOINTS] = [
    (1300, 1250),
    (1100, 1200),
    (1000, 1050),
    (950, 900),
    (300, 300),
    (150, 1500),
];

/// Places the joints as a person would: mid-range, then down, up and back along a path.
struct Script {
    bus: SharedBus,
    step: usize,
}

const STEPS: usize = 60;

impl Operator for Script {
    fn place_mid_range(&mut self) -> origami_hw::Result<()> {
        let mut b = lock(&self.bus);
        for (k, id) in motor_ids().iter().enumerate() {
            b.servo_mut(*id).unwrap().place_encoder(MID_ENCODER[k]);
        }
        Ok(())
    }

    fn sweep_step(
        &mut self,
        _p: &[i32; NUM_JOINTS],
        _r: &[(i32, i32); NUM_JOINTS],
    ) -> origami_hw::Result<bool> {
        self.step += 1;
        let s = self.step as f64 / STEPS as f64;
        let mut b = lock(&self.bus);
        for (k, id) in motor_ids().iter().enumerate() {
            // mid -> mid - down -> mid + up -> mid, piecewise linear.
            let (down, up) = (f64::from(SWEEP[k].0), f64::from(SWEEP[k].1));
            let d = if s < 0.25 {
                -down * s / 0.25
            } else if s < 0.75 {
                -down + (down + up) * (s - 0.25) / 0.5
            } else {
                up - up * (s - 0.75) / 0.25
            };
            b.servo_mut(*id).unwrap().place_encoder(MID_ENCODER[k] + d);
        }
        Ok(self.step > STEPS)
    }
}

fn serve(ids: &[u8]) -> (PtyServer, Bus<SerialTransport>) {
    let bus: SharedBus = Arc::new(Mutex::new(VirtualBus::new(ids).unwrap()));
    let server = PtyServer::start(bus, None).unwrap();
    let port = SerialTransport::open(server.path().to_str().unwrap(), DEFAULT_BAUD).unwrap();
    (server, Bus::new(port, BusConfig::default()))
}

fn quick() -> CalibrateConfig {
    CalibrateConfig {
        poll: Duration::from_millis(1),
        max_reads: 1000,
    }
}

#[test]
fn calibration_by_lerobots_procedure_on_the_virtual_bus() {
    let (server, mut bus) = serve(&[1, 2, 3, 4, 5, 6]);
    let mut op = Script {
        bus: server.bus().clone(),
        step: 0,
    };
    let cal = calibrate(&mut bus, &mut op, &quick()).unwrap();
    for (k, m) in cal.motors.iter().enumerate() {
        let name = JOINTS[k].name;
        assert_eq!(m.id, JOINTS[k].motor_id);
        assert_eq!(m.homing_offset, MID_ENCODER[k] as i32 - 2047, "{name}");
        if name == "wrist_roll" {
            assert_eq!((m.range_min, m.range_max), (0, 4095));
        } else {
            assert_eq!(i32::from(m.range_min), 2047 - SWEEP[k].0, "{name}");
            assert_eq!(i32::from(m.range_max), 2047 + SWEEP[k].1, "{name}");
        }
        let s = lock(server.bus());
        let servo = s.servo(m.id).unwrap();
        assert_eq!(servo.get(&reg::HOMING_OFFSET), m.homing_offset);
        assert_eq!(servo.get(&reg::MIN_POSITION_LIMIT), i32::from(m.range_min));
        assert_eq!(servo.get(&reg::LOCK), 1);
    }
    // The LeRobot JSON round trip through origami-core.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("so101.json");
    cal.write(&path).unwrap();
    assert_eq!(ArmCalibration::read(&path).unwrap(), cal);

    // With the encoder where the homing offset puts count 2047, each joint reads
    // (2047 - the middle of its calibrated range) counts of 2 pi / 4096 rad from the model's
    // angle at mid-range (0; the gripper's -10..100 degrees give 0.785 rad); the sweeps are
    // asymmetric, so that middle is not 2047.
    {
        let mut b = lock(server.bus());
        for (k, id) in motor_ids().iter().enumerate() {
            b.servo_mut(*id).unwrap().place_encoder(MID_ENCODER[k]);
        }
    }
    let mut arm = So101Arm::connect(bus, cal).unwrap();
    let q = arm.positions_rad().unwrap();
    for k in 0..NUM_JOINTS {
        let (lo, hi) = if JOINTS[k].name == "wrist_roll" {
            (0.0, 4095.0)
        } else {
            (f64::from(2047 - SWEEP[k].0), f64::from(2047 + SWEEP[k].1))
        };
        let at_mid_rad = if JOINTS[k].name == "gripper" {
            0.5 * (-10f64 + 100.0).to_radians()
        } else {
            0.0
        };
        let want = (2047.0 - 0.5 * (lo + hi)) * std::f64::consts::TAU / 4096.0 + at_mid_rad;
        // 1e-6: the model's limits are the URDF's radians to 6 digits.
        assert!(
            (q[k] - want).abs() < 1e-6,
            "{}: {} vs {want}",
            JOINTS[k].name,
            q[k]
        );
    }
}

#[test]
fn goals_in_radians_move_the_joints_there() {
    let (server, bus) = serve(&[1, 2, 3, 4, 5, 6]);
    let cal = ArmCalibration::nominal();
    let mut arm = So101Arm::connect(bus, cal).unwrap();
    arm.configure().unwrap();
    assert_eq!(arm.torque().unwrap(), [false; NUM_JOINTS]);
    arm.set_speed_accel(0, 0).unwrap();
    arm.set_torque(true).unwrap();
    let goal = [0.3, -0.4, 0.5, -0.2, 1.0, 0.9];
    let raw = arm.write_goals_rad(&goal).unwrap();
    // Full speed is ~3072 steps/s: half a second is plenty for these moves.
    std::thread::sleep(Duration::from_millis(500));
    let q = arm.positions_rad().unwrap();
    assert_eq!(
        lock(server.bus())
            .servo(3)
            .unwrap()
            .get(&reg::GOAL_POSITION),
        i32::from(raw[2])
    );
    for k in 0..NUM_JOINTS {
        // One count is 1.5 mrad.
        assert!(
            (q[k] - goal[k]).abs() < 2e-3,
            "{}: {} vs {}",
            JOINTS[k].name,
            q[k],
            goal[k]
        );
    }
    let t = arm.telemetry().unwrap();
    assert_eq!(t.position_raw.map(|p| p as u16), raw);
    assert!(t.voltage_v.iter().all(|&v| (v - 12.0).abs() < 1e-9));
    assert!(t.temperature_c.iter().all(|&c| (20.0..40.0).contains(&c)));
    assert!(
        t.status.iter().all(|s| s.is_ok()),
        "{:?} {:?}",
        t.status,
        t.load
    );
    // A push on the wrist shows as load and current.
    lock(server.bus())
        .servo_mut(4)
        .unwrap()
        .surroundings
        .external_load_permille = 400.0;
    std::thread::sleep(Duration::from_millis(20));
    let t = arm.telemetry().unwrap();
    assert!((t.load[3] - 0.4).abs() < 0.01, "{}", t.load[3]);
    assert!(t.current_a[3] > 0.9, "{}", t.current_a[3]);
    arm.set_torque(false).unwrap();
    assert_eq!(arm.torque().unwrap(), [false; NUM_JOINTS]);
}

#[test]
fn missing_motor_and_unswept_joint_are_named() {
    let (server, mut bus) = serve(&[1, 2, 3, 4, 5]);
    let mut op = Script {
        bus: server.bus().clone(),
        step: 0,
    };
    let e = calibrate(&mut bus, &mut op, &quick()).unwrap_err();
    assert!(e.to_string().contains("gripper (id 6)"), "{e}");
    // Missing hardware is not bad input (exit status 1 of the command lines, not 2).
    assert!(
        matches!(e, HwError::Hardware(_)) && !e.is_bad_input(),
        "{e:?}"
    );
    let e = So101Arm::connect(bus, ArmCalibration::nominal())
        .err()
        .unwrap();
    assert!(e.to_string().contains("gripper (id 6)"), "{e}");
    assert!(!e.is_bad_input(), "{e:?}");

    // A calibrated arm (offsets, limits, Lock 1) calibrated again, the sweep ended with
    // nothing swept: the error names the joint, and the arm keeps the calibration it had.
    let (server, mut bus) = serve(&[1, 2, 3, 4, 5, 6]);
    let mut op = Script {
        bus: server.bus().clone(),
        step: 0,
    };
    calibrate(&mut bus, &mut op, &quick()).unwrap();
    let eeprom_and_lock = |server: &PtyServer| -> Vec<(Vec<u8>, i32)> {
        let b = lock(server.bus());
        (1..=6)
            .map(|id| {
                let s = b.servo(id).unwrap();
                (s.registers()[..40].to_vec(), s.get(&reg::LOCK))
            })
            .collect()
    };
    let before = eeprom_and_lock(&server);
    assert!(before.iter().all(|(_, l)| *l == 1));
    let e = calibrate(&mut bus, &mut Still { sweep_done: true }, &quick()).unwrap_err();
    assert!(
        matches!(e.root(), HwError::InvalidInput(_))
            && e.is_bad_input()
            && e.to_string().contains("shoulder_pan was not swept")
            && e.to_string().contains("were written back"),
        "{e}"
    );
    assert!(
        eeprom_and_lock(&server) == before,
        "the old calibration was lost"
    );
    // The arm was left limp.
    assert!(motor_ids().iter().all(|id| {
        lock(server.bus())
            .servo(*id)
            .unwrap()
            .get(&reg::TORQUE_ENABLE)
            == 0
    }));
}

#[test]
fn impossible_calibration_is_refused_before_anything_is_written() {
    let (server, bus) = serve(&[1, 2, 3, 4, 5, 6]);
    // The control table up to the telemetry (EEPROM settings, torque, goals), before.
    let table = |server: &PtyServer| -> Vec<Vec<u8>> {
        let b = lock(server.bus());
        (1..=6)
            .map(|id| b.servo(id).unwrap().registers()[..56].to_vec())
            .collect()
    };
    let before = table(&server);
    let mut cal = ArmCalibration::nominal();
    cal.motors[2].range_max = cal.motors[2].range_min;
    let e = So101Arm::connect(bus, cal).err().unwrap();
    assert!(
        e.is_bad_input() && e.to_string().contains("empty range"),
        "{e}"
    );
    assert!(table(&server) == before, "a register changed");
}

#[test]
fn hardware_that_misbehaves_is_a_hardware_error_not_bad_input() {
    // A servo of another model on the bus.
    let (server, bus) = serve(&[1, 2, 3, 4, 5, 6]);
    lock(server.bus())
        .servo_mut(4)
        .unwrap()
        .set(&reg::MODEL_NUMBER, 1020);
    let e = So101Arm::connect(bus, ArmCalibration::nominal())
        .err()
        .unwrap();
    assert!(
        matches!(e, HwError::Hardware(_))
            && e.to_string().contains("wrist_flex (id 4) is model 1020"),
        "{e:?}"
    );

    let (_server, mut bus) = serve(&[1, 2, 3, 4, 5, 6]);
    let cfg = CalibrateConfig {
        poll: Duration::from_millis(1),
        max_reads: 5,
    };
    let e = calibrate(&mut bus, &mut Still { sweep_done: false }, &cfg).unwrap_err();
    assert!(
        matches!(e.root(), HwError::Hardware(_))
            && !e.is_bad_input()
            && e.to_string()
                .contains("the sweep did not end after 5 reads"),
        "{e:?}"
    );
}

#[test]
fn a_bus_lost_during_calibration_is_reported_with_the_arm_left_uncalibrated() {
    let (server, mut bus) = serve(&[1, 2, 3, 4, 5, 6]);
    // A calibrated arm (values unlike the reset ones the procedure writes first).
    {
        let mut b = lock(server.bus());
        for id in 1..=6u8 {
            let s = b.servo_mut(id).unwrap();
            s.set(&reg::HOMING_OFFSET, 50 * i32::from(id) - 200);
            s.set(&reg::MIN_POSITION_LIMIT, 600 + i32::from(id));
            s.set(&reg::MAX_POSITION_LIMIT, 3400 - i32::from(id));
            s.set(&reg::LOCK, 1);
        }
    }
    let before: Vec<Vec<u8>> = {
        let b = lock(server.bus());
        (1..=6)
            .map(|id| b.servo(id).unwrap().registers()[..56].to_vec())
            .collect()
    };
    // The elbow stops answering while the arm is placed: the procedure fails, and so does
    // writing the old settings back (they cannot be read back); the error says both.
    struct Unplugs(SharedBus);
    impl Operator for Unplugs {
        fn place_mid_range(&mut self) -> origami_hw::Result<()> {
            lock(&self.0).faults.silent.insert(3);
            Ok(())
        }
        fn sweep_step(
            &mut self,
            _: &[i32; NUM_JOINTS],
            _: &[(i32, i32); NUM_JOINTS],
        ) -> origami_hw::Result<bool> {
            Ok(true)
        }
    }
    let mut op = Unplugs(server.bus().clone());
    let cfg = CalibrateConfig {
        poll: Duration::from_millis(1),
        max_reads: 5,
    };
    let e = calibrate(&mut bus, &mut op, &cfg).unwrap_err();
    let msg = e.to_string();
    assert!(
        matches!(e.root(), HwError::Timeout { id: 3, .. })
            && !e.is_bad_input()
            && msg.contains("failed too")
            && msg.contains("calibrate it again"),
        "{msg}"
    );
    // The five servos that still answer got their settings back (EEPROM and Lock; the
    // torque, at 40, went off).
    let b = lock(server.bus());
    for id in [1u8, 2, 4, 5, 6] {
        let r = b.servo(id).unwrap().registers();
        let k = usize::from(id - 1);
        assert!(r[..40] == before[k][..40], "motor {id}");
        assert_eq!(r[55], before[k][55], "motor {id}: Lock");
    }
}

/// An operator who never moves the arm; `sweep_done` is what it answers when asked whether
/// the sweep is over (true: at once, with nothing swept; false: never).
struct Still {
    sweep_done: bool,
}

impl Operator for Still {
    fn place_mid_range(&mut self) -> origami_hw::Result<()> {
        Ok(())
    }
    fn sweep_step(
        &mut self,
        _: &[i32; NUM_JOINTS],
        _: &[(i32, i32); NUM_JOINTS],
    ) -> origami_hw::Result<bool> {
        Ok(self.sweep_done)
    }
}
