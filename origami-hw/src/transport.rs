//! Byte transports under the bus: a serial port through the `serialport` crate (real adapters
//! and the emulator's pty alike), or memory (see [`crate::emulator::MemoryTransport`]).

use crate::error::{HwError, Result};
use std::io::{ErrorKind, Read, Write};
use std::time::Duration;

/// The baud rate of the SO-101 bus (STS3215 factory setting, code 0).
pub const DEFAULT_BAUD: u32 = 1_000_000;

/// Moves bytes to and from the servos.
pub trait Transport: Send {
    /// The port's name, for messages.
    fn name(&self) -> &str;
    /// Sends every byte.
    fn write_all(&mut self, bytes: &[u8]) -> Result<()>;
    /// Reads what has arrived into `buf`, waiting at most `timeout` for the first byte;
    /// Ok(0) when nothing came.
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize>;
    /// Drops bytes received and not yet read (stale replies before a retry).
    fn clear_input(&mut self) -> Result<()>;
}

/// A serial port.
pub struct SerialTransport {
    port: Box<dyn serialport::SerialPort>,
    name: String,
    timeout: Duration,
}

impl SerialTransport {
    /// Opens `path` at `baud`, 8N1, no flow control, exclusively.
    pub fn open(path: &str, baud: u32) -> Result<Self> {
        let timeout = Duration::from_millis(10);
        let port = serialport::new(path, baud)
            .timeout(timeout)
            .open()
            .map_err(|e| HwError::Open {
                port: path.to_owned(),
                detail: match e.kind {
                    serialport::ErrorKind::NoDevice => {
                        format!("{e} (is the arm plugged in and is this its port?)")
                    }
                    _ => e.to_string(),
                },
            })?;
        Ok(Self {
            port,
            name: path.to_owned(),
            timeout,
        })
    }

    /// The baud rate the driver reports for the open port.
    pub fn baud_rate(&self) -> Result<u32> {
        self.port
            .baud_rate()
            .map_err(|e| self.vanished(e.to_string()))
    }

    fn vanished(&self, detail: String) -> HwError {
        HwError::PortVanished {
            port: self.name.clone(),
            detail,
        }
    }
}

impl Transport for SerialTransport {
    fn name(&self) -> &str {
        &self.name
    }

    fn write_all(&mut self, bytes: &[u8]) -> Result<()> {
        self.port
            .write_all(bytes)
            .and_then(|()| self.port.flush())
            .map_err(|e| self.vanished(e.to_string()))
    }

    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize> {
        if timeout != self.timeout {
            self.port
                .set_timeout(timeout)
                .map_err(|e| self.vanished(e.to_string()))?;
            self.timeout = timeout;
        }
        match self.port.read(buf) {
            // Readable but nothing to read: the other side hung up.
            Ok(0) => Err(self.vanished("end of file".into())),
            Ok(n) => Ok(n),
            Err(e) if e.kind() == ErrorKind::TimedOut || e.kind() == ErrorKind::Interrupted => {
                Ok(0)
            }
            Err(e) => Err(self.vanished(e.to_string())),
        }
    }

    fn clear_input(&mut self) -> Result<()> {
        self.port
            .clear(serialport::ClearBuffer::Input)
            .map_err(|e| self.vanished(e.to_string()))
    }
}
