//! Named f32 arrays in one binary file (checkpoint networks, optimiser moments, replay buffer).
//!
//! Layout: the 8 bytes `ORIGF32\x01`, a little-endian u64 `n`, `n` bytes of JSON
//! `[["name", length], ...]`, then every array's values as little-endian f32 in that order.

use origami_core::error::{OrigamiError, Result};
use std::collections::BTreeMap;
use std::io::{BufWriter, Write};
use std::path::Path;

const MAGIC: &[u8; 8] = b"ORIGF32\x01";

/// Named arrays, kept in name order so files are byte-identical for identical content.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Arrays {
    map: BTreeMap<String, Vec<f32>>,
}

impl Arrays {
    /// No arrays.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds (or replaces) one array.
    pub fn insert(&mut self, name: impl Into<String>, values: Vec<f32>) {
        self.map.insert(name.into(), values);
    }

    /// Adds a list of arrays as `prefix/0`, `prefix/1`, ...
    pub fn insert_list(&mut self, prefix: &str, values: &[Vec<f32>]) {
        for (i, v) in values.iter().enumerate() {
            self.insert(format!("{prefix}/{i}"), v.clone());
        }
    }

    /// Takes the array called `name` out; `path` names the file in the error.
    pub fn take(&mut self, name: &str, path: &Path) -> Result<Vec<f32>> {
        self.map
            .remove(name)
            .ok_or_else(|| OrigamiError::bad_file(path, Some(name), "array missing"))
    }

    /// Takes the array called `name` out when there is one.
    pub fn take_optional(&mut self, name: &str) -> Option<Vec<f32>> {
        self.map.remove(name)
    }

    /// Takes `prefix/0 ..` out, as many as there are.
    pub fn take_list(&mut self, prefix: &str) -> Vec<Vec<f32>> {
        let mut out = Vec::new();
        while let Some(v) = self.map.remove(&format!("{prefix}/{}", out.len())) {
            out.push(v);
        }
        out
    }

    /// Writes the file atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        let index: Vec<(&str, usize)> = self
            .map
            .iter()
            .map(|(k, v)| (k.as_str(), v.len()))
            .collect();
        let header = serde_json::to_vec(&index)
            .map_err(|e| OrigamiError::Numerical(format!("cannot serialise array index: {e}")))?;
        origami_core::fsutil::write_atomic_with(path, |f| {
            let mut w = BufWriter::new(f);
            w.write_all(MAGIC)?;
            w.write_all(&(header.len() as u64).to_le_bytes())?;
            w.write_all(&header)?;
            for v in self.map.values() {
                for x in v {
                    w.write_all(&x.to_le_bytes())?;
                }
            }
            w.flush()
        })
    }

    /// Reads a file written by [`write`](Self::write).
    pub fn read(path: &Path) -> Result<Self> {
        let bad = |msg: String| OrigamiError::bad_file(path, None, msg);
        let bytes = origami_core::fsutil::read_input(path)?;
        if bytes.len() < 16 || &bytes[..8] != MAGIC {
            return Err(bad("not an origami-rl array file".into()));
        }
        // Lengths come from the file: checked, so a corrupt one cannot wrap to a short slice.
        let n = usize::try_from(u64::from_le_bytes(
            bytes[8..16].try_into().expect("8 bytes"),
        ))
        .ok();
        let header = n
            .and_then(|n| bytes.get(16..16usize.checked_add(n)?))
            .ok_or_else(|| bad("truncated index".into()))?;
        let index: Vec<(String, usize)> =
            serde_json::from_slice(header).map_err(|e| bad(format!("bad index: {e}")))?;
        let mut pos = 16 + header.len();
        let mut map = BTreeMap::new();
        for (name, len) in index {
            let raw = len
                .checked_mul(4)
                .and_then(|b| pos.checked_add(b))
                .and_then(|end| bytes.get(pos..end))
                .ok_or_else(|| bad(format!("truncated array {name}")))?;
            let end = pos + raw.len();
            let v = raw
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
                .collect();
            map.insert(name, v);
            pos = end;
        }
        if pos != bytes.len() {
            return Err(bad(format!("{} trailing bytes", bytes.len() - pos)));
        }
        Ok(Self { map })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_truncation_is_detected() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.bin");
        let mut a = Arrays::new();
        a.insert("x", vec![1.0, -2.5, f32::MIN_POSITIVE]);
        a.insert_list("net", &[vec![3.0], vec![]]);
        a.write(&p).unwrap();
        let mut b = Arrays::read(&p).unwrap();
        assert_eq!(a, b);
        assert_eq!(b.take_list("net"), vec![vec![3.0], vec![]]);
        assert!(
            b.take("missing", &p)
                .unwrap_err()
                .to_string()
                .contains("missing")
        );
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() - 2]).unwrap();
        assert!(Arrays::read(&p).is_err());
    }

    /// Builds a file by hand: the magic, the index length, the index, then `data`.
    fn hand_made(index_len: u64, index: &[u8], data: &[u8]) -> Vec<u8> {
        let mut f = MAGIC.to_vec();
        f.extend_from_slice(&index_len.to_le_bytes());
        f.extend_from_slice(index);
        f.extend_from_slice(data);
        f
    }

    #[test]
    fn lengths_that_would_wrap_and_missing_files_are_bad_input() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.bin");
        // 2^62 floats: 4 * len wraps to 0 bytes on 64 bits, which must not read as empty.
        let index = br#"[["zz",4611686018427387904]]"#;
        std::fs::write(&p, hand_made(index.len() as u64, index, &[])).unwrap();
        let e = Arrays::read(&p).unwrap_err();
        assert!(
            e.is_bad_input() && e.to_string().contains("truncated array zz"),
            "{e}"
        );
        // An index length near 2^64 cannot wrap past the end of the file either.
        std::fs::write(&p, hand_made(u64::MAX - 8, index, &[])).unwrap();
        let e = Arrays::read(&p).unwrap_err();
        assert!(
            e.is_bad_input() && e.to_string().contains("truncated index"),
            "{e}"
        );
        // The well-formed file of one array reads back.
        let index = br#"[["x",1]]"#;
        std::fs::write(
            &p,
            hand_made(index.len() as u64, index, &2.5f32.to_le_bytes()),
        )
        .unwrap();
        assert_eq!(Arrays::read(&p).unwrap().take("x", &p).unwrap(), [2.5]);
        let e = Arrays::read(&dir.path().join("none.bin")).unwrap_err();
        assert!(
            e.is_bad_input() && e.to_string().contains("cannot read"),
            "{e}"
        );
    }
}
