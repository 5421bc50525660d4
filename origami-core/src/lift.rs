//! Lifting 2D pixel tracks to 3D keypoint tracks with depth frames (the `lift` command).
//!
//! Each visible track is back-projected through the intrinsics at a depth read from a small
//! window around its pixel ([`lookup_depth`]). A single pixel is a poor sample: depth cameras
//! leave holes (0) and "flying pixels" with depths between the two surfaces at an occlusion
//! edge, depths are quantised (1 mm), and a tracked point rarely sits on a pixel centre.
//!
//! **The local-plane rule.** The reference pixel is the valid pixel nearest to the tracked
//! sub-pixel position (ties go to the closer surface): it says which surface the point is on.
//! That surface is the plane through the reference pixel that the most window pixels agree
//! with (within [`LiftConfig::plane_tolerance`]; tried through the reference and every
//! non-collinear pair of other pixels, then refitted by least squares to its inliers). The
//! point's depth is that plane evaluated at the sub-pixel position. The point is invisible
//! when fewer than [`LiftConfig::min_support`] pixels back the plane, when the plane is
//! steeper than [`LiftConfig::max_slant_deg`], or (off by default) when a pixel of another
//! surface lies within [`LiftConfig::edge_margin_px`] of the tracked position. Why this rule:
//! - a thin part on a support (a 4 mm ruler on a table, seen from 0.6 m at 31 degrees from
//!   the vertical) is a few pixels wide, so nearly every window of its points holds the
//!   support too, only 3 to 5 mm farther. A depth threshold cannot separate the two: across a
//!   5 x 5 window the slant alone changes depth by as much (1.7 mm per pixel here). A median
//!   of everything within a threshold mixes the surfaces: a depth biased towards the support
//!   by an amount that changes as the part turns, which discovery takes for non-rigid motion
//!   (the old rule over-segmented the ruler). A plane separates them, since both are planes
//!   offset by the thickness;
//! - the plane interpolates between pixel centres on one surface only, which removes the
//!   quantisation (a least-squares plane over about 15 pixels of 1 mm steps is good to about
//!   0.1 mm) and never blends two surfaces;
//! - within a pixel of an edge the pixel grid cannot say on which side the point is (the edge
//!   lies anywhere between two pixel centres); the nearest pixel decides, which puts some
//!   outline points on the wrong surface in some frames (a jump of the thickness). Dropping
//!   them instead (`edge_margin_px`) also drops the outline of static parts in every frame,
//!   which costs discovery more than the jumps, whose tracks it leaves unassigned;
//! - always taking the closer surface is wrong where one link partly occludes another;
//! - flying pixels lie on no plane with enough support: a line of them, fitted together with
//!   the two surfaces as one steep ramp, is rejected by the slant limit.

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
    /// A pixel is on the reference plane when its depth is within this (metres) of the plane.
    /// Default 1.5 mm: 1.5 standard deviations of a depth camera's noise at arm's length
    /// (about 1 mm at 0.6 m), well below the 3.4 mm depth step of a 4 mm thin part on a table
    /// seen from the scene camera, so a window straddling the part and the table never fits
    /// one plane. MSAC scoring weighs pixels near the limit down rather than cutting them off.
    pub plane_tolerance: f64,
    /// Least number of window pixels on the reference plane for the depth to be trusted.
    /// 7 exceeds a line of flying pixels across a 5 x 5 window (5 pixels).
    pub min_support: usize,
    /// A point closer than this (pixels) to the centre of a pixel of another surface is
    /// invisible: the edge lies somewhere between that pixel and the reference one. Default 0
    /// (the nearest pixel decides): on recorded demos 1 px gives the ruler a cleaner
    /// segmentation (ARI 0.98-0.99 instead of 0.84-1.00) but drops the keypoints along a
    /// static handle's outline in every frame, and the knife then splits (PERCEPTION.md).
    pub edge_margin_px: f64,
    /// Planes tilted more than this (degrees) from facing the camera are rejected: depth on a
    /// surface seen nearly edge-on is unreliable, and a ramp through a step edge and its
    /// flying pixels is that steep.
    pub max_slant_deg: f64,
}

impl Default for LiftConfig {
    fn default() -> Self {
        Self {
            window: 5,
            plane_tolerance: 0.0015,
            min_support: 7,
            edge_margin_px: 0.0,
            max_slant_deg: 80.0,
        }
    }
}

impl LiftConfig {
    /// Checks that the window is odd, the tolerances positive and the support reachable.
    pub fn validate(&self) -> Result<()> {
        if self.window.is_multiple_of(2) || self.window > 63 {
            return Err(OrigamiError::invalid(format!(
                "lift window must be an odd number of pixels up to 63, got {}",
                self.window
            )));
        }
        if !(self.plane_tolerance.is_finite() && self.plane_tolerance > 0.0) {
            return Err(OrigamiError::invalid(format!(
                "lift plane_tolerance must be a positive number of metres, got {}",
                self.plane_tolerance
            )));
        }
        if self.min_support == 0 || self.min_support > self.window * self.window {
            return Err(OrigamiError::invalid(format!(
                "lift min_support must be between 1 and window^2 = {}, got {}",
                self.window * self.window,
                self.min_support
            )));
        }
        if !(self.edge_margin_px.is_finite() && self.edge_margin_px >= 0.0) {
            return Err(OrigamiError::invalid(format!(
                "lift edge_margin_px must be a number of pixels >= 0, got {}",
                self.edge_margin_px
            )));
        }
        if !(self.max_slant_deg > 0.0 && self.max_slant_deg < 90.0) {
            return Err(OrigamiError::invalid(format!(
                "lift max_slant_deg must be between 0 and 90 degrees, got {}",
                self.max_slant_deg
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
    let mut scratch = Scratch::default();
    for (t, img) in depth.iter().enumerate() {
        for i in 0..n {
            let uv = tracks.uv(t, i);
            let z = if tracks.is_visible(t, i) {
                depth_at(img, uv, intrinsics, config, &mut scratch)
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

/// The depth (metres) of sub-pixel position `uv` by the local-plane rule of the module
/// documentation; None when the pixel is outside the image, the window has no valid depth,
/// or the rule finds no trusted surface. The configuration is assumed valid.
pub fn lookup_depth(
    img: &DepthImage,
    uv: [f64; 2],
    intrinsics: &Intrinsics,
    config: &LiftConfig,
) -> Option<f64> {
    depth_at(img, uv, intrinsics, config, &mut Scratch::default())
}

/// A plane of depth over the window, depth = a + b dx + c dy in depth units, with (dx, dy)
/// the pixel offset from the tracked position: `a` is the depth at the tracked position.
#[derive(Clone, Copy)]
struct Plane {
    a: f64,
    b: f64,
    c: f64,
}

impl Plane {
    fn residual(&self, p: &[f64; 3]) -> f64 {
        p[2] - (self.a + self.b * p[0] + self.c * p[1])
    }
}

/// Reusable buffers of [`depth_at`]: the window's pixels and the flood fill's state.
#[derive(Default)]
struct Scratch {
    /// (dx, dy, depth) per window cell, row-major; depth 0 where there is none.
    cells: Vec<[f64; 3]>,
    /// Cells of the current component.
    member: Vec<bool>,
    stack: Vec<usize>,
    fit: Vec<[f64; 3]>,
}

/// [`lookup_depth`] with caller-owned buffers.
fn depth_at(
    img: &DepthImage,
    uv: [f64; 2],
    k: &Intrinsics,
    config: &LiftConfig,
    s: &mut Scratch,
) -> Option<f64> {
    // Pixel centres are at integer coordinates, so the pixel holding uv is the rounded one.
    let (xc, yc) = (uv[0].round(), uv[1].round());
    if !(xc >= 0.0 && yc >= 0.0 && xc < img.width as f64 && yc < img.height as f64) {
        return None;
    }
    let (xc, yc) = (xc as i64, yc as i64);
    let w = config.window;
    let r = (w / 2) as i64;
    // (dx, dy, depth) of every cell of the window, offsets from the tracked position; cells
    // outside the image or without depth hold depth 0.
    s.cells.clear();
    for gy in 0..w as i64 {
        for gx in 0..w as i64 {
            let (x, y) = (xc - r + gx, yc - r + gy);
            let inside = x >= 0 && y >= 0 && x < img.width as i64 && y < img.height as i64;
            let d = if inside {
                img.get(x as u32, y as u32)
            } else {
                0
            };
            s.cells
                .push([x as f64 - uv[0], y as f64 - uv[1], f64::from(d)]);
        }
    }
    let dist2 = |p: &[f64; 3]| p[0] * p[0] + p[1] * p[1];
    let (ri, _) = s
        .cells
        .iter()
        .enumerate()
        .filter(|(_, p)| p[2] > 0.0)
        .min_by(|a, b| {
            dist2(a.1)
                .total_cmp(&dist2(b.1))
                .then(a.1[2].total_cmp(&b.1[2]))
        })?;
    let rp = s.cells[ri];
    let tol = config.plane_tolerance / k.depth_scale;
    let tan_max = config.max_slant_deg.to_radians().tan();
    // The tilt of a plane from facing the camera, from its depth gradient per pixel: a
    // surface at depth z slanted by theta changes depth by about z tan(theta) / f per pixel.
    let too_steep = |p: &Plane| {
        let (gx, gy) = (p.b * k.fx / p.a, p.c * k.fy / p.a);
        !p.a.is_finite() || p.a <= 0.0 || gx * gx + gy * gy > tan_max * tan_max
    };
    // The plane through the reference pixel with gradient (b, c).
    let through_ref = |b: f64, c: f64| Plane {
        a: rp[2] - b * rp[0] - c * rp[1],
        b,
        c,
    };
    // The highest score of the reference's component; the first such plane in a fixed order,
    // so the result is deterministic.
    let mut best = through_ref(0.0, 0.0);
    let mut best_score = component(s, w, ri, &best, tol);
    for i in 0..s.cells.len() {
        for j in i + 1..s.cells.len() {
            let (p, q) = (s.cells[i], s.cells[j]);
            if p[2] == 0.0 || q[2] == 0.0 {
                continue;
            }
            let (u1, v1, w1) = (p[0] - rp[0], p[1] - rp[1], p[2] - rp[2]);
            let (u2, v2, w2) = (q[0] - rp[0], q[1] - rp[1], q[2] - rp[2]);
            let det = u1 * v2 - u2 * v1;
            // Integer pixel offsets: |det| >= 1 unless the three pixels are collinear (the
            // reference itself gives det = 0).
            if det.abs() < 0.5 {
                continue;
            }
            let plane = through_ref((w1 * v2 - w2 * v1) / det, (u1 * w2 - u2 * w1) / det);
            if too_steep(&plane) {
                continue;
            }
            let score = component(s, w, ri, &plane, tol);
            if score.1 > best_score.1 {
                (best, best_score) = (plane, score);
            }
        }
    }
    // Least squares over the component averages the quantisation out; twice, since the
    // refit may admit pixels the three-pixel plane just missed.
    for _ in 0..2 {
        component(s, w, ri, &best, tol);
        s.fit.clear();
        s.fit.extend(
            s.cells
                .iter()
                .zip(&s.member)
                .filter(|(_, m)| **m)
                .map(|(c, _)| *c),
        );
        match fit_plane(&s.fit) {
            Some(p) => best = p,
            None => break,
        }
    }
    let (support, _) = component(s, w, ri, &best, tol);
    if support < config.min_support || too_steep(&best) {
        return None;
    }
    let m2 = config.edge_margin_px * config.edge_margin_px;
    let near_other = s
        .cells
        .iter()
        .zip(&s.member)
        .any(|(c, m)| c[2] > 0.0 && !*m && dist2(c) < m2);
    if near_other {
        return None;
    }
    Some(best.a * k.depth_scale)
}

/// The pixels of the window on `plane` (within `tol`) that are 8-connected to the reference
/// cell `ri` through such pixels, marked in `s.member`: (their number, their score), (0, 0)
/// when the reference itself is off the plane. The score sums 1 - (residual / tol)^2 over the
/// component (MSAC): a plane slicing through two surfaces (a staircase across a step edge)
/// collects many pixels at large residuals, the true surface its pixels at small ones.
/// Connectivity keeps separate strips of the two surfaces from counting as one.
fn component(s: &mut Scratch, w: usize, ri: usize, plane: &Plane, tol: f64) -> (usize, f64) {
    s.member.clear();
    s.member.resize(s.cells.len(), false);
    let on = |c: &[f64; 3]| c[2] > 0.0 && plane.residual(c).abs() <= tol;
    if !on(&s.cells[ri]) {
        return (0, 0.0);
    }
    let (mut count, mut sum) = (0usize, 0.0f64);
    s.stack.clear();
    s.stack.push(ri);
    s.member[ri] = true;
    while let Some(i) = s.stack.pop() {
        count += 1;
        let e = plane.residual(&s.cells[i]) / tol;
        sum += 1.0 - e * e;
        let (gx, gy) = ((i % w) as i64, (i / w) as i64);
        for ny in (gy - 1).max(0)..=(gy + 1).min(w as i64 - 1) {
            for nx in (gx - 1).max(0)..=(gx + 1).min(w as i64 - 1) {
                let j = ny as usize * w + nx as usize;
                if !s.member[j] && on(&s.cells[j]) {
                    s.member[j] = true;
                    s.stack.push(j);
                }
            }
        }
    }
    (count, sum)
}

/// The least-squares plane through the points (dx, dy, depth); None when they are fewer
/// than three or collinear.
fn fit_plane(pts: &[[f64; 3]]) -> Option<Plane> {
    // Normal equations of depth = a + b dx + c dy, centred for conditioning.
    let n = pts.len() as f64;
    if pts.len() < 3 {
        return None;
    }
    let mean = |i: usize| pts.iter().map(|p| p[i]).sum::<f64>() / n;
    let (mx, my, mz) = (mean(0), mean(1), mean(2));
    let (mut sxx, mut sxy, mut syy, mut sxz, mut syz) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for p in pts {
        let (x, y, z) = (p[0] - mx, p[1] - my, p[2] - mz);
        sxx += x * x;
        sxy += x * y;
        syy += y * y;
        sxz += x * z;
        syz += y * z;
    }
    let det = sxx * syy - sxy * sxy;
    // Pixel offsets are integers shifted by one constant: collinear sets give det = 0, any
    // other set det >= a fraction of n.
    if det < 1e-6 * n * n {
        return None;
    }
    let b = (sxz * syy - syz * sxy) / det;
    let c = (syz * sxx - sxz * sxy) / det;
    Some(Plane {
        a: mz - b * mx - c * my,
        b,
        c,
    })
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
        // The nearest pixel decides (ties to the closer surface); the edge lies between the
        // pixel centres 29 and 30.
        for (u, expected) in [
            (27.0, 0.5),
            (28.6, 0.5),
            (29.4, 0.5),
            (29.5, 0.5),
            (29.6, 0.8),
            (30.3, 0.8),
            (33.0, 0.8),
        ] {
            let z = lookup_depth(&img, [u, 20.0], &k, &LiftConfig::default());
            assert_eq!(z, Some(expected), "u = {u}");
        }
        // With a 1 px margin, points whose side the grid cannot tell are dropped.
        let cfg = LiftConfig {
            edge_margin_px: 1.0,
            ..Default::default()
        };
        for (u, expected) in [
            (27.0, Some(0.5)),
            (29.0, Some(0.5)),
            (29.4, None),
            (29.5, None),
            (29.9, None),
            (30.0, Some(0.8)),
            (31.0, Some(0.8)),
        ] {
            let z = lookup_depth(&img, [u, 20.0], &k, &cfg);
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
        assert_eq!(lookup_depth(&img, [30.0, 20.0], &k, &cfg), None);
        assert_eq!(lookup_depth(&img, [29.0, 20.0], &k, &cfg), Some(0.5));
        // Holes around and at the centre: the nearest valid pixel decides, the median holds.
        for (x, y) in [(10, 10), (11, 10), (10, 11), (9, 9)] {
            img.data[(y * k.width + x) as usize] = 0;
        }
        assert_eq!(lookup_depth(&img, [10.2, 10.0], &k, &cfg), Some(0.5));
        // Corners clip the window; outside the image there is no depth.
        assert_eq!(lookup_depth(&img, [0.0, 0.0], &k, &cfg), Some(0.5));
        assert_eq!(lookup_depth(&img, [63.4, 47.4], &k, &cfg), Some(0.8));
        assert_eq!(lookup_depth(&img, [63.6, 10.0], &k, &cfg), None);
        assert_eq!(lookup_depth(&img, [-0.6, 10.0], &k, &cfg), None);
        assert_eq!(lookup_depth(&img, [f64::NAN, 10.0], &k, &cfg), None);
        let empty = DepthImage::new(4, 4, vec![0; 16]).unwrap();
        assert_eq!(lookup_depth(&empty, [1.0, 1.0], &k, &cfg), None);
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
        // 7..9 on the face 1.6 px from its left edge (their 5 x 5 windows hold flying pixels
        // and background); 9..11 on the background 1.6 px left of the edge; 11..14 on the
        // edge itself; 14 tracked but off the image.
        let on_bg = |u: f64, v: f64| k.backproject([u, v], 0.9 / (1.0 - 0.05 * (u - k.cx) / k.fx));
        let truth = |t: usize, i: usize| -> [f64; 3] {
            let (zb, x0, _) = frames[t];
            let edge_u = k.project([x0, 0.0, zb]).unwrap()[0];
            let row = |j: usize| -0.04 + 0.035 * j as f64;
            match i {
                0..4 => [x0 + 0.02 + 0.02 * i as f64, -0.03 + 0.017 * i as f64, zb],
                4..7 => on_bg(80.3 + i as f64, 10.7 + 12.2 * (i - 4) as f64),
                7..9 => [x0 + 1.6 * zb / k.fx, row(i - 7), zb],
                9..11 => on_bg(edge_u - 1.6, k.project([x0, row(i - 9), zb]).unwrap()[1]),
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

    /// A 4 mm thin strip, 16 mm wide and 100 mm long, lying on a table at 0.64 m that is
    /// tilted 31 degrees from facing the camera (the scene camera's view of the ruler), the
    /// strip turned by `phi` in the table plane. Returns the depth along the ray through
    /// sub-pixel (u, v) in closed form (slab test against the box, else the table plane), and
    /// whether the ray hits the strip.
    struct Strip {
        k: Intrinsics,
        c0: [f64; 3],
        n: [f64; 3],
        a1: [f64; 3],
        a2: [f64; 3],
    }

    const STRIP_HALF: [f64; 3] = [0.05, 0.008, 0.004];

    fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
        a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    }

    impl Strip {
        fn new(phi: f64) -> Self {
            let th = 31f64.to_radians();
            let (ex, ey) = ([1.0, 0.0, 0.0], [0.0, th.cos(), -th.sin()]);
            let (c, s) = (phi.cos(), phi.sin());
            Self {
                k: Intrinsics {
                    width: 256,
                    height: 256,
                    fx: 221.7,
                    fy: 221.7,
                    cx: 127.5,
                    cy: 127.5,
                    depth_scale: 0.001,
                },
                c0: [0.0, 0.0, 0.64],
                n: [0.0, -th.sin(), -th.cos()],
                a1: [0, 1, 2].map(|i| c * ex[i] + s * ey[i]),
                a2: [0, 1, 2].map(|i| -s * ex[i] + c * ey[i]),
            }
        }

        fn ray(&self, u: f64, v: f64) -> [f64; 3] {
            [
                (u - self.k.cx) / self.k.fx,
                (v - self.k.cy) / self.k.fy,
                1.0,
            ]
        }

        /// Depth of the table plane along the ray (its z, since the ray has unit z).
        fn table(&self, u: f64, v: f64) -> f64 {
            dot(self.n, self.c0) / dot(self.n, self.ray(u, v))
        }

        /// (depth, on the strip) along the ray through (u, v).
        fn depth(&self, u: f64, v: f64) -> (f64, bool) {
            let d = self.ray(u, v);
            // Strip frame: along, across, up (the box spans +-half, +-half, 0..height).
            let o = [0, 1, 2].map(|i| -self.c0[i]);
            let axes = [self.a1, self.a2, self.n];
            let (lo, hi) = (
                [-STRIP_HALF[0], -STRIP_HALF[1], 0.0],
                [STRIP_HALF[0], STRIP_HALF[1], STRIP_HALF[2]],
            );
            let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
            for a in 0..3 {
                let (oa, da) = (dot(o, axes[a]), dot(d, axes[a]));
                let (ta, tb) = ((lo[a] - oa) / da, (hi[a] - oa) / da);
                t0 = t0.max(ta.min(tb));
                t1 = t1.min(ta.max(tb));
            }
            if t0 <= t1 {
                (t0, true)
            } else {
                (self.table(u, v), false)
            }
        }

        fn image(&self) -> DepthImage {
            let k = &self.k;
            let data = (0..k.height)
                .flat_map(|y| (0..k.width).map(move |x| (x, y)))
                .map(|(x, y)| (self.depth(x as f64, y as f64).0 * 1000.0).round() as u16)
                .collect();
            DepthImage::new(k.width, k.height, data).unwrap()
        }

        /// Depths along the ray through (u, v) of the planes of the table and the strip's
        /// four side faces (each plane extended, in closed form).
        fn other_planes(&self, u: f64, v: f64) -> Vec<f64> {
            let d = self.ray(u, v);
            let mut out = vec![self.table(u, v)];
            for (axis, half) in [(self.a1, STRIP_HALF[0]), (self.a2, STRIP_HALF[1])] {
                for sign in [-1.0, 1.0] {
                    let q = [0, 1, 2].map(|i| self.c0[i] + sign * half * axis[i]);
                    out.push(dot(axis, q) / dot(axis, d));
                }
            }
            out
        }

        /// A point on the strip's top face: along, across (m) from its centre line.
        fn top_point(&self, along: f64, across: f64) -> [f64; 3] {
            [0, 1, 2].map(|i| {
                self.c0[i] + along * self.a1[i] + across * self.a2[i] + STRIP_HALF[2] * self.n[i]
            })
        }
    }

    #[test]
    fn a_thin_strip_on_a_slanted_table_is_lifted_on_its_top_face() {
        let mut centre_err = vec![];
        let (mut on_top, mut on_table, mut mixed, mut total) = (0, 0, 0, 0);
        for step in 0..12 {
            let strip = Strip::new(15f64.to_radians() * step as f64);
            let k = strip.k;
            let img = strip.image();
            for i in 0..=16 {
                for across_mm in [-7.0, -5.0, -2.5, 0.0, 2.5, 5.0, 7.0] {
                    let p = strip.top_point(-0.045 + 0.005 * i as f64, across_mm * 1e-3);
                    let uv = k.project(p).unwrap();
                    // The closed form agrees with itself: the ray through uv meets this point.
                    let (z_ray, hit) = strip.depth(uv[0], uv[1]);
                    assert!(hit && (z_ray - p[2]).abs() < 1e-9);
                    total += 1;
                    let z = lookup_depth(&img, uv, &k, &LiftConfig::default());
                    if across_mm.abs() <= 2.5 {
                        // Inside the strip, 1.5 px or more from the outline: always its top
                        // face, within the 1 mm quantisation's half step.
                        let z = z.unwrap_or_else(|| panic!("step {step}: ({i}, {across_mm}) lost"));
                        assert!(
                            (z - p[2]).abs() <= 0.5e-3,
                            "step {step}, point ({i}, {across_mm} mm): z = {z}, top {}",
                            p[2]
                        );
                        on_top += 1;
                        if across_mm == 0.0 {
                            centre_err.push((z - p[2]).abs());
                        }
                        continue;
                    }
                    let Some(z) = z else { continue };
                    // Within a pixel of the outline: one surface, never a mix of two: the top
                    // face, or where the nearest pixel shows something else, the table or a
                    // side face (a band of 1 to 2 pixels seen at 59 degrees), within 1 mm.
                    let others = strip.other_planes(uv[0], uv[1]);
                    if (z - p[2]).abs() <= 1e-3 {
                        on_top += 1;
                    } else if others.iter().any(|o| (z - o).abs() <= 1e-3) {
                        on_table += 1;
                    } else {
                        mixed += 1;
                    }
                }
            }
        }
        // The table is 3.4 to 4.7 mm behind the top face along these rays. Where the outline
        // crosses the window at a slant, a plane through a few pixels of both surfaces can
        // still win (measured: 4 of the 1428 points, up to 1.8 mm off the top face).
        eprintln!(
            "strip: {on_top} on top, {on_table} on another surface, {mixed} mixed of {total}"
        );
        assert!(
            on_top as f64 >= 0.85 * total as f64,
            "{on_top} + {on_table} of {total}"
        );
        assert!(
            mixed as f64 <= 0.01 * total as f64,
            "{mixed} mixed of {total}"
        );
        assert_eq!(centre_err.len(), 12 * 17, "centre-line points lost");
        let mean = centre_err.iter().sum::<f64>() / centre_err.len() as f64;
        let worst = centre_err.iter().fold(0.0f64, |m, e| m.max(*e));
        // The plane fit averages the 1 mm steps away (a single pixel's error is up to 0.5 mm
        // plus the slope across the sub-pixel offset, 1.7 mm per pixel here).
        assert!(
            mean < 0.1e-3 && worst < 0.3e-3,
            "centre line: mean {mean}, worst {worst}"
        );
        // A 1 px margin drops the outline instead: every lifted point is on the top face.
        let cfg = LiftConfig {
            edge_margin_px: 1.0,
            ..Default::default()
        };
        for step in 0..12 {
            let strip = Strip::new(15f64.to_radians() * step as f64);
            let img = strip.image();
            for across_mm in [-7.0, -2.5, 0.0, 2.5, 7.0] {
                let p = strip.top_point(0.01, across_mm * 1e-3);
                let uv = strip.k.project(p).unwrap();
                let z = lookup_depth(&img, uv, &strip.k, &cfg);
                if let Some(z) = z {
                    assert!((z - p[2]).abs() <= 1e-3, "step {step} {across_mm}: {z}");
                } else {
                    assert!(across_mm.abs() > 5.0, "step {step}: centre point dropped");
                }
            }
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
                plane_tolerance: 0.0,
                ..Default::default()
            },
            LiftConfig {
                edge_margin_px: f64::NAN,
                ..Default::default()
            },
            LiftConfig {
                max_slant_deg: 90.0,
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
