//! A streaming frame decoder that resynchronises on garbage.
//!
//! Bytes arrive in arbitrary pieces; frames come out whole. Anything that cannot open a frame
//! (a byte other than the `FF FF` header, an id of 0xFF, a LEN outside 2..=246) is skipped one
//! byte at a time, and a frame whose checksum fails is reported and then skipped by one byte
//! only, because its "header" may have been two 0xFF bytes of garbage in front of a real frame.

use super::packet::{Frame, HEADER, MAX_LEN, checksum};

/// What the decoder found next in the stream.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Event {
    /// A whole frame with a good checksum.
    Frame(Frame),
    /// A frame-shaped run of bytes whose checksum does not match.
    BadChecksum {
        /// Id byte of the bad frame.
        id: u8,
        /// Checksum byte received.
        got: u8,
        /// Checksum computed.
        expected: u8,
    },
}

/// A frame begun but not finished: how far it got.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Partial {
    /// Id in the frame's header, when received.
    pub id: Option<u8>,
    /// Bytes received so far.
    pub got: usize,
    /// Bytes the frame announced, when LEN was received.
    pub expected: Option<usize>,
}

/// The decoder state: unconsumed bytes and a count of skipped ones.
#[derive(Clone, Debug, Default)]
pub struct Decoder {
    buf: Vec<u8>,
    start: usize,
    skipped: u64,
}

impl Decoder {
    /// An empty decoder.
    pub fn new() -> Self {
        Self::default()
    }

    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        // Compact before growing so a long-running stream keeps a bounded buffer.
        if self.start > 0 && self.start >= self.buf.len() / 2 {
            self.buf.drain(..self.start);
            self.start = 0;
        }
        self.buf.extend_from_slice(bytes);
    }

    /// Forgets every buffered byte (e.g. before a retry).
    pub fn clear(&mut self) {
        self.buf.clear();
        self.start = 0;
    }

    /// Bytes skipped as garbage since the decoder was made.
    pub fn skipped_bytes(&self) -> u64 {
        self.skipped
    }

    /// Bytes received and not yet consumed.
    pub fn buffered(&self) -> usize {
        self.buf.len() - self.start
    }

    fn skip(&mut self, n: usize) {
        self.start += n;
        self.skipped += n as u64;
    }

    /// The next frame or checksum failure, or None when more bytes are needed.
    pub fn next_event(&mut self) -> Option<Event> {
        loop {
            let b = &self.buf[self.start..];
            if b.is_empty() {
                return None;
            }
            if b[0] != HEADER[0] {
                let n = b.iter().position(|&x| x == HEADER[0]).unwrap_or(b.len());
                self.skip(n);
                continue;
            }
            if b.len() < 4 {
                // "FF x" with x != FF can never open a frame.
                if b.len() >= 2 && b[1] != HEADER[1] {
                    self.skip(1);
                    continue;
                }
                return None;
            }
            let (id, len) = (b[2], b[3]);
            if b[1] != HEADER[1] || id == 0xFF || !(2..=MAX_LEN).contains(&len) {
                self.skip(1);
                continue;
            }
            let total = 4 + usize::from(len);
            if b.len() < total {
                return None;
            }
            let expected = checksum(&b[2..total - 1]);
            let got = b[total - 1];
            if expected != got {
                self.skip(1);
                return Some(Event::BadChecksum { id, got, expected });
            }
            let frame = Frame {
                id,
                code: b[4],
                params: b[5..total - 1].to_vec(),
            };
            self.start += total;
            return Some(Event::Frame(frame));
        }
    }

    /// The frame begun at the front of the buffer, if any (what a timeout cut short).
    pub fn partial(&self) -> Option<Partial> {
        let b = &self.buf[self.start..];
        if b.is_empty() || b[0] != HEADER[0] {
            return None;
        }
        Some(Partial {
            id: b.get(2).copied(),
            got: b.len(),
            expected: b.get(3).map(|&l| 4 + usize::from(l)),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::packet::Request;

    fn frames(events: impl IntoIterator<Item = Event>) -> Vec<Frame> {
        events
            .into_iter()
            .filter_map(|e| match e {
                Event::Frame(f) => Some(f),
                Event::BadChecksum { .. } => None,
            })
            .collect()
    }

    fn drain(d: &mut Decoder) -> Vec<Event> {
        std::iter::from_fn(|| d.next_event()).collect()
    }

    #[test]
    fn frame_split_byte_by_byte() {
        let f = Request::Read {
            id: 1,
            addr: 56,
            len: 2,
        }
        .to_frame()
        .unwrap();
        let mut d = Decoder::new();
        let bytes = f.encode();
        for (i, b) in bytes.iter().enumerate() {
            d.push(&[*b]);
            let ev = d.next_event();
            if i + 1 < bytes.len() {
                assert_eq!(ev, None);
            } else {
                assert_eq!(ev, Some(Event::Frame(f.clone())));
            }
        }
        assert_eq!(d.skipped_bytes(), 0);
    }

    #[test]
    fn resyncs_after_a_corrupt_frame_and_extra_header_bytes() {
        let a = Request::Ping { id: 3 }.to_frame().unwrap();
        let mut bad = a.encode();
        *bad.last_mut().unwrap() ^= 0x55;
        let mut stream = vec![0x00, 0xFF, 0x12];
        stream.extend(&bad);
        stream.extend([0xFF, 0xFF, 0xFF]);
        stream.extend(a.encode());
        let mut d = Decoder::new();
        d.push(&stream);
        let ev = drain(&mut d);
        assert!(
            ev.iter()
                .any(|e| matches!(e, Event::BadChecksum { id: 3, .. }))
        );
        assert_eq!(frames(ev), vec![a]);
    }

    #[test]
    fn partial_reports_announced_length() {
        let f = Request::Read {
            id: 9,
            addr: 56,
            len: 2,
        }
        .to_frame()
        .unwrap();
        let mut d = Decoder::new();
        d.push(&f.encode()[..5]);
        assert_eq!(d.next_event(), None);
        let p = d.partial().unwrap();
        assert_eq!((p.id, p.got, p.expected), (Some(9), 5, Some(8)));
    }
}
