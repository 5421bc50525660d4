//! The safety layer against the emulator (in memory: emulated time advances 1 ms per exchange,
//! the watchdog's clock is driven by hand): each check, each watch, each safe stop.

use origami_core::arm::{ArmCalibration, NUM_JOINTS, So101};
use origami_hw::arm::{So101Arm, motor_ids};
use origami_hw::emulator::{MemoryTransport, SharedBus, VirtualBus, lock};
use origami_hw::protocol::{ErrorBits, registers as reg};
use origami_hw::safety::{
    ClampKind, Clock, SafeArm, SafetyConfig, SafetyState, StopAction, WorkspaceBox,
};
use origami_hw::{Bus, BusConfig, HwError};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

#[derive(Clone, Default)]
struct HandClock(Arc<AtomicU64>);

impl HandClock {
    fn set(&self, t: f64) {
        self.0.store(t.to_bits(), Ordering::SeqCst);
    }
}

impl Clock for HandClock {
    fn now_s(&self) -> f64 {
        f64::from_bits(self.0.load(Ordering::SeqCst))
    }
}

fn setup(cfg: SafetyConfig) -> (SharedBus, HandClock, SafeArm<MemoryTransport>) {
    let bus: SharedBus = Arc::new(Mutex::new(VirtualBus::new(&motor_ids()).unwrap()));
    let t = MemoryTransport::new(bus.clone());
    let arm =
        So101Arm::connect(Bus::new(t, BusConfig::default()), ArmCalibration::nominal()).unwrap();
    let clock = HandClock::default();
    let safe = SafeArm::start(arm, cfg, Box::new(clock.clone())).unwrap();
    (bus, clock, safe)
}

fn goals(bus: &SharedBus) -> [i32; NUM_JOINTS] {
    let b = lock(bus);
    motor_ids().map(|id| b.servo(id).unwrap().get(&reg::GOAL_POSITION))
}

fn wide() -> SafetyConfig {
    SafetyConfig {
        max_step_rad: 10.0,
        ..SafetyConfig::default()
    }
}

#[test]
fn start_writes_the_torque_limit_and_holds() {
    let (bus, _c, safe) = setup(SafetyConfig {
        torque_limit_permille: 420,
        ..SafetyConfig::default()
    });
    let b = lock(&bus);
    for id in motor_ids() {
        assert_eq!(b.servo(id).unwrap().get(&reg::TORQUE_LIMIT), 420);
        assert_eq!(b.servo(id).unwrap().get(&reg::TORQUE_ENABLE), 1);
        assert_eq!(b.servo(id).unwrap().get(&reg::GOAL_POSITION), 2048);
    }
    assert_eq!(*safe.state(), SafetyState::Running);
}

#[test]
fn goal_outside_the_joint_limits_is_clamped_and_reported_never_written() {
    let everywhere = WorkspaceBox {
        min_m: [-9.0; 3],
        max_m: [9.0; 3],
    };
    let (bus, _c, mut safe) = setup(SafetyConfig {
        workspace: everywhere,
        body_floor_m: -9.0,
        ..wide()
    });
    let (lo, hi) = safe.limits_rad()[1];
    let mut q = safe.last_goal_rad();
    q[1] = hi + 0.7;
    q[3] = -5.0;
    let r = safe.command(&q).unwrap();
    assert!(
        r.clamps
            .iter()
            .any(|c| c.joint == 1 && c.kind == ClampKind::JointLimit && c.written_rad == hi)
    );
    assert!(
        r.clamps
            .iter()
            .any(|c| c.joint == 3 && c.kind == ClampKind::JointLimit)
    );
    assert_eq!(r.written_rad[1], hi);
    // What reached the servo is the calibrated range's upper end.
    let g = goals(&bus);
    let c = ArmCalibration::nominal().motors;
    assert_eq!(g[1], i32::from(c[1].range_max));
    for k in 0..NUM_JOINTS {
        assert!((i32::from(c[k].range_min)..=i32::from(c[k].range_max)).contains(&g[k]));
    }
    assert!(lo < hi);
}

#[test]
fn each_step_is_bounded() {
    let (bus, _c, mut safe) = setup(SafetyConfig {
        max_step_rad: 0.05,
        ..SafetyConfig::default()
    });
    let mut q = safe.last_goal_rad();
    let start = q[0];
    q[0] += 1.0;
    let r = safe.command(&q).unwrap();
    assert!((r.written_rad[0] - (start + 0.05)).abs() < 1e-12);
    assert!(
        r.clamps
            .iter()
            .any(|c| c.kind == ClampKind::StepBound && c.joint == 0)
    );
    let r2 = safe.command(&q).unwrap();
    assert!((r2.written_rad[0] - (start + 0.10)).abs() < 1e-12);
    // The nominal calibration centres the joint on count 2048, 4096 counts a turn.
    let want = 2048 + ((start + 0.10) * 4096.0 / std::f64::consts::TAU).round() as i32;
    assert_eq!(goals(&bus)[0], want);
}

#[test]
fn tool_point_stays_in_the_workspace_box() {
    // At q = 0 the tool is at z = 0.2265 m; a ceiling at 0.25 m.
    let ws = WorkspaceBox {
        min_m: [-0.5, -0.5, 0.0],
        max_m: [0.5, 0.5, 0.25],
    };
    let (_bus, _c, mut safe) = setup(SafetyConfig {
        workspace: ws,
        ..wide()
    });
    let mut q = safe.last_goal_rad();
    q[2] = -1.2; // elbow up: the tool rises well above 0.25 m
    let arm = So101::new();
    assert!(arm.tool_pose(&q).unwrap().translation.z > 0.3);
    let r = safe.command(&q).unwrap();
    assert!(r.clamps.iter().any(|c| c.kind == ClampKind::Workspace));
    let z = arm.tool_pose(&r.written_rad).unwrap().translation.z;
    assert!(z <= 0.25 && z > 0.249, "{z}");
    // A move that stays inside passes untouched.
    let mut q2 = safe.last_goal_rad();
    q2[0] += 0.1;
    assert!(safe.command(&q2).unwrap().clamps.is_empty());
}

#[test]
fn an_arm_started_outside_the_box_may_move_back_in_but_not_further_out() {
    // At q = 0 the tool is at z = 0.2265 m: 2.65 cm above a ceiling at 0.20 m.
    let ws = WorkspaceBox {
        min_m: [-0.5, -0.5, 0.0],
        max_m: [0.5, 0.5, 0.20],
    };
    let (_bus, _c, mut safe) = setup(SafetyConfig {
        workspace: ws,
        ..wide()
    });
    let arm = So101::new();
    let start = safe.last_goal_rad();
    assert!(arm.tool_pose(&start).unwrap().translation.z > 0.22);
    // Elbow up: the tool would rise further out; the goal stays where it was.
    let mut up = start;
    up[2] -= 0.5;
    let r = safe.command(&up).unwrap();
    assert!(r.clamps.iter().any(|c| c.kind == ClampKind::Workspace));
    assert_eq!(r.written_rad, start);
    // Elbow down, back into the box (z = 0.086 m at 0.5 rad): passes untouched.
    let mut down = start;
    down[2] += 0.5;
    let r = safe.command(&down).unwrap();
    assert!(r.clamps.is_empty(), "{:?}", r.clamps);
    assert!(arm.tool_pose(&r.written_rad).unwrap().translation.z < 0.1);
    // Inside now, the ceiling holds again: up again stops at 0.20 m.
    let r = safe.command(&up).unwrap();
    let z = arm.tool_pose(&r.written_rad).unwrap().translation.z;
    assert!(z <= 0.20 && z > 0.199, "{z}");

    // Out through another face: from 2.65 cm over the ceiling, a goal 2 cm under the floor
    // (less far out, but past a face the arm was within) stops at the floor.
    let (_bus, _c, mut safe) = setup(SafetyConfig {
        workspace: ws,
        ..wide()
    });
    let mut through_floor = start;
    through_floor[2] = 1.0;
    let z_asked = arm.tool_pose(&through_floor).unwrap().translation.z;
    assert!((-0.03..-0.01).contains(&z_asked), "{z_asked}");
    let r = safe.command(&through_floor).unwrap();
    assert!(r.clamps.iter().any(|c| c.kind == ClampKind::Workspace));
    let z = arm.tool_pose(&r.written_rad).unwrap().translation.z;
    assert!((0.0..0.001).contains(&z), "{z}");
}

#[test]
fn the_forearm_and_wrist_stay_above_the_table() {
    // The default box (the tool 1 cm over the table at least), the floor at the table.
    let cfg = SafetyConfig {
        body_floor_m: 0.0,
        ..wide()
    };
    let (_bus, _c, mut safe) = setup(cfg);
    let arm = So101::new();
    // The capsules of the upper arm, forearm and wrist run between the joint origins of
    // shoulder_lift .. wrist_roll (radii 20, 18 and 18 mm): their lowest point.
    let lowest = |q: &[f64; NUM_JOINTS]| {
        let f = arm.forward(q).unwrap();
        let z = |j: usize| f.joint_position_m(j).z;
        (z(1) - 0.02)
            .min(z(2) - 0.02)
            .min(z(3) - 0.018)
            .min(z(4) - 0.018)
    };
    // Shoulder leaning far forward, elbow and wrist bent up: the tool is 5.5 cm over the
    // table, inside the box, while the forearm's end goes 3 cm into the table.
    let mut q = safe.last_goal_rad();
    (q[1], q[2], q[3]) = (1.5, -0.5, -1.5);
    assert!(lowest(&q) < -0.03);
    let tool = arm.tool_pose(&q).unwrap().translation.vector;
    assert!(cfg.workspace.contains(&tool.into()), "{tool:?}");
    let r = safe.command(&q).unwrap();
    assert!(
        r.clamps
            .iter()
            .any(|c| c.kind == ClampKind::BodyFloor && c.joint == 1),
        "{:?}",
        r.clamps
    );
    let low = lowest(&r.written_rad);
    assert!((-1e-6..0.001).contains(&low), "{low}");
    assert!(r.written_rad[1] > 0.5 && r.written_rad[1] < 1.5);
}

#[test]
fn bad_goals_are_refused_and_nothing_is_written() {
    let (bus, _c, mut safe) = setup(wide());
    let before = goals(&bus);
    let mut q = safe.last_goal_rad();
    q[4] = f64::NAN;
    let e = safe.command(&q).unwrap_err();
    assert!(
        e.is_bad_input() && e.to_string().contains("wrist_roll"),
        "{e}"
    );
    assert!(safe.command(&q[..5]).unwrap_err().is_bad_input());
    assert_eq!(goals(&bus), before);
    assert_eq!(*safe.state(), SafetyState::Running);
}

#[test]
fn watchdog_holds_the_present_position_until_the_next_command() {
    let (bus, clock, mut safe) = setup(SafetyConfig {
        watchdog_s: 0.2,
        ..wide()
    });
    let mut q = safe.last_goal_rad();
    q[0] += 0.8;
    safe.command(&q).unwrap();
    // The shaft is on its way (a few ms of emulated time): not at the goal yet.
    clock.set(0.1);
    safe.tick().unwrap();
    assert_eq!(*safe.state(), SafetyState::Running);
    clock.set(0.5);
    let t = safe.tick().unwrap();
    assert_eq!(*safe.state(), SafetyState::Holding);
    let g = goals(&bus);
    assert_eq!(g[0], t.position_raw[0]);
    assert!(g[0] < 2048 + 500, "held short of the old goal: {}", g[0]);
    safe.command(&q).unwrap();
    assert_eq!(*safe.state(), SafetyState::Running);
}

#[test]
fn overheat_stops_with_torque_off_when_so_configured() {
    let (bus, _c, mut safe) = setup(SafetyConfig {
        max_temperature_c: 55.0,
        on_fault: StopAction::TorqueOff,
        ..wide()
    });
    lock(&bus).servo_mut(3).unwrap().set_temperature_c(58.0);
    let e = safe.tick().unwrap_err();
    assert!(e.to_string().contains("elbow_flex at 58 C"), "{e}");
    assert!(
        motor_ids()
            .iter()
            .all(|&id| lock(&bus).servo(id).unwrap().get(&reg::TORQUE_ENABLE) == 0)
    );
    assert!(matches!(safe.state(), SafetyState::Stopped(_)));
    assert!(matches!(
        safe.command(&safe.last_goal_rad()).unwrap_err(),
        HwError::SafetyStop(_)
    ));
}

#[test]
fn low_voltage_stops_holding_when_so_configured() {
    let (bus, _c, mut safe) = setup(SafetyConfig {
        on_fault: StopAction::Hold,
        ..wide()
    });
    let mut q = safe.last_goal_rad();
    q[1] += 0.5;
    safe.command(&q).unwrap();
    for id in motor_ids() {
        lock(&bus).servo_mut(id).unwrap().surroundings.supply_v = 5.5;
    }
    let e = safe.tick().unwrap_err();
    assert!(e.to_string().contains("supply 5.5 V"), "{e}");
    let b = lock(&bus);
    let s = b.servo(2).unwrap();
    assert_eq!(s.get(&reg::TORQUE_ENABLE), 1);
    assert_eq!(s.get(&reg::GOAL_POSITION), s.get(&reg::PRESENT_POSITION));
}

#[test]
fn servo_fault_bits_stop_the_arm() {
    // Overload: a push the motor must resist for longer than Protection_Time (2 s).
    let (bus, _c, mut safe) = setup(SafetyConfig {
        max_temperature_c: 200.0,
        ..wide()
    });
    {
        let mut b = lock(&bus);
        b.servo_mut(6).unwrap().surroundings.external_load_permille = 900.0;
        b.advance(2.5);
        assert!(b.servo(6).unwrap().status().has(ErrorBits::OVERLOAD));
    }
    let e = safe.tick().unwrap_err();
    assert!(
        e.to_string().contains("gripper (id 6) reports overload"),
        "{e}"
    );
}

#[test]
fn port_vanishing_mid_run_is_a_clear_error() {
    let (bus, _c, mut safe) = setup(wide());
    lock(&bus).faults.vanished = true;
    let e = safe.command(&safe.last_goal_rad()).unwrap_err();
    let s = e.to_string();
    assert!(
        s.contains("vanished") && s.contains("safe stop failed"),
        "{s}"
    );
    assert!(matches!(safe.state(), SafetyState::Stopped(_)));
}

#[test]
fn silent_servo_mid_run_stops_the_arm_naming_it() {
    // By default the arm holds: no telemetry can be read, so the last goal goes out again
    // and every servo keeps its torque on.
    let (bus, _c, mut safe) = setup(wide());
    let mut q = safe.last_goal_rad();
    q[1] += 0.3;
    safe.command(&q).unwrap();
    let held = goals(&bus);
    // A goal changed behind the layer's back: the hold sends the last goal again.
    lock(&bus)
        .servo_mut(2)
        .unwrap()
        .set(&reg::GOAL_POSITION, held[1] + 300);
    lock(&bus).faults.silent.insert(4);
    let e = safe.tick().unwrap_err();
    assert!(e.to_string().contains("servo 4 does not answer"), "{e}");
    assert!(!e.to_string().contains("safe stop failed"), "{e}");
    assert!(matches!(safe.state(), SafetyState::Stopped(_)));
    let b = lock(&bus);
    assert!(
        motor_ids()
            .iter()
            .all(|&id| b.servo(id).unwrap().get(&reg::TORQUE_ENABLE) == 1)
    );
    drop(b);
    assert_eq!(goals(&bus), held);

    // Torque off when asked for: the broadcast still reaches every servo.
    let (bus, _c, mut safe) = setup(SafetyConfig {
        on_fault: StopAction::TorqueOff,
        ..wide()
    });
    lock(&bus).faults.silent.insert(4);
    let e = safe.tick().unwrap_err();
    assert!(e.to_string().contains("servo 4 does not answer"), "{e}");
    let b = lock(&bus);
    assert!(
        motor_ids()
            .iter()
            .all(|&id| b.servo(id).unwrap().get(&reg::TORQUE_ENABLE) == 0)
    );
}

#[test]
fn bad_settings_are_refused() {
    let bus: SharedBus = Arc::new(Mutex::new(VirtualBus::new(&motor_ids()).unwrap()));
    let arm = So101Arm::connect(
        Bus::new(MemoryTransport::new(bus), BusConfig::default()),
        ArmCalibration::nominal(),
    )
    .unwrap();
    let cfg = SafetyConfig {
        max_step_rad: f64::NAN,
        ..SafetyConfig::default()
    };
    assert!(
        SafeArm::start(arm, cfg, Box::new(HandClock::default()))
            .err()
            .unwrap()
            .is_bad_input()
    );
}

#[test]
fn start_keeps_the_gripper_under_its_max_torque_limit() {
    let bus: SharedBus = Arc::new(Mutex::new(VirtualBus::new(&motor_ids()).unwrap()));
    let t = MemoryTransport::new(bus.clone());
    let mut arm =
        So101Arm::connect(Bus::new(t, BusConfig::default()), ArmCalibration::nominal()).unwrap();
    // configure writes LeRobot's Max_Torque_Limit 500 for the gripper; the servo copies it to
    // Torque_Limit only at power-on, so SafeArm's 80 % must not override it.
    arm.configure().unwrap();
    let mut safe = SafeArm::start(arm, wide(), Box::new(HandClock::default())).unwrap();
    {
        let b = lock(&bus);
        for id in motor_ids() {
            let want = if id == 6 { 500 } else { 800 };
            assert_eq!(
                b.servo(id).unwrap().get(&reg::TORQUE_LIMIT),
                want,
                "id {id}"
            );
        }
    }
    // A load of 60 % is more than the gripper may push, so it stalls (its current and
    // overload protections, LeRobot's 250 / 25 %, are set back to the factory's here so that
    // they do not switch it off first, which would stop it too).
    {
        let mut b = lock(&bus);
        let g = b.servo_mut(6).unwrap();
        g.set(&reg::PROTECTION_CURRENT, 500);
        g.set(&reg::OVERLOAD_TORQUE, 80);
        g.surroundings.external_load_permille = 600.0;
    }
    let start = lock(&bus).servo(6).unwrap().get(&reg::PRESENT_POSITION);
    let mut q = safe.last_goal_rad();
    q[5] += 0.3;
    safe.command(&q).unwrap();
    lock(&bus).advance(1.0);
    let b = lock(&bus);
    let g = b.servo(6).unwrap();
    assert_eq!(g.get(&reg::TORQUE_ENABLE), 1);
    assert_eq!(g.get(&reg::PRESENT_POSITION), start);
    assert!(g.get(&reg::GOAL_POSITION) > start + 150);
}

#[test]
fn a_joint_far_outside_its_range_is_refused_before_the_torque_goes_on() {
    let bus: SharedBus = Arc::new(Mutex::new(VirtualBus::new(&motor_ids()).unwrap()));
    let cal = ArmCalibration::nominal();
    // elbow_flex (id 3) 0.3 rad past its upper end; the others mid-range.
    let over = f64::from(cal.motors[2].range_max)
        + 0.3 / (std::f64::consts::TAU / f64::from(origami_core::arm::COUNTS_PER_REV));
    lock(&bus).servo_mut(3).unwrap().place_encoder(over);
    let connect = |bus: &SharedBus| {
        So101Arm::connect(
            Bus::new(MemoryTransport::new(bus.clone()), BusConfig::default()),
            cal,
        )
        .unwrap()
    };
    let e = SafeArm::start(
        connect(&bus),
        SafetyConfig::default(),
        Box::new(HandClock::default()),
    )
    .err()
    .unwrap();
    assert!(
        e.to_string().contains("elbow_flex")
            && e.to_string().contains("outside its calibrated range"),
        "{e}"
    );
    let b = lock(&bus);
    assert!(
        motor_ids()
            .iter()
            .all(|&id| b.servo(id).unwrap().get(&reg::TORQUE_ENABLE) == 0)
    );
    drop(b);
    // Within one step of its range: it starts from the range's end.
    let near = f64::from(cal.motors[2].range_max)
        + 0.05 / (std::f64::consts::TAU / f64::from(origami_core::arm::COUNTS_PER_REV));
    lock(&bus).servo_mut(3).unwrap().place_encoder(near);
    let safe = SafeArm::start(
        connect(&bus),
        SafetyConfig::default(),
        Box::new(HandClock::default()),
    )
    .unwrap();
    assert_eq!(safe.last_goal_rad()[2], safe.limits_rad()[2].1);
    assert_eq!(goals(&bus)[2], i32::from(cal.motors[2].range_max));
}
