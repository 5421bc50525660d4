//! 2D pixel tracks as a point tracker (CoTracker3 and the like) writes them, before lifting
//! with depth (FORMATS.md §1).

use crate::error::Result;

/// T x N pixel coordinates (u, v) with the tracker's visibility, frame-major.
///
/// Pixel centres are at integer coordinates (the OpenCV convention the intrinsics use), so the
/// pixel that holds (u, v) is (round(u), round(v)). Invisible entries carry whatever the
/// tracker wrote and must not be read as positions.
#[derive(Clone, Debug, PartialEq)]
pub struct Tracks2d {
    num_frames: usize,
    num_points: usize,
    uv: Vec<[f64; 2]>,
    visible: Vec<bool>,
    /// Optional per-frame timestamps in seconds, passed on to the lifted 3D tracks.
    pub timestamps: Option<Vec<f64>>,
}

impl Tracks2d {
    /// Builds tracks from frame-major arrays (`uv[t * N + i]`), checking shapes and that every
    /// visible point is finite.
    pub fn new(
        num_frames: usize,
        num_points: usize,
        uv: Vec<[f64; 2]>,
        visible: Vec<bool>,
    ) -> Result<Self> {
        crate::tracks::check_frame_major(
            num_frames,
            num_points,
            &uv,
            &visible,
            ("tracks", "track"),
        )?;
        Ok(Self {
            num_frames,
            num_points,
            uv,
            visible,
            timestamps: None,
        })
    }

    /// Number of frames T.
    pub fn num_frames(&self) -> usize {
        self.num_frames
    }

    /// Number of tracked points N.
    pub fn num_points(&self) -> usize {
        self.num_points
    }

    /// Pixel coordinates (u, v) of point `i` at frame `t` (meaningful only where visible).
    #[inline]
    pub fn uv(&self, t: usize, i: usize) -> [f64; 2] {
        self.uv[t * self.num_points + i]
    }

    /// Whether the tracker saw point `i` at frame `t`.
    #[inline]
    pub fn is_visible(&self, t: usize, i: usize) -> bool {
        self.visible[t * self.num_points + i]
    }

    /// All pixel coordinates, frame-major.
    pub fn all_uv(&self) -> &[[f64; 2]] {
        &self.uv
    }

    /// The visibility mask, frame-major.
    pub fn visible(&self) -> &[bool] {
        &self.visible
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checks_shapes_and_visible_finiteness() {
        assert!(Tracks2d::new(2, 2, vec![[0.0; 2]; 3], vec![true; 4]).is_err());
        assert!(Tracks2d::new(2, 2, vec![[0.0; 2]; 4], vec![true; 3]).is_err());
        let mut uv = vec![[1.0, 2.0]; 4];
        uv[3] = [f64::NAN, 0.0];
        let err = Tracks2d::new(2, 2, uv.clone(), vec![true; 4]).unwrap_err();
        assert!(err.to_string().contains("track 1 at frame 1"), "{err}");
        let tr = Tracks2d::new(2, 2, uv, vec![true, true, true, false]).unwrap();
        assert_eq!(tr.uv(1, 0), [1.0, 2.0]);
        assert!(!tr.is_visible(1, 1));
    }
}
