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
