//! The live keypoint stream of FORMATS.md §1: one JSON object per line,
//! `{"t": 12.034, "points": [[x, y, z], null, ...]}`, N entries in the model's keypoint order,
//! metres in the camera frame, `null` where a point is not visible. [`parse_frame`] is the one
//! parser (real trackers and the dry run's simulated one alike); a [`KeypointFeed`] hands the
//! deploy loop lines: [`ReaderFeed`] from stdin or a Unix socket, the dry run from the
//! simulator.

use std::io::BufRead;
use std::sync::mpsc;
use std::time::Duration;

/// One parsed frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// The tracker's timestamp, s.
    pub t_s: f64,
    /// Points, camera frame, m (NaN where invisible).
    pub points: Vec<[f64; 3]>,
    /// Visibility.
    pub visible: Vec<bool>,
}

/// Why a line is not a usable frame.
#[derive(Clone, Debug, PartialEq)]
pub enum FrameError {
    /// A glitch of one frame (a NaN or infinite coordinate): skipped and reported, the arm
    /// holds its goal.
    Skip(String),
    /// The stream is not what the model needs (not JSON, wrong count, wrong shape): the run
    /// stops.
    Fatal(String),
}

/// Watches the tracker's clock, the frames' `t` (FORMATS.md §1: the tracker's timestamp of the
/// frame, seconds): each frame must be later than the one before it. A repeated or backwards
/// `t` is a stale frame (the tracker sent an old frame again), and a `t` that has not advanced
/// for the frame timeout is a frozen tracker, however many lines it still writes.
#[derive(Clone, Debug, Default)]
pub struct FrameClock {
    /// The latest `t` seen, s.
    last_t_s: Option<f64>,
    /// Loop time when `t` last advanced, s.
    advanced_at_s: f64,
}

/// What [`FrameClock::check`] makes of a frame's `t`.
#[derive(Clone, Debug, PartialEq)]
pub enum FrameTime {
    /// Later than every frame before: a new frame.
    Fresh,
    /// Repeated or backwards: skip the frame (the message says which).
    Stale(String),
    /// Stale, and `t` has not advanced for longer than the timeout: as if no frame came.
    Frozen(String),
}

impl FrameClock {
    /// Checks the `t_s` of a frame that arrived at loop time `now_s`, with `timeout_s` the
    /// longest the tracker's clock may stand still; a fresh `t` is remembered.
    pub fn check(&mut self, t_s: f64, now_s: f64, timeout_s: f64) -> FrameTime {
        let Some(last) = self.last_t_s else {
            self.last_t_s = Some(t_s);
            self.advanced_at_s = now_s;
            return FrameTime::Fresh;
        };
        if t_s > last {
            self.last_t_s = Some(t_s);
            self.advanced_at_s = now_s;
            return FrameTime::Fresh;
        }
        let still = now_s - self.advanced_at_s;
        if still > timeout_s {
            return FrameTime::Frozen(format!(
                "frame time t has not advanced past {last} s for {still:.2} s (frame timeout {timeout_s} s): the tracker is frozen"
            ));
        }
        let how = if t_s == last {
            "repeats"
        } else {
            "goes back from"
        };
        FrameTime::Stale(format!(
            "stale frame: t = {t_s} s {how} the last frame's {last} s"
        ))
    }
}

/// What a feed has for the loop.
#[derive(Clone, Debug, PartialEq)]
pub enum FeedItem {
    /// The newest line (older unread lines are dropped: the loop wants the present).
    Line {
        /// The line.
        text: String,
        /// Lines dropped unread before it.
        dropped: usize,
    },
    /// Nothing new yet.
    Pending,
    /// The stream ended.
    End,
}

/// A source of keypoint lines.
pub trait KeypointFeed {
    /// Waits at most `wait` for a line.
    fn next(&mut self, wait: Duration) -> Result<FeedItem, String>;

    /// Extra per-step facts for the log (the dry run's simulated truth); None for real feeds.
    fn annotate(&self) -> Option<serde_json::Value> {
        None
    }
}

/// Parses one line of the stream for a model of `n` keypoints.
pub fn parse_frame(line: &str, n: usize) -> Result<Frame, FrameError> {
    let v: serde_json::Value = match serde_json::from_str(line) {
        Ok(v) => v,
        // Python's json.dumps writes NaN and Infinity as bare words, which are not JSON.
        Err(_) if ["NaN", "Infinity"].iter().any(|w| line.contains(w)) => {
            return Err(FrameError::Skip(
                "non-finite coordinate (NaN or Infinity) in the frame".into(),
            ));
        }
        Err(e) => return Err(FrameError::Fatal(format!("not a JSON object: {e}"))),
    };
    let fatal = |m: String| Err(FrameError::Fatal(m));
    let Some(obj) = v.as_object() else {
        return fatal("not a JSON object".into());
    };
    let t_s = match obj.get("t").map(|t| t.as_f64()) {
        Some(Some(t)) if t.is_finite() => t,
        Some(_) => return fatal("key \"t\" is not a number".into()),
        None => return fatal("key \"t\" missing".into()),
    };
    let Some(pts) = obj.get("points").and_then(|p| p.as_array()) else {
        return fatal("key \"points\" missing or not a list".into());
    };
    if pts.len() != n {
        return fatal(format!(
            "key \"points\" has {} entries, the model has {n} keypoints",
            pts.len()
        ));
    }
    let mut points = vec![[f64::NAN; 3]; n];
    let mut visible = vec![false; n];
    for (i, p) in pts.iter().enumerate() {
        if p.is_null() {
            continue;
        }
        let xyz: Option<Vec<f64>> = p
            .as_array()
            .filter(|a| a.len() == 3)
            .and_then(|a| a.iter().map(|c| c.as_f64()).collect());
        let Some(xyz) = xyz else {
            return fatal(format!("point {i} is neither null nor [x, y, z]"));
        };
        if xyz.iter().any(|c| !c.is_finite()) {
            return Err(FrameError::Skip(format!("point {i} is not finite")));
        }
        points[i] = [xyz[0], xyz[1], xyz[2]];
        visible[i] = true;
    }
    Ok(Frame {
        t_s,
        points,
        visible,
    })
}

/// Writes one frame as a line of the stream (no newline), `null` for invisible points.
pub fn format_frame(t_s: f64, points: &[[f64; 3]], visible: &[bool]) -> String {
    let pts: Vec<serde_json::Value> = points
        .iter()
        .zip(visible)
        .map(|(p, &v)| {
            if v {
                serde_json::json!(p)
            } else {
                serde_json::Value::Null
            }
        })
        .collect();
    serde_json::json!({"t": t_s, "points": pts}).to_string()
}

/// Lines from a reader (stdin, a Unix socket) read by a thread, so that the loop never blocks
/// on the tracker.
pub struct ReaderFeed {
    rx: mpsc::Receiver<Result<String, String>>,
    ended: bool,
}

impl ReaderFeed {
    /// Starts reading `reader` (named `what` in errors).
    pub fn new<R: BufRead + Send + 'static>(reader: R, what: String) -> Self {
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in reader.lines() {
                let item = line.map_err(|e| format!("{what}: {e}"));
                let stop = item.is_err();
                if tx.send(item).is_err() || stop {
                    break;
                }
            }
        });
        Self { rx, ended: false }
    }
}

impl KeypointFeed for ReaderFeed {
    fn next(&mut self, wait: Duration) -> Result<FeedItem, String> {
        if self.ended {
            return Ok(FeedItem::End);
        }
        let first = match self.rx.recv_timeout(wait) {
            Ok(item) => item?,
            Err(mpsc::RecvTimeoutError::Timeout) => return Ok(FeedItem::Pending),
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                self.ended = true;
                return Ok(FeedItem::End);
            }
        };
        let mut text = first;
        let mut dropped = 0;
        loop {
            match self.rx.try_recv() {
                Ok(item) => {
                    text = item?;
                    dropped += 1;
                }
                Err(mpsc::TryRecvError::Empty) => break,
                // The newest line is still served; End comes on the next call.
                Err(mpsc::TryRecvError::Disconnected) => {
                    self.ended = true;
                    break;
                }
            }
        }
        // Blank lines (keep-alives) carry no frame.
        if text.trim().is_empty() {
            return Ok(FeedItem::Pending);
        }
        Ok(FeedItem::Line { text, dropped })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_points_nulls_and_rejects_what_the_model_cannot_use() {
        let f = parse_frame(r#"{"t": 1.5, "points": [[0.1, 0.2, 0.3], null]}"#, 2).unwrap();
        assert_eq!(f.t_s, 1.5);
        assert_eq!(f.points[0], [0.1, 0.2, 0.3]);
        assert_eq!(f.visible, vec![true, false]);
        assert!(f.points[1][0].is_nan());
        let line = format_frame(1.5, &f.points, &f.visible);
        assert_eq!(parse_frame(&line, 2).unwrap().points[0], f.points[0]);
        let fatal = |l: &str| matches!(parse_frame(l, 2), Err(FrameError::Fatal(_)));
        assert!(fatal(r#"{"t": 1, "points": [null]}"#));
        assert!(fatal(r#"{"points": [null, null]}"#));
        assert!(fatal(r#"{"t": 1, "points": [[1, 2], null]}"#));
        assert!(fatal("not json"));
        assert!(matches!(
            parse_frame(r#"{"t": 1, "points": [[NaN, 0, 0], null]}"#, 2),
            Err(FrameError::Skip(_))
        ));
    }

    #[test]
    fn frame_time_must_advance() {
        let mut c = FrameClock::default();
        assert_eq!(c.check(10.0, 0.0, 1.0), FrameTime::Fresh);
        assert_eq!(c.check(10.05, 0.05, 1.0), FrameTime::Fresh);
        // A repeat and a step back are stale, and name both times.
        let FrameTime::Stale(m) = c.check(10.05, 0.1, 1.0) else {
            panic!("a repeated t is stale")
        };
        assert!(
            m.contains("t = 10.05 s repeats the last frame's 10.05 s"),
            "{m}"
        );
        let FrameTime::Stale(m) = c.check(9.0, 0.5, 1.0) else {
            panic!("a backwards t is stale")
        };
        assert!(m.contains("goes back from"), "{m}");
        // Still at 10.05 more than the timeout after it arrived: frozen.
        let FrameTime::Frozen(m) = c.check(10.05, 1.1, 1.0) else {
            panic!("a t that stands still past the timeout is a frozen tracker")
        };
        assert!(m.contains("not advanced past 10.05 s"), "{m}");
        // Moving on again is fresh, and restarts the timer.
        assert_eq!(c.check(10.1, 1.2, 1.0), FrameTime::Fresh);
        assert!(matches!(c.check(10.1, 2.0, 1.0), FrameTime::Stale(_)));
    }

    #[test]
    fn reader_feed_serves_the_newest_line_then_ends() {
        let text = "{\"a\": 1}\n{\"a\": 2}\n";
        let mut feed = ReaderFeed::new(std::io::Cursor::new(text), "test".into());
        std::thread::sleep(Duration::from_millis(50));
        match feed.next(Duration::from_secs(1)).unwrap() {
            FeedItem::Line { text, dropped } => {
                assert_eq!(text, "{\"a\": 2}");
                assert_eq!(dropped, 1);
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(feed.next(Duration::from_secs(1)).unwrap(), FeedItem::End);
    }
}
