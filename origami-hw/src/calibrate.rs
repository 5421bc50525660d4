//! LeRobot's calibration procedure on the bus: torque off, Lock 0, position mode, limits and
//! offsets reset; the operator puts the arm mid-range and `homing_offset = position - 2047` is
//! written (so mid-range reads 2047); then every joint but wrist_roll is swept and its lowest
//! and highest Present_Position recorded (wrist_roll gets the whole turn, 0..4095); offsets and
//! limits are written to EEPROM and the file is LeRobot's JSON.

use crate::arm::{check_motors, motor_ids};
use crate::bus::Bus;
use crate::error::{HwError, Result};
use crate::protocol::registers::{self as reg, Register};
use crate::transport::Transport;
use origami_core::arm::{ArmCalibration, JOINTS, MotorCalibration, NUM_JOINTS};
use std::time::Duration;

/// Position that mid-range reads after homing (LeRobot: half a turn, (4096 - 1) / 2).
pub const HALF_TURN: i32 = 2047;
/// A swept range narrower than this (counts) means the joint was not moved.
pub const MIN_SWEEP_COUNTS: i32 = 64;

/// Whoever moves the limp arm: a person at a terminal, or a test script on the emulator.
pub trait Operator {
    /// Told once the six motors answered, just before their torque goes off, and whether
    /// any is on now (a raised arm holding itself falls where nothing holds it); returns when
    /// the procedure may go on.
    fn torque_goes_off(&mut self, torque_on: bool) -> Result<()> {
        let _ = torque_on;
        Ok(())
    }
    /// Asks for the arm to be put in the middle of every joint's range; returns when it is.
    fn place_mid_range(&mut self) -> Result<()>;
    /// Called between position reads while the joints are swept, with the raw positions and
    /// the ranges so far; returns true when the sweep is over.
    fn sweep_step(
        &mut self,
        positions: &[i32; NUM_JOINTS],
        ranges: &[(i32, i32); NUM_JOINTS],
    ) -> Result<bool>;
}

/// Settings of the procedure.
#[derive(Clone, Copy, Debug)]
pub struct CalibrateConfig {
    /// Pause between position reads during the sweep.
    pub poll: Duration,
    /// Give up after this many reads (a sweep that never ends is a fault, not a hang).
    pub max_reads: usize,
}

impl Default for CalibrateConfig {
    fn default() -> Self {
        Self {
            poll: Duration::from_millis(20),
            max_reads: 100_000,
        }
    }
}

const WRIST_ROLL: usize = 4;

/// The registers the procedure overwrites, in the order [`put_back`] restores them (Lock last,
/// since Lock 1 would make the servo ignore the EEPROM writes before it).
const CHANGED_REGISTERS: [&Register; 5] = [
    &reg::OPERATING_MODE,
    &reg::HOMING_OFFSET,
    &reg::MIN_POSITION_LIMIT,
    &reg::MAX_POSITION_LIMIT,
    &reg::LOCK,
];

/// Runs the procedure. On a failure once the torque went off (Ctrl-C, an unswept joint, a bus
/// fault) the operating modes, homing offsets, position limits and Lock the arm had before
/// are written back and read back, so that an aborted calibration does not cost the arm the
/// one it had (LeRobot's leaves the offsets and limits reset); the torque is left off (the
/// arm limp, as during the procedure), and the error says whether the put-back worked.
pub fn calibrate<T: Transport>(
    bus: &mut Bus<T>,
    operator: &mut dyn Operator,
    cfg: &CalibrateConfig,
) -> Result<ArmCalibration> {
    check_motors(bus)?;
    let ids = motor_ids();
    let torque = bus.sync_read_register(&reg::TORQUE_ENABLE, &ids)?;
    let saved: Vec<Vec<i32>> = CHANGED_REGISTERS
        .iter()
        .map(|r| bus.sync_read_register(r, &ids))
        .collect::<Result<_>>()?;
    operator.torque_goes_off(torque.iter().any(|&t| t != 0))?;
    reset_and_measure(bus, operator, cfg).map_err(|cause| {
        let restored = put_back(bus, &saved).map_err(|e| e.to_string());
        HwError::Aborted {
            cause: Box::new(cause),
            restored,
        }
    })
}

/// Writes the `saved` values of [`CHANGED_REGISTERS`] back and reads them back.
fn put_back<T: Transport>(bus: &mut Bus<T>, saved: &[Vec<i32>]) -> Result<()> {
    let ids = motor_ids();
    bus.sync_write_register(&reg::LOCK, &ids.map(|id| (id, 0)))?;
    for (r, values) in CHANGED_REGISTERS.iter().zip(saved) {
        let blocks: Vec<(u8, i32)> = ids.iter().copied().zip(values.iter().copied()).collect();
        bus.sync_write_register(r, &blocks)?;
    }
    for (r, values) in CHANGED_REGISTERS.iter().zip(saved) {
        let back = bus.sync_read_register(r, &ids)?;
        if let Some(k) = (0..NUM_JOINTS).find(|&k| back[k] != values[k]) {
            return Err(HwError::hardware(format!(
                "{}: {} reads {} after writing back {}",
                JOINTS[k].name, r.name, back[k], values[k]
            )));
        }
    }
    Ok(())
}

/// The procedure from the torque going off to the limits read back.
fn reset_and_measure<T: Transport>(
    bus: &mut Bus<T>,
    operator: &mut dyn Operator,
    cfg: &CalibrateConfig,
) -> Result<ArmCalibration> {
    let ids = motor_ids();
    let all = |v: i32| ids.map(|id| (id, v));
    bus.sync_write_register(&reg::TORQUE_ENABLE, &all(0))?;
    bus.sync_write_register(&reg::LOCK, &all(0))?;
    bus.sync_write_register(&reg::OPERATING_MODE, &all(0))?;
    bus.sync_write_register(&reg::HOMING_OFFSET, &all(0))?;
    bus.sync_write_register(&reg::MIN_POSITION_LIMIT, &all(0))?;
    bus.sync_write_register(&reg::MAX_POSITION_LIMIT, &all(4095))?;

    operator.place_mid_range()?;
    let pos = bus.sync_read_register(&reg::PRESENT_POSITION, &ids)?;
    let mut offsets = [0i32; NUM_JOINTS];
    for k in 0..NUM_JOINTS {
        offsets[k] = pos[k] - HALF_TURN;
        if offsets[k].abs() > origami_core::arm::calibration::MAX_HOMING_OFFSET {
            return Err(HwError::hardware(format!(
                "{} reads {} at mid-range: its homing offset {} exceeds +-2047; turn the horn",
                JOINTS[k].name, pos[k], offsets[k]
            )));
        }
    }
    let blocks: Vec<(u8, i32)> = (0..NUM_JOINTS).map(|k| (ids[k], offsets[k])).collect();
    bus.sync_write_register(&reg::HOMING_OFFSET, &blocks)?;

    let mut ranges = [(i32::MAX, i32::MIN); NUM_JOINTS];
    let mut reads = 0;
    loop {
        let p = bus.sync_read_register(&reg::PRESENT_POSITION, &ids)?;
        let p: [i32; NUM_JOINTS] = std::array::from_fn(|k| p[k]);
        for k in 0..NUM_JOINTS {
            ranges[k] = (ranges[k].0.min(p[k]), ranges[k].1.max(p[k]));
        }
        reads += 1;
        if operator.sweep_step(&p, &ranges)? {
            break;
        }
        if reads >= cfg.max_reads {
            return Err(HwError::hardware(format!(
                "the sweep did not end after {reads} reads"
            )));
        }
        std::thread::sleep(cfg.poll);
    }
    ranges[WRIST_ROLL] = (0, 4095);
    for (k, &(lo, hi)) in ranges.iter().enumerate() {
        if hi - lo < MIN_SWEEP_COUNTS {
            return Err(HwError::invalid(format!(
                "{} was not swept: range {lo}..{hi} is under {MIN_SWEEP_COUNTS} counts",
                JOINTS[k].name
            )));
        }
    }
    let motors: [MotorCalibration; NUM_JOINTS] = std::array::from_fn(|k| MotorCalibration {
        id: ids[k],
        drive_mode: 0,
        homing_offset: offsets[k],
        range_min: ranges[k].0 as u16,
        range_max: ranges[k].1 as u16,
    });
    let cal = ArmCalibration { motors };
    cal.validate()?;
    let lim = |f: &dyn Fn(&MotorCalibration) -> u16| -> Vec<(u8, i32)> {
        motors.iter().map(|m| (m.id, i32::from(f(m)))).collect()
    };
    bus.sync_write_register(&reg::MIN_POSITION_LIMIT, &lim(&|m| m.range_min))?;
    bus.sync_write_register(&reg::MAX_POSITION_LIMIT, &lim(&|m| m.range_max))?;
    bus.sync_write_register(&reg::LOCK, &all(1))?;
    let back = bus.sync_read_register(&reg::MAX_POSITION_LIMIT, &ids)?;
    if let Some(k) = (0..NUM_JOINTS).find(|&k| back[k] != i32::from(motors[k].range_max)) {
        return Err(HwError::hardware(format!(
            "{}: Max_Position_Limit reads {} after writing {}",
            JOINTS[k].name, back[k], motors[k].range_max
        )));
    }
    Ok(cal)
}
