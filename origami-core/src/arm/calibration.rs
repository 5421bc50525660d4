//! STS3215 counts <-> joint radians, and LeRobot's calibration file.
//!
//! A raw count is the servo's Present_Position / Goal_Position (0..4095, 4096 per revolution),
//! which the servo already reports relative to its Homing_Offset. The encoder is a circle, so a
//! count is taken modulo 4096 and placed within the calibrated range `range_min..range_max`
//! walking up from `range_min`. A count in the gap outside the range belongs to the nearer end
//! (the joint went past it). One joint's mapping ([`JointMapping`]) also handles a range with
//! `range_min > range_max`, wrapping through 4095 -> 0, but an arm's calibration
//! ([`ArmCalibration`]) refuses one: the servo enforces Min/Max_Position_Limit as the plain
//! interval min..max, so a wrapped range written there would pin the joint to its gap.
//!
//! Joint angle: `q = sign * (d - span / 2) * 2 pi / 4096 + offset_rad`, where `d` is the count's
//! distance above `range_min`, `span` the range's length in counts and `sign` the joint's
//! [`JointConvention::sign`], negated when LeRobot's `drive_mode` is 1. That is LeRobot's
//! degrees normalisation of body joints, `(raw - mid) * 360 / 4095` with
//! `mid = (range_min + range_max) / 2` (ROBOT.md), in radians, with one difference kept on
//! purpose: the project divides a turn into 4096 counts (the encoder's true resolution, what
//! the simulator and the tests use), LeRobot into 4095, so the two differ by 1/4096 of the
//! angle (0.04 degrees at 2000 counts from mid-range). LeRobot's degrees mode has no
//! drive_mode term for body joints, so an arm's calibration refuses drive_mode 1 on them; the
//! gripper, which LeRobot maps to 0..100 (100 - x when drive_mode is set), may have it: its
//! angle is then mirrored about mid-range, as 100 - x mirrors LeRobot's value.

use super::chain::{JOINTS, NUM_JOINTS};
use crate::error::{OrigamiError, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::f64::consts::TAU;
use std::path::Path;

/// Encoder steps per revolution of the STS3215 output shaft (12-bit encoder). LeRobot's degrees
/// normalisation divides by 4095 instead (its `max_res`); the project keeps 4096 (module notes).
pub const COUNTS_PER_REV: i32 = 4096;
/// Largest raw count.
pub const MAX_COUNT: u16 = 4095;
/// Largest Homing_Offset magnitude (sign-magnitude, sign in bit 11).
pub const MAX_HOMING_OFFSET: i32 = 2047;

const RAD_PER_COUNT: f64 = TAU / COUNTS_PER_REV as f64;

/// One motor's entry of a LeRobot calibration file (field names as LeRobot writes them).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotorCalibration {
    /// Bus id of the motor.
    pub id: u8,
    /// 0: the servo's own direction; 1: inverted.
    pub drive_mode: u8,
    /// Homing_Offset written to the servo (Present_Position = actual - homing_offset).
    pub homing_offset: i32,
    /// Lowest count of the calibrated range.
    pub range_min: u16,
    /// Highest count of the calibrated range (an arm's calibration needs it above
    /// `range_min`; one joint's mapping also takes a wrapping range, below it).
    pub range_max: u16,
}

impl MotorCalibration {
    /// Checks the fields' ranges; `what` names the motor in the message.
    pub fn validate(&self, what: &str) -> Result<()> {
        let bad = |m: String| Err(OrigamiError::invalid(format!("calibration of {what}: {m}")));
        if self.drive_mode > 1 {
            return bad(format!("drive_mode {} is not 0 or 1", self.drive_mode));
        }
        if self.homing_offset.abs() > MAX_HOMING_OFFSET {
            return bad(format!(
                "homing_offset {} exceeds +-{MAX_HOMING_OFFSET}",
                self.homing_offset
            ));
        }
        if self.range_min > MAX_COUNT || self.range_max > MAX_COUNT {
            return bad(format!(
                "range {}..{} is outside 0..{MAX_COUNT}",
                self.range_min, self.range_max
            ));
        }
        if self.range_min == self.range_max {
            return bad(format!(
                "empty range {}..{}",
                self.range_min, self.range_max
            ));
        }
        Ok(())
    }

    /// True when the range passes through 4095 -> 0.
    pub fn wraps(&self) -> bool {
        self.range_min > self.range_max
    }

    /// Length of the range in counts.
    pub fn span_counts(&self) -> i32 {
        (i32::from(self.range_max) - i32::from(self.range_min)).rem_euclid(COUNTS_PER_REV)
    }

    /// The count at the middle of the range (LeRobot's `mid`), in 0..4096; half counts exist.
    pub fn mid_count(&self) -> f64 {
        (f64::from(self.range_min) + 0.5 * f64::from(self.span_counts()))
            .rem_euclid(f64::from(COUNTS_PER_REV))
    }

    /// Present_Position the servo reports for encoder reading `encoder` (ROBOT.md: actual minus
    /// Homing_Offset), wrapped to 0..4095 like the encoder.
    pub fn present_from_encoder(&self, encoder: u16) -> u16 {
        (i32::from(encoder) - self.homing_offset).rem_euclid(COUNTS_PER_REV) as u16
    }

    /// Encoder reading behind a Present_Position (the inverse of [`Self::present_from_encoder`]).
    pub fn encoder_from_present(&self, present: u16) -> u16 {
        (i32::from(present) + self.homing_offset).rem_euclid(COUNTS_PER_REV) as u16
    }
}

/// A whole arm's calibration, one entry per joint in [`JOINTS`] order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ArmCalibration {
    /// Entries in [`JOINTS`] order.
    pub motors: [MotorCalibration; NUM_JOINTS],
}

impl ArmCalibration {
    /// The calibration of an ideal arm: homed at 2048 with the URDF limits as the range
    /// (wrist_roll 0..4095 as LeRobot records it); what the simulator's servos use.
    pub fn nominal() -> Self {
        let motors = JOINTS.map(|j| {
            let half = (0.5 * (j.upper_rad - j.lower_rad) / RAD_PER_COUNT).round() as i32;
            // LeRobot gives wrist_roll the whole turn instead of a swept range.
            let (lo, hi) = if j.name == "wrist_roll" {
                (0, i32::from(MAX_COUNT))
            } else {
                (2048 - half, 2048 + half)
            };
            MotorCalibration {
                id: j.motor_id,
                drive_mode: 0,
                homing_offset: 0,
                range_min: lo as u16,
                range_max: hi as u16,
            }
        });
        Self { motors }
    }

    /// Checks every entry, that each id is the joint's bus id, that no range wraps and that
    /// only the gripper has drive_mode 1 (see the module notes).
    pub fn validate(&self) -> Result<()> {
        for (k, (m, j)) in self.motors.iter().zip(JOINTS.iter()).enumerate() {
            m.validate(j.name)?;
            check_on_arm(m, k).map_err(|msg| {
                OrigamiError::invalid(format!("calibration of {}: {msg}", j.name))
            })?;
            if m.id != j.motor_id {
                return Err(OrigamiError::invalid(format!(
                    "calibration of {}: id {} but the SO-101 uses id {}",
                    j.name, m.id, j.motor_id
                )));
            }
        }
        Ok(())
    }

    /// Parses a LeRobot calibration JSON; `path` names the source in errors.
    pub fn from_json_str(text: &str, path: &Path) -> Result<Self> {
        let mut map: BTreeMap<String, MotorCalibration> = serde_json::from_str(text)
            .map_err(|e| OrigamiError::bad_file(path, None, format!("invalid JSON: {e}")))?;
        let mut motors = [MotorCalibration {
            id: 0,
            drive_mode: 0,
            homing_offset: 0,
            range_min: 0,
            range_max: 1,
        }; NUM_JOINTS];
        for (m, j) in motors.iter_mut().zip(JOINTS.iter()) {
            *m = map
                .remove(j.name)
                .ok_or_else(|| OrigamiError::bad_file(path, Some(j.name), "missing motor"))?;
        }
        if let Some(extra) = map.keys().next() {
            return Err(OrigamiError::bad_file(
                path,
                Some(extra),
                "not a motor of the SO-101",
            ));
        }
        let cal = Self { motors };
        for (k, (m, j)) in cal.motors.iter().zip(JOINTS.iter()).enumerate() {
            let e = |msg: String| OrigamiError::bad_file(path, Some(j.name), msg);
            m.validate(j.name).map_err(|err| e(err.to_string()))?;
            check_on_arm(m, k).map_err(e)?;
            if m.id != j.motor_id {
                return Err(e(format!("id {} but the SO-101 uses {}", m.id, j.motor_id)));
            }
        }
        Ok(cal)
    }

    /// The LeRobot JSON text: indent 4, motors in joint order.
    pub fn to_json_string(&self) -> String {
        // serde_json's maps sort their keys; LeRobot writes motor order, so write it by hand.
        let mut out = String::from("{\n");
        for (i, (m, j)) in self.motors.iter().zip(JOINTS.iter()).enumerate() {
            out.push_str(&format!(
                "    \"{}\": {{\n        \"id\": {},\n        \"drive_mode\": {},\n        \
                 \"homing_offset\": {},\n        \"range_min\": {},\n        \"range_max\": {}\n    }}{}\n",
                j.name,
                m.id,
                m.drive_mode,
                m.homing_offset,
                m.range_min,
                m.range_max,
                if i + 1 < NUM_JOINTS { "," } else { "" }
            ));
        }
        out.push('}');
        out
    }

    /// Reads a LeRobot calibration file.
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| OrigamiError::bad_file(path, None, format!("cannot read: {e}")))?;
        Self::from_json_str(&text, path)
    }

    /// Writes a LeRobot calibration file atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        self.validate()?;
        crate::fsutil::write_atomic(path, self.to_json_string().as_bytes())
    }
}

/// What a motor's entry must satisfy on the SO-101 beyond [`MotorCalibration::validate`]:
/// `joint` is its index in [`JOINTS`]; the error is the problem in words.
fn check_on_arm(m: &MotorCalibration, joint: usize) -> std::result::Result<(), String> {
    if m.wraps() {
        return Err(format!(
            "range_min {} > range_max {}: the servo enforces Min/Max_Position_Limit as the plain interval min..max, so a range through 4095 -> 0 cannot be written (LeRobot records min <= max; wrist_roll gets 0..4095)",
            m.range_min, m.range_max
        ));
    }
    if m.drive_mode == 1 && joint != super::chain::GRIPPER {
        return Err(
            "drive_mode 1 on a body joint: LeRobot's degrees normalisation of body joints, which the model's radians follow, has no drive_mode term (ROBOT.md), so an inverted body joint cannot be honoured; only the gripper may have drive_mode 1"
                .to_owned(),
        );
    }
    Ok(())
}

/// The model's side of a joint's mapping: which way positive counts turn it, and the angle at
/// the middle of the calibrated range.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointConvention {
    /// +1 when increasing counts (drive_mode 0) increase the URDF angle, -1 otherwise.
    pub sign: f64,
    /// URDF angle at the middle of the calibrated range, radians.
    pub offset_rad: f64,
}

/// Per-joint conventions, [`JOINTS`] order. The new-calib URDF puts each body joint's zero at
/// the middle of its range with LeRobot's direction (ROBOT.md), so sign +1 and offset 0; the
/// gripper's URDF range is -10..100 degrees, so its mid-range is 0.785 rad.
pub const JOINT_CONVENTIONS: [JointConvention; NUM_JOINTS] = [
    JointConvention {
        sign: 1.0,
        offset_rad: 0.0,
    },
    JointConvention {
        sign: 1.0,
        offset_rad: 0.0,
    },
    JointConvention {
        sign: 1.0,
        offset_rad: 0.0,
    },
    JointConvention {
        sign: 1.0,
        offset_rad: 0.0,
    },
    JointConvention {
        sign: 1.0,
        offset_rad: 0.0,
    },
    JointConvention {
        sign: 1.0,
        offset_rad: 0.5 * (-0.174533 + 1.74533),
    },
];

/// The mapping of one joint: its convention and its calibration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointMapping {
    /// Direction after drive_mode, +-1.
    pub sign: f64,
    /// URDF angle at mid-range, radians.
    pub offset_rad: f64,
    /// The motor's calibration.
    pub calibration: MotorCalibration,
}

impl JointMapping {
    /// Builds the mapping from a convention and a checked calibration.
    pub fn new(convention: JointConvention, calibration: MotorCalibration) -> Result<Self> {
        calibration.validate("joint")?;
        if convention.sign.abs() != 1.0 || !convention.offset_rad.is_finite() {
            return Err(OrigamiError::invalid(
                "joint convention: sign must be +-1 and offset finite",
            ));
        }
        let flip = if calibration.drive_mode == 1 {
            -1.0
        } else {
            1.0
        };
        Ok(Self {
            sign: convention.sign * flip,
            offset_rad: convention.offset_rad,
            calibration,
        })
    }

    /// Distance of `raw` above range_min in counts, negative below it (see the module notes).
    fn counts_above_min(&self, raw: i32) -> i32 {
        let c = &self.calibration;
        let d = (raw - i32::from(c.range_min)).rem_euclid(COUNTS_PER_REV);
        let span = c.span_counts();
        // In the gap: the nearer end wins; past range_max keeps d, below range_min goes negative.
        if d > span && COUNTS_PER_REV - d < d - span {
            d - COUNTS_PER_REV
        } else {
            d
        }
    }

    /// Joint angle (radians) of raw count `raw` (taken modulo 4096).
    pub fn rad_from_raw(&self, raw: i32) -> f64 {
        let half = 0.5 * f64::from(self.calibration.span_counts());
        self.sign * (f64::from(self.counts_above_min(raw)) - half) * RAD_PER_COUNT + self.offset_rad
    }

    /// Raw goal count of angle `q_rad`, clamped into the calibrated range (a count outside it
    /// would drive the joint into its stop, or the long way round when the range wraps).
    pub fn raw_from_rad(&self, q_rad: f64) -> Result<u16> {
        if !q_rad.is_finite() {
            return Err(OrigamiError::invalid(format!(
                "joint angle {q_rad} is not finite"
            )));
        }
        let c = &self.calibration;
        let span = f64::from(c.span_counts());
        let d = ((q_rad - self.offset_rad) * self.sign / RAD_PER_COUNT + 0.5 * span)
            .round()
            .clamp(0.0, span);
        Ok((i32::from(c.range_min) + d as i32).rem_euclid(COUNTS_PER_REV) as u16)
    }

    /// The joint's calibrated range in radians, (lowest, highest).
    pub fn range_rad(&self) -> (f64, f64) {
        let half = 0.5 * f64::from(self.calibration.span_counts()) * RAD_PER_COUNT;
        let (a, b) = (self.offset_rad - half, self.offset_rad + half);
        (a.min(b), a.max(b))
    }
}

/// The mapping of the whole arm, [`JOINTS`] order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RawMapping {
    /// One mapping per joint.
    pub joints: [JointMapping; NUM_JOINTS],
}

impl RawMapping {
    /// The mapping of `calibration` with the model's [`JOINT_CONVENTIONS`].
    pub fn new(calibration: &ArmCalibration) -> Result<Self> {
        calibration.validate()?;
        let mut joints = [JointMapping {
            sign: 1.0,
            offset_rad: 0.0,
            calibration: calibration.motors[0],
        }; NUM_JOINTS];
        for (i, m) in joints.iter_mut().enumerate() {
            *m = JointMapping::new(JOINT_CONVENTIONS[i], calibration.motors[i])
                .map_err(|e| OrigamiError::invalid(format!("{}: {e}", JOINTS[i].name)))?;
        }
        Ok(Self { joints })
    }

    /// Joint angles from six raw counts.
    pub fn q_from_raw(&self, raw: &[i32], q_rad: &mut [f64]) -> Result<()> {
        check_len(raw.len(), "raw counts")?;
        check_len(q_rad.len(), "joint angles")?;
        for ((q, &r), m) in q_rad.iter_mut().zip(raw).zip(&self.joints) {
            *q = m.rad_from_raw(r);
        }
        Ok(())
    }

    /// Raw goal counts from six joint angles, each clamped into its calibrated range.
    pub fn raw_from_q(&self, q_rad: &[f64], raw: &mut [u16]) -> Result<()> {
        check_len(q_rad.len(), "joint angles")?;
        check_len(raw.len(), "raw counts")?;
        for ((r, &q), m) in raw.iter_mut().zip(q_rad).zip(&self.joints) {
            *r = m.raw_from_rad(q)?;
        }
        Ok(())
    }
}

fn check_len(n: usize, what: &str) -> Result<()> {
    if n == NUM_JOINTS {
        Ok(())
    } else {
        Err(OrigamiError::invalid(format!(
            "{n} {what}, expected {NUM_JOINTS}"
        )))
    }
}

#[cfg(test)]
#[path = "calibration_tests.rs"]
mod tests;

/// The checks of a whole arm's calibration that one joint's mapping does not make.
#[cfg(test)]
mod arm_checks {
    use super::*;

    fn key_and_message(text: &str) -> (Option<String>, String) {
        match ArmCalibration::from_json_str(text, Path::new("cal.json")) {
            Err(e @ OrigamiError::BadFile { .. }) => {
                let msg = e.to_string();
                let OrigamiError::BadFile { key, .. } = e else {
                    unreachable!()
                };
                (key, msg)
            }
            other => panic!("not a BadFile: {other:?}"),
        }
    }

    #[test]
    fn a_wrapping_range_is_refused_naming_the_motor() {
        let mut cal = ArmCalibration::nominal();
        cal.motors[1].range_min = 3500;
        cal.motors[1].range_max = 600;
        let e = cal.validate().unwrap_err();
        assert!(e.is_bad_input());
        let msg = e.to_string();
        assert!(
            msg.contains("shoulder_lift") && msg.contains("range_min 3500 > range_max 600"),
            "{msg}"
        );
        assert!(RawMapping::new(&cal).is_err());
        let (key, msg) = key_and_message(&cal.to_json_string());
        assert_eq!(key.as_deref(), Some("shoulder_lift"));
        assert!(msg.contains("plain interval"), "{msg}");
        // wrist_roll's whole turn is a plain range.
        assert!(ArmCalibration::nominal().validate().is_ok());
    }

    #[test]
    fn drive_mode_1_is_refused_on_body_joints_and_mirrors_the_gripper() {
        for (k, joint) in JOINTS.iter().enumerate().take(GRIPPER_INDEX) {
            let mut cal = ArmCalibration::nominal();
            cal.motors[k].drive_mode = 1;
            let msg = cal.validate().unwrap_err().to_string();
            assert!(
                msg.contains(joint.name) && msg.contains("drive_mode 1"),
                "{msg}"
            );
            let (key, _) = key_and_message(&cal.to_json_string());
            assert_eq!(key.as_deref(), Some(joint.name));
        }
        // The gripper: LeRobot's 0..100 becomes 100 - x, i.e. the angle mirrored in its range.
        let mut cal = ArmCalibration::nominal();
        cal.motors[GRIPPER_INDEX].drive_mode = 1;
        let mirrored = RawMapping::new(&cal).unwrap().joints[GRIPPER_INDEX];
        let plain = RawMapping::new(&ArmCalibration::nominal()).unwrap().joints[GRIPPER_INDEX];
        let c = cal.motors[GRIPPER_INDEX];
        let (lo, hi) = mirrored.range_rad();
        for raw in [c.range_min, c.range_min + 100, 2048, c.range_max] {
            let x = f64::from(raw - c.range_min) / f64::from(c.range_max - c.range_min) * 100.0;
            let q = mirrored.rad_from_raw(i32::from(raw));
            assert!(
                ((q - lo) / (hi - lo) * 100.0 - (100.0 - x)).abs() < 1e-9,
                "{raw}"
            );
            let q0 = plain.rad_from_raw(i32::from(raw));
            assert!(((q0 - lo) / (hi - lo) * 100.0 - x).abs() < 1e-9, "{raw}");
        }
    }

    const GRIPPER_INDEX: usize = super::super::chain::GRIPPER;
}
