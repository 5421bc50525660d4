//! The Feetech SCS/STS serial protocol: frames ([`packet`]), the streaming decoder
//! ([`decoder`]) and the STS3215 control table ([`registers`]).

pub mod decoder;
pub mod packet;
pub mod registers;

pub use decoder::{Decoder, Event, Partial};
pub use packet::{BROADCAST_ID, ErrorBits, Frame, Instruction, MAX_ID, Request, Status, checksum};
pub use registers::{Access, Area, Encoding, Register, Unit};
