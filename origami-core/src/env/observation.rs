//! Observations: the values that match a [`Space`](super::Space), and how policies read them.

use super::space::ImageSpace;
use crate::error::{OrigamiError, Result};
use std::collections::{BTreeMap, VecDeque};

/// A u8 image in CHW order in one contiguous buffer: `data[(c * height + y) * width + x]`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ImageObs {
    channels: usize,
    height: usize,
    width: usize,
    data: Vec<u8>,
}

impl ImageObs {
    /// An image from its CHW bytes; fails when their count does not match the shape.
    pub fn new(channels: usize, height: usize, width: usize, data: Vec<u8>) -> Result<Self> {
        let expected = channels * height * width;
        if data.len() != expected {
            return Err(OrigamiError::invalid(format!(
                "image {channels}x{height}x{width} needs {expected} bytes, got {}",
                data.len()
            )));
        }
        Ok(Self {
            channels,
            height,
            width,
            data,
        })
    }

    /// An all-black image of the given shape.
    pub fn zeros(channels: usize, height: usize, width: usize) -> Self {
        Self {
            channels,
            height,
            width,
            data: vec![0; channels * height * width],
        }
    }

    /// Number of channels (frames times channels per frame, when stacked).
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// `[channels, height, width]`.
    pub fn shape(&self) -> [usize; 3] {
        [self.channels, self.height, self.width]
    }

    /// The CHW bytes.
    pub fn data(&self) -> &[u8] {
        &self.data
    }

    /// The CHW bytes, to draw into; the shape cannot change through them.
    pub fn data_mut(&mut self) -> &mut [u8] {
        &mut self.data
    }

    /// The CHW bytes, handing over the buffer.
    pub fn into_data(self) -> Vec<u8> {
        self.data
    }

    /// The pixel at channel `c`, row `y`, column `x`, or None outside the image.
    pub fn get(&self, c: usize, y: usize, x: usize) -> Option<u8> {
        (c < self.channels && y < self.height && x < self.width)
            .then(|| self.data[(c * self.height + y) * self.width + x])
    }

    /// Frames of equal height and width concatenated along the channel axis, first frame first.
    pub fn stack(frames: &[ImageObs]) -> Result<ImageObs> {
        let first = frames
            .first()
            .ok_or_else(|| OrigamiError::invalid("stack of no frames"))?;
        let (h, w) = (first.height, first.width);
        if let Some(bad) = frames.iter().find(|f| (f.height, f.width) != (h, w)) {
            return Err(OrigamiError::invalid(format!(
                "cannot stack a {}x{} frame onto {h}x{w} frames",
                bad.height, bad.width
            )));
        }
        // CHW makes channel-axis concatenation a plain concatenation of the buffers.
        let data: Vec<u8> = frames.iter().flat_map(|f| f.data.iter().copied()).collect();
        let channels = frames.iter().map(|f| f.channels).sum();
        Ok(ImageObs {
            channels,
            height: h,
            width: w,
            data,
        })
    }
}

/// Keeps the last `frame_stack` frames of an episode and hands them out stacked, oldest first,
/// as pixel baselines (DrQ-v2) feed their encoders.
#[derive(Clone, Debug)]
pub struct FrameStacker {
    space: ImageSpace,
    frames: VecDeque<ImageObs>,
}

impl FrameStacker {
    /// A stacker whose frames have `space`'s per-frame shape and whose output is `space`.
    pub fn new(space: ImageSpace) -> Self {
        Self {
            space,
            frames: VecDeque::with_capacity(space.frame_stack()),
        }
    }

    /// Starts an episode: the stack is filled with copies of its first frame.
    pub fn reset(&mut self, frame: ImageObs) -> Result<ImageObs> {
        self.check_frame(&frame)?;
        self.frames.clear();
        for _ in 1..self.space.frame_stack() {
            self.frames.push_back(frame.clone());
        }
        self.frames.push_back(frame);
        Ok(self.stacked())
    }

    /// Adds the newest frame, drops the oldest, and returns the stack.
    pub fn push(&mut self, frame: ImageObs) -> Result<ImageObs> {
        if self.frames.is_empty() {
            return Err(OrigamiError::Env("frame stacker: push before reset".into()));
        }
        self.check_frame(&frame)?;
        self.frames.pop_front();
        self.frames.push_back(frame);
        Ok(self.stacked())
    }

    fn check_frame(&self, frame: &ImageObs) -> Result<()> {
        let s = &self.space;
        let want = [s.channels(), s.height(), s.width()];
        if frame.shape() != want {
            return Err(OrigamiError::invalid(format!(
                "frame stacker: frame shape {:?}, expected {want:?}",
                frame.shape()
            )));
        }
        Ok(())
    }

    fn stacked(&self) -> ImageObs {
        // Frames were checked on the way in, so only the buffers need joining.
        let data = self
            .frames
            .iter()
            .flat_map(|f| f.data.iter().copied())
            .collect();
        let s = &self.space;
        ImageObs {
            channels: s.total_channels(),
            height: s.height(),
            width: s.width(),
            data,
        }
    }
}

/// One observation, matching a [`Space`](super::Space) of the same variant.
#[derive(Clone, Debug, PartialEq)]
pub enum Observation {
    /// An f32 vector (a [`Space::Box`](super::Space::Box) element).
    Vector(Vec<f32>),
    /// A u8 CHW image, possibly frame-stacked.
    Image(ImageObs),
    /// Named parts, sorted by name; e.g. "current" and "goal" images and a "state" vector.
    Dict(BTreeMap<String, Observation>),
}

impl Observation {
    /// Shorthand for an [`Observation::Dict`] of the given named parts.
    pub fn dict<K: Into<String>>(parts: impl IntoIterator<Item = (K, Observation)>) -> Self {
        Self::Dict(parts.into_iter().map(|(k, o)| (k.into(), o)).collect())
    }

    /// The vector, when this is one.
    pub fn as_vector(&self) -> Option<&[f32]> {
        match self {
            Self::Vector(v) => Some(v),
            _ => None,
        }
    }

    /// The image, when this is one.
    pub fn as_image(&self) -> Option<&ImageObs> {
        match self {
            Self::Image(i) => Some(i),
            _ => None,
        }
    }

    /// The named parts, when this is a composite.
    pub fn as_dict(&self) -> Option<&BTreeMap<String, Observation>> {
        match self {
            Self::Dict(d) => Some(d),
            _ => None,
        }
    }

    /// The part called `name` of a composite.
    pub fn get(&self, name: &str) -> Option<&Observation> {
        self.as_dict()?.get(name)
    }

    /// All vector values in one `Vec<f32>` for an MLP policy. Order: a vector as is; a composite
    /// part by part in ascending name order (byte-wise, as `BTreeMap` sorts), depth first.
    /// Fails when an image is inside, since pixels need an encoder, not a flat vector.
    pub fn flatten(&self) -> Result<Vec<f32>> {
        let mut out = Vec::new();
        self.flatten_into(&mut out)?;
        Ok(out)
    }

    /// [`flatten`](Self::flatten), appending to `out` so a batch can share one buffer; on
    /// error `out` may hold a partial observation.
    pub fn flatten_into(&self, out: &mut Vec<f32>) -> Result<()> {
        match self {
            Self::Vector(v) => out.extend_from_slice(v),
            Self::Image(_) => {
                return Err(OrigamiError::invalid(
                    "cannot flatten an image observation into a vector",
                ));
            }
            Self::Dict(parts) => {
                for part in parts.values() {
                    part.flatten_into(out)?;
                }
            }
        }
        Ok(())
    }

    /// Flattens observations row after row into one row-major `[n, flat_dim]` buffer.
    pub fn flatten_batch<'a>(obs: impl IntoIterator<Item = &'a Observation>) -> Result<Vec<f32>> {
        let mut out = Vec::new();
        for o in obs {
            o.flatten_into(&mut out)?;
        }
        Ok(out)
    }

    pub(crate) fn kind(&self) -> &'static str {
        match self {
            Self::Vector(_) => "vector",
            Self::Image(_) => "image",
            Self::Dict(_) => "dict",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{BoxSpace, Space};

    #[test]
    fn flatten_orders_parts_by_name_depth_first() {
        let obs = Observation::dict([
            ("state", Observation::Vector(vec![1.0, 2.0])),
            ("goal", Observation::Vector(vec![3.0])),
            (
                "arm",
                Observation::dict([
                    ("z", Observation::Vector(vec![4.0])),
                    ("B", Observation::Vector(vec![5.0])),
                ]),
            ),
        ]);
        // "arm" < "goal" < "state"; inside "arm", uppercase "B" sorts before "z".
        assert_eq!(obs.flatten().unwrap(), vec![5.0, 4.0, 3.0, 1.0, 2.0]);
        let space = Space::dict([
            ("state", Space::Box(BoxSpace::cube(2, -9.0, 9.0).unwrap())),
            ("goal", Space::Box(BoxSpace::cube(1, -9.0, 9.0).unwrap())),
            (
                "arm",
                Space::dict([
                    ("z", Space::Box(BoxSpace::cube(1, -9.0, 9.0).unwrap())),
                    ("B", Space::Box(BoxSpace::cube(1, -9.0, 9.0).unwrap())),
                ]),
            ),
        ]);
        assert!(space.contains(&obs));
        assert_eq!(space.flat_dim(), Some(5));
        let batch = Observation::flatten_batch([&obs, &obs]).unwrap();
        assert_eq!(batch.len(), 10);
        assert_eq!(&batch[5..], &[5.0, 4.0, 3.0, 1.0, 2.0]);
    }

    #[test]
    fn flatten_refuses_images() {
        let obs = Observation::dict([
            ("state", Observation::Vector(vec![1.0])),
            ("current", Observation::Image(ImageObs::zeros(1, 1, 1))),
        ]);
        assert!(obs.flatten().is_err());
        assert_eq!(
            obs.get("state").and_then(Observation::as_vector),
            Some(&[1.0][..])
        );
    }

    #[test]
    fn image_indexing_is_chw() {
        let img = ImageObs::new(2, 2, 3, (0..12).collect()).unwrap();
        assert_eq!(img.get(0, 0, 2), Some(2));
        assert_eq!(img.get(0, 1, 0), Some(3));
        assert_eq!(img.get(1, 0, 0), Some(6));
        assert_eq!(img.get(1, 1, 2), Some(11));
        assert_eq!(img.get(2, 0, 0), None);
        assert!(ImageObs::new(2, 2, 3, vec![0; 11]).is_err());
    }

    #[test]
    fn frame_stacker_keeps_oldest_first() {
        let frame = |v: u8| ImageObs::new(1, 1, 2, vec![v, v + 100]).unwrap();
        let space = ImageSpace::new(1, 1, 2)
            .unwrap()
            .with_frame_stack(3)
            .unwrap();
        let mut stacker = FrameStacker::new(space);
        assert!(stacker.push(frame(0)).is_err());
        let s0 = stacker.reset(frame(1)).unwrap();
        assert!(space.contains(&s0));
        assert_eq!(s0.data(), &[1, 101, 1, 101, 1, 101]);
        stacker.push(frame(2)).unwrap();
        let s2 = stacker.push(frame(3)).unwrap();
        assert_eq!(s2.data(), &[1, 101, 2, 102, 3, 103]);
        let s3 = stacker.push(frame(4)).unwrap();
        assert_eq!(s3.data(), &[2, 102, 3, 103, 4, 104]);
        assert!(stacker.push(ImageObs::zeros(2, 1, 2)).is_err());
        // A new episode must not see the previous episode's frames.
        assert_eq!(
            stacker.reset(frame(9)).unwrap().data(),
            &[9, 109, 9, 109, 9, 109]
        );
    }
}
