//! Lifting 2D pixel tracks to 3D keypoint tracks with depth frames (the `lift` command).
//!
//! Each visible track is back-projected through the intrinsics at a robust depth read from a
//! small window around its pixel ([`lookup_depth`]). A single pixel is a poor sample: depth
//! cameras leave holes (0) and "flying pixels" with depths between the two surfaces at an
//! occlusion edge, and a tracked point rarely sits exactly on a pixel centre.
//!
//! **The depth-edge rule.** Within the window, the valid depths are grouped by the surface of
//! the reference pixel: the valid pixel nearest to the tracked sub-pixel position (the centre
//! pixel whenever it has depth; ties go to the closer surface). Only depths within
//! [`LiftConfig::edge_threshold`] of the reference depth are kept, and their median is the
//! point's depth. If fewer than [`LiftConfig::min_support`] pixels back that surface, the
//! point is marked invisible. Why this rule rather than the two simpler ones:
//! - a median over the whole window at an edge returns either surface or, worse, a flying
//!   pixel in between: a mixed depth that is a wrong 3D point, which the estimator would take
//!   as motion;
//! - always taking the closer surface is wrong where one link partly occludes another: a point
//!   tracked on the farther link just beside the occluder would be moved onto the occluder;
//! - marking every edge point invisible loses most points of thin parts (a ruler segment seen
//!   edge-on is a few pixels wide, so nearly every window of its points crosses an edge);
//! - the pixel the tracker put the point on shows which surface the point is on, and the
//!   support count rejects the case where that pixel is itself a flying pixel: flying pixels
//!   form a line along the edge, at most `window` of them in the window, below the default
//!   support.

use crate::camera::Intrinsics;
use crate::depth::DepthImage;
use crate::error::{OrigamiError, Result};
use crate::tracks::Tracks;
use crate::tracks2d::Tracks2d;

/// How depth is looked up for each tracked point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LiftConfig {
    /// Side of the square look-up window in pixels (odd; 1 reads the single rounded pixel).
    pub window: usize,
    /// Depths further than this (metres) from the reference pixel's depth belong to another
    /// surface. 2 cm: well above sensor noise at arm's length (a few mm) and the depth change
    /// across a 5 x 5 window on a surface slanted at 60 degrees (about 1 cm at 0.6 m), well
    /// below the gap between an object and what is behind it.
    pub edge_threshold: f64,
    /// Least number of window pixels on the reference surface for the depth to be trusted.
    /// The default 7 exceeds a line of flying pixels across a 5 x 5 window (5 pixels).
    pub min_support: usize,
}

impl Default for LiftConfig {
    fn default() -> Self {
        Self {
            window: 5,
            edge_threshold: 0.02,
            min_support: 7,
        }
    }
}

impl LiftConfig {
    /// Checks that the window is odd, the threshold positive and the support reachable.
    pub fn validate(&self) -> Result<()> {
        if self.window.is_multiple_of(2) || self.window > 63 {
            return Err(OrigamiError::invalid(format!(
                "lift window must be an odd number of pixels up to 63, got {}",
                self.window
            )));
        }
        if !(self.edge_threshold.is_finite() && self.edge_threshold > 0.0) {
            return Err(OrigamiError::invalid(format!(
                "lift edge_threshold must be a positive number of metres, got {}",
                self.edge_threshold
            )));
        }
        if self.min_support == 0 || self.min_support > self.window * self.window {
            return Err(OrigamiError::invalid(format!(
                "lift min_support must be between 1 and window^2 = {}, got {}",
                self.window * self.window,
                self.min_support
            )));
        }
        Ok(())
    }
}

/// Lifts 2D tracks to 3D: a point is visible where the tracker saw it and a trusted depth was
/// found (see the module documentation for the rule); invisible points are NaN. Errors when
/// the frame counts differ, a depth frame's size is not the intrinsics' image size, or the
/// configuration is invalid. Timestamps are passed on.
pub fn lift(
    tracks: &Tracks2d,
    depth: &[DepthImage],
    intrinsics: &Intrinsics,
    config: &LiftConfig,
) -> Result<Tracks> {
    intrinsics.validate()?;
    config.validate()?;
    let (t_count, n) = (tracks.num_frames(), tracks.num_points());
    if depth.len() != t_count {
        return Err(OrigamiError::invalid(format!(
            "the 2D tracks have {t_count} frames but there are {} depth frames",
            depth.len()
        )));
    }
    for (t, img) in depth.iter().enumerate() {
        if (img.width, img.height) != (intrinsics.width, intrinsics.height) {
            return Err(OrigamiError::invalid(format!(
                "depth frame {t} is {} x {} but the intrinsics describe a {} x {} image",
                img.width, img.height, intrinsics.width, intrinsics.height
            )));
        }
    }
    let mut points = Vec::with_capacity(t_count * n);
    let mut visible = Vec::with_capacity(t_count * n);
    for (t, img) in depth.iter().enumerate() {
        for i in 0..n {
            let uv = tracks.uv(t, i);
            let z = if tracks.is_visible(t, i) {
                lookup_depth(img, uv, intrinsics.depth_scale, config)
            } else {
                None
            };
            match z {
                Some(z) => {
                    points.push(intrinsics.backproject(uv, z));
                    visible.push(true);
                }
                None => {
                    points.push([f64::NAN; 3]);
                    visible.push(false);
                }
            }
        }
    }
    let mut out = Tracks::new(t_count, n, points, visible)?;
    out.timestamps = tracks.timestamps.clone();
    Ok(out)
}

/// The depth (metres) of sub-pixel position `uv` by the depth-edge rule of the module
/// documentation; None when the pixel is outside the image, the window has no valid depth,
/// or too few pixels back the reference surface. `depth_scale` is metres per depth unit.
pub fn lookup_depth(
    img: &DepthImage,
    uv: [f64; 2],
    depth_scale: f64,
    config: &LiftConfig,
) -> Option<f64> {
    // Pixel centres are at integer coordinates, so the pixel holding uv is the rounded one.
    let (xc, yc) = (uv[0].round(), uv[1].round());
    if !(xc >= 0.0 && yc >= 0.0 && xc < img.width as f64 && yc < img.height as f64) {
        return None;
    }
    let (xc, yc) = (xc as i64, yc as i64);
    let r = (config.window / 2) as i64;
    // (distance^2 to uv, depth) of every valid pixel of the window, clipped to the image.
    let mut samples: Vec<(f64, u16)> = Vec::with_capacity(config.window * config.window);
    for y in (yc - r).max(0)..=(yc + r).min(img.height as i64 - 1) {
        for x in (xc - r).max(0)..=(xc + r).min(img.width as i64 - 1) {
            let d = img.get(x as u32, y as u32);
            if d > 0 {
                let (du, dv) = (x as f64 - uv[0], y as f64 - uv[1]);
                samples.push((du * du + dv * dv, d));
            }
        }
    }
    let &(_, reference) = samples
        .iter()
        .min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)))?;
    let threshold = config.edge_threshold / depth_scale;
    let mut surface: Vec<u16> = samples
        .iter()
        .map(|&(_, d)| d)
        .filter(|&d| (f64::from(d) - f64::from(reference)).abs() <= threshold)
        .collect();
    if surface.len() < config.min_support {
        return None;
    }
    surface.sort_unstable();
    let m = surface.len() / 2;
    let median = if surface.len() % 2 == 1 {
        f64::from(surface[m])
    } else {
        0.5 * (f64::from(surface[m - 1]) + f64::from(surface[m]))
    };
    Some(median * depth_scale)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera() -> Intrinsics {
        Intrinsics {
            width: 64,
            height: 48,
            fx: 60.0,
            fy: 62.0,
            cx: 31.5,
            cy: 23.5,
            depth_scale: 0.001,
        }
    }

    /// A fronto-parallel background at `far` mm with a box face at `near` mm over x < `edge`.
    fn step_image(k: &Intrinsics, edge: u32, near: u16, far: u16) -> DepthImage {
        let data = (0..k.height)
            .flat_map(|_| (0..k.width).map(move |x| if x < edge { near } else { far }))
            .collect();
        DepthImage::new(k.width, k.height, data).unwrap()
    }

    #[test]
    fn recovers_points_on_a_plane_exactly_and_honours_the_mask() {
        let k = camera();
        let img = step_image(&k, 0, 0, 750);
        let truth = [[0.01, -0.02, 0.75], [-0.1, 0.08, 0.75], [0.2, 0.1, 0.75]];
        let uv: Vec<[f64; 2]> = truth.iter().map(|&p| k.project(p).unwrap()).collect();
        let tr = Tracks2d::new(1, 3, uv, vec![true, true, false]).unwrap();
        let out = lift(&tr, &[img], &k, &LiftConfig::default()).unwrap();
        for (i, q) in truth.iter().enumerate().take(2) {
            assert!(out.is_visible(0, i));
            let p = out.point(0, i);
            assert!((0..3).all(|a| (p[a] - q[a]).abs() < 1e-12), "{i}: {p:?}");
        }
        assert!(!out.is_visible(0, 2));
    }

    #[test]
    fn a_depth_edge_gives_one_surface_never_a_mix() {
        let k = camera();
        let img = step_image(&k, 30, 500, 800);
        for u in [27.0, 28.6, 29.0, 29.4, 29.5, 30.0, 30.3, 31.0, 33.0] {
            let z = lookup_depth(&img, [u, 20.0], 0.001, &LiftConfig::default()).unwrap();
            // At u = 29.5 both pixels are equally near; the tie goes to the closer surface.
            let expected = if u <= 29.5 { 0.5 } else { 0.8 };
            assert_eq!(z, expected, "u = {u}");
        }
    }

    #[test]
    fn holes_flying_pixels_and_borders() {
        let k = camera();
        let mut img = step_image(&k, 30, 500, 800);
        // A column of flying pixels at x = 30 between the two surfaces.
        for y in 0..k.height {
            img.data[(y * k.width + 30) as usize] = 650;
        }
        let cfg = LiftConfig::default();
        assert_eq!(lookup_depth(&img, [30.0, 20.0], 0.001, &cfg), None);
        assert_eq!(lookup_depth(&img, [29.0, 20.0], 0.001, &cfg), Some(0.5));
        // Holes around and at the centre: the nearest valid pixel decides, the median holds.
        for (x, y) in [(10, 10), (11, 10), (10, 11), (9, 9)] {
            img.data[(y * k.width + x) as usize] = 0;
        }
        assert_eq!(lookup_depth(&img, [10.2, 10.0], 0.001, &cfg), Some(0.5));
        // Corners clip the window; outside the image there is no depth.
        assert_eq!(lookup_depth(&img, [0.0, 0.0], 0.001, &cfg), Some(0.5));
        assert_eq!(lookup_depth(&img, [63.4, 47.4], 0.001, &cfg), Some(0.8));
        assert_eq!(lookup_depth(&img, [63.6, 10.0], 0.001, &cfg), None);
        assert_eq!(lookup_depth(&img, [-0.6, 10.0], 0.001, &cfg), None);
        assert_eq!(lookup_depth(&img, [f64::NAN, 10.0], 0.001, &cfg), None);
        let empty = DepthImage::new(4, 4, vec![0; 16]).unwrap();
        assert_eq!(lookup_depth(&empty, [1.0, 1.0], 0.001, &cfg), None);
    }

    /// Depth (m) along the ray through sub-pixel (u, v) of a scene: a background plane
    /// z = 0.9 + 0.05 x, and in front of it the fronto-parallel face of a box at depth `zb`
    /// spanning x0 <= x <= x1, -0.05 <= y <= 0.05.
    fn scene_depth(k: &Intrinsics, u: f64, v: f64, zb: f64, x0: f64, x1: f64) -> f64 {
        let (dx, dy) = ((u - k.cx) / k.fx, (v - k.cy) / k.fy);
        let background = 0.9 / (1.0 - 0.05 * dx);
        let on_box = (x0..=x1).contains(&(zb * dx)) && (-0.05..=0.05).contains(&(zb * dy));
        if on_box { zb } else { background }
    }

    /// Renders in millimetres, averaging 4 x 4 sub-samples per pixel: pixels that straddle the
    /// box outline get a depth between the two surfaces, as real sensors' flying pixels do.
    fn render(k: &Intrinsics, zb: f64, x0: f64, x1: f64) -> DepthImage {
        let mut data = Vec::new();
        for y in 0..k.height {
            for x in 0..k.width {
                let mut sum = 0.0;
                for sy in 0..4 {
                    for sx in 0..4 {
                        let (u, v) = (
                            x as f64 - 0.375 + 0.25 * sx as f64,
                            y as f64 - 0.375 + 0.25 * sy as f64,
                        );
                        sum += scene_depth(k, u, v, zb, x0, x1);
                    }
                }
                data.push((sum / 16.0 * 1000.0).round() as u16);
            }
        }
        DepthImage::new(k.width, k.height, data).unwrap()
    }

    #[test]
    fn lifts_a_rendered_moving_box_through_png_files() {
        let k = Intrinsics {
            width: 96,
            height: 72,
            fx: 80.0,
            fy: 80.0,
            cx: 47.5,
            cy: 35.5,
            depth_scale: 0.001,
        };
        let dir = tempfile::tempdir().unwrap();
        // The box comes 1 cm closer and moves 1 cm right per frame: (zb, x0, x1).
        let step = |t: usize| 0.01 * t as f64;
        let frames: Vec<(f64, f64, f64)> = (0..3)
            .map(|t| (0.5 + step(t), -0.06 + step(t), 0.04 + step(t)))
            .collect();
        for (t, &(zb, x0, x1)) in frames.iter().enumerate() {
            let path = dir.path().join(format!("depth_{t:03}.png"));
            render(&k, zb, x0, x1).write(&path).unwrap();
        }
        // Frame t's 3D truth, by index: 0..4 inside the box face; 4..7 on the background;
        // 7..9 on the face 1.2 px from its left edge (their 5 x 5 windows hold flying pixels
        // and background); 9..11 on the background 1.2 px left of the edge; 11..14 on the
        // edge itself; 14 tracked but off the image.
        let on_bg = |u: f64, v: f64| k.backproject([u, v], 0.9 / (1.0 - 0.05 * (u - k.cx) / k.fx));
        let truth = |t: usize, i: usize| -> [f64; 3] {
            let (zb, x0, _) = frames[t];
            let edge_u = k.project([x0, 0.0, zb]).unwrap()[0];
            let row = |j: usize| -0.04 + 0.035 * j as f64;
            match i {
                0..4 => [x0 + 0.02 + 0.02 * i as f64, -0.03 + 0.017 * i as f64, zb],
                4..7 => on_bg(80.3 + i as f64, 10.7 + 12.2 * (i - 4) as f64),
                7..9 => [x0 + 1.2 * zb / k.fx, row(i - 7), zb],
                9..11 => on_bg(edge_u - 1.2, k.project([x0, row(i - 9), zb]).unwrap()[1]),
                11..14 => [x0, row(i - 11), zb],
                _ => [0.0, 0.0, -1.0],
            }
        };
        let n = 15;
        let mut uv = vec![];
        for t in 0..3 {
            for i in 0..n {
                uv.push(k.project(truth(t, i)).unwrap_or([500.0, 500.0]));
            }
        }
        let tracks = Tracks2d::new(3, n, uv, vec![true; 3 * n]).unwrap();
        let depth = crate::depth::load_depth_dir(dir.path()).unwrap();
        let lifted = lift(&tracks, &depth, &k, &LiftConfig::default()).unwrap();
        for (t, &(zb, _, _)) in frames.iter().enumerate() {
            for i in 0..11 {
                assert!(lifted.is_visible(t, i), "frame {t} point {i}");
                let (p, q) = (lifted.point(t, i), truth(t, i));
                // Box face: exact; slanted background: within the 1 mm quantisation.
                let tol = if i < 4 || (7..9).contains(&i) {
                    1e-9
                } else {
                    1e-3
                };
                assert!(
                    (0..3).all(|a| (p[a] - q[a]).abs() <= tol),
                    "frame {t} point {i}: {p:?} vs {q:?}"
                );
            }
            for i in 11..14 {
                if lifted.is_visible(t, i) {
                    // On the outline: the box face or the background there, never in between.
                    let [u, v] = tracks.uv(t, i);
                    let (z, behind) = (lifted.point(t, i)[2], on_bg(u, v)[2]);
                    assert!(
                        (z - zb).abs() <= 1e-3 || (z - behind).abs() <= 3e-3,
                        "frame {t} point {i}: z = {z}"
                    );
                }
            }
            assert!(!lifted.is_visible(t, 14));
        }
    }

    #[test]
    fn rejects_mismatched_inputs() {
        let k = camera();
        let tr = Tracks2d::new(2, 1, vec![[1.0, 1.0]; 2], vec![true; 2]).unwrap();
        let img = step_image(&k, 0, 0, 700);
        let err = lift(&tr, std::slice::from_ref(&img), &k, &LiftConfig::default()).unwrap_err();
        assert!(
            err.to_string().contains("2 frames but there are 1"),
            "{err}"
        );
        let small = DepthImage::new(8, 8, vec![700; 64]).unwrap();
        let err = lift(&tr, &[img, small], &k, &LiftConfig::default()).unwrap_err();
        assert!(err.to_string().contains("depth frame 1 is 8 x 8"), "{err}");
        for bad in [
            LiftConfig {
                window: 4,
                ..Default::default()
            },
            LiftConfig {
                edge_threshold: 0.0,
                ..Default::default()
            },
            LiftConfig {
                min_support: 26,
                ..Default::default()
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
    }
}
