//! The paper's Fig. 2 from a discovery: the distance-MAD and affinity matrices sorted by
//! discovered link, and the reference frame's keypoints coloured by link with the joint axes.
//!
//! Images are drawn into memory (plotters' bitmap backend, text in the font shipped under
//! `assets/fonts`, so no system fonts are needed) and written as PNG atomically.

use origami_core::estimator::Discovery;
use origami_core::estimator::affinity::{MadMatrix, affinity};
use origami_core::image::RgbImage;
use origami_core::{Intrinsics, JointType, KinematicModel, OrigamiError, Result};
use plotters::prelude::*;
use plotters::style::colors::colormaps::ViridisRGB;
use std::sync::Once;

/// The font family every figure of the project draws its text in.
pub const FONT: &str = "sans-serif";

/// Registers the shipped DejaVu Sans as [`FONT`] (once per process).
pub fn ensure_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The bytes are a known-good TTF compiled into the binary, so this cannot fail at run
        // time unless the asset itself is replaced by a broken file; a figure without text is
        // still better than no figure then.
        let _ = plotters::style::register_font(
            FONT,
            FontStyle::Normal,
            include_bytes!("../../assets/fonts/DejaVuSans.ttf"),
        );
    });
}

fn draw_err<E: std::fmt::Debug>(e: E) -> OrigamiError {
    OrigamiError::Numerical(format!("drawing a figure failed: {e:?}"))
}

/// Colours of links 0, 1, 2, ... (repeating): distinct on white and for common colour blindness
/// (Okabe-Ito, then a few darker tones).
pub const LINK_COLOURS: [[u8; 3]; 10] = [
    [0, 114, 178],
    [230, 159, 0],
    [0, 158, 115],
    [204, 121, 167],
    [213, 94, 0],
    [86, 180, 233],
    [240, 228, 66],
    [90, 90, 90],
    [120, 60, 160],
    [160, 110, 40],
];

/// Colour of matrix cells without a value (pairs never seen together).
pub const NO_VALUE: [u8; 3] = [200, 200, 200];

/// The colour of discovered link `label` (outliers, label < 0, are black).
pub fn link_colour(label: i64) -> [u8; 3] {
    if label < 0 {
        [0, 0, 0]
    } else {
        LINK_COLOURS[label as usize % LINK_COLOURS.len()]
    }
}

/// A square matrix to draw as a heat map.
#[derive(Clone, Debug)]
pub struct Heatmap<'a> {
    /// Row-major n x n values; NaN marks a cell with no value.
    pub values: &'a [f64],
    /// Side length.
    pub n: usize,
    /// Title above the matrix.
    pub title: &'a str,
    /// Label of the colour bar (quantity and unit).
    pub bar_label: &'a str,
    /// Values mapped to the two ends of the colour map (clamped outside).
    pub range: (f64, f64),
    /// Indices where a new block (link) starts, drawn as white lines.
    pub boundaries: &'a [usize],
}

/// Where a heat map's cells lie in its image, so callers (and tests) can find cell (i, j).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MatrixArea {
    /// Left pixel of column 0.
    pub x0: u32,
    /// Top pixel of row 0.
    pub y0: u32,
    /// Pixels per cell side.
    pub cell: u32,
}

impl MatrixArea {
    /// The pixel at the centre of cell (row i, column j).
    pub fn centre(&self, i: usize, j: usize) -> (u32, u32) {
        (
            self.x0 + j as u32 * self.cell + self.cell / 2,
            self.y0 + i as u32 * self.cell + self.cell / 2,
        )
    }
}

/// The colour map value of `v` within `range` (viridis), or [`NO_VALUE`] for NaN.
pub fn heat_colour(v: f64, range: (f64, f64)) -> [u8; 3] {
    if v.is_nan() {
        return NO_VALUE;
    }
    let (lo, hi) = range;
    let span = (hi - lo).max(f64::MIN_POSITIVE);
    let h = ((v - lo) / span).clamp(0.0, 1.0) as f32;
    let c: RGBColor = ViridisRGB.get_color(h);
    [c.0, c.1, c.2]
}

fn put(buf: &mut [u8], width: u32, x: u32, y: u32, c: [u8; 3]) {
    let i = (y as usize * width as usize + x as usize) * 3;
    buf[i..i + 3].copy_from_slice(&c);
}

/// Draws a heat map with a colour bar; cells are `cell` pixels square (at least 1).
pub fn draw_heatmap(h: &Heatmap, cell: u32) -> Result<(RgbImage, MatrixArea)> {
    if h.n == 0 || h.values.len() != h.n * h.n {
        return Err(OrigamiError::invalid(format!(
            "heat map of side {} needs {} values, got {}",
            h.n,
            h.n * h.n,
            h.values.len()
        )));
    }
    if !(h.range.0.is_finite() && h.range.1.is_finite() && h.range.1 > h.range.0) {
        return Err(OrigamiError::invalid(format!(
            "heat map range {:?} must be finite and increasing",
            h.range
        )));
    }
    ensure_font();
    let cell = cell.max(1);
    let side = h.n as u32 * cell;
    let area = MatrixArea {
        x0: 40,
        y0: 50,
        cell,
    };
    let (bar_x, bar_w) = (area.x0 + side + 30, 24u32);
    let width = bar_x + bar_w + 90;
    let height = area.y0 + side + 50;
    let mut buf = vec![255u8; width as usize * height as usize * 3];
    // Cells and the bar are written straight into the buffer: exact pixel geometry, and far
    // fewer calls than one rectangle element per cell.
    for i in 0..h.n {
        for j in 0..h.n {
            let c = heat_colour(h.values[i * h.n + j], h.range);
            for dy in 0..cell {
                for dx in 0..cell {
                    put(
                        &mut buf,
                        width,
                        area.x0 + j as u32 * cell + dx,
                        area.y0 + i as u32 * cell + dy,
                        c,
                    );
                }
            }
        }
    }
    for y in 0..side {
        // Top of the bar is the top of the range.
        let v = h.range.1 - (h.range.1 - h.range.0) * (y as f64 + 0.5) / side as f64;
        let c = heat_colour(v, h.range);
        for x in 0..bar_w {
            put(&mut buf, width, bar_x + x, area.y0 + y, c);
        }
    }
    {
        let root = BitMapBackend::with_buffer(&mut buf, (width, height)).into_drawing_area();
        let text = TextStyle::from((FONT, 16).into_font()).color(&BLACK);
        let small = TextStyle::from((FONT, 12).into_font()).color(&BLACK);
        root.draw_text(h.title, &text, (area.x0 as i32, 14))
            .map_err(draw_err)?;
        let (x0, y0, s) = (area.x0 as i32, area.y0 as i32, side as i32);
        for &b in h.boundaries.iter().filter(|&&b| b > 0 && b < h.n) {
            let p = (b as u32 * cell) as i32;
            let white = WHITE.stroke_width(1);
            root.draw(&PathElement::new(
                vec![(x0 + p, y0), (x0 + p, y0 + s)],
                white,
            ))
            .map_err(draw_err)?;
            root.draw(&PathElement::new(
                vec![(x0, y0 + p), (x0 + s, y0 + p)],
                white,
            ))
            .map_err(draw_err)?;
        }
        root.draw(&Rectangle::new(
            [(x0 - 1, y0 - 1), (x0 + s, y0 + s)],
            BLACK.stroke_width(1),
        ))
        .map_err(draw_err)?;
        root.draw_text(
            "keypoints sorted by discovered link",
            &small,
            (x0, y0 + s + 12),
        )
        .map_err(draw_err)?;
        let (bx, bw) = (bar_x as i32, bar_w as i32);
        root.draw(&Rectangle::new(
            [(bx - 1, y0 - 1), (bx + bw, y0 + s)],
            BLACK.stroke_width(1),
        ))
        .map_err(draw_err)?;
        for k in 0..=4 {
            let f = k as f64 / 4.0;
            let v = h.range.1 - (h.range.1 - h.range.0) * f;
            let y = y0 + (f * (s - 1) as f64).round() as i32;
            root.draw(&PathElement::new(
                vec![(bx + bw, y), (bx + bw + 4, y)],
                BLACK.stroke_width(1),
            ))
            .map_err(draw_err)?;
            root.draw_text(&format_tick(v), &small, (bx + bw + 7, y - 6))
                .map_err(draw_err)?;
        }
        root.draw_text(h.bar_label, &small, (bx - 10, y0 + s + 12))
            .map_err(draw_err)?;
        root.present().map_err(draw_err)?;
    }
    Ok((RgbImage::new(width, height, buf)?, area))
}

fn format_tick(v: f64) -> String {
    let a = v.abs();
    if a >= 100.0 {
        format!("{v:.0}")
    } else if a >= 1.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

/// Keypoint order for the matrices: by discovered link, outliers last, then by index.
pub fn link_order(labels: &[i64]) -> (Vec<usize>, Vec<usize>) {
    let mut order: Vec<usize> = (0..labels.len()).collect();
    let key = |l: i64| if l < 0 { i64::MAX } else { l };
    order.sort_by_key(|&i| (key(labels[i]), i));
    let boundaries = (1..order.len())
        .filter(|&k| labels[order[k]] != labels[order[k - 1]])
        .collect();
    (order, boundaries)
}

fn permuted(values: &[f64], n: usize, order: &[usize]) -> Vec<f64> {
    let mut out = vec![f64::NAN; n * n];
    for (a, &i) in order.iter().enumerate() {
        for (b, &j) in order.iter().enumerate() {
            out[a * n + b] = values[i * n + j];
        }
    }
    out
}

/// The distance-MAD matrix in millimetres (NaN where a pair was discarded).
fn mad_mm(mad: &MadMatrix) -> Vec<f64> {
    let n = mad.len();
    let mut v = vec![f64::NAN; n * n];
    for i in 0..n {
        for j in 0..n {
            if let Some(m) = mad.get(i, j) {
                v[i * n + j] = m as f64 * 1e3;
            }
        }
    }
    v
}

/// The 95th percentile of the finite values: a colour range that a few far pairs do not wash out.
fn upper_range(values: &[f64]) -> f64 {
    let mut finite: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    if finite.is_empty() {
        return 1.0;
    }
    let k = ((finite.len() - 1) as f64 * 0.95).round() as usize;
    let (_, m, _) = finite.select_nth_unstable_by(k, f64::total_cmp);
    if *m > 0.0 { *m } else { 1.0 }
}

/// Where the keypoint figure's image pixels lie: pixel (u, v) of the camera is drawn at
/// `(x0 + u * scale, y0 + v * scale)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraArea {
    /// Left edge of the camera image in the figure.
    pub x0: f64,
    /// Top edge of the camera image in the figure.
    pub y0: f64,
    /// Figure pixels per camera pixel.
    pub scale: f64,
}

impl CameraArea {
    /// The figure pixel of camera pixel `uv`.
    pub fn to_figure(&self, uv: [f64; 2]) -> (i32, i32) {
        (
            (self.x0 + uv[0] * self.scale).round() as i32,
            (self.y0 + uv[1] * self.scale).round() as i32,
        )
    }
}

/// Length of a drawn joint axis either side of its origin (m).
const AXIS_HALF_LENGTH_M: f64 = 0.06;

/// Draws the reference frame's keypoints projected through `k`, coloured by discovered link,
/// with each joint's axis: revolute axes as a segment through the pivot, prismatic ones as an
/// arrow from the child link's centroid.
pub fn draw_keypoints(model: &KinematicModel, k: &Intrinsics) -> Result<(RgbImage, CameraArea)> {
    k.validate()?;
    ensure_font();
    // Small images are enlarged to about 512 px, large ones drawn at their size up to 2048 px
    // a side (a bigger camera, up to Intrinsics::validate's 65536 px, is shrunk to it).
    let side = k.width.max(k.height) as f64;
    let scale = (512.0 / side).clamp(1.0, 4.0).min(2048.0 / side);
    let cam = CameraArea {
        x0: 10.0,
        y0: 40.0,
        scale,
    };
    let img_w = (k.width as f64 * scale).round() as u32;
    let img_h = (k.height as f64 * scale).round() as u32;
    let legend_w = 210;
    let width = cam.x0 as u32 + img_w + legend_w;
    let height =
        (cam.y0 as u32 + img_h + 10).max(60 + 18 * (model.num_links() + model.joints.len()) as u32);
    let mut buf = vec![255u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (width, height)).into_drawing_area();
        let text = TextStyle::from((FONT, 16).into_font()).color(&BLACK);
        let small = TextStyle::from((FONT, 12).into_font()).color(&BLACK);
        let (ix, iy) = (cam.x0 as i32, cam.y0 as i32);
        root.draw(&Rectangle::new(
            [(ix, iy), (ix + img_w as i32, iy + img_h as i32)],
            RGBColor(236, 236, 236).filled(),
        ))
        .map_err(draw_err)?;
        root.draw_text(
            &format!(
                "reference frame {}: keypoints by discovered link",
                model.reference_frame
            ),
            &text,
            (ix, 12),
        )
        .map_err(draw_err)?;
        let inside = |uv: [f64; 2]| k.contains(uv);
        for (i, p) in model.reference_points.iter().enumerate() {
            let Some(p) = p else { continue };
            let Some(uv) = k.project(*p).filter(|&uv| inside(uv)) else {
                continue;
            };
            let label = model.labels.get(i).copied().unwrap_or(-1);
            let (x, y) = cam.to_figure(uv);
            if label < 0 {
                let s = BLACK.stroke_width(1);
                root.draw(&PathElement::new(vec![(x - 3, y - 3), (x + 3, y + 3)], s))
                    .map_err(draw_err)?;
                root.draw(&PathElement::new(vec![(x - 3, y + 3), (x + 3, y - 3)], s))
                    .map_err(draw_err)?;
            } else {
                let [r, g, b] = link_colour(label);
                root.draw(&Circle::new((x, y), 3, RGBColor(r, g, b).filled()))
                    .map_err(draw_err)?;
            }
        }
        let lx = ix + img_w as i32 + 16;
        let mut ly = iy;
        for link in &model.links {
            let [r, g, b] = link_colour(link.id as i64);
            root.draw(&Circle::new(
                (lx + 5, ly + 6),
                5,
                RGBColor(r, g, b).filled(),
            ))
            .map_err(draw_err)?;
            let root_mark = if link.id == model.root { " (root)" } else { "" };
            root.draw_text(
                &format!("link {}: {} points{root_mark}", link.id, link.num_keypoints),
                &small,
                (lx + 16, ly),
            )
            .map_err(draw_err)?;
            ly += 18;
        }
        for (j, joint) in model.joints.iter().enumerate() {
            let axis = joint.axis;
            let (start, end, kind) = match joint.joint_type {
                JointType::Revolute => {
                    let Some(o) = joint.origin else { continue };
                    let a = add(o, axis, -AXIS_HALF_LENGTH_M);
                    let b = add(o, axis, AXIS_HALF_LENGTH_M);
                    (a, b, "revolute")
                }
                JointType::Prismatic => {
                    let Some(c) = centroid(model, joint.child) else {
                        continue;
                    };
                    (c, add(c, axis, 2.0 * AXIS_HALF_LENGTH_M), "prismatic")
                }
            };
            let (Some(a), Some(b)) = (k.project(start), k.project(end)) else {
                continue;
            };
            let (pa, pb) = (cam.to_figure(a), cam.to_figure(b));
            root.draw(&PathElement::new(vec![pa, pb], BLACK.stroke_width(2)))
                .map_err(draw_err)?;
            if joint.joint_type == JointType::Revolute {
                let o = joint.origin.and_then(|o| k.project(o));
                if let Some(o) = o {
                    root.draw(&Circle::new(cam.to_figure(o), 5, BLACK.stroke_width(2)))
                        .map_err(draw_err)?;
                }
            } else {
                draw_arrow_head(&root, pa, pb)?;
            }
            root.draw_text(&format!("J{j}"), &small, (pb.0 + 4, pb.1 - 6))
                .map_err(draw_err)?;
            root.draw_text(
                &format!("J{j}: {kind}, link {} -> {}", joint.parent, joint.child),
                &small,
                (lx, ly),
            )
            .map_err(draw_err)?;
            ly += 18;
        }
        root.present().map_err(draw_err)?;
    }
    Ok((RgbImage::new(width, height, buf)?, cam))
}

fn draw_arrow_head<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    from: (i32, i32),
    to: (i32, i32),
) -> Result<()> {
    let (dx, dy) = ((to.0 - from.0) as f64, (to.1 - from.1) as f64);
    let len = dx.hypot(dy);
    if len < 1.0 {
        return Ok(());
    }
    let (ux, uy) = (dx / len, dy / len);
    let head = 8.0;
    let wing = |s: f64| {
        (
            (to.0 as f64 - head * ux + s * head * 0.5 * uy).round() as i32,
            (to.1 as f64 - head * uy - s * head * 0.5 * ux).round() as i32,
        )
    };
    root.draw(&Polygon::new(
        vec![to, wing(1.0), wing(-1.0)],
        BLACK.filled(),
    ))
    .map_err(draw_err)?;
    Ok(())
}

fn add(p: [f64; 3], d: [f64; 3], s: f64) -> [f64; 3] {
    [p[0] + s * d[0], p[1] + s * d[1], p[2] + s * d[2]]
}

fn centroid(model: &KinematicModel, link: usize) -> Option<[f64; 3]> {
    let pts: Vec<[f64; 3]> = model
        .labels
        .iter()
        .zip(&model.reference_points)
        .filter(|(l, _)| **l == link as i64)
        .filter_map(|(_, p)| *p)
        .collect();
    if pts.is_empty() {
        return None;
    }
    let n = pts.len() as f64;
    Some([0, 1, 2].map(|c| pts.iter().map(|p| p[c]).sum::<f64>() / n))
}

/// The file names of [`discovery_figures`], in its order.
pub const DISCOVERY_FIGURES: [&str; 3] = ["mad.png", "affinity.png", "keypoints.png"];

/// Draws a discovery's figures, [`DISCOVERY_FIGURES`] (the distance MAD and affinity
/// matrices sorted by link, the keypoints in the camera), as (file name, image); the caller
/// writes them, so that they can go out together with the model.
pub fn discovery_figures(d: &Discovery, k: &Intrinsics) -> Result<Vec<(&'static str, RgbImage)>> {
    let n = d.mad.len();
    if n == 0 {
        return Err(OrigamiError::invalid(
            "a discovery of no keypoints has no figures",
        ));
    }
    let (order, boundaries) = link_order(&d.model.labels);
    // About 512 pixels for the matrix whatever the number of keypoints.
    let cell = (512 / n as u32).clamp(1, 16);
    let mad = permuted(&mad_mm(&d.mad), n, &order);
    let mad_hi = upper_range(&mad);
    let (mad_img, _) = draw_heatmap(
        &Heatmap {
            values: &mad,
            n,
            title: "pairwise distance MAD, sorted by discovered link",
            bar_label: "MAD (mm)",
            range: (0.0, mad_hi),
            boundaries: &boundaries,
        },
        cell,
    )?;
    let w = affinity(&d.mad, d.gamma_m as f32);
    let w = permuted(&w, n, &order);
    let (aff_img, _) = draw_heatmap(
        &Heatmap {
            values: &w,
            n,
            title: &format!(
                "affinity exp(-m^2/gamma^2), gamma = {:.2} mm",
                d.gamma_m * 1e3
            ),
            bar_label: "affinity",
            range: (0.0, 1.0),
            boundaries: &boundaries,
        },
        cell,
    )?;
    let (kp_img, _) = draw_keypoints(&d.model, k)?;
    Ok(DISCOVERY_FIGURES
        .into_iter()
        .zip([mad_img, aff_img, kp_img])
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use origami_core::Link;

    #[test]
    fn heatmap_cells_carry_the_colour_of_their_value() {
        let values = [0.0, 0.5, 1.0, f64::NAN];
        let h = Heatmap {
            values: &values,
            n: 2,
            title: "t",
            bar_label: "v",
            range: (0.0, 1.0),
            boundaries: &[1],
        };
        let (img, area) = draw_heatmap(&h, 20).unwrap();
        // Away from the white boundary line through the middle.
        let at = |i, j| {
            let (x, y) = area.centre(i, j);
            img.pixel(x - 4, y - 4).unwrap()
        };
        assert_eq!(at(0, 0), heat_colour(0.0, (0.0, 1.0)));
        assert_eq!(at(0, 1), heat_colour(0.5, (0.0, 1.0)));
        assert_eq!(at(1, 0), heat_colour(1.0, (0.0, 1.0)));
        assert_eq!(at(1, 1), NO_VALUE);
        assert_ne!(heat_colour(0.0, (0.0, 1.0)), heat_colour(1.0, (0.0, 1.0)));
        // The block boundary at index 1 is a white line.
        assert_eq!(
            img.pixel(area.x0 + 20, area.y0 + 5).unwrap(),
            [255, 255, 255]
        );
    }

    #[test]
    fn heatmap_rejects_bad_shapes_and_ranges() {
        let v = [0.0; 3];
        let mut h = Heatmap {
            values: &v,
            n: 2,
            title: "",
            bar_label: "",
            range: (0.0, 1.0),
            boundaries: &[],
        };
        assert!(draw_heatmap(&h, 4).is_err());
        let v4 = [0.0; 4];
        h.values = &v4;
        h.range = (1.0, 1.0);
        assert!(draw_heatmap(&h, 4).is_err());
    }

    #[test]
    fn link_order_groups_links_and_puts_outliers_last() {
        let (order, b) = link_order(&[1, 0, -1, 1, 0]);
        assert_eq!(order, vec![1, 4, 0, 3, 2]);
        assert_eq!(b, vec![2, 4]);
    }

    #[test]
    fn keypoints_are_drawn_where_the_camera_sees_them_in_their_link_colour() {
        let k = Intrinsics::default_256();
        let pts = [[-0.05, 0.0, 0.5], [0.05, 0.02, 0.5], [0.0, -0.05, 0.6]];
        let model = KinematicModel {
            format: origami_core::model::MODEL_FORMAT.into(),
            num_keypoints: 3,
            labels: vec![0, 1, -1],
            root: 0,
            links: vec![
                Link {
                    id: 0,
                    num_keypoints: 1,
                },
                Link {
                    id: 1,
                    num_keypoints: 1,
                },
            ],
            joints: vec![],
            reference_frame: 0,
            reference_points: pts.iter().map(|p| Some(*p)).collect(),
            warnings: vec![],
            diagnostics: None,
        };
        let (img, cam) = draw_keypoints(&model, &k).unwrap();
        for (i, p) in pts.iter().enumerate().take(2) {
            let (x, y) = cam.to_figure(k.project(*p).unwrap());
            assert_eq!(
                img.pixel(x as u32, y as u32).unwrap(),
                link_colour(i as i64),
                "point {i}"
            );
        }
        let (x, y) = cam.to_figure(k.project(pts[2]).unwrap());
        assert_eq!(img.pixel(x as u32, y as u32).unwrap(), [0, 0, 0]);
    }
}
