//! Pictures people can look at: RGB-D frames as PNG files and episodes as animated GIFs.

use super::RgbdFrame;
use origami_core::error::{OrigamiError, Result};
use origami_core::fsutil::write_atomic;
use origami_core::image::RgbImage;
use std::path::Path;

/// Writes `<dir>/<stem>_rgb.png` (8-bit RGB) and `<dir>/<stem>_depth.png` (16-bit depth in
/// millimetres, 0 = no surface, FORMATS.md §1), creating `dir`; returns both paths.
pub fn save_rgbd_pngs(
    frame: &RgbdFrame,
    dir: &Path,
    stem: &str,
) -> Result<(std::path::PathBuf, std::path::PathBuf)> {
    std::fs::create_dir_all(dir).map_err(|e| OrigamiError::io(dir, e))?;
    let rgb_path = dir.join(format!("{stem}_rgb.png"));
    let depth_path = dir.join(format!("{stem}_depth.png"));
    frame.to_rgb_image()?.write_png(&rgb_path)?;
    frame.to_depth_image()?.write(&depth_path)?;
    Ok((rgb_path, depth_path))
}

/// Writes frames as an animated GIF looping forever at `fps` frames per second (GIF delays
/// are whole hundredths of a second), atomically: the file appears whole or not at all.
pub fn write_gif(path: &Path, frames: &[RgbImage], fps: f64) -> Result<()> {
    let first = frames
        .first()
        .ok_or_else(|| OrigamiError::invalid("a GIF needs at least one frame"))?;
    if !(fps.is_finite() && fps > 0.0 && fps <= 100.0) {
        return Err(OrigamiError::invalid(format!(
            "GIF frame rate must be in (0, 100] frames/s, got {fps}"
        )));
    }
    let (w, h) = (first.width, first.height);
    let (w16, h16) = match (u16::try_from(w), u16::try_from(h)) {
        (Ok(a), Ok(b)) if a > 0 && b > 0 => (a, b),
        _ => {
            return Err(OrigamiError::invalid(format!(
                "GIF frames must be 1..=65535 pixels a side, got {w} x {h}"
            )));
        }
    };
    for (i, f) in frames.iter().enumerate() {
        if (f.width, f.height) != (w, h) || f.data.len() != 3 * w as usize * h as usize {
            return Err(OrigamiError::invalid(format!(
                "GIF frame {i} is {} x {} with {} bytes; frame 0 is {w} x {h}",
                f.width,
                f.height,
                f.data.len()
            )));
        }
    }
    let delay = ((100.0 / fps).round() as u16).max(1);
    let gif_err = |e: gif::EncodingError| OrigamiError::invalid(format!("GIF encoding: {e}"));
    let mut bytes = Vec::new();
    {
        let mut enc = gif::Encoder::new(&mut bytes, w16, h16, &[]).map_err(gif_err)?;
        enc.set_repeat(gif::Repeat::Infinite).map_err(gif_err)?;
        for f in frames {
            // Speed 10: NeuQuant's suggested balance of palette quality and time.
            let mut frame = gif::Frame::from_rgb_speed(w16, h16, &f.data, 10);
            frame.delay = delay;
            enc.write_frame(&frame).map_err(gif_err)?;
        }
    }
    write_atomic(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image(w: u32, h: u32, shade: u8) -> RgbImage {
        let data = (0..w * h)
            .flat_map(|i| [shade, (i % 256) as u8, 255 - shade])
            .collect();
        RgbImage::new(w, h, data).unwrap()
    }

    #[test]
    fn gif_decodes_back_with_its_frame_count_size_and_delay() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("episode.gif");
        let frames: Vec<_> = (0..5).map(|k| image(20, 12, 40 * k)).collect();
        write_gif(&path, &frames, 25.0).unwrap();
        let file = std::fs::File::open(&path).unwrap();
        let mut opts = gif::DecodeOptions::new();
        opts.set_color_output(gif::ColorOutput::RGBA);
        let mut dec = opts.read_info(file).unwrap();
        assert_eq!((dec.width(), dec.height()), (20, 12));
        let mut count = 0;
        while let Some(f) = dec.read_next_frame().unwrap() {
            assert_eq!((f.width, f.height), (20, 12));
            assert_eq!(f.delay, 4);
            // A two-colour-channel gradient survives quantisation closely.
            let px = &f.buffer[..4];
            assert!(
                (px[0] as i32 - 40 * count).abs() <= 8,
                "{px:?} frame {count}"
            );
            count += 1;
        }
        assert_eq!(count, 5);
    }

    #[test]
    fn bad_gif_inputs_are_errors_and_leave_no_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.gif");
        assert!(write_gif(&path, &[], 10.0).is_err());
        assert!(write_gif(&path, &[image(4, 4, 0)], 0.0).is_err());
        assert!(write_gif(&path, &[image(4, 4, 0), image(5, 4, 0)], 10.0).is_err());
        assert!(!path.exists());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    }
}
