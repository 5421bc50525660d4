//! The one error type of origami-hw: every failure names the servo, the port or the file.

use std::path::PathBuf;
use std::time::Duration;

/// Errors of the bus, the arm and the tools around them.
#[derive(Debug, thiserror::Error)]
pub enum HwError {
    /// A servo sent nothing (or not all of its reply) before the deadline, after every retry.
    #[error(
        "servo {id} does not answer on {port} ({what}: no reply within {timeout:?}, {attempts} attempt(s))"
    )]
    Timeout {
        /// Bus id of the servo that was asked.
        id: u8,
        /// The port the request went out on.
        port: String,
        /// What was asked (instruction and address).
        what: String,
        /// The per-attempt deadline.
        timeout: Duration,
        /// How many times the request was sent.
        attempts: u32,
    },
    /// A reply arrived with a wrong checksum (after every retry).
    #[error(
        "servo {id} on {port}: bad checksum in the reply to {what} (got {got:#04x}, expected {expected:#04x})"
    )]
    Checksum {
        /// Bus id in the corrupted reply's header.
        id: u8,
        /// The port.
        port: String,
        /// What was asked.
        what: String,
        /// Checksum byte received.
        got: u8,
        /// Checksum computed over the frame.
        expected: u8,
    },
    /// A reply started but stopped short of its announced length (after every retry).
    #[error("servo {id} on {port}: truncated reply to {what} ({got} of {expected} bytes)")]
    Truncated {
        /// Bus id of the servo that was asked.
        id: u8,
        /// The port.
        port: String,
        /// What was asked.
        what: String,
        /// Bytes of the frame received.
        got: usize,
        /// Bytes the frame announced.
        expected: usize,
    },
    /// A reply that is a valid frame but not the one asked for (wrong id or length).
    #[error("servo {id} on {port}: unexpected reply to {what}: {detail}")]
    BadReply {
        /// Bus id of the servo that was asked.
        id: u8,
        /// The port.
        port: String,
        /// What was asked.
        what: String,
        /// What was wrong with it.
        detail: String,
    },
    /// The serial device went away (unplugged, emulator stopped) or cannot be used any more.
    #[error("serial port {port} vanished: {detail}")]
    PortVanished {
        /// The port.
        port: String,
        /// The operating system's words.
        detail: String,
    },
    /// The serial device could not be opened or configured.
    #[error("cannot open serial port {port}: {detail}")]
    Open {
        /// The port.
        port: String,
        /// Why.
        detail: String,
    },
    /// A servo reported a hardware fault in its status byte or Status register.
    #[error("servo {id} ({name}) reports {bits}")]
    ServoFault {
        /// Bus id.
        id: u8,
        /// Joint name where known.
        name: String,
        /// The fault bits in words.
        bits: crate::protocol::ErrorBits,
    },
    /// The safety layer stopped the arm (watchdog, temperature, voltage, interrupt).
    #[error("safety stop: {0}")]
    SafetyStop(String),
    /// Input that cannot be used as given (ids, values, calibration ranges, options).
    #[error("invalid input: {0}")]
    InvalidInput(String),
    /// The hardware is not what it should be or does not do what it was told: motors missing
    /// or of another model, a register that reads back something else than was written, a
    /// procedure that never ended. Not the user's input: exit status 1 of the command lines.
    #[error("{0}")]
    Hardware(String),
    /// A file could not be read, parsed or written.
    #[error("{}: {msg}", path.display())]
    BadFile {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        msg: String,
    },
    /// A procedure that failed part-way (`cause`) after changing the servos' settings, and
    /// whether writing back the ones it had changed worked.
    #[error("{cause}; {}", restored_words(.restored))]
    Aborted {
        /// What ended the procedure.
        cause: Box<HwError>,
        /// Ok when the settings from before were written and read back; else why not.
        restored: std::result::Result<(), String>,
    },
    /// An error of origami-core (calibration files, kinematics).
    #[error(transparent)]
    Core(#[from] origami_core::OrigamiError),
    /// Another operating-system error (pseudo-terminal set-up, links).
    #[error("{what}: {source}")]
    Os {
        /// What was being done.
        what: String,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
}

fn restored_words(restored: &std::result::Result<(), String>) -> String {
    match restored {
        Ok(()) => {
            "the offsets, limits and modes the arm had before were written back (torque left off)"
                .to_owned()
        }
        Err(e) => format!(
            "writing back the offsets and limits the arm had before failed too ({e}): the arm may be left uncalibrated; calibrate it again before use"
        ),
    }
}

impl HwError {
    /// True when the error is the user's input (exit status 2 of the command lines).
    pub fn is_bad_input(&self) -> bool {
        match self {
            Self::InvalidInput(_) | Self::BadFile { .. } => true,
            Self::Core(e) => e.is_bad_input(),
            Self::Aborted { cause, .. } => cause.is_bad_input(),
            _ => false,
        }
    }

    /// True for failures of one exchange that a retry may cure (noise on the line).
    pub fn is_transient(&self) -> bool {
        matches!(
            self,
            Self::Timeout { .. }
                | Self::Checksum { .. }
                | Self::Truncated { .. }
                | Self::BadReply { .. }
        )
    }

    /// The error that ended a procedure: the cause of [`HwError::Aborted`], else itself.
    pub fn root(&self) -> &HwError {
        match self {
            Self::Aborted { cause, .. } => cause.root(),
            e => e,
        }
    }

    /// Shorthand for [`HwError::InvalidInput`].
    pub fn invalid(msg: impl Into<String>) -> Self {
        Self::InvalidInput(msg.into())
    }

    /// Shorthand for [`HwError::Hardware`].
    pub fn hardware(msg: impl Into<String>) -> Self {
        Self::Hardware(msg.into())
    }

    /// Shorthand for [`HwError::Os`].
    pub fn os(what: impl Into<String>, source: std::io::Error) -> Self {
        Self::Os {
            what: what.into(),
            source,
        }
    }
}

/// Result alias used across origami-hw.
pub type Result<T, E = HwError> = std::result::Result<T, E>;
