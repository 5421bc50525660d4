//! A virtual STS3215 bus: servos answering the full protocol from their register files
//! ([`servo`]), served in memory ([`MemoryTransport`]) or on a pseudo-terminal ([`pty`]) so that
//! any client (this crate through `serialport`, Feetech's SDK, LeRobot) can talk to it as to
//! `/dev/ttyACM0`. Faults can be injected: silent servos, corrupted or cut replies, a port that
//! vanishes.

pub mod pty;
pub mod servo;

pub use pty::PtyServer;
pub use servo::{HandMove, Servo, Surroundings};

use crate::error::{HwError, Result};
use crate::protocol::registers as reg;
use crate::protocol::{BROADCAST_ID, Decoder, Event, Request, Status};
use crate::transport::Transport;
use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

/// Faults the bus puts on its replies, for tests of the driver's error paths.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Faults {
    /// Servos that hear but never answer.
    pub silent: BTreeSet<u8>,
    /// The next this many replies get a wrong checksum.
    pub corrupt_replies: u32,
    /// The next this many replies lose their last bytes.
    pub truncate_replies: u32,
    /// Bytes of noise put before each of the next replies (count of replies).
    pub garbage_before_replies: u32,
    /// The port is gone: the in-memory transport fails, the pty server closes.
    pub vanished: bool,
}

/// The servos of one bus, keyed by id, and the faults to inject.
#[derive(Clone, Debug, Default)]
pub struct VirtualBus {
    servos: BTreeMap<u8, Servo>,
    decoder: Decoder,
    /// Faults to inject.
    pub faults: Faults,
    time_s: f64,
    requests: u64,
}

impl VirtualBus {
    /// A bus of fresh STS3215s (model 777) at `ids`, each at mid-range (encoder 2048).
    pub fn new(ids: &[u8]) -> Result<Self> {
        let mut bus = Self::default();
        for &id in ids {
            if id > crate::protocol::MAX_ID {
                return Err(HwError::invalid(format!(
                    "servo id {id} is out of range 0..=252"
                )));
            }
            if bus.servos.insert(id, Servo::new(id, 2048)).is_some() {
                return Err(HwError::invalid(format!("servo id {id} given twice")));
            }
        }
        Ok(bus)
    }

    /// The servo at `id`.
    pub fn servo(&self, id: u8) -> Option<&Servo> {
        self.servos.get(&id)
    }

    /// The servo at `id`, mutably (test scripts: place joints, heat, load).
    pub fn servo_mut(&mut self, id: u8) -> Option<&mut Servo> {
        self.servos.get_mut(&id)
    }

    /// Ids on the bus.
    pub fn ids(&self) -> Vec<u8> {
        self.servos.keys().copied().collect()
    }

    /// Emulated seconds so far.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// Requests handled so far.
    pub fn requests(&self) -> u64 {
        self.requests
    }

    /// Advances every servo by `dt_s` seconds.
    pub fn advance(&mut self, dt_s: f64) {
        for s in self.servos.values_mut() {
            s.advance(dt_s);
        }
        self.time_s += dt_s.max(0.0);
    }

    /// Takes bytes from the wire and returns the bytes the servos answer.
    pub fn feed(&mut self, bytes: &[u8]) -> Vec<u8> {
        self.decoder.push(bytes);
        let mut out = Vec::new();
        while let Some(ev) = self.decoder.next_event() {
            // A servo ignores a frame with a bad checksum, as the real one does.
            let Event::Frame(frame) = ev else { continue };
            let Some(req) = Request::from_frame(&frame) else {
                continue;
            };
            self.requests += 1;
            for st in self.handle(&req) {
                self.emit(&st, &mut out);
            }
        }
        out
    }

    fn emit(&mut self, st: &Status, out: &mut Vec<u8>) {
        let Ok(frame) = st.to_frame() else { return };
        let mut bytes = frame.encode();
        if self.faults.garbage_before_replies > 0 {
            self.faults.garbage_before_replies -= 1;
            out.extend_from_slice(&[0x00, 0xFF, 0x13, 0xFF, 0xFF, 0xFF]);
        }
        if self.faults.corrupt_replies > 0 {
            self.faults.corrupt_replies -= 1;
            *bytes.last_mut().expect("a frame has bytes") ^= 0x5A;
        } else if self.faults.truncate_replies > 0 {
            self.faults.truncate_replies -= 1;
            bytes.truncate(bytes.len() - 2);
        }
        out.extend_from_slice(&bytes);
    }

    fn answers(&self, id: u8) -> bool {
        self.servos.contains_key(&id) && !self.faults.silent.contains(&id)
    }

    /// Whether servo `id` sends a status reply to a non-read request.
    fn replies_to_writes(&self, id: u8) -> bool {
        self.servos
            .get(&id)
            .is_some_and(|s| s.get(&reg::RESPONSE_STATUS_LEVEL) != 0)
    }

    fn status(&self, id: u8, data: Vec<u8>) -> Status {
        let error = self.servos.get(&id).map(Servo::status).unwrap_or_default();
        Status { id, error, data }
    }

    /// Carries out one request; returns the replies in wire order.
    pub fn handle(&mut self, req: &Request) -> Vec<Status> {
        let targets: Vec<u8> = match req.id() {
            BROADCAST_ID => self.ids(),
            id => self
                .servos
                .contains_key(&id)
                .then_some(id)
                .into_iter()
                .collect(),
        };
        let broadcast = req.id() == BROADCAST_ID;
        let mut replies = Vec::new();
        match req {
            Request::Ping { id } => {
                if self.answers(*id) {
                    replies.push(self.status(*id, vec![]));
                }
            }
            Request::Read { id, addr, len } => {
                if let Some(data) = self.servos.get(id).and_then(|s| s.read(*addr, *len))
                    && self.answers(*id)
                {
                    replies.push(self.status(*id, data));
                }
            }
            Request::Write { addr, data, .. } | Request::RegWrite { addr, data, .. } => {
                let is_reg = matches!(req, Request::RegWrite { .. });
                for id in targets {
                    let Some(s) = self.servos.get_mut(&id) else {
                        continue;
                    };
                    let ok = if is_reg {
                        s.reg_write(*addr, data)
                    } else {
                        s.write(*addr, data)
                    };
                    let new_id = s.id();
                    if new_id != id {
                        self.rekey(id, new_id);
                    }
                    if ok && !broadcast && self.answers(new_id) && self.replies_to_writes(new_id) {
                        replies.push(self.status(new_id, vec![]));
                    }
                }
            }
            Request::Action { .. } => {
                for id in &targets {
                    if let Some(s) = self.servos.get_mut(id) {
                        s.action();
                    }
                }
                if !broadcast {
                    for id in targets {
                        if self.answers(id) && self.replies_to_writes(id) {
                            replies.push(self.status(id, vec![]));
                        }
                    }
                }
            }
            Request::SyncRead { addr, len, ids } => {
                for id in ids {
                    if let Some(data) = self.servos.get(id).and_then(|s| s.read(*addr, *len))
                        && self.answers(*id)
                    {
                        replies.push(self.status(*id, data));
                    }
                }
            }
            Request::SyncWrite { addr, blocks, .. } => {
                for (id, data) in blocks {
                    let Some(s) = self.servos.get_mut(id) else {
                        continue;
                    };
                    s.write(*addr, data);
                    let new_id = s.id();
                    if new_id != *id {
                        self.rekey(*id, new_id);
                    }
                }
            }
        }
        replies
    }

    fn rekey(&mut self, old: u8, new: u8) {
        if self.servos.contains_key(&new) {
            // Two servos on one id: the real bus would garble; keep the old key so both live.
            if let Some(s) = self.servos.get_mut(&old) {
                s.set(&reg::ID, i32::from(old));
            }
            return;
        }
        if let Some(s) = self.servos.remove(&old) {
            self.servos.insert(new, s);
        }
    }
}

/// A shared handle on a virtual bus: the transports serve it, test scripts move its joints.
pub type SharedBus = Arc<Mutex<VirtualBus>>;

/// Locks a shared bus (a poisoned lock still holds a consistent register file).
pub fn lock(bus: &SharedBus) -> MutexGuard<'_, VirtualBus> {
    bus.lock().unwrap_or_else(|p| p.into_inner())
}

/// An in-memory transport straight into a virtual bus: no serial port, no threads. Each
/// exchange advances emulated time by `step_s` so that motion happens as requests go by.
pub struct MemoryTransport {
    bus: SharedBus,
    inbox: VecDeque<u8>,
    /// Emulated seconds added on every write (default: 1 ms, about one exchange at 1 Mbaud).
    pub step_s: f64,
}

impl MemoryTransport {
    /// A transport to `bus`.
    pub fn new(bus: SharedBus) -> Self {
        Self {
            bus,
            inbox: VecDeque::new(),
            step_s: 1e-3,
        }
    }
}

impl Transport for MemoryTransport {
    fn name(&self) -> &str {
        "memory"
    }

    fn write_all(&mut self, bytes: &[u8]) -> Result<()> {
        let mut bus = lock(&self.bus);
        if bus.faults.vanished {
            return Err(HwError::PortVanished {
                port: "memory".into(),
                detail: "the virtual bus was unplugged".into(),
            });
        }
        bus.advance(self.step_s);
        let reply = bus.feed(bytes);
        self.inbox.extend(reply);
        Ok(())
    }

    fn read(&mut self, buf: &mut [u8], _timeout: Duration) -> Result<usize> {
        if lock(&self.bus).faults.vanished {
            return Err(HwError::PortVanished {
                port: "memory".into(),
                detail: "the virtual bus was unplugged".into(),
            });
        }
        let n = buf.len().min(self.inbox.len());
        for (b, x) in buf.iter_mut().zip(self.inbox.drain(..n)) {
            *b = x;
        }
        Ok(n)
    }

    fn clear_input(&mut self) -> Result<()> {
        self.inbox.clear();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sync_read_replies_in_list_order_and_skips_missing_ids() {
        let mut bus = VirtualBus::new(&[1, 2, 3]).unwrap();
        let r = bus.handle(&Request::SyncRead {
            addr: 3,
            len: 2,
            ids: vec![3, 9, 1],
        });
        let ids: Vec<u8> = r.iter().map(|s| s.id).collect();
        assert_eq!(ids, vec![3, 1]);
        assert!(r.iter().all(|s| s.data == vec![0x09, 0x03]));
    }

    #[test]
    fn broadcast_write_is_silent_and_id_change_rekeys() {
        let mut bus = VirtualBus::new(&[1, 2]).unwrap();
        assert!(
            bus.handle(&Request::Write {
                id: BROADCAST_ID,
                addr: 41,
                data: vec![7]
            })
            .is_empty()
        );
        assert_eq!(bus.servo(2).unwrap().get(&reg::ACCELERATION), 7);
        let r = bus.handle(&Request::Write {
            id: 2,
            addr: reg::ID.address,
            data: vec![9],
        });
        assert_eq!(r[0].id, 9);
        assert_eq!(bus.ids(), vec![1, 9]);
        assert!(VirtualBus::new(&[1, 1]).is_err());
        assert!(VirtualBus::new(&[253]).is_err());
    }
}
