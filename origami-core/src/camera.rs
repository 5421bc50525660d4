//! Pinhole camera intrinsics in the OpenCV convention (x right, y down, z forward).

use crate::error::{OrigamiError, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Pinhole intrinsics, as the intrinsics JSON of FORMATS.md §1 stores them.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length along u, pixels.
    pub fx: f64,
    /// Focal length along v, pixels.
    pub fy: f64,
    /// Principal point u, pixels.
    pub cx: f64,
    /// Principal point v, pixels.
    pub cy: f64,
    /// Metres per depth unit of the 16-bit depth images (0.001: millimetres).
    #[serde(default = "default_depth_scale")]
    pub depth_scale: f64,
}

/// Largest image side [`Intrinsics::validate`] accepts, pixels.
pub const MAX_IMAGE_SIDE_PX: u32 = 65_536;
/// Smallest focal length [`Intrinsics::validate`] accepts, pixels.
pub const MIN_FOCAL_PX: f64 = 0.01;
/// Largest focal length (and principal-point offset) [`Intrinsics::validate`] accepts, pixels.
pub const MAX_FOCAL_PX: f64 = 1e7;

fn default_depth_scale() -> f64 {
    0.001
}

impl Intrinsics {
    /// The project's standard 256 x 256 camera with a 60 degree horizontal field of view.
    pub fn default_256() -> Self {
        let f = 128.0 / (30f64.to_radians()).tan();
        Self {
            width: 256,
            height: 256,
            fx: f,
            fy: f,
            cx: 127.5,
            cy: 127.5,
            depth_scale: 0.001,
        }
    }

    /// Checks that the numbers describe a usable camera.
    pub fn validate(&self) -> Result<()> {
        // Bounds far outside any real sensor, inside which pixel and metre arithmetic stays
        // finite: a focal length of 1e-308 px would lift every point to infinity, a width of
        // u32::MAX overflow every image buffer.
        let size = 1..=MAX_IMAGE_SIDE_PX;
        let focal = MIN_FOCAL_PX..=MAX_FOCAL_PX;
        let bad = |key: &str, v: String, want: String| {
            Err(OrigamiError::invalid(format!(
                "intrinsics {key} = {v}: must be {want}"
            )))
        };
        for (key, v) in [("width", self.width), ("height", self.height)] {
            if !size.contains(&v) {
                return bad(key, v.to_string(), format!("1 to {MAX_IMAGE_SIDE_PX} px"));
            }
        }
        for (key, v) in [("fx", self.fx), ("fy", self.fy)] {
            if !(v.is_finite() && focal.contains(&v)) {
                return bad(
                    key,
                    v.to_string(),
                    format!("a focal length of {MIN_FOCAL_PX} to {MAX_FOCAL_PX:e} px"),
                );
            }
        }
        for (key, v) in [("cx", self.cx), ("cy", self.cy)] {
            if !(v.is_finite() && v.abs() <= MAX_FOCAL_PX) {
                return bad(
                    key,
                    v.to_string(),
                    format!("finite, |{key}| at most {MAX_FOCAL_PX:e} px"),
                );
            }
        }
        if !(self.depth_scale.is_finite() && self.depth_scale > 0.0) {
            return bad(
                "depth_scale",
                self.depth_scale.to_string(),
                "finite and positive".into(),
            );
        }
        Ok(())
    }

    /// Projects a camera-frame point (metres) to pixel coordinates (u, v); None behind the camera.
    #[inline]
    pub fn project(&self, p: [f64; 3]) -> Option<[f64; 2]> {
        if p[2] <= 1e-9 {
            return None;
        }
        Some([
            self.fx * p[0] / p[2] + self.cx,
            self.fy * p[1] / p[2] + self.cy,
        ])
    }

    /// Back-projects pixel (u, v) at depth z (metres along the optical axis) to a camera-frame point.
    #[inline]
    pub fn backproject(&self, uv: [f64; 2], z: f64) -> [f64; 3] {
        [
            (uv[0] - self.cx) / self.fx * z,
            (uv[1] - self.cy) / self.fy * z,
            z,
        ]
    }

    /// Whether pixel coordinates fall inside the image. Pixel centres lie at integer
    /// coordinates (cx = 127.5 is the middle of a 256-wide image), so the image spans
    /// (-0.5, width - 0.5) and the pixel holding uv is the rounded one (Rust rounds -0.5 to
    /// -1, off the image).
    #[inline]
    pub fn contains(&self, uv: [f64; 2]) -> bool {
        uv[0] > -0.5
            && uv[1] > -0.5
            && uv[0] < self.width as f64 - 0.5
            && uv[1] < self.height as f64 - 0.5
    }

    /// Reads an intrinsics JSON file, naming the file and the field on error.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| OrigamiError::bad_file(path, None, format!("cannot read: {e}")))?;
        let k: Self = serde_json::from_str(&text).map_err(|e| {
            OrigamiError::bad_file(path, None, format!("not an intrinsics JSON: {e}"))
        })?;
        k.validate()
            .map_err(|e| OrigamiError::bad_file(path, None, e.to_string()))?;
        Ok(k)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_image_spans_half_a_pixel_beyond_the_outer_pixel_centres() {
        let k = Intrinsics::default_256();
        // The principal point of a 256-wide image lies between pixels 127 and 128.
        assert_eq!(k.cx, 127.5);
        let (w, h) = (k.width as f64, k.height as f64);
        for (uv, inside) in [
            ([-0.5, 0.0], false),
            ([-0.49, -0.3], true),
            ([-0.51, 10.0], false),
            ([w - 0.51, h - 0.51], true),
            ([w - 0.5, 10.0], false),
            ([10.0, h - 0.3], false),
        ] {
            assert_eq!(k.contains(uv), inside, "{uv:?}");
            // Inside exactly where the rounded pixel exists.
            let (x, y) = (uv[0].round(), uv[1].round());
            assert_eq!(x >= 0.0 && y >= 0.0 && x < w && y < h, inside, "{uv:?}");
        }
    }

    #[test]
    fn project_backproject_round_trip() {
        let k = Intrinsics::default_256();
        let p = [0.05, -0.02, 0.6];
        let uv = k.project(p).unwrap();
        let q = k.backproject(uv, p[2]);
        for a in 0..3 {
            assert!((p[a] - q[a]).abs() < 1e-12);
        }
        assert!(k.project([0.0, 0.0, -1.0]).is_none());
        // 60 degree horizontal field of view: a point at 30 degrees lands on the image edge.
        let edge = k.project([30f64.to_radians().tan(), 0.0, 1.0]).unwrap();
        assert!((edge[0] - 255.5).abs() < 1e-9);
    }

    #[test]
    fn cameras_no_sensor_has_are_refused_and_real_ones_pass() {
        let k = Intrinsics::default_256();
        // A RealSense D435 colour stream and a 4K sensor pass.
        let d435 = Intrinsics {
            width: 1280,
            height: 720,
            fx: 910.0,
            fy: 910.0,
            cx: 640.0,
            cy: 360.0,
            ..k
        };
        let uhd = Intrinsics {
            width: 3840,
            height: 2160,
            fx: 3000.0,
            fy: 3000.0,
            ..d435
        };
        assert!(k.validate().is_ok() && d435.validate().is_ok() && uhd.validate().is_ok());
        // Each refused by the key it gets wrong, and only that key.
        let bad = [
            (Intrinsics { width: 0, ..k }, "width"),
            (
                Intrinsics {
                    width: u32::MAX,
                    ..k
                },
                "width",
            ),
            (Intrinsics { fx: 1e-308, ..k }, "fx"),
            (Intrinsics { fy: f64::NAN, ..k }, "fy"),
            (Intrinsics { cx: 1e300, ..k }, "cx"),
            (
                Intrinsics {
                    depth_scale: 0.0,
                    ..k
                },
                "depth_scale",
            ),
        ];
        for (b, key) in bad {
            let e = b.validate().unwrap_err().to_string();
            assert!(
                e.starts_with(&format!("invalid input: intrinsics {key} = ")),
                "{e}"
            );
        }
    }
}
