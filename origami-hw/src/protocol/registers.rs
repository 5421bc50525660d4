//! The STS3215 control table as typed registers: address, size, access, area, unit, encoding
//! of negative values, and the value a fresh servo holds (what the emulator starts with).
//!
//! Words are little-endian. Negative values are sign-magnitude with the sign in a register-
//! specific bit (ROBOT.md): bit 15 for goal/present position and velocity, bit 11 for
//! Homing_Offset, bit 10 for Present_Load. Names follow LeRobot's spelling.

use crate::error::{HwError, Result};

/// Who may write a register.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Access {
    /// Read only (the servo ignores writes).
    Read,
    /// Read and write.
    ReadWrite,
}

/// Where a register lives: EEPROM (kept over power cycles, guarded by Lock) or RAM.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Area {
    /// Addresses 0..40: kept when the servo is off.
    Eeprom,
    /// Addresses from 40: lost when the servo is off.
    Ram,
}

/// Physical unit of one count of a register.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Unit {
    /// A plain number, code or flag.
    Raw,
    /// Encoder steps, 4096 per revolution.
    Steps,
    /// Encoder steps per second.
    StepsPerS,
    /// 100 encoder steps per second squared (0: the servo's maximum).
    Steps100PerS2,
    /// 0.1 % of the maximum torque.
    PerMille,
    /// 0.1 V.
    DeciVolt,
    /// Degrees Celsius.
    Celsius,
    /// 2 microseconds.
    TwoMicroseconds,
    /// 6.5 mA.
    CurrentStep,
    /// Milliseconds.
    Milliseconds,
}

impl Unit {
    /// SI value of one count (steps and raw codes: 1).
    pub fn si_per_count(self) -> f64 {
        match self {
            Self::Raw | Self::Steps | Self::StepsPerS | Self::Celsius => 1.0,
            Self::Steps100PerS2 => 100.0,
            Self::PerMille => 1e-3,
            Self::DeciVolt => 0.1,
            Self::TwoMicroseconds => 2e-6,
            Self::CurrentStep => 6.5e-3,
            Self::Milliseconds => 1e-3,
        }
    }
}

/// How a register's bytes map to a signed value.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Encoding {
    /// Unsigned little-endian.
    Unsigned,
    /// Sign-magnitude with the sign in this bit.
    SignBit(u8),
}

/// One register of the control table.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Register {
    /// LeRobot's name.
    pub name: &'static str,
    /// First address.
    pub address: u8,
    /// Size in bytes (1 or 2).
    pub size: u8,
    /// Read only or read-write.
    pub access: Access,
    /// EEPROM or RAM.
    pub area: Area,
    /// Unit of one count.
    pub unit: Unit,
    /// Encoding of negative values.
    pub encoding: Encoding,
    /// Value of a fresh servo.
    pub default: i32,
}

impl Register {
    /// Largest magnitude the register can hold.
    pub fn max_magnitude(&self) -> i32 {
        match self.encoding {
            Encoding::Unsigned => (1i32 << (8 * u32::from(self.size))) - 1,
            Encoding::SignBit(b) => (1i32 << b) - 1,
        }
    }

    /// Bytes of `value` (little-endian, sign-magnitude where the register says so).
    pub fn encode(&self, value: i32) -> Result<Vec<u8>> {
        let bad = || {
            HwError::invalid(format!(
                "{} = {value} does not fit the register ({}{})",
                self.name,
                if matches!(self.encoding, Encoding::SignBit(_)) {
                    "+-"
                } else {
                    "0.."
                },
                self.max_magnitude()
            ))
        };
        let raw: u32 = match self.encoding {
            Encoding::Unsigned if (0..=self.max_magnitude()).contains(&value) => value as u32,
            Encoding::SignBit(b) if value.unsigned_abs() <= self.max_magnitude() as u32 => {
                value.unsigned_abs() | if value < 0 { 1 << b } else { 0 }
            }
            _ => return Err(bad()),
        };
        Ok(raw.to_le_bytes()[..usize::from(self.size)].to_vec())
    }

    /// Value of the register's bytes.
    pub fn decode(&self, bytes: &[u8]) -> Result<i32> {
        if bytes.len() != usize::from(self.size) {
            return Err(HwError::invalid(format!(
                "{}: {} bytes, expected {}",
                self.name,
                bytes.len(),
                self.size
            )));
        }
        let raw = bytes
            .iter()
            .rev()
            .fold(0u32, |acc, &b| (acc << 8) | u32::from(b));
        Ok(decode_raw(self.encoding, raw))
    }
}

/// Signed value of a raw register word under `encoding`.
pub fn decode_raw(encoding: Encoding, raw: u32) -> i32 {
    match encoding {
        Encoding::Unsigned => raw as i32,
        Encoding::SignBit(b) => {
            let mag = (raw & ((1 << b) - 1)) as i32;
            if raw & (1 << b) != 0 { -mag } else { mag }
        }
    }
}

macro_rules! registers {
    ($($konst:ident = $name:literal, $addr:literal, $size:literal, $acc:ident, $unit:ident, $enc:expr, $def:literal;)*) => {
        $(
            #[doc = concat!("`", $name, "`, address ", stringify!($addr), ", ", stringify!($size), " byte(s).")]
            pub const $konst: Register = Register {
                name: $name,
                address: $addr,
                size: $size,
                access: Access::$acc,
                area: if $addr < 40 { Area::Eeprom } else { Area::Ram },
                unit: Unit::$unit,
                encoding: $enc,
                default: $def,
            };
        )*
        /// Every register, by address.
        pub const TABLE: &[Register] = &[$($konst),*];
    };
}

const U: Encoding = Encoding::Unsigned;

// Defaults of a fresh servo: model 777 and the limits LeRobot relies on are from ROBOT.md; the
// tuning values are Feetech's usual factory settings (they only matter to the emulator).
registers! {
    FIRMWARE_MAJOR = "Firmware_Major_Version", 0, 1, Read, Raw, U, 3;
    FIRMWARE_MINOR = "Firmware_Minor_Version", 1, 1, Read, Raw, U, 10;
    MODEL_NUMBER = "Model_Number", 3, 2, Read, Raw, U, 777;
    ID = "ID", 5, 1, ReadWrite, Raw, U, 1;
    BAUD_RATE = "Baud_Rate", 6, 1, ReadWrite, Raw, U, 0;
    RETURN_DELAY_TIME = "Return_Delay_Time", 7, 1, ReadWrite, TwoMicroseconds, U, 0;
    RESPONSE_STATUS_LEVEL = "Response_Status_Level", 8, 1, ReadWrite, Raw, U, 1;
    MIN_POSITION_LIMIT = "Min_Position_Limit", 9, 2, ReadWrite, Steps, U, 0;
    MAX_POSITION_LIMIT = "Max_Position_Limit", 11, 2, ReadWrite, Steps, U, 4095;
    MAX_TEMPERATURE_LIMIT = "Max_Temperature_Limit", 13, 1, ReadWrite, Celsius, U, 70;
    MAX_VOLTAGE_LIMIT = "Max_Voltage_Limit", 14, 1, ReadWrite, DeciVolt, U, 140;
    MIN_VOLTAGE_LIMIT = "Min_Voltage_Limit", 15, 1, ReadWrite, DeciVolt, U, 40;
    MAX_TORQUE_LIMIT = "Max_Torque_Limit", 16, 2, ReadWrite, PerMille, U, 1000;
    PHASE = "Phase", 18, 1, ReadWrite, Raw, U, 12;
    UNLOADING_CONDITION = "Unloading_Condition", 19, 1, ReadWrite, Raw, U, 44;
    LED_ALARM_CONDITION = "LED_Alarm_Condition", 20, 1, ReadWrite, Raw, U, 47;
    P_COEFFICIENT = "P_Coefficient", 21, 1, ReadWrite, Raw, U, 32;
    D_COEFFICIENT = "D_Coefficient", 22, 1, ReadWrite, Raw, U, 32;
    I_COEFFICIENT = "I_Coefficient", 23, 1, ReadWrite, Raw, U, 0;
    MINIMUM_STARTUP_FORCE = "Minimum_Startup_Force", 24, 2, ReadWrite, PerMille, U, 16;
    CW_DEAD_ZONE = "CW_Dead_Zone", 26, 1, ReadWrite, Steps, U, 1;
    CCW_DEAD_ZONE = "CCW_Dead_Zone", 27, 1, ReadWrite, Steps, U, 1;
    PROTECTION_CURRENT = "Protection_Current", 28, 2, ReadWrite, CurrentStep, U, 500;
    ANGULAR_RESOLUTION = "Angular_Resolution", 30, 1, ReadWrite, Raw, U, 1;
    HOMING_OFFSET = "Homing_Offset", 31, 2, ReadWrite, Steps, Encoding::SignBit(11), 0;
    OPERATING_MODE = "Operating_Mode", 33, 1, ReadWrite, Raw, U, 0;
    PROTECTIVE_TORQUE = "Protective_Torque", 34, 1, ReadWrite, Raw, U, 20;
    PROTECTION_TIME = "Protection_Time", 35, 1, ReadWrite, Raw, U, 200;
    OVERLOAD_TORQUE = "Overload_Torque", 36, 1, ReadWrite, Raw, U, 80;
    TORQUE_ENABLE = "Torque_Enable", 40, 1, ReadWrite, Raw, U, 0;
    ACCELERATION = "Acceleration", 41, 1, ReadWrite, Steps100PerS2, U, 0;
    GOAL_POSITION = "Goal_Position", 42, 2, ReadWrite, Steps, Encoding::SignBit(15), 0;
    GOAL_TIME = "Goal_Time", 44, 2, ReadWrite, Milliseconds, U, 0;
    GOAL_VELOCITY = "Goal_Velocity", 46, 2, ReadWrite, StepsPerS, Encoding::SignBit(15), 0;
    TORQUE_LIMIT = "Torque_Limit", 48, 2, ReadWrite, PerMille, U, 1000;
    LOCK = "Lock", 55, 1, ReadWrite, Raw, U, 0;
    PRESENT_POSITION = "Present_Position", 56, 2, Read, Steps, Encoding::SignBit(15), 0;
    PRESENT_VELOCITY = "Present_Velocity", 58, 2, Read, StepsPerS, Encoding::SignBit(15), 0;
    PRESENT_LOAD = "Present_Load", 60, 2, Read, PerMille, Encoding::SignBit(10), 0;
    PRESENT_VOLTAGE = "Present_Voltage", 62, 1, Read, DeciVolt, U, 120;
    PRESENT_TEMPERATURE = "Present_Temperature", 63, 1, Read, Celsius, U, 25;
    STATUS = "Status", 65, 1, Read, Raw, U, 0;
    MOVING = "Moving", 66, 1, Read, Raw, U, 0;
    PRESENT_CURRENT = "Present_Current", 69, 2, Read, CurrentStep, U, 0;
    MAXIMUM_ACCELERATION = "Maximum_Acceleration", 85, 1, ReadWrite, Steps100PerS2, U, 0;
}

/// Torque_Enable value that makes the present position read 2048 (sets Homing_Offset).
pub const TORQUE_ENABLE_SET_MIDDLE: u8 = 128;

/// The register at `address`, if one starts there.
pub fn by_address(address: u8) -> Option<&'static Register> {
    TABLE.iter().find(|r| r.address == address)
}

/// The register of a LeRobot name.
pub fn by_name(name: &str) -> Option<&'static Register> {
    TABLE.iter().find(|r| r.name == name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_is_sorted_and_registers_do_not_overlap() {
        for w in TABLE.windows(2) {
            assert!(
                w[0].address + w[0].size <= w[1].address,
                "{} overlaps {}",
                w[0].name,
                w[1].name
            );
        }
        for r in TABLE {
            r.encode(r.default).unwrap_or_else(|e| panic!("{e}"));
        }
    }

    #[test]
    fn sign_bit_encodings_match_robot_md() {
        // -5 steps of goal position: magnitude 5 with bit 15.
        assert_eq!(GOAL_POSITION.encode(-5).unwrap(), vec![0x05, 0x80]);
        assert_eq!(GOAL_POSITION.decode(&[0x05, 0x80]).unwrap(), -5);
        // Homing_Offset -1396: 1396 = 0x574, plus bit 11 = 0xD74.
        assert_eq!(HOMING_OFFSET.encode(-1396).unwrap(), vec![0x74, 0x0D]);
        assert_eq!(HOMING_OFFSET.decode(&[0x74, 0x0D]).unwrap(), -1396);
        assert!(HOMING_OFFSET.encode(2048).is_err());
        // Present_Load -100 (10 %): bit 10.
        assert_eq!(PRESENT_LOAD.decode(&[100, 0x04]).unwrap(), -100);
        // Little-endian words.
        assert_eq!(GOAL_POSITION.encode(2048).unwrap(), vec![0x00, 0x08]);
        assert_eq!(MODEL_NUMBER.decode(&[0x09, 0x03]).unwrap(), 777);
        assert!(ID.encode(256).is_err());
        assert!(ID.encode(-1).is_err());
    }

    #[test]
    fn every_signed_value_round_trips() {
        for r in TABLE
            .iter()
            .filter(|r| matches!(r.encoding, Encoding::SignBit(_)))
        {
            let m = r.max_magnitude();
            for v in [-m, -1, 0, 1, m, m / 3, -m / 7] {
                assert_eq!(r.decode(&r.encode(v).unwrap()).unwrap(), v, "{}", r.name);
            }
        }
    }

    #[test]
    fn lookups() {
        assert_eq!(by_address(56), Some(&PRESENT_POSITION));
        assert_eq!(by_name("Goal_Position"), Some(&GOAL_POSITION));
        assert_eq!(by_address(57), None);
    }
}
