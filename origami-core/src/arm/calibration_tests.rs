//! Tests of the count mapping and the LeRobot calibration file.

use super::*;
use std::f64::consts::PI;

const K: f64 = 2.0 * PI / 4096.0;

fn motor(id: u8, drive_mode: u8, range_min: u16, range_max: u16) -> MotorCalibration {
    MotorCalibration {
        id,
        drive_mode,
        homing_offset: 0,
        range_min,
        range_max,
    }
}

/// A plausible LeRobot file: ROBOT.md's shoulder_pan entry plus made-up others.
fn example() -> ArmCalibration {
    let mut motors = ArmCalibration::nominal().motors;
    motors[0] = MotorCalibration {
        id: 1,
        drive_mode: 0,
        homing_offset: -1396,
        range_min: 620,
        range_max: 3440,
    };
    motors[3].homing_offset = 512;
    motors[4] = motor(5, 0, 0, 4095);
    ArmCalibration { motors }
}

#[test]
fn raw_round_trip_every_joint_and_count() {
    for cal in [ArmCalibration::nominal(), example()] {
        let map = RawMapping::new(&cal).unwrap();
        for (j, m) in map.joints.iter().enumerate() {
            let c = m.calibration;
            for d in 0..=c.span_counts() {
                let raw = (i32::from(c.range_min) + d) % 4096;
                let q = m.rad_from_raw(raw);
                assert_eq!(
                    i32::from(m.raw_from_rad(q).unwrap()),
                    raw,
                    "joint {j} raw {raw}"
                );
            }
            // Angles inside the range come back within half a count.
            let (lo, hi) = m.range_rad();
            for i in 0..=200 {
                let q = lo + (hi - lo) * f64::from(i) / 200.0;
                let back = m.rad_from_raw(i32::from(m.raw_from_rad(q).unwrap()));
                assert!((back - q).abs() <= 0.5 * K + 1e-12, "joint {j} q {q}");
            }
        }
    }
}

#[test]
fn mid_range_is_the_joint_offset_and_scale_is_4096_per_turn() {
    let map = RawMapping::new(&example()).unwrap();
    let pan = &map.joints[0];
    // ROBOT.md example: mid = (620 + 3440) / 2 = 2030, q = (raw - mid) * 2 pi / 4096.
    assert!(pan.rad_from_raw(2030).abs() < 1e-15);
    assert!((pan.rad_from_raw(3030) - 1000.0 * K).abs() < 1e-12);
    assert!((pan.rad_from_raw(620) + 1410.0 * K).abs() < 1e-12);
    let grip = &map.joints[5];
    let mid = grip.calibration.mid_count() as i32;
    assert!((grip.rad_from_raw(mid) - JOINT_CONVENTIONS[5].offset_rad).abs() < 1e-12);
}

#[test]
fn nominal_ranges_are_the_urdf_limits() {
    let map = RawMapping::new(&ArmCalibration::nominal()).unwrap();
    for (j, spec) in JOINTS.iter().enumerate() {
        let (lo, hi) = map.joints[j].range_rad();
        if spec.name == "wrist_roll" {
            assert!(lo < spec.lower_rad && hi > spec.upper_rad);
        } else {
            assert!((lo - spec.lower_rad).abs() <= K, "{}", spec.name);
            assert!((hi - spec.upper_rad).abs() <= K, "{}", spec.name);
        }
    }
}

#[test]
fn wrapping_range_is_continuous_across_the_seam() {
    // 3500 .. 4095, 0 .. 600: span 1196, mid at unwrapped 4098, i.e. count 2.
    let c = motor(2, 0, 3500, 600);
    assert!(c.wraps());
    assert_eq!(c.span_counts(), 1196);
    assert!((c.mid_count() - 2.0).abs() < 1e-12);
    let m = JointMapping::new(JOINT_CONVENTIONS[1], c).unwrap();
    assert!((m.rad_from_raw(4095) + 3.0 * K).abs() < 1e-12);
    assert!((m.rad_from_raw(10) - 8.0 * K).abs() < 1e-12);
    assert!((m.rad_from_raw(0) - m.rad_from_raw(4095) - K).abs() < 1e-12);
    assert!((m.rad_from_raw(3500) + 598.0 * K).abs() < 1e-12);
    assert!((m.rad_from_raw(600) - 598.0 * K).abs() < 1e-12);
    // A sign-magnitude negative reading is the same point of the circle.
    assert_eq!(m.rad_from_raw(-1), m.rad_from_raw(4095));
    // Goals are clamped to the ends, never sent the long way round.
    assert_eq!(m.raw_from_rad(10.0).unwrap(), 600);
    assert_eq!(m.raw_from_rad(-10.0).unwrap(), 3500);
    assert_eq!(m.raw_from_rad(0.0).unwrap(), 2);
}

#[test]
fn counts_outside_the_range_belong_to_the_nearer_end() {
    // Gap 3000 -> 4095 -> 1000; its middle is unwrapped 4048.
    let m = JointMapping::new(JOINT_CONVENTIONS[2], motor(3, 0, 1000, 3000)).unwrap();
    let (lo, hi) = (m.rad_from_raw(1000), m.rad_from_raw(3000));
    assert!((m.rad_from_raw(3100) - (hi + 100.0 * K)).abs() < 1e-12);
    assert!((m.rad_from_raw(4000) - (hi + 1000.0 * K)).abs() < 1e-12);
    assert!((m.rad_from_raw(900) - (lo - 100.0 * K)).abs() < 1e-12);
    assert!((m.rad_from_raw(4095) - (lo - 1001.0 * K)).abs() < 1e-12);
    assert!((m.rad_from_raw(0) - (lo - 1000.0 * K)).abs() < 1e-12);
    assert_eq!(m.raw_from_rad(hi + 0.5).unwrap(), 3000);
    assert_eq!(m.raw_from_rad(lo - 0.5).unwrap(), 1000);
}

#[test]
fn drive_mode_mirrors_about_mid_range() {
    for j in [0, 5] {
        let c0 = motor(j as u8 + 1, 0, 900, 3100);
        let c1 = MotorCalibration {
            drive_mode: 1,
            ..c0
        };
        let (m0, m1) = (
            JointMapping::new(JOINT_CONVENTIONS[j], c0).unwrap(),
            JointMapping::new(JOINT_CONVENTIONS[j], c1).unwrap(),
        );
        let off = JOINT_CONVENTIONS[j].offset_rad;
        for raw in [900, 1500, 2000, 2700, 3100] {
            let (a, b) = (m0.rad_from_raw(raw) - off, m1.rad_from_raw(raw) - off);
            assert!((a + b).abs() < 1e-12, "joint {j} raw {raw}");
            assert_eq!(
                i32::from(m1.raw_from_rad(m1.rad_from_raw(raw)).unwrap()),
                raw
            );
        }
        // Increasing counts now decrease the angle.
        assert!(m1.rad_from_raw(2500) < m1.rad_from_raw(2400));
        assert_eq!(m1.range_rad(), m0.range_rad());
    }
}

#[test]
fn bad_values_are_typed_errors() {
    let m = JointMapping::new(JOINT_CONVENTIONS[0], motor(1, 0, 10, 20)).unwrap();
    assert!(m.raw_from_rad(f64::NAN).unwrap_err().is_bad_input());
    for bad in [
        motor(1, 2, 0, 100),
        motor(1, 0, 100, 100),
        motor(1, 0, 0, 5000),
        MotorCalibration {
            homing_offset: 2048,
            ..motor(1, 0, 0, 100)
        },
    ] {
        assert!(
            JointMapping::new(JOINT_CONVENTIONS[0], bad).is_err(),
            "{bad:?}"
        );
    }
    let map = RawMapping::new(&ArmCalibration::nominal()).unwrap();
    let mut q = [0.0; 6];
    assert!(map.q_from_raw(&[0; 5], &mut q).unwrap_err().is_bad_input());
    let mut raw = [0u16; 6];
    assert!(map.raw_from_q(&[0.0; 7], &mut raw).is_err());
    let mut cal = ArmCalibration::nominal();
    cal.motors[2].id = 9;
    assert!(RawMapping::new(&cal).is_err());
}

#[test]
fn homing_offset_makes_mid_range_read_2047() {
    // LeRobot: homing_offset = position - 2047 with the arm at mid-range.
    let c = example().motors[0];
    let encoder_at_mid = (2047 + c.homing_offset) as u16;
    assert_eq!(c.present_from_encoder(encoder_at_mid), 2047);
    for e in [0u16, 1, 700, 2047, 4000, 4095] {
        assert_eq!(c.encoder_from_present(c.present_from_encoder(e)), e);
    }
}

#[test]
fn json_round_trip_in_lerobot_format() {
    let cal = example();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("follower.json");
    cal.write(&path).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.starts_with(
        "{\n    \"shoulder_pan\": {\n        \"id\": 1,\n        \"drive_mode\": 0,\n        \
         \"homing_offset\": -1396,\n        \"range_min\": 620,\n        \"range_max\": 3440\n    },\n"
    ));
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["gripper"]["id"], 6);
    assert_eq!(ArmCalibration::read(&path).unwrap(), cal);
}

#[test]
fn json_errors_name_the_motor() {
    let p = Path::new("cal.json");
    let good = example().to_json_string();
    let key_of = |text: &str| match ArmCalibration::from_json_str(text, p).unwrap_err() {
        OrigamiError::BadFile { key, .. } => key,
        e => panic!("not a BadFile: {e}"),
    };
    let missing = good.replace("\"wrist_flex\"", "\"wrist_flexx\"");
    assert_eq!(key_of(&missing).as_deref(), Some("wrist_flex"));
    let mut v: serde_json::Value = serde_json::from_str(&good).unwrap();
    v["elbow_flex"]["drive_mode"] = 3.into();
    assert_eq!(key_of(&v.to_string()).as_deref(), Some("elbow_flex"));
    v["elbow_flex"]["drive_mode"] = 0.into();
    v["extra"] = v["elbow_flex"].clone();
    assert_eq!(key_of(&v.to_string()).as_deref(), Some("extra"));
    let mut w: serde_json::Value = serde_json::from_str(&good).unwrap();
    w["gripper"]["id"] = 2.into();
    assert_eq!(key_of(&w.to_string()).as_deref(), Some("gripper"));
    w["gripper"]["id"] = 6.into();
    w["gripper"]["colour"] = 1.into();
    assert!(ArmCalibration::from_json_str(&w.to_string(), p).is_err());
    assert!(
        ArmCalibration::from_json_str("[1, 2]", p)
            .unwrap_err()
            .is_bad_input()
    );
}
