//! One emulated STS3215: its register file and a motion model.
//!
//! State is kept in the servo's present coordinates (`pos` = encoder - Homing_Offset, in
//! steps, continuous). In position mode with torque on, the shaft runs a trapezoidal profile
//! toward Goal_Position (clamped to the position limits) at Goal_Velocity (0: full speed) and
//! Acceleration (0: full acceleration), as fast as the supply voltage allows and only while the
//! Torque_Limit exceeds the external load. With torque off the shaft goes where a hand (the
//! test's script) moves it. Load, current and temperature follow the effort: load from the
//! external torque, speed and acceleration; current from load; temperature a first-order
//! response to current squared. Faults set Status bits and, where Unloading_Condition says so,
//! switch the torque off, as the real servo protects itself.

use crate::protocol::registers::{self as reg, Access, Area, Encoding, Register, TABLE};
use crate::protocol::{ErrorBits, registers::decode_raw};

/// No-load speed at 12 V: about 45 rpm (ROBOT.md), in steps per second.
pub const MAX_SPEED_STEPS_S_AT_12V: f64 = 45.0 * 4096.0 / 60.0;
/// Acceleration used when the Acceleration register is 0 (steps/s^2).
pub const MAX_ACCEL_STEPS_S2: f64 = 254.0 * 100.0;
/// Stall current at full load, amperes (order of the STS3215 datasheet's figure).
const STALL_CURRENT_A: f64 = 2.7;
/// Thermal time constant, seconds.
const THERMAL_TAU_S: f64 = 120.0;
/// Temperature rise at full load in steady state, kelvin.
const FULL_LOAD_RISE_K: f64 = 60.0;

/// What the world does to a servo: supply, ambient temperature, external torque, a hand.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Surroundings {
    /// Supply voltage, volts.
    pub supply_v: f64,
    /// Ambient temperature, Celsius.
    pub ambient_c: f64,
    /// Torque the load puts on the shaft, 0.1 % of the maximum (signed).
    pub external_load_permille: f64,
    /// Steady-state error of the servo's position loop under a constant load (gravity on an
    /// arm joint), steps, signed: in position mode with torque on the shaft settles at
    /// Goal_Position + `droop_steps` instead of at the goal (0: it reaches the goal).
    pub droop_steps: f64,
}

impl Default for Surroundings {
    fn default() -> Self {
        Self {
            supply_v: 12.0,
            ambient_c: 25.0,
            external_load_permille: 0.0,
            droop_steps: 0.0,
        }
    }
}

/// A hand moving the (unpowered) shaft toward an encoder reading at a speed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HandMove {
    /// Encoder reading to reach, steps (may lie outside 0..4096 before wrapping).
    pub target_encoder: f64,
    /// Speed, steps per second.
    pub speed_steps_s: f64,
}

/// One emulated servo.
#[derive(Clone, Debug)]
pub struct Servo {
    regs: [u8; 256],
    pending: Option<(u8, Vec<u8>)>,
    pos: f64,
    vel: f64,
    accel: f64,
    temp_c: f64,
    overload_s: f64,
    latched: u8,
    /// Speed of the current move when it was given a Goal_Time, steps/s.
    timed_speed: Option<f64>,
    /// The world around the servo.
    pub surroundings: Surroundings,
    /// Where a hand moves the shaft while torque is off.
    pub hand: Option<HandMove>,
}

fn read_word(regs: &[u8; 256], r: &Register) -> i32 {
    let a = usize::from(r.address);
    let raw = match r.size {
        1 => u32::from(regs[a]),
        _ => u32::from(regs[a]) | (u32::from(regs[a + 1]) << 8),
    };
    decode_raw(r.encoding, raw)
}

fn write_word(regs: &mut [u8; 256], r: &Register, value: i32) {
    let v = value.clamp(-r.max_magnitude(), r.max_magnitude());
    let v = if matches!(r.encoding, Encoding::Unsigned) {
        v.max(0)
    } else {
        v
    };
    let bytes = r.encode(v).unwrap_or_else(|_| vec![0; usize::from(r.size)]);
    let a = usize::from(r.address);
    regs[a..a + bytes.len()].copy_from_slice(&bytes);
}

impl Servo {
    /// A fresh servo with bus id `id` at encoder reading `encoder` (steps).
    pub fn new(id: u8, encoder: u16) -> Self {
        let mut regs = [0u8; 256];
        for r in TABLE {
            write_word(&mut regs, r, r.default);
        }
        regs[usize::from(reg::ID.address)] = id;
        let mut s = Self {
            regs,
            pending: None,
            pos: f64::from(encoder % 4096),
            vel: 0.0,
            accel: 0.0,
            temp_c: 25.0,
            overload_s: 0.0,
            latched: 0,
            timed_speed: None,
            surroundings: Surroundings::default(),
            hand: None,
        };
        s.power_on_ram();
        s.refresh_present();
        s
    }

    /// Switches the servo's supply off and on: the RAM registers (address 40 on) go back to
    /// their factory values, except Torque_Limit, which the servo loads from Max_Torque_Limit
    /// as it powers up; the EEPROM area and the shaft's position stay, torque is off, a
    /// latched fault and a pending REG_WRITE are gone.
    pub fn power_cycle(&mut self) {
        self.pending = None;
        self.latched = 0;
        self.timed_speed = None;
        self.vel = 0.0;
        self.accel = 0.0;
        self.power_on_ram();
        self.refresh_present();
    }

    /// The RAM area as the servo sets it at power-on.
    fn power_on_ram(&mut self) {
        for r in TABLE.iter().filter(|r| r.area == Area::Ram) {
            write_word(&mut self.regs, r, r.default);
        }
        let cap = self.get(&reg::MAX_TORQUE_LIMIT);
        write_word(&mut self.regs, &reg::TORQUE_LIMIT, cap);
    }

    /// Current bus id (the ID register).
    pub fn id(&self) -> u8 {
        self.regs[usize::from(reg::ID.address)]
    }

    /// Value of a register.
    pub fn get(&self, r: &Register) -> i32 {
        read_word(&self.regs, r)
    }

    /// Sets a register as the servo itself would (read-only ones included): for test set-up.
    pub fn set(&mut self, r: &Register, value: i32) {
        let bytes = r
            .encode(value)
            .unwrap_or_else(|_| vec![0; usize::from(r.size)]);
        self.write_bytes(r.address, &bytes, true);
    }

    /// The raw register file.
    pub fn registers(&self) -> &[u8; 256] {
        &self.regs
    }

    /// Encoder reading of the shaft, steps in 0..4096.
    pub fn encoder(&self) -> f64 {
        (self.pos + f64::from(self.get(&reg::HOMING_OFFSET))).rem_euclid(4096.0)
    }

    /// Present position, continuous, steps.
    pub fn position_steps(&self) -> f64 {
        self.pos
    }

    /// Temperature, Celsius.
    pub fn temperature_c(&self) -> f64 {
        self.temp_c
    }

    /// Forces the temperature (a hot room, a test of the watch).
    pub fn set_temperature_c(&mut self, t: f64) {
        self.temp_c = t;
        self.refresh_present();
    }

    /// Puts the shaft at encoder reading `encoder` at once (the arm placed by hand).
    pub fn place_encoder(&mut self, encoder: f64) {
        self.pos = (encoder - f64::from(self.get(&reg::HOMING_OFFSET))).rem_euclid(4096.0);
        self.vel = 0.0;
        self.refresh_present();
    }

    /// Bytes `addr..addr + len` of the register file, or None past its end.
    pub fn read(&self, addr: u8, len: u8) -> Option<Vec<u8>> {
        let (a, n) = (usize::from(addr), usize::from(len));
        (a + n <= 256).then(|| self.regs[a..a + n].to_vec())
    }

    /// A WRITE from the bus; false when it runs past the register file (ignored).
    pub fn write(&mut self, addr: u8, data: &[u8]) -> bool {
        if usize::from(addr) + data.len() > 256 {
            return false;
        }
        self.write_bytes(addr, data, false);
        true
    }

    /// A REG_WRITE: kept until ACTION.
    pub fn reg_write(&mut self, addr: u8, data: &[u8]) -> bool {
        if usize::from(addr) + data.len() > 256 {
            return false;
        }
        self.pending = Some((addr, data.to_vec()));
        true
    }

    /// ACTION: applies the pending REG_WRITE, if any.
    pub fn action(&mut self) {
        if let Some((addr, data)) = self.pending.take() {
            self.write_bytes(addr, &data, false);
        }
    }

    /// Fault bits now (the Status register).
    pub fn status(&self) -> ErrorBits {
        ErrorBits(self.regs[usize::from(reg::STATUS.address)])
    }

    fn write_bytes(&mut self, addr: u8, data: &[u8], force: bool) {
        let old_offset = self.get(&reg::HOMING_OFFSET);
        let old_torque = self.regs[usize::from(reg::TORQUE_ENABLE.address)];
        // Lock = 1 guards the EEPROM area: the servo acknowledges and keeps the old values.
        let locked = self.regs[usize::from(reg::LOCK.address)] == 1;
        for (k, &b) in data.iter().enumerate() {
            let a = usize::from(addr) + k;
            let writable = TABLE
                .iter()
                .find(|r| (usize::from(r.address)..usize::from(r.address + r.size)).contains(&a))
                .is_none_or(|r| {
                    r.access == Access::ReadWrite && !(locked && r.area == Area::Eeprom)
                });
            if force || writable {
                self.regs[a] = b;
            }
        }
        let goal_addr = usize::from(reg::GOAL_POSITION.address);
        let touched = |r: usize, n: usize| {
            let (a, e) = (usize::from(addr), usize::from(addr) + data.len());
            a < r + n && r < e
        };
        if touched(goal_addr, 2) || touched(usize::from(reg::GOAL_TIME.address), 2) {
            // Goal_Time (ms, with Goal_Velocity 0) sets the speed so that the move from here
            // takes that long; a goal without it runs at Goal_Velocity.
            let t_ms = self.get(&reg::GOAL_TIME);
            self.timed_speed =
                (t_ms > 0).then(|| (self.goal_steps() - self.pos).abs() / (f64::from(t_ms) * 1e-3));
        }
        let encoder = self.pos + f64::from(old_offset);
        let te = usize::from(reg::TORQUE_ENABLE.address);
        if self.regs[te] == reg::TORQUE_ENABLE_SET_MIDDLE {
            // Make the present position read 2048: offset = encoder - 2048.
            let off = (encoder.round() as i32 - 2048).clamp(-2047, 2047);
            write_word(&mut self.regs, &reg::HOMING_OFFSET, off);
            self.regs[te] = old_torque;
        }
        let new_offset = self.get(&reg::HOMING_OFFSET);
        if new_offset != old_offset {
            self.pos = (encoder - f64::from(new_offset)).rem_euclid(4096.0);
        }
        if old_torque == 0 && self.regs[te] == 1 {
            // Switching torque on holds where the shaft is, not an old goal.
            let p = self.pos.round() as i32;
            write_word(&mut self.regs, &reg::GOAL_POSITION, p);
            self.hand = None;
            self.latched = 0;
        }
        self.refresh_present();
    }

    fn torque_on(&self) -> bool {
        self.regs[usize::from(reg::TORQUE_ENABLE.address)] == 1
    }

    fn goal_steps(&self) -> f64 {
        let mut g = f64::from(self.get(&reg::GOAL_POSITION));
        let (lo, hi) = (
            self.get(&reg::MIN_POSITION_LIMIT),
            self.get(&reg::MAX_POSITION_LIMIT),
        );
        // Both limits 0 is Feetech's multi-turn setting: no clamp.
        if lo != 0 || hi != 0 {
            g = g.clamp(f64::from(lo.min(hi)), f64::from(hi.max(lo)));
        }
        g
    }

    /// Where the position loop brings the shaft: the goal, short by the droop under load.
    fn settle_steps(&self) -> f64 {
        self.goal_steps() + self.surroundings.droop_steps
    }

    fn max_speed(&self) -> f64 {
        MAX_SPEED_STEPS_S_AT_12V * (self.surroundings.supply_v / 12.0).clamp(0.0, 1.5)
    }

    /// Advances the servo by `dt_s` seconds (sub-stepped at 1 ms).
    pub fn advance(&mut self, dt_s: f64) {
        let mut left = dt_s.max(0.0);
        while left > 0.0 {
            let h = left.min(1e-3);
            self.step(h);
            left -= h;
        }
        self.refresh_present();
    }

    fn step(&mut self, h: f64) {
        let v0 = self.vel;
        if self.torque_on() {
            self.powered_step(h);
        } else if let Some(hand) = self.hand {
            let target = hand.target_encoder - f64::from(self.get(&reg::HOMING_OFFSET));
            let d = target - self.pos;
            let stepv = hand.speed_steps_s * h;
            if d.abs() <= stepv {
                self.pos = target;
                self.hand = None;
                self.vel = 0.0;
            } else {
                self.pos += stepv * d.signum();
                self.vel = hand.speed_steps_s * d.signum();
            }
        } else {
            self.vel = 0.0;
        }
        self.accel = (self.vel - v0) / h;
        self.thermal_step(h);
        self.protect(h);
    }

    fn powered_step(&mut self, h: f64) {
        // The real servo obeys Torque_Limit alone; Max_Torque_Limit only seeds it at power-on.
        let torque_limit = f64::from(self.get(&reg::TORQUE_LIMIT));
        let spare = (torque_limit - self.surroundings.external_load_permille.abs()) / 1000.0;
        if spare <= 0.0 {
            // The load is stronger than the motor may push: the shaft stalls.
            self.vel = 0.0;
            return;
        }
        let acc_reg = f64::from(self.get(&reg::ACCELERATION));
        let a = if acc_reg == 0.0 {
            MAX_ACCEL_STEPS_S2
        } else {
            acc_reg * 100.0
        } * spare.min(1.0);
        let vmax = self.max_speed();
        let cmd_v = f64::from(self.get(&reg::GOAL_VELOCITY));
        let target_v = if self.get(&reg::OPERATING_MODE) == 1 {
            cmd_v.clamp(-vmax, vmax)
        } else {
            let v_lim = match (cmd_v, self.timed_speed) {
                (0.0, Some(v)) => v.min(vmax),
                (0.0, None) => vmax,
                (v, _) => v.abs().min(vmax),
            };
            let d = self.settle_steps() - self.pos;
            // Fastest speed from which the shaft can still stop at the goal.
            d.signum() * v_lim.min((2.0 * a * d.abs()).sqrt())
        };
        let dv = (target_v - self.vel).clamp(-a * h, a * h);
        self.vel += dv;
        self.pos += self.vel * h;
        if self.get(&reg::OPERATING_MODE) != 1 {
            let d = self.settle_steps() - self.pos;
            if d.abs() < 0.5 && self.vel.abs() < a * h * 2.0 {
                self.pos = self.settle_steps();
                self.vel = 0.0;
            }
        }
    }

    fn load_permille(&self) -> f64 {
        if !self.torque_on() {
            return 0.0;
        }
        let vmax = self.max_speed().max(1.0);
        let effort = self.surroundings.external_load_permille
            + 150.0 * self.vel / vmax
            + 300.0 * self.accel / MAX_ACCEL_STEPS_S2;
        effort.clamp(-1000.0, 1000.0)
    }

    fn current_a(&self) -> f64 {
        if !self.torque_on() {
            return 0.0;
        }
        0.03 + STALL_CURRENT_A * self.load_permille().abs() / 1000.0
    }

    fn thermal_step(&mut self, h: f64) {
        let i = self.current_a();
        let heat = FULL_LOAD_RISE_K / (THERMAL_TAU_S * STALL_CURRENT_A * STALL_CURRENT_A);
        let dtemp = heat * i * i - (self.temp_c - self.surroundings.ambient_c) / THERMAL_TAU_S;
        self.temp_c += dtemp * h;
    }

    fn protect(&mut self, h: f64) {
        let mut bits = 0u8;
        let v10 = self.surroundings.supply_v * 10.0;
        if v10 > f64::from(self.get(&reg::MAX_VOLTAGE_LIMIT))
            || v10 < f64::from(self.get(&reg::MIN_VOLTAGE_LIMIT))
        {
            bits |= ErrorBits::VOLTAGE;
        }
        if self.temp_c > f64::from(self.get(&reg::MAX_TEMPERATURE_LIMIT)) {
            bits |= ErrorBits::OVERHEAT;
        }
        let i_steps = self.current_a() / 6.5e-3;
        if i_steps > f64::from(self.get(&reg::PROTECTION_CURRENT)) {
            bits |= ErrorBits::OVERCURRENT;
        }
        let overload_at = f64::from(self.get(&reg::OVERLOAD_TORQUE)) * 10.0;
        if self.load_permille().abs() >= overload_at {
            self.overload_s += h;
        } else {
            self.overload_s = 0.0;
        }
        // Protection_Time in 10 ms units.
        if self.overload_s > f64::from(self.get(&reg::PROTECTION_TIME)) * 0.01 {
            bits |= ErrorBits::OVERLOAD;
        }
        let unload = self.get(&reg::UNLOADING_CONDITION) as u8;
        if bits & unload != 0 && self.torque_on() {
            self.regs[usize::from(reg::TORQUE_ENABLE.address)] = 0;
            // The fault that unloaded the motor stays reported until torque is switched on again.
            self.latched |= bits & unload;
        }
        self.regs[usize::from(reg::STATUS.address)] = bits | self.latched;
    }

    fn refresh_present(&mut self) {
        let pos = (self.pos.round() as i32).rem_euclid(4096);
        write_word(&mut self.regs, &reg::PRESENT_POSITION, pos);
        write_word(
            &mut self.regs,
            &reg::PRESENT_VELOCITY,
            self.vel.round() as i32,
        );
        let load = self.load_permille().round() as i32;
        let current = (self.current_a() / 6.5e-3).round() as i32;
        write_word(&mut self.regs, &reg::PRESENT_LOAD, load);
        let v10 = (self.surroundings.supply_v * 10.0).round() as i32;
        write_word(&mut self.regs, &reg::PRESENT_VOLTAGE, v10);
        write_word(
            &mut self.regs,
            &reg::PRESENT_TEMPERATURE,
            self.temp_c.round() as i32,
        );
        write_word(&mut self.regs, &reg::PRESENT_CURRENT, current);
        let moving = self.vel.abs() > 1.0
            || (self.torque_on() && (self.settle_steps() - self.pos).abs() > 1.0);
        self.regs[usize::from(reg::MOVING.address)] = u8::from(moving);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moves_to_goal_at_the_commanded_speed() {
        let mut s = Servo::new(1, 1000);
        s.set(&reg::TORQUE_ENABLE, 1);
        s.set(&reg::GOAL_VELOCITY, 500);
        s.set(&reg::ACCELERATION, 0);
        s.set(&reg::GOAL_POSITION, 2000);
        s.advance(1.0);
        // 1000 steps at 500 steps/s (plus a few ms of acceleration): half way after 1 s.
        let p = s.get(&reg::PRESENT_POSITION);
        assert!((1480..=1500).contains(&p), "{p}");
        assert_eq!(s.get(&reg::PRESENT_VELOCITY), 500);
        assert_eq!(s.get(&reg::MOVING), 1);
        s.advance(1.5);
        assert_eq!(s.get(&reg::PRESENT_POSITION), 2000);
        assert_eq!(s.get(&reg::MOVING), 0);
    }

    #[test]
    fn goal_is_clamped_to_the_position_limits_and_offset_shifts_present() {
        let mut s = Servo::new(1, 2000);
        s.set(&reg::MAX_POSITION_LIMIT, 2100);
        s.set(&reg::TORQUE_ENABLE, 1);
        s.set(&reg::GOAL_POSITION, 3000);
        s.advance(2.0);
        assert_eq!(s.get(&reg::PRESENT_POSITION), 2100);
        s.set(&reg::TORQUE_ENABLE, 0);
        s.set(&reg::HOMING_OFFSET, 100);
        assert_eq!(s.get(&reg::PRESENT_POSITION), 2000);
        assert_eq!(s.encoder().round() as i32, 2100);
        s.set(
            &reg::TORQUE_ENABLE,
            i32::from(reg::TORQUE_ENABLE_SET_MIDDLE),
        );
        assert_eq!(s.get(&reg::PRESENT_POSITION), 2048);
        assert_eq!(s.get(&reg::HOMING_OFFSET), 2100 - 2048);
    }

    #[test]
    fn load_heat_and_protection_respond_to_effort() {
        let mut s = Servo::new(1, 2048);
        s.set(&reg::TORQUE_ENABLE, 1);
        assert_eq!(s.get(&reg::PRESENT_LOAD), 0);
        s.surroundings.external_load_permille = -600.0;
        s.advance(0.01);
        assert_eq!(s.get(&reg::PRESENT_LOAD), -600);
        assert!(s.get(&reg::PRESENT_CURRENT) > 200);
        let t0 = s.temperature_c();
        s.advance(30.0);
        assert!(s.temperature_c() > t0 + 3.0, "{}", s.temperature_c());
        // A torque limit below the load stalls the shaft.
        s.set(&reg::TORQUE_LIMIT, 500);
        s.set(&reg::GOAL_POSITION, 3000);
        s.advance(0.5);
        assert_eq!(s.get(&reg::PRESENT_POSITION), 2048);
        // Overheat: Status bit and torque off (Unloading_Condition 44 has the bit).
        s.set_temperature_c(80.0);
        s.advance(0.001);
        assert!(s.status().has(ErrorBits::OVERHEAT));
        assert_eq!(s.get(&reg::TORQUE_ENABLE), 0);
        s.surroundings.supply_v = 3.0;
        s.advance(0.001);
        assert!(s.status().has(ErrorBits::VOLTAGE));
    }

    #[test]
    fn torque_limit_alone_is_obeyed_and_power_on_loads_it_from_max_torque_limit() {
        let mut s = Servo::new(6, 2048);
        // Power-on copies Max_Torque_Limit into Torque_Limit (factory: 1000 both).
        assert_eq!(s.get(&reg::TORQUE_LIMIT), 1000);
        s.set(&reg::MAX_TORQUE_LIMIT, 500);
        s.set(&reg::TORQUE_LIMIT, 800);
        s.set(&reg::TORQUE_ENABLE, 1);
        s.surroundings.external_load_permille = 600.0;
        s.set(&reg::GOAL_POSITION, 2548);
        // The spare 20 % of torque accelerates the shaft at a fifth of the full rate: 0.63 s.
        s.advance(1.0);
        // Torque_Limit 800 beats the load of 600: Max_Torque_Limit 500 does not cap it.
        assert_eq!(s.get(&reg::PRESENT_POSITION), 2548);
        s.set(&reg::ACCELERATION, 7);
        s.power_cycle();
        assert_eq!(s.get(&reg::TORQUE_LIMIT), 500);
        assert_eq!(s.get(&reg::MAX_TORQUE_LIMIT), 500);
        assert_eq!(s.get(&reg::TORQUE_ENABLE), 0);
        assert_eq!(s.get(&reg::ACCELERATION), 0);
        assert_eq!(s.get(&reg::PRESENT_POSITION), 2548);
        s.set(&reg::TORQUE_ENABLE, 1);
        s.set(&reg::GOAL_POSITION, 2048);
        s.advance(0.5);
        // Now 500 is below the load: the shaft stalls where it was.
        assert_eq!(s.get(&reg::PRESENT_POSITION), 2548);
    }

    #[test]
    fn droop_settles_the_shaft_short_of_its_goal() {
        let mut s = Servo::new(2, 2048);
        s.surroundings.droop_steps = -20.0;
        s.set(&reg::TORQUE_ENABLE, 1);
        s.advance(0.2);
        // Torque on holds where the shaft was, less the droop.
        assert_eq!(s.get(&reg::GOAL_POSITION), 2048);
        assert_eq!(s.get(&reg::PRESENT_POSITION), 2028);
        s.set(&reg::GOAL_POSITION, 2500);
        s.advance(0.5);
        assert_eq!(s.get(&reg::PRESENT_POSITION), 2480);
        assert_eq!(s.get(&reg::MOVING), 0);
    }

    #[test]
    fn goal_time_sets_the_speed_of_a_move() {
        let mut s = Servo::new(1, 1000);
        s.set(&reg::TORQUE_ENABLE, 1);
        // 1000 steps in 2 s: 500 steps/s (the full speed would take 0.33 s).
        assert!(s.write(reg::GOAL_TIME.address, &[0xD0, 0x07]));
        assert!(s.write(reg::GOAL_POSITION.address, &[0xD0, 0x07]));
        s.advance(1.0);
        let p = s.get(&reg::PRESENT_POSITION);
        assert!((1480..=1520).contains(&p), "{p}");
        s.advance(1.2);
        assert_eq!(s.get(&reg::PRESENT_POSITION), 2000);
        // Goal_Velocity, when set, wins over Goal_Time.
        s.set(&reg::GOAL_VELOCITY, 2000);
        assert!(s.write(reg::GOAL_POSITION.address, &[0xE8, 0x03]));
        s.advance(0.8);
        assert_eq!(s.get(&reg::PRESENT_POSITION), 1000);
    }

    #[test]
    fn lock_guards_the_eeprom_area_only() {
        let mut s = Servo::new(1, 2048);
        assert!(s.write(reg::MAX_POSITION_LIMIT.address, &[0x00, 0x0C]));
        assert_eq!(s.get(&reg::MAX_POSITION_LIMIT), 3072);
        assert!(s.write(reg::LOCK.address, &[1]));
        // EEPROM (below 40): ignored while locked; RAM (from 40): written.
        assert!(s.write(reg::MAX_POSITION_LIMIT.address, &[0x00, 0x08]));
        assert!(s.write(reg::HOMING_OFFSET.address, &[100, 0]));
        assert!(s.write(reg::ACCELERATION.address, &[7]));
        assert_eq!(s.get(&reg::MAX_POSITION_LIMIT), 3072);
        assert_eq!(s.get(&reg::HOMING_OFFSET), 0);
        assert_eq!(s.get(&reg::ACCELERATION), 7);
        assert!(s.write(reg::LOCK.address, &[0]));
        assert!(s.write(reg::MAX_POSITION_LIMIT.address, &[0x00, 0x08]));
        assert_eq!(s.get(&reg::MAX_POSITION_LIMIT), 2048);
    }

    #[test]
    fn read_only_registers_ignore_bus_writes_and_reg_write_waits_for_action() {
        let mut s = Servo::new(3, 100);
        assert!(s.write(reg::MODEL_NUMBER.address, &[0, 0]));
        assert_eq!(s.get(&reg::MODEL_NUMBER), 777);
        assert!(!s.write(255, &[0, 0]));
        assert!(s.reg_write(reg::GOAL_VELOCITY.address, &[10, 0]));
        assert_eq!(s.get(&reg::GOAL_VELOCITY), 0);
        s.action();
        assert_eq!(s.get(&reg::GOAL_VELOCITY), 10);
    }
}
