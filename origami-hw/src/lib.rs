//! origami-hw: the LeRobot SO-101 arm on its Feetech STS bus.
//!
//! [`protocol`] (frames, decoder, control table) -> [`transport`] (serial port or in-memory)
//! -> [`bus`] (requests with timeouts and retries) -> [`arm`] (six motors in joint radians)
//! -> [`safety`] (limits, watchdog, safe stop). [`emulator`] is a virtual STS3215 bus served on
//! a pseudo-terminal, so tests and dry runs go through the same serial path as the real arm.

#![warn(missing_docs)]
pub mod arm;
pub mod bus;
pub mod calibrate;
pub mod emulator;
pub mod error;
pub mod hand_eye;
pub mod protocol;
pub mod safety;
pub mod signal;
pub mod transport;

pub use bus::{Bus, BusConfig};
pub use error::{HwError, Result};
pub use transport::{DEFAULT_BAUD, SerialTransport, Transport};
