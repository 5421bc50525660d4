//! Frames of the Feetech SCS/STS protocol: `FF FF ID LEN X P1..PN CHK`, where `X` is the
//! instruction (requests) or the error byte (status replies), `LEN = N + 2` and
//! `CHK = ~(ID + LEN + X + sum P) & 0xFF`.

use crate::error::{HwError, Result};
use std::fmt;

/// The two header bytes that open every frame.
pub const HEADER: [u8; 2] = [0xFF, 0xFF];
/// Broadcast id: every servo acts, none replies (except to SYNC_READ, each in turn).
pub const BROADCAST_ID: u8 = 0xFE;
/// Highest id a servo can have.
pub const MAX_ID: u8 = 0xFC;
/// Longest frame on the bus, header to checksum, in bytes.
pub const MAX_FRAME_BYTES: usize = 250;
/// Largest LEN byte: the frame minus header, id and LEN itself.
pub const MAX_LEN: u8 = (MAX_FRAME_BYTES - 4) as u8;
/// Most parameter bytes one frame can carry.
pub const MAX_PARAMS: usize = MAX_LEN as usize - 2;

/// Instruction codes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Instruction {
    /// Is the servo there? (status reply without data)
    Ping,
    /// Read `len` bytes from `addr`.
    Read,
    /// Write bytes at `addr` now.
    Write,
    /// Write bytes at `addr` when ACTION comes.
    RegWrite,
    /// Apply pending REG_WRITEs.
    Action,
    /// Read the same block from several servos (each replies in list order).
    SyncRead,
    /// Write a block to several servos at once (no reply).
    SyncWrite,
}

impl Instruction {
    /// The code on the wire.
    pub fn code(self) -> u8 {
        match self {
            Self::Ping => 0x01,
            Self::Read => 0x02,
            Self::Write => 0x03,
            Self::RegWrite => 0x04,
            Self::Action => 0x05,
            Self::SyncRead => 0x82,
            Self::SyncWrite => 0x83,
        }
    }

    /// The instruction of a wire code, if it is one of the seven.
    pub fn from_code(code: u8) -> Option<Self> {
        Some(match code {
            0x01 => Self::Ping,
            0x02 => Self::Read,
            0x03 => Self::Write,
            0x04 => Self::RegWrite,
            0x05 => Self::Action,
            0x82 => Self::SyncRead,
            0x83 => Self::SyncWrite,
            _ => return None,
        })
    }
}

impl fmt::Display for Instruction {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = match self {
            Self::Ping => "PING",
            Self::Read => "READ",
            Self::Write => "WRITE",
            Self::RegWrite => "REG_WRITE",
            Self::Action => "ACTION",
            Self::SyncRead => "SYNC_READ",
            Self::SyncWrite => "SYNC_WRITE",
        };
        f.write_str(s)
    }
}

/// The fault bits of a status byte (also the servo's Status register, address 65).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct ErrorBits(pub u8);

impl ErrorBits {
    /// Supply voltage outside the Min/Max_Voltage_Limit.
    pub const VOLTAGE: u8 = 1;
    /// Magnetic encoder (angle sensor) fault.
    pub const ANGLE: u8 = 2;
    /// Temperature above Max_Temperature_Limit.
    pub const OVERHEAT: u8 = 4;
    /// Current above Protection_Current.
    pub const OVERCURRENT: u8 = 8;
    /// Load above the overload threshold for too long.
    pub const OVERLOAD: u8 = 32;

    /// True when no fault bit is set.
    pub fn is_ok(self) -> bool {
        self.0 == 0
    }

    /// True when `bit` (one of the constants) is set.
    pub fn has(self, bit: u8) -> bool {
        self.0 & bit != 0
    }
}

impl fmt::Display for ErrorBits {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.0 == 0 {
            return f.write_str("no fault");
        }
        let names = [
            (Self::VOLTAGE, "voltage"),
            (Self::ANGLE, "angle sensor"),
            (Self::OVERHEAT, "overheat"),
            (Self::OVERCURRENT, "over-current"),
            (Self::OVERLOAD, "overload"),
        ];
        let mut first = true;
        let known: u8 = names.iter().map(|(b, _)| b).sum();
        for (bit, name) in names {
            if self.0 & bit != 0 {
                write!(f, "{}{name}", if first { "" } else { ", " })?;
                first = false;
            }
        }
        if self.0 & !known != 0 {
            write!(
                f,
                "{}unknown bits {:#04x}",
                if first { "" } else { ", " },
                self.0 & !known
            )?;
        }
        write!(f, " fault (status {:#04x})", self.0)
    }
}

/// Checksum of a frame body (id, LEN, instruction or error, parameters).
pub fn checksum(body: &[u8]) -> u8 {
    !body.iter().fold(0u8, |a, &b| a.wrapping_add(b))
}

/// One frame, either direction: `id`, the byte after LEN (`code`), and the parameters.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Frame {
    /// Servo id (or broadcast).
    pub id: u8,
    /// Instruction code (requests) or error byte (status replies).
    pub code: u8,
    /// Parameter bytes.
    pub params: Vec<u8>,
}

impl Frame {
    /// A frame; fails when the parameters do not fit in one frame.
    pub fn new(id: u8, code: u8, params: Vec<u8>) -> Result<Self> {
        if params.len() > MAX_PARAMS {
            return Err(HwError::invalid(format!(
                "{} parameter bytes do not fit in one frame (at most {MAX_PARAMS})",
                params.len()
            )));
        }
        Ok(Self { id, code, params })
    }

    /// Appends the frame's bytes to `out`.
    pub fn encode_into(&self, out: &mut Vec<u8>) {
        let start = out.len();
        out.extend_from_slice(&HEADER);
        out.push(self.id);
        out.push((self.params.len() + 2) as u8);
        out.push(self.code);
        out.extend_from_slice(&self.params);
        let chk = checksum(&out[start + 2..]);
        out.push(chk);
    }

    /// The frame's bytes.
    pub fn encode(&self) -> Vec<u8> {
        let mut v = Vec::with_capacity(self.params.len() + 6);
        self.encode_into(&mut v);
        v
    }

    /// Length of the encoded frame in bytes.
    pub fn wire_len(&self) -> usize {
        self.params.len() + 6
    }
}

/// A request as the driver builds it and the emulator parses it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Request {
    /// PING `id`.
    Ping {
        /// Target.
        id: u8,
    },
    /// READ `len` bytes at `addr` of `id`.
    Read {
        /// Target.
        id: u8,
        /// First address.
        addr: u8,
        /// Byte count.
        len: u8,
    },
    /// WRITE `data` at `addr` of `id`.
    Write {
        /// Target (or broadcast).
        id: u8,
        /// First address.
        addr: u8,
        /// Bytes.
        data: Vec<u8>,
    },
    /// REG_WRITE `data` at `addr` of `id`, applied at ACTION.
    RegWrite {
        /// Target (or broadcast).
        id: u8,
        /// First address.
        addr: u8,
        /// Bytes.
        data: Vec<u8>,
    },
    /// ACTION (usually broadcast).
    Action {
        /// Target (or broadcast).
        id: u8,
    },
    /// SYNC_READ `len` bytes at `addr` from each of `ids`.
    SyncRead {
        /// First address.
        addr: u8,
        /// Byte count per servo.
        len: u8,
        /// Servos, in reply order.
        ids: Vec<u8>,
    },
    /// SYNC_WRITE `len` bytes at `addr`, one block per servo.
    SyncWrite {
        /// First address.
        addr: u8,
        /// Byte count per servo.
        len: u8,
        /// (id, bytes) pairs; every block has `len` bytes.
        blocks: Vec<(u8, Vec<u8>)>,
    },
}

impl Request {
    /// The instruction.
    pub fn instruction(&self) -> Instruction {
        match self {
            Self::Ping { .. } => Instruction::Ping,
            Self::Read { .. } => Instruction::Read,
            Self::Write { .. } => Instruction::Write,
            Self::RegWrite { .. } => Instruction::RegWrite,
            Self::Action { .. } => Instruction::Action,
            Self::SyncRead { .. } => Instruction::SyncRead,
            Self::SyncWrite { .. } => Instruction::SyncWrite,
        }
    }

    /// The id in the frame header.
    pub fn id(&self) -> u8 {
        match self {
            Self::Ping { id }
            | Self::Read { id, .. }
            | Self::Write { id, .. }
            | Self::RegWrite { id, .. }
            | Self::Action { id } => *id,
            Self::SyncRead { .. } | Self::SyncWrite { .. } => BROADCAST_ID,
        }
    }

    /// The frame of the request; fails on ids out of range, empty data or frames too long.
    pub fn to_frame(&self) -> Result<Frame> {
        let check_id = |id: u8, broadcast_ok: bool| {
            if id <= MAX_ID || (broadcast_ok && id == BROADCAST_ID) {
                Ok(())
            } else {
                Err(HwError::invalid(format!(
                    "servo id {id} is out of range (0..={MAX_ID}{})",
                    if broadcast_ok {
                        " or broadcast 254"
                    } else {
                        ""
                    }
                )))
            }
        };
        let params = match self {
            Self::Ping { id } => {
                check_id(*id, false)?;
                vec![]
            }
            Self::Read { id, addr, len } => {
                check_id(*id, false)?;
                if *len == 0 {
                    return Err(HwError::invalid("READ of 0 bytes"));
                }
                vec![*addr, *len]
            }
            Self::Write { id, addr, data } | Self::RegWrite { id, addr, data } => {
                check_id(*id, true)?;
                if data.is_empty() {
                    return Err(HwError::invalid("WRITE of 0 bytes"));
                }
                let mut p = vec![*addr];
                p.extend_from_slice(data);
                p
            }
            Self::Action { id } => {
                check_id(*id, true)?;
                vec![]
            }
            Self::SyncRead { addr, len, ids } => {
                if *len == 0 || ids.is_empty() {
                    return Err(HwError::invalid(
                        "SYNC_READ needs a length and at least one id",
                    ));
                }
                for &id in ids {
                    check_id(id, false)?;
                }
                let mut p = vec![*addr, *len];
                p.extend_from_slice(ids);
                p
            }
            Self::SyncWrite { addr, len, blocks } => {
                if *len == 0 || blocks.is_empty() {
                    return Err(HwError::invalid(
                        "SYNC_WRITE needs a length and at least one servo",
                    ));
                }
                let mut p = vec![*addr, *len];
                for (id, data) in blocks {
                    check_id(*id, false)?;
                    if data.len() != usize::from(*len) {
                        return Err(HwError::invalid(format!(
                            "SYNC_WRITE block for servo {id} has {} bytes, expected {len}",
                            data.len()
                        )));
                    }
                    p.push(*id);
                    p.extend_from_slice(data);
                }
                p
            }
        };
        Frame::new(self.id(), self.instruction().code(), params)
    }

    /// Parses a request frame (the emulator's side); None for unknown or malformed requests,
    /// which a servo ignores.
    pub fn from_frame(frame: &Frame) -> Option<Self> {
        let p = &frame.params;
        let id = frame.id;
        Some(match Instruction::from_code(frame.code)? {
            Instruction::Ping => Self::Ping { id },
            Instruction::Read => match p.as_slice() {
                [addr, len] if *len > 0 => Self::Read {
                    id,
                    addr: *addr,
                    len: *len,
                },
                _ => return None,
            },
            Instruction::Write | Instruction::RegWrite => {
                let (&addr, data) = p.split_first()?;
                if data.is_empty() {
                    return None;
                }
                let data = data.to_vec();
                if frame.code == Instruction::Write.code() {
                    Self::Write { id, addr, data }
                } else {
                    Self::RegWrite { id, addr, data }
                }
            }
            Instruction::Action => Self::Action { id },
            Instruction::SyncRead => {
                let [addr, len, ids @ ..] = p.as_slice() else {
                    return None;
                };
                if *len == 0 || ids.is_empty() {
                    return None;
                }
                Self::SyncRead {
                    addr: *addr,
                    len: *len,
                    ids: ids.to_vec(),
                }
            }
            Instruction::SyncWrite => {
                let [addr, len, rest @ ..] = p.as_slice() else {
                    return None;
                };
                let block = usize::from(*len) + 1;
                if *len == 0 || rest.is_empty() || rest.len() % block != 0 {
                    return None;
                }
                let blocks = rest
                    .chunks(block)
                    .map(|c| (c[0], c[1..].to_vec()))
                    .collect();
                Self::SyncWrite {
                    addr: *addr,
                    len: *len,
                    blocks,
                }
            }
        })
    }

    /// Short description for error messages ("READ 56 (2 bytes)").
    pub fn describe(&self) -> String {
        match self {
            Self::Ping { .. } | Self::Action { .. } => self.instruction().to_string(),
            Self::Read { addr, len, .. } | Self::SyncRead { addr, len, .. } => {
                format!("{} at {addr} ({len} bytes)", self.instruction())
            }
            Self::Write { addr, data, .. } | Self::RegWrite { addr, data, .. } => {
                format!("{} at {addr} ({} bytes)", self.instruction(), data.len())
            }
            Self::SyncWrite { addr, len, .. } => {
                format!("{} at {addr} ({len} bytes)", self.instruction())
            }
        }
    }
}

/// A status reply: which servo, its fault bits, and the data it returned.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Status {
    /// Replying servo.
    pub id: u8,
    /// Fault bits at the time of the reply.
    pub error: ErrorBits,
    /// Returned data (READ / SYNC_READ), empty otherwise.
    pub data: Vec<u8>,
}

impl Status {
    /// The frame of the reply.
    pub fn to_frame(&self) -> Result<Frame> {
        Frame::new(self.id, self.error.0, self.data.clone())
    }

    /// A status reply read from a frame.
    pub fn from_frame(frame: Frame) -> Self {
        Self {
            id: frame.id,
            error: ErrorBits(frame.code),
            data: frame.params,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ping_frame_matches_the_protocol_example() {
        // PING id 1: FF FF 01 02 01 ~(1+2+1) = 0xFB.
        let f = Request::Ping { id: 1 }.to_frame().unwrap();
        assert_eq!(f.encode(), vec![0xFF, 0xFF, 0x01, 0x02, 0x01, 0xFB]);
    }

    #[test]
    fn read_present_position_frame() {
        // READ id 1, addr 56, len 2: LEN 4, CHK = ~(1 + 4 + 2 + 56 + 2) = ~65.
        let f = Request::Read {
            id: 1,
            addr: 56,
            len: 2,
        }
        .to_frame()
        .unwrap();
        assert_eq!(f.encode(), vec![0xFF, 0xFF, 1, 4, 2, 56, 2, !65u8]);
    }

    #[test]
    fn every_request_round_trips_through_its_frame() {
        let reqs = vec![
            Request::Ping { id: 7 },
            Request::Read {
                id: 3,
                addr: 56,
                len: 8,
            },
            Request::Write {
                id: 254,
                addr: 40,
                data: vec![1],
            },
            Request::RegWrite {
                id: 2,
                addr: 42,
                data: vec![0x00, 0x08],
            },
            Request::Action { id: 254 },
            Request::SyncRead {
                addr: 56,
                len: 2,
                ids: vec![1, 2, 3, 4, 5, 6],
            },
            Request::SyncWrite {
                addr: 42,
                len: 2,
                blocks: vec![(1, vec![1, 2]), (6, vec![3, 4])],
            },
        ];
        for r in reqs {
            let f = r.to_frame().unwrap();
            assert_eq!(Request::from_frame(&f), Some(r.clone()), "{r:?}");
        }
    }

    #[test]
    fn bad_requests_are_refused() {
        assert!(Request::Ping { id: 253 }.to_frame().is_err());
        assert!(Request::Ping { id: BROADCAST_ID }.to_frame().is_err());
        assert!(
            Request::Read {
                id: 1,
                addr: 0,
                len: 0
            }
            .to_frame()
            .is_err()
        );
        assert!(
            Request::Write {
                id: 1,
                addr: 0,
                data: vec![]
            }
            .to_frame()
            .is_err()
        );
        assert!(
            Request::Write {
                id: 1,
                addr: 0,
                data: vec![0; 300]
            }
            .to_frame()
            .is_err()
        );
        let bad_block = Request::SyncWrite {
            addr: 42,
            len: 2,
            blocks: vec![(1, vec![0])],
        };
        assert!(bad_block.to_frame().is_err());
    }

    #[test]
    fn error_bits_in_words() {
        assert_eq!(ErrorBits(0).to_string(), "no fault");
        let s = ErrorBits(ErrorBits::OVERHEAT | ErrorBits::VOLTAGE).to_string();
        assert!(s.contains("voltage") && s.contains("overheat"), "{s}");
        assert!(ErrorBits(0x40).to_string().contains("unknown bits 0x40"));
    }
}
