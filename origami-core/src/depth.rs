//! Depth frames as 16-bit grayscale PNG (FORMATS.md §1): one file per frame, in depth units
//! of the intrinsics' `depth_scale` (millimetres for RealSense), 0 where the sensor has no depth.

use crate::error::{OrigamiError, Result};
use crate::fsutil;
use std::fs::File;
use std::io::{self, BufReader};
use std::path::{Path, PathBuf};

/// One depth frame: `data[y * width + x]` in depth units, 0 = no depth.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DepthImage {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Row-major depth values; 0 marks a pixel without depth.
    pub data: Vec<u16>,
}

impl DepthImage {
    /// Builds an image, checking that `data` holds width x height values.
    pub fn new(width: u32, height: u32, data: Vec<u16>) -> Result<Self> {
        let expected = width as usize * height as usize;
        if data.len() != expected {
            return Err(OrigamiError::invalid(format!(
                "depth image data has {} values, expected {width} x {height} = {expected}",
                data.len()
            )));
        }
        Ok(Self {
            width,
            height,
            data,
        })
    }

    /// Depth value of pixel (x, y) (column, row); panics out of range like slice indexing.
    #[inline]
    pub fn get(&self, x: u32, y: u32) -> u16 {
        assert!(
            x < self.width && y < self.height,
            "pixel ({x}, {y}) out of range"
        );
        self.data[y as usize * self.width as usize + x as usize]
    }

    /// Reads a 16-bit grayscale PNG; any other PNG kind is a [`OrigamiError::BadFile`], since
    /// an 8-bit or colour image holds no millimetres.
    pub fn read(path: &Path) -> Result<Self> {
        let bad = |msg: String| OrigamiError::bad_file(path, None, msg);
        let file = File::open(path).map_err(|e| bad(format!("cannot open: {e}")))?;
        let decoder = png::Decoder::new(BufReader::new(file));
        let mut reader = decoder
            .read_info()
            .map_err(|e| bad(format!("not a readable PNG: {e}")))?;
        let (color, bits) = reader.output_color_type();
        if color != png::ColorType::Grayscale || bits != png::BitDepth::Sixteen {
            return Err(bad(format!(
                "is a {}-bit {color:?} PNG, expected 16-bit grayscale depth",
                bits as u8
            )));
        }
        let size = reader
            .output_buffer_size()
            .ok_or_else(|| bad("image too large".into()))?;
        let mut buf = vec![0u8; size];
        let info = reader
            .next_frame(&mut buf)
            .map_err(|e| bad(format!("cannot decode (corrupt or truncated PNG): {e}")))?;
        // PNG stores 16-bit samples big-endian.
        let data = buf[..info.buffer_size()]
            .chunks_exact(2)
            .map(|b| u16::from_be_bytes([b[0], b[1]]))
            .collect();
        Self::new(info.width, info.height, data).map_err(|e| bad(e.to_string()))
    }

    /// Writes the image as a 16-bit grayscale PNG, atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        if self.data.len() != self.width as usize * self.height as usize || self.data.is_empty() {
            return Err(OrigamiError::invalid(format!(
                "depth image of {} x {} with {} values cannot be written",
                self.width,
                self.height,
                self.data.len()
            )));
        }
        // Encode in memory so that every encoder error is seen before the file is touched.
        let bytes = self
            .encode_png()
            .map_err(|e| OrigamiError::io(path, io::Error::from(e)))?;
        fsutil::write_atomic(path, &bytes)
    }

    fn encode_png(&self) -> std::result::Result<Vec<u8>, png::EncodingError> {
        let samples: Vec<u8> = self.data.iter().flat_map(|v| v.to_be_bytes()).collect();
        let mut bytes = Vec::new();
        let mut enc = png::Encoder::new(&mut bytes, self.width, self.height);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Sixteen);
        let mut writer = enc.write_header()?;
        writer.write_image_data(&samples)?;
        writer.finish()?;
        Ok(bytes)
    }
}

/// The PNG files of `dir` (extension `.png`, any case), sorted by file name: the frame order.
pub fn depth_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let bad = |msg: String| OrigamiError::bad_file(dir, None, msg);
    let entries =
        std::fs::read_dir(dir).map_err(|e| bad(format!("cannot list the depth folder: {e}")))?;
    let mut files = Vec::new();
    for entry in entries {
        let path = entry
            .map_err(|e| bad(format!("cannot list the depth folder: {e}")))?
            .path();
        let is_png = path
            .extension()
            .is_some_and(|x| x.eq_ignore_ascii_case("png"));
        if is_png && path.is_file() {
            files.push(path);
        }
    }
    // Byte-wise name order, so that frame_0009.png < frame_0010.png as the contract says.
    files.sort_by(|a, b| a.file_name().cmp(&b.file_name()));
    Ok(files)
}

/// Loads every depth PNG of `dir` in lexical order (frame order). Errors when the folder has
/// no PNG, when a file is not 16-bit grayscale, or when the frames differ in size.
pub fn load_depth_dir(dir: &Path) -> Result<Vec<DepthImage>> {
    let files = depth_files(dir)?;
    if files.is_empty() {
        return Err(OrigamiError::bad_file(
            dir,
            None,
            "holds no .png depth frame",
        ));
    }
    let mut frames: Vec<DepthImage> = Vec::with_capacity(files.len());
    for path in &files {
        let img = DepthImage::read(path)?;
        if let Some(first) = frames.first()
            && (img.width, img.height) != (first.width, first.height)
        {
            return Err(OrigamiError::bad_file(
                path,
                None,
                format!(
                    "is {} x {}, but {} is {} x {}; all depth frames must have one size",
                    img.width,
                    img.height,
                    files[0].display(),
                    first.width,
                    first.height
                ),
            ));
        }
        frames.push(img);
    }
    Ok(frames)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::BufWriter;

    #[test]
    fn png_round_trip_keeps_every_value() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("d.png");
        let data: Vec<u16> = (0..12u16)
            .map(|v| v.wrapping_mul(5471))
            .chain([0, u16::MAX])
            .collect();
        let img = DepthImage::new(7, 2, data).unwrap();
        img.write(&p).unwrap();
        assert_eq!(DepthImage::read(&p).unwrap(), img);
        assert_eq!(img.get(6, 1), u16::MAX);
    }

    #[test]
    fn dir_is_read_in_lexical_order_and_checked() {
        let dir = tempfile::tempdir().unwrap();
        let err = load_depth_dir(dir.path()).unwrap_err();
        assert!(
            err.is_bad_input() && err.to_string().contains("no .png"),
            "{err}"
        );
        for (name, v) in [("f10.png", 3u16), ("f02.png", 1), ("f09.PNG", 2)] {
            DepthImage::new(2, 2, vec![v; 4])
                .unwrap()
                .write(&dir.path().join(name))
                .unwrap();
        }
        std::fs::write(dir.path().join("notes.txt"), "not a frame").unwrap();
        let frames = load_depth_dir(dir.path()).unwrap();
        let firsts: Vec<u16> = frames.iter().map(|f| f.data[0]).collect();
        assert_eq!(firsts, vec![1, 2, 3]);
        DepthImage::new(3, 2, vec![0; 6])
            .unwrap()
            .write(&dir.path().join("f11.png"))
            .unwrap();
        let err = load_depth_dir(dir.path()).unwrap_err();
        assert!(
            err.to_string().contains("f11.png") && err.to_string().contains("one size"),
            "{err}"
        );
    }

    #[test]
    fn rejects_8bit_and_garbage() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("rgb.png");
        let f = std::fs::File::create(&p).unwrap();
        let mut enc = png::Encoder::new(BufWriter::new(f), 2, 1);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().unwrap();
        w.write_image_data(&[0; 6]).unwrap();
        w.finish().unwrap();
        let err = DepthImage::read(&p).unwrap_err();
        assert!(
            err.is_bad_input() && err.to_string().contains("16-bit grayscale"),
            "{err}"
        );
        let g = dir.path().join("garbage.png");
        std::fs::write(&g, b"\x89PNG\r\n\x1a\n garbage").unwrap();
        assert!(DepthImage::read(&g).unwrap_err().is_bad_input());
        // A truncated file: the header is there, the pixels are not.
        let ok = dir.path().join("ok.png");
        DepthImage::new(64, 64, vec![1234; 64 * 64])
            .unwrap()
            .write(&ok)
            .unwrap();
        let bytes = std::fs::read(&ok).unwrap();
        std::fs::write(&g, &bytes[..bytes.len() / 2]).unwrap();
        assert!(DepthImage::read(&g).unwrap_err().is_bad_input());
    }
}
