//! TensorBoard scalar event files, written directly in the TFRecord + `Event` protobuf format.
//!
//! Written here rather than with `tensorboard-rs` (whose writer panics on any I/O error and
//! names files by the second and process id, so two writers of one process in the same second
//! overwrite each other) or `tboard` (which needs `protoc` at build time). Scalars only; the
//! test suite reads the files back with TensorBoard's own Python reader.
//!
//! Record framing (TFRecord): `u64 len`, `u32 masked_crc32c(len)`, `data`,
//! `u32 masked_crc32c(data)`, all little-endian; `data` is a serialised `tensorflow.Event`.

use crate::runlog::Keep;
use origami_core::error::{OrigamiError, Result};
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// The file name every run uses inside its `tb/` folder (TensorBoard looks for "tfevents").
pub const EVENT_FILE: &str = "events.out.tfevents.origami-rl";

fn crc32c(data: &[u8]) -> u32 {
    // Bitwise CRC-32C (Castagnoli, reflected polynomial 0x82F63B78): event records are small.
    let mut crc = !0u32;
    for &b in data {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 == 1 {
                (crc >> 1) ^ 0x82F6_3B78
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

fn masked_crc(data: &[u8]) -> u32 {
    let c = crc32c(data);
    (c.rotate_right(15)).wrapping_add(0xa282_ead8)
}

fn varint(mut v: u64, out: &mut Vec<u8>) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn bytes_field(field: u32, payload: &[u8], out: &mut Vec<u8>) {
    varint(u64::from(field << 3 | 2), out);
    varint(payload.len() as u64, out);
    out.extend_from_slice(payload);
}

/// A serialised `Event` with wall time, step and either a file version or one scalar.
fn event(
    wall_time_s: f64,
    step: i64,
    file_version: Option<&str>,
    scalar: Option<(&str, f32)>,
) -> Vec<u8> {
    let mut e = Vec::new();
    e.push(0x09); // field 1, 64-bit: wall_time
    e.extend_from_slice(&wall_time_s.to_le_bytes());
    e.push(0x10); // field 2, varint: step
    varint(step as u64, &mut e);
    if let Some(v) = file_version {
        bytes_field(3, v.as_bytes(), &mut e);
    }
    if let Some((tag, value)) = scalar {
        let mut val = Vec::new();
        bytes_field(1, tag.as_bytes(), &mut val); // Summary.Value.tag
        val.push(0x15); // field 2, 32-bit: simple_value
        val.extend_from_slice(&value.to_le_bytes());
        let mut summary = Vec::new();
        bytes_field(1, &val, &mut summary); // Summary.value
        bytes_field(5, &summary, &mut e); // Event.summary
    }
    e
}

fn record(data: &[u8]) -> Vec<u8> {
    let len = (data.len() as u64).to_le_bytes();
    let mut r = Vec::with_capacity(data.len() + 16);
    r.extend_from_slice(&len);
    r.extend_from_slice(&masked_crc(&len).to_le_bytes());
    r.extend_from_slice(data);
    r.extend_from_slice(&masked_crc(data).to_le_bytes());
    r
}

/// The records of an event file as (step, raw record bytes); stops at a torn last record (a
/// run killed mid-write) and fails on a corrupt one.
pub(crate) fn read_records(path: &Path) -> Result<Vec<(i64, Vec<u8>)>> {
    let bytes = origami_core::fsutil::read_input(path)?;
    let bad = |msg: &str| OrigamiError::bad_file(path, None, msg.to_owned());
    let mut out = Vec::new();
    let mut i = 0;
    while i + 12 <= bytes.len() {
        let len_bytes = &bytes[i..i + 8];
        let len_crc = u32::from_le_bytes(bytes[i + 8..i + 12].try_into().expect("4 bytes"));
        // The length's own checksum: a corrupt length is refused before it sizes a slice.
        if len_crc != masked_crc(len_bytes) {
            return Err(bad("corrupt TensorBoard record (length checksum)"));
        }
        let len = u64::from_le_bytes(len_bytes.try_into().expect("8 bytes"));
        let Some(end) = usize::try_from(len)
            .ok()
            .and_then(|l| l.checked_add(i + 16))
            .filter(|&end| end <= bytes.len())
        else {
            break;
        };
        let data = &bytes[i + 12..end - 4];
        let crc = u32::from_le_bytes(bytes[end - 4..end].try_into().expect("4 bytes"));
        if crc != masked_crc(data) {
            return Err(bad("corrupt TensorBoard record (checksum)"));
        }
        out.push((
            event_step(data).ok_or_else(|| bad("event without a step"))?,
            bytes[i..end].to_vec(),
        ));
        i = end;
    }
    Ok(out)
}

/// The step of a serialised `Event` (field 2).
fn event_step(data: &[u8]) -> Option<i64> {
    let mut i = 0;
    let read_varint = |i: &mut usize| -> Option<u64> {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let b = *data.get(*i)?;
            *i += 1;
            v |= u64::from(b & 0x7f) << shift;
            if b & 0x80 == 0 {
                return Some(v);
            }
        }
        None
    };
    while i < data.len() {
        let key = read_varint(&mut i)?;
        match (key >> 3, key & 7) {
            (2, 0) => return read_varint(&mut i).map(|v| v as i64),
            (_, 0) => {
                read_varint(&mut i)?;
            }
            (_, 1) => i += 8,
            (_, 5) => i += 4,
            (_, 2) => {
                let n = usize::try_from(read_varint(&mut i)?).ok()?;
                i = i.checked_add(n)?;
            }
            _ => return None,
        }
    }
    None
}

/// Appends scalar events to a run's event file.
pub struct EventWriter {
    path: PathBuf,
    out: BufWriter<File>,
    records: u64,
}

impl EventWriter {
    /// Opens `dir/EVENT_FILE` with the records `keep` names of an existing one (dropping the
    /// events a run stopped after its last checkpoint wrote, so that a resumed run writes one
    /// unbroken curve), or afresh with a file-version event.
    pub fn open(dir: &Path, keep: Keep) -> Result<Self> {
        Self::create(dir, Self::kept_records(dir, keep)?)
    }

    /// The records [`open`](Self::open) keeps of an existing event file, read and checked
    /// without writing anything.
    pub fn kept_records(dir: &Path, keep: Keep) -> Result<Vec<Vec<u8>>> {
        let path = dir.join(EVENT_FILE);
        if keep == Keep::Nothing || !path.exists() {
            return Ok(Vec::new());
        }
        Ok(read_records(&path)?
            .into_iter()
            .enumerate()
            .filter(|(i, (s, _))| keep.keeps(*i as u64, u64::try_from(*s).ok()))
            .map(|(_, (_, r))| r)
            .collect())
    }

    /// Writes `dir/EVENT_FILE` anew with `kept` (from [`kept_records`](Self::kept_records); a
    /// file-version event when empty) and opens it for appending.
    pub fn create(dir: &Path, kept: Vec<Vec<u8>>) -> Result<Self> {
        std::fs::create_dir_all(dir).map_err(|e| OrigamiError::io(dir, e))?;
        let path = dir.join(EVENT_FILE);
        let kept = if kept.is_empty() {
            vec![record(&event(now_s(), 0, Some("brain.Event:2"), None))]
        } else {
            kept
        };
        origami_core::fsutil::write_atomic(&path, &kept.concat())?;
        let file = OpenOptions::new()
            .append(true)
            .open(&path)
            .map_err(|e| OrigamiError::io(&path, e))?;
        Ok(Self {
            path,
            out: BufWriter::new(file),
            records: kept.len() as u64,
        })
    }

    /// Records the file holds, written or buffered (the file-version event counted).
    pub fn records(&self) -> u64 {
        self.records
    }

    fn write(&mut self, data: &[u8]) -> Result<()> {
        self.out
            .write_all(&record(data))
            .map_err(|e| OrigamiError::io(&self.path, e))?;
        self.records += 1;
        Ok(())
    }

    /// Adds one scalar at an environment step.
    pub fn scalar(&mut self, tag: &str, value: f64, step: u64) -> Result<()> {
        self.write(&event(
            now_s(),
            step as i64,
            None,
            Some((tag, value as f32)),
        ))
    }

    /// Writes buffered events to disk.
    pub fn flush(&mut self) -> Result<()> {
        self.out
            .flush()
            .map_err(|e| OrigamiError::io(&self.path, e))
    }
}

fn now_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32c_matches_the_standard_check_value() {
        // The CRC-32C check value of "123456789" (RFC 3720, appendix B.4).
        assert_eq!(crc32c(b"123456789"), 0xE306_9283);
    }

    #[test]
    fn resume_drops_events_past_the_checkpoint_and_keeps_a_torn_file_readable() {
        let dir = tempfile::tempdir().unwrap();
        let mut w = EventWriter::open(dir.path(), Keep::Nothing).unwrap();
        for s in [10u64, 20, 30, 40] {
            w.scalar("a/b", s as f64, s).unwrap();
        }
        w.flush().unwrap();
        drop(w);
        let path = dir.path().join(EVENT_FILE);
        // A torn last record, as a kill mid-write leaves it.
        let mut bytes = std::fs::read(&path).unwrap();
        bytes.extend_from_slice(&[7, 0, 0]);
        std::fs::write(&path, bytes).unwrap();
        let mut w = EventWriter::open(dir.path(), Keep::UpToStep(20)).unwrap();
        w.scalar("a/b", 25.0, 25).unwrap();
        w.flush().unwrap();
        let steps: Vec<i64> = read_records(&path).unwrap().iter().map(|r| r.0).collect();
        assert_eq!(steps, [0, 10, 20, 25]);
    }

    #[test]
    fn resume_by_count_keeps_the_records_the_checkpoint_saw() {
        let dir = tempfile::tempdir().unwrap();
        let mut w = EventWriter::open(dir.path(), Keep::Nothing).unwrap();
        w.scalar("eval/success_rate", 0.1, 10).unwrap();
        w.scalar("eval/success_rate", 0.2, 20).unwrap();
        let saved = w.records();
        assert_eq!(saved, 3, "the file-version event and two scalars");
        // The final evaluation at the checkpoint's own step, logged after the checkpoint.
        w.scalar("eval/success_rate", 0.3, 20).unwrap();
        w.flush().unwrap();
        drop(w);
        let path = dir.path().join(EVENT_FILE);
        let w = EventWriter::open(dir.path(), Keep::First(saved)).unwrap();
        assert_eq!(w.records(), 3);
        let steps: Vec<i64> = read_records(&path).unwrap().iter().map(|r| r.0).collect();
        assert_eq!(steps, [0, 10, 20]);
        drop(w);
        // Fresh: the file-version event alone.
        let w = EventWriter::open(dir.path(), Keep::Nothing).unwrap();
        assert_eq!(w.records(), 1);
        assert_eq!(read_records(&path).unwrap().len(), 1);
    }

    #[test]
    fn a_corrupt_length_is_refused_before_anything_is_rewritten() {
        let dir = tempfile::tempdir().unwrap();
        let mut w = EventWriter::open(dir.path(), Keep::Nothing).unwrap();
        w.scalar("a/b", 1.0, 10).unwrap();
        w.flush().unwrap();
        drop(w);
        let path = dir.path().join(EVENT_FILE);
        let good = std::fs::read(&path).unwrap();
        // A length of 2^64 - 12 on the last record: wrapping arithmetic would slice backwards.
        let first = 16 + u64::from_le_bytes(good[..8].try_into().unwrap()) as usize;
        let mut bad = good.clone();
        bad[first..first + 8].copy_from_slice(&(u64::MAX - 11).to_le_bytes());
        std::fs::write(&path, &bad).unwrap();
        let e = EventWriter::open(dir.path(), Keep::UpToStep(10))
            .err()
            .unwrap();
        assert!(
            e.is_bad_input() && e.to_string().contains("length checksum"),
            "{e}"
        );
        assert_eq!(
            std::fs::read(&path).unwrap(),
            bad,
            "the refused file is left as it was"
        );
        // The same length with its own checksum right reads as a torn last record.
        let len = (u64::MAX - 11).to_le_bytes();
        bad[first + 8..first + 12].copy_from_slice(&masked_crc(&len).to_le_bytes());
        std::fs::write(&path, &bad).unwrap();
        let steps: Vec<i64> = read_records(&path).unwrap().iter().map(|r| r.0).collect();
        assert_eq!(steps, [0]);
        // A real record cut short in its data, as a kill mid-write leaves it: torn, not corrupt.
        std::fs::write(&path, &good[..good.len() - 3]).unwrap();
        let steps: Vec<i64> = read_records(&path).unwrap().iter().map(|r| r.0).collect();
        assert_eq!(steps, [0]);
    }
}
