//! Ctrl-C: the stop flag (what SIGINT sets) brings the arm to the configured safe state. In its
//! own test binary because the flag is process-wide.

use origami_core::arm::ArmCalibration;
use origami_hw::arm::{So101Arm, motor_ids};
use origami_hw::emulator::{MemoryTransport, SharedBus, VirtualBus, lock};
use origami_hw::protocol::registers as reg;
use origami_hw::safety::{MonotonicClock, SafeArm, SafetyConfig, SafetyState, StopAction};
use origami_hw::{Bus, BusConfig, HwError};
use std::sync::{Arc, Mutex};

fn start(action: StopAction) -> (SharedBus, SafeArm<MemoryTransport>) {
    let bus: SharedBus = Arc::new(Mutex::new(VirtualBus::new(&motor_ids()).unwrap()));
    let t = MemoryTransport::new(bus.clone());
    let arm =
        So101Arm::connect(Bus::new(t, BusConfig::default()), ArmCalibration::nominal()).unwrap();
    let cfg = SafetyConfig {
        on_interrupt: action,
        ..SafetyConfig::default()
    };
    (
        bus,
        SafeArm::start(arm, cfg, Box::new(MonotonicClock::default())).unwrap(),
    )
}

#[test]
fn interrupt_holds_or_switches_torque_off_as_configured() {
    let ids = motor_ids();
    // Hold: torque stays on, the goal becomes the present position.
    let (bus, mut safe) = start(StopAction::Hold);
    let mut q = safe.last_goal_rad();
    q[0] += 0.1;
    safe.command(&q).unwrap();
    origami_hw::signal::request_stop();
    let e = safe.command(&q).unwrap_err();
    assert!(
        matches!(e, HwError::SafetyStop(ref s) if s.contains("interrupted")),
        "{e}"
    );
    assert!(matches!(safe.state(), SafetyState::Stopped(_)));
    {
        let b = lock(&bus);
        for id in ids {
            let s = b.servo(id).unwrap();
            assert_eq!(s.get(&reg::TORQUE_ENABLE), 1);
            assert_eq!(s.get(&reg::GOAL_POSITION), s.get(&reg::PRESENT_POSITION));
        }
    }
    origami_hw::signal::clear_stop();

    // Torque off.
    let (bus, mut safe) = start(StopAction::TorqueOff);
    origami_hw::signal::request_stop();
    assert!(safe.tick().is_err());
    origami_hw::signal::clear_stop();
    assert!(
        ids.iter()
            .all(|&id| lock(&bus).servo(id).unwrap().get(&reg::TORQUE_ENABLE) == 0)
    );

    // Dropping a running layer also brings the arm to the interrupt's safe state.
    let (bus, safe) = start(StopAction::TorqueOff);
    drop(safe);
    assert!(
        ids.iter()
            .all(|&id| lock(&bus).servo(id).unwrap().get(&reg::TORQUE_ENABLE) == 0)
    );

    // Ctrl-C during the start-up: the torque never goes on.
    let bus: SharedBus = Arc::new(Mutex::new(VirtualBus::new(&ids).unwrap()));
    let arm = So101Arm::connect(
        Bus::new(MemoryTransport::new(bus.clone()), BusConfig::default()),
        ArmCalibration::nominal(),
    )
    .unwrap();
    origami_hw::signal::request_stop();
    let e = SafeArm::start(
        arm,
        SafetyConfig::default(),
        Box::new(MonotonicClock::default()),
    )
    .err()
    .unwrap();
    origami_hw::signal::clear_stop();
    assert!(
        e.to_string().contains("the torque was not switched on"),
        "{e}"
    );
    assert!(
        ids.iter()
            .all(|&id| lock(&bus).servo(id).unwrap().get(&reg::TORQUE_ENABLE) == 0)
    );
}
