//! Property tests of the streaming decoder (fixed seed): random and mutated byte streams never
//! panic it, frames round-trip whatever the chunking, and it resynchronises after garbage.

use origami_hw::protocol::{Decoder, Event, Frame};
use proptest::prelude::*;

fn config() -> ProptestConfig {
    ProptestConfig {
        cases: 256,
        rng_seed: proptest::test_runner::RngSeed::Fixed(20261213),
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

/// Frames without 0xFF in id or parameters, so that a header can only start at a real frame.
fn clean_frame() -> impl Strategy<Value = Frame> {
    (
        0u8..=0xFE,
        0u8..=0xFE,
        prop::collection::vec(0u8..=0xFE, 0..40),
    )
        .prop_map(|(id, code, params)| Frame::new(id, code, params).unwrap())
}

/// Any frame, 0xFF bytes included.
fn any_frame() -> impl Strategy<Value = Frame> {
    (
        0u8..=0xFE,
        any::<u8>(),
        prop::collection::vec(any::<u8>(), 0..60),
    )
        .prop_map(|(id, code, params)| Frame::new(id, code, params).unwrap())
}

/// Feeds `bytes` in pieces of the given sizes (cycled) and collects every event.
fn decode_chunked(bytes: &[u8], chunks: &[usize]) -> Vec<Event> {
    let mut d = Decoder::new();
    let mut out = Vec::new();
    let mut pos = 0;
    let mut k = 0;
    while pos < bytes.len() {
        let n = chunks[k % chunks.len()].max(1).min(bytes.len() - pos);
        d.push(&bytes[pos..pos + n]);
        pos += n;
        k += 1;
        while let Some(e) = d.next_event() {
            out.push(e);
        }
    }
    out
}

fn frames_of(ev: &[Event]) -> Vec<Frame> {
    ev.iter()
        .filter_map(|e| match e {
            Event::Frame(f) => Some(f.clone()),
            Event::BadChecksum { .. } => None,
        })
        .collect()
}

fn contains(hay: &[u8], needle: &[u8]) -> bool {
    hay.windows(needle.len()).any(|w| w == needle)
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn random_bytes_never_panic_and_frames_are_genuine(
        bytes in prop::collection::vec(any::<u8>(), 0..2000),
        chunks in prop::collection::vec(1usize..64, 1..8),
    ) {
        let ev = decode_chunked(&bytes, &chunks);
        // Every frame reported really is in the stream, checksum and all.
        for f in frames_of(&ev) {
            prop_assert!(contains(&bytes, &f.encode()));
        }
    }

    #[test]
    fn frames_round_trip_whatever_the_chunking(
        frames in prop::collection::vec(any_frame(), 1..20),
        chunks in prop::collection::vec(1usize..300, 1..8),
    ) {
        let bytes: Vec<u8> = frames.iter().flat_map(Frame::encode).collect();
        let ev = decode_chunked(&bytes, &chunks);
        prop_assert_eq!(frames_of(&ev), frames);
        prop_assert!(ev.iter().all(|e| matches!(e, Event::Frame(_))));
    }

    #[test]
    fn resyncs_after_garbage_between_frames(
        frames in prop::collection::vec(clean_frame(), 1..12),
        garbage in prop::collection::vec(prop::collection::vec(0u8..=0xFE, 0..50), 12),
        chunks in prop::collection::vec(1usize..64, 1..8),
    ) {
        // Garbage free of 0xFF cannot open a frame, so every real frame must come out, in order.
        let mut bytes = Vec::new();
        for (f, g) in frames.iter().zip(&garbage) {
            bytes.extend(g);
            bytes.extend(f.encode());
        }
        bytes.extend(&garbage[11]);
        prop_assert_eq!(frames_of(&decode_chunked(&bytes, &chunks)), frames);
    }

    #[test]
    fn mutated_streams_recover_once_clean_bytes_follow(
        frames in prop::collection::vec(clean_frame(), 1..10),
        tail in prop::collection::vec(clean_frame(), 1..10),
        mutations in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..10),
        chunks in prop::collection::vec(1usize..64, 1..8),
    ) {
        // Corrupt bytes of the first part (0xFF included, so false headers appear); after 250
        // clean filler bytes (longer than any frame a false header can announce) the tail's
        // frames must all come out, in order.
        let mut bytes: Vec<u8> = frames.iter().flat_map(Frame::encode).collect();
        for (i, v) in &mutations {
            let k = i.index(bytes.len());
            bytes[k] = *v;
        }
        bytes.extend(std::iter::repeat_n(0u8, 250));
        for f in &tail {
            bytes.extend(f.encode());
        }
        let ev = decode_chunked(&bytes, &chunks);
        for f in frames_of(&ev) {
            prop_assert!(contains(&bytes, &f.encode()));
        }
        let got = frames_of(&ev);
        prop_assert!(got.len() >= tail.len());
        prop_assert_eq!(&got[got.len() - tail.len()..], &tail[..]);
    }
}
