//! The SO-101 on its bus: six STS3215s with LeRobot's ids and names (shoulder_pan 1 ..
//! gripper 6), positions in joint radians through origami-core's calibration mapping
//! ([`origami_core::arm::RawMapping`], the same model the simulator uses).

use crate::bus::Bus;
use crate::error::{HwError, Result};
use crate::protocol::ErrorBits;
use crate::protocol::registers::{self as reg, Register};
use crate::transport::Transport;
use origami_core::arm::{ArmCalibration, JOINTS, NUM_JOINTS, RawMapping};

/// Model number of the STS3215.
pub const STS3215_MODEL: u16 = 777;

/// Max_Torque_Limit (0.1 % of the stall torque) of each motor, joint order: the factory 1000
/// for the body joints, LeRobot's 500 for the gripper (ROBOT.md), which [`So101Arm::configure`]
/// writes. The servo copies Max_Torque_Limit into Torque_Limit only at power-on and then obeys
/// Torque_Limit alone, so [`So101Arm::set_torque_limit`] keeps every motor under its cap itself.
pub const MAX_TORQUE_LIMIT_PERMILLE: [u16; NUM_JOINTS] = [1000, 1000, 1000, 1000, 1000, 500];

/// Bus ids in joint order.
pub fn motor_ids() -> [u8; NUM_JOINTS] {
    JOINTS.map(|j| j.motor_id)
}

/// Name of the joint driven by motor `id` (or "motor N" for an id not on the SO-101).
pub fn motor_name(id: u8) -> String {
    JOINTS
        .iter()
        .find(|j| j.motor_id == id)
        .map_or_else(|| format!("motor {id}"), |j| j.name.to_owned())
}

/// Checks that all six motors answer as STS3215s with one firmware version; the error names
/// every missing motor.
pub fn check_motors<T: Transport>(bus: &mut Bus<T>) -> Result<()> {
    let found = bus.scan(motor_ids())?;
    let missing: Vec<String> = motor_ids()
        .iter()
        .filter(|id| !found.iter().any(|(f, _)| f == *id))
        .map(|&id| format!("{} (id {id})", motor_name(id)))
        .collect();
    if !missing.is_empty() {
        return Err(HwError::hardware(format!(
            "SO-101 motors not answering on {}: {}",
            bus.transport().name(),
            missing.join(", ")
        )));
    }
    if let Some((id, m)) = found.iter().find(|(_, m)| *m != STS3215_MODEL) {
        return Err(HwError::hardware(format!(
            "{} (id {id}) is model {m}, not an STS3215 ({STS3215_MODEL})",
            motor_name(*id)
        )));
    }
    let ids = motor_ids();
    let major = bus.sync_read_register(&reg::FIRMWARE_MAJOR, &ids)?;
    let minor = bus.sync_read_register(&reg::FIRMWARE_MINOR, &ids)?;
    let first = (major[0], minor[0]);
    if let Some(k) = (0..NUM_JOINTS).find(|&k| (major[k], minor[k]) != first) {
        return Err(HwError::hardware(format!(
            "firmware {}.{} of {} differs from {}.{} of {}: LeRobot requires one version",
            major[k], minor[k], JOINTS[k].name, first.0, first.1, JOINTS[0].name
        )));
    }
    Ok(())
}

/// What the servos report besides position, one entry per joint.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Telemetry {
    /// Present_Position, raw counts.
    pub position_raw: [i32; NUM_JOINTS],
    /// Joint angles, radians.
    pub q_rad: [f64; NUM_JOINTS],
    /// Present_Velocity, steps per second.
    pub velocity_steps_s: [i32; NUM_JOINTS],
    /// Present_Load as a fraction of the maximum torque (signed, -1..1).
    pub load: [f64; NUM_JOINTS],
    /// Supply voltage, volts.
    pub voltage_v: [f64; NUM_JOINTS],
    /// Temperature, Celsius.
    pub temperature_c: [f64; NUM_JOINTS],
    /// Motor current, amperes.
    pub current_a: [f64; NUM_JOINTS],
    /// Status register fault bits.
    pub status: [ErrorBits; NUM_JOINTS],
    /// Moving flag.
    pub moving: [bool; NUM_JOINTS],
}

/// The first register and length of the block [`So101Arm::telemetry`] reads in one SYNC_READ.
const TELEMETRY_START: u8 = reg::PRESENT_POSITION.address;
const TELEMETRY_LEN: u8 = reg::PRESENT_CURRENT.address + 2 - TELEMETRY_START;

fn field(block: &[u8], r: &Register) -> Result<i32> {
    let a = usize::from(r.address - TELEMETRY_START);
    r.decode(&block[a..a + usize::from(r.size)])
}

/// LeRobot's EEPROM settings of every motor: return delay 0, position mode, P/I/D 16/0/32.
const MOTOR_SETTINGS: [(&Register, i32); 5] = [
    (&reg::RETURN_DELAY_TIME, 0),
    (&reg::OPERATING_MODE, 0),
    (&reg::P_COEFFICIENT, 16),
    (&reg::I_COEFFICIENT, 0),
    (&reg::D_COEFFICIENT, 32),
];

/// LeRobot's EEPROM settings of the gripper alone: its torque cap, current and overload limits.
const GRIPPER_SETTINGS: [(&Register, i32); 3] = [
    (
        &reg::MAX_TORQUE_LIMIT,
        MAX_TORQUE_LIMIT_PERMILLE[origami_core::arm::GRIPPER] as i32,
    ),
    (&reg::PROTECTION_CURRENT, 250),
    (&reg::OVERLOAD_TORQUE, 25),
];

/// LeRobot's RAM settings of every motor (full acceleration), reset at every power-on.
const RAM_SETTINGS: [(&Register, i32); 2] =
    [(&reg::MAXIMUM_ACCELERATION, 254), (&reg::ACCELERATION, 254)];

/// What [`So101Arm::check_configuration`] found: the first difference of each kind, in words.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ConfigCheck {
    /// A calibration register that differs from the calibration file.
    pub calibration: Option<String>,
    /// Another setting [`So101Arm::configure`] writes that differs.
    pub settings: Option<String>,
    /// Whether any motor has its torque on (configuring turns it off: a raised arm falls).
    pub torque_on: bool,
}

impl ConfigCheck {
    /// Whether the servos are configured as `configure` would leave them.
    pub fn matches(&self) -> bool {
        self.calibration.is_none() && self.settings.is_none()
    }
}

/// The arm: a bus and the calibration that maps its counts to radians.
pub struct So101Arm<T: Transport> {
    bus: Bus<T>,
    calibration: ArmCalibration,
    mapping: RawMapping,
}

impl<T: Transport> So101Arm<T> {
    /// Connects: checks the six motors and the calibration (nothing is written).
    pub fn connect(mut bus: Bus<T>, calibration: ArmCalibration) -> Result<Self> {
        let mapping = RawMapping::new(&calibration)?;
        check_motors(&mut bus)?;
        Ok(Self {
            bus,
            calibration,
            mapping,
        })
    }

    /// The bus, for direct register access.
    pub fn bus(&mut self) -> &mut Bus<T> {
        &mut self.bus
    }

    /// The calibration in use.
    pub fn calibration(&self) -> &ArmCalibration {
        &self.calibration
    }

    /// The counts <-> radians mapping in use.
    pub fn mapping(&self) -> &RawMapping {
        &self.mapping
    }

    /// Reads back what [`Self::configure`] writes to EEPROM and says where the servos differ
    /// from it: the calibration registers (Homing_Offset, Min/Max_Position_Limit: another
    /// arm's file, or this arm recalibrated since) apart from the other settings. The RAM
    /// registers it writes (accelerations, the gripper's Torque_Limit), which reset at every
    /// power-on, are not compared: [`Self::write_ram_settings`] writes them with the torque
    /// on. Writes nothing.
    pub fn check_configuration(&mut self) -> Result<ConfigCheck> {
        let ids = motor_ids();
        let mut check = ConfigCheck {
            torque_on: self.torque()?.iter().any(|&on| on),
            ..ConfigCheck::default()
        };
        for (r, want) in self.calibration_registers() {
            let got = self.bus.sync_read_register(r, &ids)?;
            if let Some(k) = (0..NUM_JOINTS).find(|&k| got[k] != want[k]) {
                check.calibration.get_or_insert(format!(
                    "{}: {} reads {}, the calibration has {}",
                    JOINTS[k].name, r.name, got[k], want[k]
                ));
            }
        }
        for (r, want) in MOTOR_SETTINGS {
            let got = self.bus.sync_read_register(r, &ids)?;
            if let Some(k) = (0..NUM_JOINTS).find(|&k| got[k] != want) {
                check.settings.get_or_insert(format!(
                    "{}: {} reads {}, deploy runs with {want}",
                    JOINTS[k].name, r.name, got[k]
                ));
            }
        }
        let gripper = origami_core::arm::GRIPPER;
        for (r, want) in GRIPPER_SETTINGS {
            let got = self.bus.read_register(ids[gripper], r)?;
            if got != want {
                check.settings.get_or_insert(format!(
                    "{}: {} reads {got}, deploy runs with {want}",
                    JOINTS[gripper].name, r.name
                ));
            }
        }
        Ok(check)
    }

    /// The calibration's registers and their values per motor: Homing_Offset and
    /// Min/Max_Position_Limit.
    fn calibration_registers(&self) -> [(&'static Register, [i32; NUM_JOINTS]); 3] {
        let cal = self.calibration.motors;
        [
            (&reg::HOMING_OFFSET, cal.map(|m| m.homing_offset)),
            (
                &reg::MIN_POSITION_LIMIT,
                cal.map(|m| i32::from(m.range_min)),
            ),
            (
                &reg::MAX_POSITION_LIMIT,
                cal.map(|m| i32::from(m.range_max)),
            ),
        ]
    }

    /// Writes LeRobot's settings: the calibration (homing offsets, position limits) into EEPROM
    /// with torque off, position mode, return delay 0, P/I/D 16/0/32, full acceleration, and the
    /// gripper's current and torque limits (its Max_Torque_Limit, and the same value as its
    /// Torque_Limit, which the servo would otherwise load from it only at power-on). Leaves
    /// torque off.
    pub fn configure(&mut self) -> Result<()> {
        self.set_torque(false)?;
        let ids = motor_ids();
        let all = |v: i32| ids.map(|id| (id, v));
        self.bus.sync_write_register(&reg::LOCK, &all(0))?;
        for (r, v) in MOTOR_SETTINGS {
            self.bus.sync_write_register(r, &all(v))?;
        }
        for (r, want) in self.calibration_registers() {
            let blocks: Vec<(u8, i32)> = (0..NUM_JOINTS).map(|k| (ids[k], want[k])).collect();
            self.bus.sync_write_register(r, &blocks)?;
        }
        let g = ids[origami_core::arm::GRIPPER];
        for (r, v) in GRIPPER_SETTINGS {
            self.bus.write_register(g, r, v)?;
        }
        self.write_ram_settings()?;
        self.bus.sync_write_register(&reg::LOCK, &all(1))?;
        let cal = self.calibration.motors;
        // SYNC_WRITE has no reply: read one register back so a dead bus shows here.
        let back = self.bus.sync_read_register(&reg::HOMING_OFFSET, &ids)?;
        for k in 0..NUM_JOINTS {
            if back[k] != cal[k].homing_offset {
                return Err(HwError::hardware(format!(
                    "{}: Homing_Offset reads {} after writing {}",
                    JOINTS[k].name, back[k], cal[k].homing_offset
                )));
            }
        }
        Ok(())
    }

    /// Writes the RAM settings of [`Self::configure`] (full acceleration, the gripper's
    /// Torque_Limit at its cap), which need neither the torque off nor the Lock cleared.
    pub fn write_ram_settings(&mut self) -> Result<()> {
        let ids = motor_ids();
        for (r, v) in RAM_SETTINGS {
            self.bus.sync_write_register(r, &ids.map(|id| (id, v)))?;
        }
        // The servo loads Max_Torque_Limit into Torque_Limit only at power-on: without this
        // the cap would wait for the next power cycle.
        let gripper = origami_core::arm::GRIPPER;
        let cap = i32::from(MAX_TORQUE_LIMIT_PERMILLE[gripper]);
        self.bus
            .write_register(ids[gripper], &reg::TORQUE_LIMIT, cap)
    }

    /// Torque on or off on all six motors at once.
    pub fn set_torque(&mut self, on: bool) -> Result<()> {
        let v = i32::from(on);
        self.bus
            .sync_write_register(&reg::TORQUE_ENABLE, &motor_ids().map(|id| (id, v)))
    }

    /// Torque_Enable of each motor.
    pub fn torque(&mut self) -> Result<[bool; NUM_JOINTS]> {
        let v = self
            .bus
            .sync_read_register(&reg::TORQUE_ENABLE, &motor_ids())?;
        Ok(std::array::from_fn(|k| v[k] == 1))
    }

    /// Present positions, raw counts (one SYNC_READ).
    pub fn positions_raw(&mut self) -> Result<[i32; NUM_JOINTS]> {
        let v = self
            .bus
            .sync_read_register(&reg::PRESENT_POSITION, &motor_ids())?;
        Ok(std::array::from_fn(|k| v[k]))
    }

    /// Present joint angles, radians.
    pub fn positions_rad(&mut self) -> Result<[f64; NUM_JOINTS]> {
        let raw = self.positions_raw()?;
        let mut q = [0.0; NUM_JOINTS];
        self.mapping.q_from_raw(&raw, &mut q)?;
        Ok(q)
    }

    /// Sends six raw goals (one SYNC_WRITE).
    pub fn write_goals_raw(&mut self, raw: &[u16; NUM_JOINTS]) -> Result<()> {
        let ids = motor_ids();
        let v: Vec<(u8, i32)> = (0..NUM_JOINTS)
            .map(|k| (ids[k], i32::from(raw[k])))
            .collect();
        self.bus.sync_write_register(&reg::GOAL_POSITION, &v)
    }

    /// Sends six goals in radians, each clamped into its calibrated range; returns the counts.
    pub fn write_goals_rad(&mut self, q_rad: &[f64; NUM_JOINTS]) -> Result<[u16; NUM_JOINTS]> {
        let mut raw = [0u16; NUM_JOINTS];
        self.mapping.raw_from_q(q_rad, &mut raw)?;
        self.write_goals_raw(&raw)?;
        Ok(raw)
    }

    /// Goal speed (steps/s, 0: full speed) and acceleration (100 steps/s^2, 0: full) of all.
    pub fn set_speed_accel(&mut self, speed_steps_s: u16, accel: u8) -> Result<()> {
        let ids = motor_ids();
        self.bus.sync_write_register(
            &reg::GOAL_VELOCITY,
            &ids.map(|id| (id, i32::from(speed_steps_s))),
        )?;
        self.bus
            .sync_write_register(&reg::ACCELERATION, &ids.map(|id| (id, i32::from(accel))))
    }

    /// Writes the Torque_Limit register (0.1 % units) of every motor: `permille`, but never
    /// more than that motor's cap ([`MAX_TORQUE_LIMIT_PERMILLE`]) or the Max_Torque_Limit its
    /// EEPROM holds (the servo would not lower a later Torque_Limit write to it). Returns the
    /// values written, joint order.
    pub fn set_torque_limit(&mut self, permille: u16) -> Result<[u16; NUM_JOINTS]> {
        if permille > 1000 {
            return Err(HwError::invalid(format!(
                "torque limit {permille} exceeds 1000 (100 %)"
            )));
        }
        let ids = motor_ids();
        let eeprom = self.bus.sync_read_register(&reg::MAX_TORQUE_LIMIT, &ids)?;
        let limits: [u16; NUM_JOINTS] = std::array::from_fn(|k| {
            let cap = eeprom[k].clamp(0, 1000) as u16;
            permille.min(MAX_TORQUE_LIMIT_PERMILLE[k]).min(cap)
        });
        let values: Vec<(u8, i32)> = (0..NUM_JOINTS)
            .map(|k| (ids[k], i32::from(limits[k])))
            .collect();
        self.bus.sync_write_register(&reg::TORQUE_LIMIT, &values)?;
        Ok(limits)
    }

    /// Position, velocity, load, voltage, temperature, status and current of all six in one
    /// SYNC_READ of addresses 56..71.
    pub fn telemetry(&mut self) -> Result<Telemetry> {
        let blocks = self
            .bus
            .sync_read(TELEMETRY_START, TELEMETRY_LEN, &motor_ids())?;
        let mut t = Telemetry::default();
        for (k, b) in blocks.iter().enumerate() {
            t.position_raw[k] = field(b, &reg::PRESENT_POSITION)?;
            t.velocity_steps_s[k] = field(b, &reg::PRESENT_VELOCITY)?;
            t.load[k] = f64::from(field(b, &reg::PRESENT_LOAD)?) * 1e-3;
            t.voltage_v[k] = f64::from(field(b, &reg::PRESENT_VOLTAGE)?) * 0.1;
            t.temperature_c[k] = f64::from(field(b, &reg::PRESENT_TEMPERATURE)?);
            t.current_a[k] = f64::from(field(b, &reg::PRESENT_CURRENT)?) * 6.5e-3;
            t.status[k] = ErrorBits(field(b, &reg::STATUS)? as u8);
            t.moving[k] = field(b, &reg::MOVING)? != 0;
        }
        self.mapping.q_from_raw(&t.position_raw, &mut t.q_rad)?;
        Ok(t)
    }
}
