//! Keypoint tracks: T frames of N 3D points in the camera frame, with visibility.

use crate::error::{OrigamiError, Result};
use nalgebra::Point3;

/// T x N keypoint positions (metres, camera frame) with a visibility mask, frame-major.
///
/// Invisible entries carry whatever the source wrote (often NaN) and must not be read as
/// positions; every consumer checks [`Tracks::is_visible`] first.
#[derive(Clone, Debug, PartialEq)]
pub struct Tracks {
    num_frames: usize,
    num_points: usize,
    points: Vec<[f64; 3]>,
    visible: Vec<bool>,
    /// Optional per-frame timestamps in seconds.
    pub timestamps: Option<Vec<f64>>,
}

impl Tracks {
    /// Builds tracks from frame-major arrays (`points[t * N + i]`), checking shapes and that
    /// every visible point is finite.
    pub fn new(
        num_frames: usize,
        num_points: usize,
        points: Vec<[f64; 3]>,
        visible: Vec<bool>,
    ) -> Result<Self> {
        check_frame_major(
            num_frames,
            num_points,
            &points,
            &visible,
            ("points", "point"),
        )?;
        Ok(Self {
            num_frames,
            num_points,
            points,
            visible,
            timestamps: None,
        })
    }

    /// Number of frames T.
    pub fn num_frames(&self) -> usize {
        self.num_frames
    }

    /// Number of keypoints N.
    pub fn num_points(&self) -> usize {
        self.num_points
    }

    /// Position of point `i` at frame `t` (meaningful only where visible).
    #[inline]
    pub fn point(&self, t: usize, i: usize) -> [f64; 3] {
        self.points[t * self.num_points + i]
    }

    /// Position of point `i` at frame `t` as a nalgebra point.
    #[inline]
    pub fn point3(&self, t: usize, i: usize) -> Point3<f64> {
        Point3::from(self.point(t, i))
    }

    /// Whether point `i` was tracked and lifted at frame `t`.
    #[inline]
    pub fn is_visible(&self, t: usize, i: usize) -> bool {
        self.visible[t * self.num_points + i]
    }

    /// All positions, frame-major.
    pub fn points(&self) -> &[[f64; 3]] {
        &self.points
    }

    /// The visibility mask, frame-major.
    pub fn visible(&self) -> &[bool] {
        &self.visible
    }

    /// Positions of frame `t` (N entries).
    pub fn frame_points(&self, t: usize) -> &[[f64; 3]] {
        &self.points[t * self.num_points..(t + 1) * self.num_points]
    }

    /// Visibility of frame `t` (N entries).
    pub fn frame_visible(&self, t: usize) -> &[bool] {
        &self.visible[t * self.num_points..(t + 1) * self.num_points]
    }

    /// Replaces the position of a point (used by smoothing); visibility is unchanged. Crate
    /// only: a caller could break the invariant that every visible point is finite.
    pub(crate) fn set_point(&mut self, t: usize, i: usize, p: [f64; 3]) {
        self.points[t * self.num_points + i] = p;
    }

    /// Number of frames in which point `i` is visible.
    pub fn visible_count(&self, i: usize) -> usize {
        (0..self.num_frames)
            .filter(|&t| self.is_visible(t, i))
            .count()
    }

    /// Keeps only the frames in `frames` (in that order).
    pub fn select_frames(&self, frames: &[usize]) -> Result<Self> {
        let mut points = Vec::with_capacity(frames.len() * self.num_points);
        let mut visible = Vec::with_capacity(frames.len() * self.num_points);
        for &t in frames {
            if t >= self.num_frames {
                return Err(OrigamiError::invalid(format!(
                    "frame {t} out of range (T = {})",
                    self.num_frames
                )));
            }
            points.extend_from_slice(self.frame_points(t));
            visible.extend_from_slice(self.frame_visible(t));
        }
        let mut out = Self::new(frames.len(), self.num_points, points, visible)?;
        out.timestamps = self
            .timestamps
            .as_ref()
            .map(|ts| {
                frames
                    .iter()
                    .map(|&t| {
                        ts.get(t).copied().ok_or_else(|| {
                            OrigamiError::invalid(format!(
                                "timestamps hold {} entries for {} frames",
                                ts.len(),
                                self.num_frames
                            ))
                        })
                    })
                    .collect::<Result<Vec<f64>>>()
            })
            .transpose()?;
        Ok(out)
    }
}

/// Checks frame-major per-point data (`coords[t * N + i]` with a visibility flag each): both
/// arrays hold T x N entries and every visible entry is finite. `names` are the array's name
/// and the word for one entry, used in the messages.
pub(crate) fn check_frame_major<const D: usize>(
    num_frames: usize,
    num_points: usize,
    coords: &[[f64; D]],
    visible: &[bool],
    (array, entry): (&str, &str),
) -> Result<()> {
    let expected = num_frames
        .checked_mul(num_points)
        .ok_or_else(|| OrigamiError::invalid("T x N overflows"))?;
    for (name, len) in [(array, coords.len()), ("visible", visible.len())] {
        if len != expected {
            return Err(OrigamiError::invalid(format!(
                "{name} has {len} entries, expected T x N = {num_frames} x {num_points} = {expected}"
            )));
        }
    }
    if let Some(k) = (0..expected).find(|&k| visible[k] && !coords[k].iter().all(|c| c.is_finite()))
    {
        return Err(OrigamiError::invalid(format!(
            "{entry} {} at frame {} is marked visible but has a non-finite coordinate {:?}",
            k % num_points,
            k / num_points,
            coords[k]
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_wrong_shapes_and_visible_nan() {
        assert!(Tracks::new(2, 3, vec![[0.0; 3]; 5], vec![true; 6]).is_err());
        assert!(Tracks::new(2, 3, vec![[0.0; 3]; 6], vec![true; 5]).is_err());
        let mut pts = vec![[0.0; 3]; 6];
        pts[4] = [f64::NAN, 0.0, 0.0];
        let mut vis = vec![true; 6];
        let err = Tracks::new(2, 3, pts.clone(), vis.clone()).unwrap_err();
        assert!(err.to_string().contains("point 1 at frame 1"), "{err}");
        vis[4] = false;
        let tr = Tracks::new(2, 3, pts, vis).unwrap();
        assert_eq!(tr.visible_count(1), 1);
        assert_eq!(tr.select_frames(&[1]).unwrap().num_frames(), 1);
        // The public timestamps field can disagree with T: an error, not a panic.
        let mut short = tr.clone();
        short.timestamps = Some(vec![0.0]);
        let err = short.select_frames(&[1]).unwrap_err();
        assert!(err.to_string().contains("timestamps hold 1"), "{err}");
    }
}
