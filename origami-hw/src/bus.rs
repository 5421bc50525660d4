//! Requests on the bus: one exchange at a time, with a deadline per attempt and a bounded
//! number of retries for transient failures (timeouts, bad checksums, cut or stray replies).
//! A port that vanished is never retried.

use crate::error::{HwError, Result};
use crate::protocol::registers::{self as reg, Register};
use crate::protocol::{Decoder, ErrorBits, Event, Request, Status};
use crate::transport::Transport;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// Timeouts and retries.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BusConfig {
    /// How long to wait for a reply, per attempt (a SYNC_READ gets this per servo).
    pub timeout: Duration,
    /// Extra attempts after a transient failure.
    pub retries: u32,
}

impl Default for BusConfig {
    fn default() -> Self {
        // 20 ms covers USB adapters' latency timers (16 ms on FTDI-style chips) at 1 Mbaud.
        Self {
            timeout: Duration::from_millis(20),
            retries: 2,
        }
    }
}

/// The driver's side of one bus.
pub struct Bus<T: Transport> {
    transport: T,
    config: BusConfig,
    decoder: Decoder,
    buf: Vec<u8>,
    last_error: BTreeMap<u8, ErrorBits>,
}

impl<T: Transport> Bus<T> {
    /// A bus over `transport`.
    pub fn new(transport: T, config: BusConfig) -> Self {
        Self {
            transport,
            config,
            decoder: Decoder::new(),
            buf: vec![0; 512],
            last_error: BTreeMap::new(),
        }
    }

    /// The settings.
    pub fn config(&self) -> BusConfig {
        self.config
    }

    /// Changes the settings.
    pub fn set_config(&mut self, config: BusConfig) {
        self.config = config;
    }

    /// The transport (e.g. to query the port).
    pub fn transport(&self) -> &T {
        &self.transport
    }

    /// Fault bits of the last status `id` sent (no fault when none came yet).
    pub fn last_error(&self, id: u8) -> ErrorBits {
        self.last_error.get(&id).copied().unwrap_or_default()
    }

    fn port(&self) -> String {
        self.transport.name().to_owned()
    }

    /// Waits for the status of servo `id` until `deadline`.
    fn receive(&mut self, id: u8, what: &str, deadline: Instant) -> Result<Status> {
        loop {
            while let Some(ev) = self.decoder.next_event() {
                match ev {
                    // Someone else's reply (a late one from an earlier timeout): not ours.
                    Event::Frame(f) if f.id != id => continue,
                    Event::Frame(f) => {
                        let st = Status::from_frame(f);
                        self.last_error.insert(id, st.error);
                        return Ok(st);
                    }
                    Event::BadChecksum {
                        id: got_id,
                        got,
                        expected,
                    } => {
                        return Err(HwError::Checksum {
                            id: got_id,
                            port: self.port(),
                            what: what.to_owned(),
                            got,
                            expected,
                        });
                    }
                }
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(match self.decoder.partial() {
                    Some(p) if p.id.is_none_or(|i| i == id) && p.got >= 2 => HwError::Truncated {
                        id,
                        port: self.port(),
                        what: what.to_owned(),
                        got: p.got,
                        expected: p.expected.unwrap_or(6),
                    },
                    _ => HwError::Timeout {
                        id,
                        port: self.port(),
                        what: what.to_owned(),
                        timeout: self.config.timeout,
                        attempts: 1,
                    },
                });
            }
            let n = self.transport.read(&mut self.buf, deadline - now)?;
            self.decoder.push(&self.buf[..n]);
        }
    }

    /// Sends `req` and collects one status from each of `ids` (in order), retrying the whole
    /// exchange on transient failures.
    fn exchange(&mut self, req: &Request, ids: &[u8], data_len: Option<u8>) -> Result<Vec<Status>> {
        let bytes = req.to_frame()?.encode();
        let what = req.describe();
        let attempts = self.config.retries + 1;
        let mut last = None;
        for _ in 0..attempts {
            self.decoder.clear();
            self.transport.clear_input()?;
            self.transport.write_all(&bytes)?;
            match self.collect(ids, &what, data_len) {
                Ok(r) => return Ok(r),
                Err(e) if e.is_transient() => last = Some(e),
                Err(e) => return Err(e),
            }
        }
        Err(match last.expect("at least one attempt") {
            HwError::Timeout {
                id,
                port,
                what,
                timeout,
                ..
            } => HwError::Timeout {
                id,
                port,
                what,
                timeout,
                attempts,
            },
            e => e,
        })
    }

    fn collect(&mut self, ids: &[u8], what: &str, data_len: Option<u8>) -> Result<Vec<Status>> {
        let mut out = Vec::with_capacity(ids.len());
        for &id in ids {
            let deadline = Instant::now() + self.config.timeout;
            let st = self.receive(id, what, deadline)?;
            if let Some(n) = data_len
                && st.data.len() != usize::from(n)
            {
                return Err(HwError::BadReply {
                    id,
                    port: self.port(),
                    what: what.to_owned(),
                    detail: format!("{} data bytes, expected {n}", st.data.len()),
                });
            }
            out.push(st);
        }
        Ok(out)
    }

    /// Sends a request that no servo answers (broadcasts, SYNC_WRITE).
    fn send_only(&mut self, req: &Request) -> Result<()> {
        let bytes = req.to_frame()?.encode();
        self.transport.write_all(&bytes)
    }

    /// PING: Ok with the servo's fault bits when it answers.
    pub fn ping(&mut self, id: u8) -> Result<ErrorBits> {
        Ok(self.exchange(&Request::Ping { id }, &[id], Some(0))?[0].error)
    }

    /// READ `len` bytes at `addr`.
    pub fn read(&mut self, id: u8, addr: u8, len: u8) -> Result<Vec<u8>> {
        let req = Request::Read { id, addr, len };
        Ok(self.exchange(&req, &[id], Some(len))?.remove(0).data)
    }

    /// Sends a request that a servo acknowledges with an empty status packet; to the broadcast
    /// id nobody answers, so it is only sent.
    fn send_acknowledged(&mut self, id: u8, req: &Request) -> Result<()> {
        if id == crate::protocol::BROADCAST_ID {
            return self.send_only(req);
        }
        self.exchange(req, &[id], Some(0)).map(drop)
    }

    /// WRITE `data` at `addr`; a broadcast id gets no reply.
    pub fn write(&mut self, id: u8, addr: u8, data: &[u8]) -> Result<()> {
        let req = Request::Write {
            id,
            addr,
            data: data.to_vec(),
        };
        self.send_acknowledged(id, &req)
    }

    /// REG_WRITE `data` at `addr` (applied by [`Bus::action`]).
    pub fn reg_write(&mut self, id: u8, addr: u8, data: &[u8]) -> Result<()> {
        let req = Request::RegWrite {
            id,
            addr,
            data: data.to_vec(),
        };
        self.send_acknowledged(id, &req)
    }

    /// ACTION: applies pending REG_WRITEs (broadcast: no reply).
    pub fn action(&mut self, id: u8) -> Result<()> {
        let req = Request::Action { id };
        if id == crate::protocol::BROADCAST_ID {
            return self.send_only(&req);
        }
        self.exchange(&req, &[id], Some(0)).map(drop)
    }

    /// SYNC_READ `len` bytes at `addr` from each of `ids`, in order.
    pub fn sync_read(&mut self, addr: u8, len: u8, ids: &[u8]) -> Result<Vec<Vec<u8>>> {
        let req = Request::SyncRead {
            addr,
            len,
            ids: ids.to_vec(),
        };
        Ok(self
            .exchange(&req, ids, Some(len))?
            .into_iter()
            .map(|s| s.data)
            .collect())
    }

    /// SYNC_WRITE one block per servo (every block `len` bytes long).
    pub fn sync_write(&mut self, addr: u8, len: u8, blocks: &[(u8, Vec<u8>)]) -> Result<()> {
        self.send_only(&Request::SyncWrite {
            addr,
            len,
            blocks: blocks.to_vec(),
        })
    }

    /// Ids in `ids` that answer a PING (one quick attempt each), with their model numbers.
    pub fn scan(&mut self, ids: impl IntoIterator<Item = u8>) -> Result<Vec<(u8, u16)>> {
        let saved = self.config;
        self.config.retries = 0;
        let mut found = Vec::new();
        let mut result = Ok(());
        for id in ids {
            match self.ping(id) {
                Ok(_) => match self.read_register(id, &reg::MODEL_NUMBER) {
                    Ok(m) => found.push((id, m as u16)),
                    Err(e) if e.is_transient() => {}
                    Err(e) => {
                        result = Err(e);
                        break;
                    }
                },
                Err(e) if e.is_transient() => {}
                Err(e) => {
                    result = Err(e);
                    break;
                }
            }
        }
        self.config = saved;
        result.map(|()| found)
    }

    /// Value of register `r` of servo `id`.
    pub fn read_register(&mut self, id: u8, r: &Register) -> Result<i32> {
        let bytes = self.read(id, r.address, r.size)?;
        r.decode(&bytes)
    }

    /// Writes `value` into register `r` of servo `id`.
    pub fn write_register(&mut self, id: u8, r: &Register, value: i32) -> Result<()> {
        let bytes = r.encode(value)?;
        self.write(id, r.address, &bytes)
    }

    /// Register `r` of every servo in `ids`, by SYNC_READ.
    pub fn sync_read_register(&mut self, r: &Register, ids: &[u8]) -> Result<Vec<i32>> {
        self.sync_read(r.address, r.size, ids)?
            .iter()
            .map(|b| r.decode(b))
            .collect()
    }

    /// Writes register `r` of several servos at once, by SYNC_WRITE.
    pub fn sync_write_register(&mut self, r: &Register, values: &[(u8, i32)]) -> Result<()> {
        let blocks = values
            .iter()
            .map(|&(id, v)| Ok((id, r.encode(v)?)))
            .collect::<Result<Vec<_>>>()?;
        self.sync_write(r.address, r.size, &blocks)
    }
}
