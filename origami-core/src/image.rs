//! 8-bit RGB images as PNG files: what figures, renderers and videos write.

use crate::error::{OrigamiError, Result};
use crate::fsutil;
use std::io;
use std::path::Path;

/// An 8-bit RGB image, rows top to bottom, `data[(y * width + x) * 3 + c]`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RgbImage {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Interleaved RGB bytes.
    pub data: Vec<u8>,
}

impl RgbImage {
    /// An image from its interleaved bytes; fails when their count does not match the size.
    pub fn new(width: u32, height: u32, data: Vec<u8>) -> Result<Self> {
        let expected = width as usize * height as usize * 3;
        if width == 0 || height == 0 || data.len() != expected {
            return Err(OrigamiError::invalid(format!(
                "an RGB image of {width} x {height} needs {expected} bytes (and a non-zero size), got {}",
                data.len()
            )));
        }
        Ok(Self {
            width,
            height,
            data,
        })
    }

    /// The pixel at column `x`, row `y`, or None outside the image.
    pub fn pixel(&self, x: u32, y: u32) -> Option<[u8; 3]> {
        (x < self.width && y < self.height).then(|| {
            let i = (y as usize * self.width as usize + x as usize) * 3;
            [self.data[i], self.data[i + 1], self.data[i + 2]]
        })
    }

    /// Encodes the image as PNG in memory.
    pub fn encode_png(&self) -> Result<Vec<u8>> {
        let mut bytes = Vec::new();
        let encoded = (|| {
            let mut enc = png::Encoder::new(&mut bytes, self.width, self.height);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut writer = enc.write_header()?;
            writer.write_image_data(&self.data)?;
            writer.finish()
        })();
        encoded.map_err(|e| OrigamiError::Numerical(format!("PNG encoding failed: {e}")))?;
        Ok(bytes)
    }

    /// Writes the image as an RGB PNG, atomically (encoded fully before the file is touched).
    pub fn write_png(&self, path: &Path) -> Result<()> {
        let bytes = self.encode_png()?;
        fsutil::write_atomic(path, &bytes)
    }

    /// Reads an 8-bit RGB or RGBA PNG (alpha dropped), naming the file on error.
    pub fn read_png(path: &Path) -> Result<Self> {
        let bad = |msg: String| OrigamiError::bad_file(path, None, msg);
        let bytes = fsutil::read_input(path)?;
        let decoder = png::Decoder::new(io::Cursor::new(bytes));
        let mut reader = decoder
            .read_info()
            .map_err(|e| bad(format!("not a readable PNG: {e}")))?;
        let size = reader
            .output_buffer_size()
            .ok_or_else(|| bad("PNG too large to decode".into()))?;
        let mut buf = vec![0u8; size];
        let info = reader
            .next_frame(&mut buf)
            .map_err(|e| bad(format!("PNG decoding failed: {e}")))?;
        if info.bit_depth != png::BitDepth::Eight {
            return Err(bad(format!(
                "expected 8-bit samples, got {:?}",
                info.bit_depth
            )));
        }
        let data: Vec<u8> = match info.color_type {
            png::ColorType::Rgb => buf[..info.buffer_size()].to_vec(),
            png::ColorType::Rgba => buf[..info.buffer_size()]
                .chunks_exact(4)
                .flat_map(|p| [p[0], p[1], p[2]])
                .collect(),
            other => return Err(bad(format!("expected an RGB or RGBA PNG, got {other:?}"))),
        };
        Self::new(info.width, info.height, data).map_err(|e| bad(e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_round_trip_keeps_every_pixel() {
        let (w, h) = (7u32, 5u32);
        let data: Vec<u8> = (0..w * h * 3).map(|i| (i * 37 % 251) as u8).collect();
        let img = RgbImage::new(w, h, data).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.png");
        img.write_png(&path).unwrap();
        assert_eq!(RgbImage::read_png(&path).unwrap(), img);
        assert_eq!(
            img.pixel(6, 4),
            Some([img.data[102], img.data[103], img.data[104]])
        );
        assert_eq!(img.pixel(7, 0), None);
    }

    #[test]
    fn wrong_sizes_and_bad_files_are_errors() {
        assert!(RgbImage::new(2, 2, vec![0; 11]).is_err());
        assert!(RgbImage::new(0, 2, vec![]).is_err());
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("not.png");
        std::fs::write(&path, b"hello").unwrap();
        let e = RgbImage::read_png(&path).unwrap_err().to_string();
        assert!(e.contains("not.png"), "{e}");
    }
}
