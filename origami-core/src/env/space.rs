//! Observation and action spaces: what values an environment hands out and accepts.

use super::observation::{ImageObs, Observation};
use super::strip_invalid;
use crate::error::{OrigamiError, Result};
use rand::{Rng, RngExt};
use rand_distr::{Exp1, StandardNormal};
use std::collections::BTreeMap;

/// A box of f32 vectors with per-dimension bounds (Gymnasium's `Box`); bounds may be infinite.
#[derive(Clone, Debug, PartialEq)]
pub struct BoxSpace {
    low: Vec<f32>,
    high: Vec<f32>,
    shape: Vec<usize>,
}

impl BoxSpace {
    /// A one-dimensional box with the given per-dimension bounds.
    pub fn new(low: Vec<f32>, high: Vec<f32>) -> Result<Self> {
        let shape = vec![low.len()];
        Self::with_shape(low, high, shape)
    }

    /// A box of any shape; `low` and `high` are its values in row-major order.
    pub fn with_shape(low: Vec<f32>, high: Vec<f32>, shape: Vec<usize>) -> Result<Self> {
        if low.len() != high.len() {
            return Err(OrigamiError::invalid(format!(
                "box space: {} low bounds but {} high bounds",
                low.len(),
                high.len()
            )));
        }
        let size: usize = shape.iter().product();
        if size != low.len() {
            return Err(OrigamiError::invalid(format!(
                "box space: shape {shape:?} holds {size} values but {} bounds were given",
                low.len()
            )));
        }
        for (i, (&l, &h)) in low.iter().zip(&high).enumerate() {
            // Bounds at +inf (low) or -inf (high) leave nothing to sample or clip to.
            if l.is_nan() || h.is_nan() || l > h || l == f32::INFINITY || h == f32::NEG_INFINITY {
                return Err(OrigamiError::invalid(format!(
                    "box space: dimension {i} has unusable bounds [{l}, {h}]"
                )));
            }
        }
        Ok(Self { low, high, shape })
    }

    /// A one-dimensional box of `dim` dimensions that all share the bounds `[low, high]`.
    pub fn cube(dim: usize, low: f32, high: f32) -> Result<Self> {
        Self::new(vec![low; dim], vec![high; dim])
    }

    /// Lower bounds, one per value, row-major.
    pub fn low(&self) -> &[f32] {
        &self.low
    }

    /// Upper bounds, one per value, row-major.
    pub fn high(&self) -> &[f32] {
        &self.high
    }

    /// The shape of one value of the space.
    pub fn shape(&self) -> &[usize] {
        &self.shape
    }

    /// Number of f32 values in one element (the product of the shape).
    pub fn dim(&self) -> usize {
        self.low.len()
    }

    /// True when every bound is finite, as action spaces must be for tanh-squashed policies.
    pub fn is_bounded(&self) -> bool {
        self.low.iter().chain(&self.high).all(|v| v.is_finite())
    }

    /// True when `x` has the right length and every value lies within its bounds (NaN never does).
    pub fn contains(&self, x: &[f32]) -> bool {
        x.len() == self.dim()
            && x.iter()
                .zip(self.low.iter().zip(&self.high))
                .all(|(v, (l, h))| l <= v && v <= h)
    }

    /// Like [`contains`](Self::contains), but says which value is wrong.
    pub fn check(&self, x: &[f32]) -> Result<()> {
        self.check_len(x)?;
        for (i, (&v, (&l, &h))) in x.iter().zip(self.low.iter().zip(&self.high)).enumerate() {
            if !(l <= v && v <= h) {
                return Err(OrigamiError::invalid(format!(
                    "value {v} at index {i} is outside [{l}, {h}]"
                )));
            }
        }
        Ok(())
    }

    /// Checks an action: right length and every value finite; out-of-bounds values are allowed
    /// because environments clip them, as Gymnasium's do.
    pub fn check_action(&self, action: &[f32]) -> Result<()> {
        self.check_len(action)?;
        if let Some(i) = action.iter().position(|v| !v.is_finite()) {
            return Err(OrigamiError::invalid(format!(
                "action value {} at index {i} is not finite",
                action[i]
            )));
        }
        Ok(())
    }

    fn check_len(&self, x: &[f32]) -> Result<()> {
        if x.len() != self.dim() {
            return Err(OrigamiError::invalid(format!(
                "expected {} values (shape {:?}), got {}",
                self.dim(),
                self.shape,
                x.len()
            )));
        }
        Ok(())
    }

    /// A random element: uniform where both bounds are finite, an exponential tail from the
    /// finite bound where one is, a standard normal where neither is (Gymnasium's rule).
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> Vec<f32> {
        self.low
            .iter()
            .zip(&self.high)
            .map(|(&l, &h)| match (l.is_finite(), h.is_finite()) {
                (true, true) => {
                    let u: f32 = rng.random();
                    // Mixing rather than `l + u * (h - l)` cannot overflow when h - l exceeds f32::MAX.
                    (l * (1.0 - u) + h * u).clamp(l, h)
                }
                (true, false) => l + rng.sample::<f32, _>(Exp1),
                (false, true) => h - rng.sample::<f32, _>(Exp1),
                (false, false) => rng.sample(StandardNormal),
            })
            .collect()
    }

    /// `x` clamped into the box, value by value; NaN stays NaN so that callers still see it.
    pub fn clip(&self, x: &[f32]) -> Vec<f32> {
        let mut out = x.to_vec();
        self.clip_in_place(&mut out);
        out
    }

    /// Clamps `x` into the box in place; values past the box's length are left alone.
    pub fn clip_in_place(&self, x: &mut [f32]) {
        for (v, (&l, &h)) in x.iter_mut().zip(self.low.iter().zip(&self.high)) {
            *v = v.clamp(l, h);
        }
    }
}

/// Images of u8 pixels, channels x height x width, with `frame_stack` frames stacked along the
/// channel axis (oldest first), so one observation has `frame_stack * channels` channels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ImageSpace {
    channels: usize,
    height: usize,
    width: usize,
    frame_stack: usize,
}

impl ImageSpace {
    /// Single-frame images of the given channel count and size.
    pub fn new(channels: usize, height: usize, width: usize) -> Result<Self> {
        if channels == 0 || height == 0 || width == 0 {
            return Err(OrigamiError::invalid(format!(
                "image space: {channels}x{height}x{width} has an empty dimension"
            )));
        }
        Ok(Self {
            channels,
            height,
            width,
            frame_stack: 1,
        })
    }

    /// The same frames, `frames` of them stacked (e.g. 3 for DrQ-v2).
    pub fn with_frame_stack(self, frames: usize) -> Result<Self> {
        if frames == 0 {
            return Err(OrigamiError::invalid(
                "image space: frame stack must be at least 1",
            ));
        }
        Ok(Self {
            frame_stack: frames,
            ..self
        })
    }

    /// Channels of one frame (3 for RGB).
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// Image height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Image width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Number of frames stacked in one observation.
    pub fn frame_stack(&self) -> usize {
        self.frame_stack
    }

    /// Channels of one observation: frames times channels per frame.
    pub fn total_channels(&self) -> usize {
        self.frame_stack * self.channels
    }

    /// Shape of one observation, `[total_channels, height, width]`, as a CNN encoder takes it.
    pub fn shape(&self) -> [usize; 3] {
        [self.total_channels(), self.height, self.width]
    }

    /// Bytes in one observation.
    pub fn num_bytes(&self) -> usize {
        self.total_channels() * self.height * self.width
    }

    /// True when `image` has this space's stacked shape; every u8 value is a valid pixel.
    pub fn contains(&self, image: &ImageObs) -> bool {
        image.shape() == self.shape()
    }

    /// An all-black observation of this space's stacked shape.
    pub fn zeros(&self) -> ImageObs {
        let [c, h, w] = self.shape();
        ImageObs::zeros(c, h, w)
    }

    /// An observation of uniformly random pixels.
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> ImageObs {
        let mut image = self.zeros();
        rng.fill_bytes(image.data_mut());
        image
    }
}

/// Named sub-spaces (Gymnasium's `Dict`), kept sorted by name: that order is the flatten order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DictSpace {
    spaces: BTreeMap<String, Space>,
}

impl DictSpace {
    /// A composite space of the given named parts; a repeated name keeps the last part.
    pub fn new<K: Into<String>>(parts: impl IntoIterator<Item = (K, Space)>) -> Self {
        Self {
            spaces: parts.into_iter().map(|(k, s)| (k.into(), s)).collect(),
        }
    }

    /// The sub-space called `name`.
    pub fn get(&self, name: &str) -> Option<&Space> {
        self.spaces.get(name)
    }

    /// The parts, sorted by name.
    pub fn iter(&self) -> impl Iterator<Item = (&str, &Space)> {
        self.spaces.iter().map(|(k, s)| (k.as_str(), s))
    }

    /// Number of parts.
    pub fn len(&self) -> usize {
        self.spaces.len()
    }

    /// True when there are no parts.
    pub fn is_empty(&self) -> bool {
        self.spaces.is_empty()
    }
}

/// Any observation space: a vector box, an image, or named parts of either.
#[derive(Clone, Debug, PartialEq)]
pub enum Space {
    /// f32 vectors, matched by [`Observation::Vector`].
    Box(BoxSpace),
    /// u8 CHW images, matched by [`Observation::Image`].
    Image(ImageSpace),
    /// Named sub-spaces, matched by [`Observation::Dict`].
    Dict(DictSpace),
}

impl Space {
    /// Shorthand for a [`Space::Dict`] of the given named parts.
    pub fn dict<K: Into<String>>(parts: impl IntoIterator<Item = (K, Space)>) -> Self {
        Self::Dict(DictSpace::new(parts))
    }

    /// The box, when this is one.
    pub fn as_box(&self) -> Option<&BoxSpace> {
        match self {
            Self::Box(b) => Some(b),
            _ => None,
        }
    }

    /// The image space, when this is one.
    pub fn as_image(&self) -> Option<&ImageSpace> {
        match self {
            Self::Image(i) => Some(i),
            _ => None,
        }
    }

    /// The composite, when this is one.
    pub fn as_dict(&self) -> Option<&DictSpace> {
        match self {
            Self::Dict(d) => Some(d),
            _ => None,
        }
    }

    /// Length of [`Observation::flatten`]'s output, or None when an image is inside: the input
    /// size of an MLP policy.
    pub fn flat_dim(&self) -> Option<usize> {
        match self {
            Self::Box(b) => Some(b.dim()),
            Self::Image(_) => None,
            Self::Dict(d) => d.iter().map(|(_, s)| s.flat_dim()).sum(),
        }
    }

    /// True when `obs` has this space's structure, names, shapes and bounds.
    pub fn contains(&self, obs: &Observation) -> bool {
        self.check(obs).is_ok()
    }

    /// Like [`contains`](Self::contains), but says what is wrong and where (`goal/...`).
    pub fn check(&self, obs: &Observation) -> Result<()> {
        self.check_at(obs, "")
            .map_err(|msg| OrigamiError::invalid(format!("observation{msg}")))
    }

    fn check_at(&self, obs: &Observation, path: &str) -> std::result::Result<(), String> {
        match (self, obs) {
            (Self::Box(b), Observation::Vector(v)) => b
                .check(v)
                .map_err(|e| format!("{path}: {}", strip_invalid(&e))),
            (Self::Image(s), Observation::Image(img)) if s.contains(img) => Ok(()),
            (Self::Image(s), Observation::Image(img)) => Err(format!(
                "{path}: image shape {:?}, expected {:?}",
                img.shape(),
                s.shape()
            )),
            (Self::Dict(d), Observation::Dict(parts)) => {
                if let Some(extra) = parts.keys().find(|k| d.get(k).is_none()) {
                    return Err(format!("{path}: unexpected part {extra:?}"));
                }
                for (name, space) in d.iter() {
                    let sub = format!("{path}/{name}");
                    let part = parts.get(name).ok_or_else(|| format!("{sub}: missing"))?;
                    space.check_at(part, &sub)?;
                }
                Ok(())
            }
            _ => Err(format!(
                "{path}: {} observation where the space is {}",
                obs.kind(),
                self.kind()
            )),
        }
    }

    fn kind(&self) -> &'static str {
        match self {
            Self::Box(_) => "box",
            Self::Image(_) => "image",
            Self::Dict(_) => "dict",
        }
    }

    /// A random observation of this space.
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> Observation {
        match self {
            Self::Box(b) => Observation::Vector(b.sample(rng)),
            Self::Image(i) => Observation::Image(i.sample(rng)),
            Self::Dict(d) => Observation::Dict(
                d.iter()
                    .map(|(name, s)| (name.to_owned(), s.sample(rng)))
                    .collect(),
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::env_rng;

    #[test]
    fn box_rejects_bad_bounds() {
        assert!(BoxSpace::new(vec![0.0], vec![1.0, 2.0]).is_err());
        assert!(BoxSpace::new(vec![1.0], vec![0.0]).is_err());
        assert!(BoxSpace::new(vec![f32::NAN], vec![0.0]).is_err());
        assert!(BoxSpace::new(vec![f32::INFINITY], vec![f32::INFINITY]).is_err());
        assert!(BoxSpace::with_shape(vec![0.0; 6], vec![1.0; 6], vec![2, 2]).is_err());
        let b = BoxSpace::with_shape(vec![0.0; 6], vec![1.0; 6], vec![2, 3]).unwrap();
        assert_eq!((b.dim(), b.shape()), (6, &[2, 3][..]));
    }

    #[test]
    fn box_sample_stays_in_bounds() {
        let inf = f32::INFINITY;
        let b = BoxSpace::new(
            vec![-1.0, 2.0, 5.0, -inf, -inf, -f32::MAX],
            vec![1.0, 2.0, inf, 0.5, inf, f32::MAX],
        )
        .unwrap();
        assert!(!b.is_bounded());
        let mut rng = env_rng(11);
        let samples: Vec<Vec<f32>> = (0..2000).map(|_| b.sample(&mut rng)).collect();
        for s in &samples {
            assert!(b.contains(s), "{s:?}");
            assert!(s.iter().all(|v| v.is_finite()));
            assert_eq!(s[1], 2.0);
        }
        // Uniform on [-1, 1] must reach both halves, not collapse onto one bound.
        let mean = samples.iter().map(|s| s[0]).sum::<f32>() / samples.len() as f32;
        assert!(mean.abs() < 0.1, "mean {mean}");
        assert!(samples.iter().any(|s| s[0] < -0.9) && samples.iter().any(|s| s[0] > 0.9));
    }

    #[test]
    fn box_clip_and_checks() {
        let b = BoxSpace::new(vec![-1.0, 0.0], vec![1.0, 10.0]).unwrap();
        assert_eq!(b.clip(&[-3.0, 4.0]), vec![-1.0, 4.0]);
        assert_eq!(b.clip(&[3.0, 11.0]), vec![1.0, 10.0]);
        assert!(b.clip(&[f32::NAN, 0.0])[0].is_nan());
        assert!(b.contains(&[1.0, 0.0]));
        assert!(!b.contains(&[1.5, 0.0]));
        assert!(!b.contains(&[f32::NAN, 0.0]));
        assert!(!b.contains(&[0.0]));
        assert!(
            b.check(&[0.0, 11.0])
                .unwrap_err()
                .to_string()
                .contains("index 1")
        );
        assert!(b.check_action(&[5.0, -5.0]).is_ok());
        assert!(b.check_action(&[0.0, f32::NAN]).is_err());
        assert!(b.check_action(&[0.0, f32::INFINITY]).is_err());
        assert!(b.check_action(&[0.0]).is_err());
    }

    #[test]
    fn image_space_shape_and_sample() {
        let s = ImageSpace::new(3, 4, 5)
            .unwrap()
            .with_frame_stack(2)
            .unwrap();
        assert_eq!(s.shape(), [6, 4, 5]);
        assert_eq!(s.num_bytes(), 120);
        let img = s.sample(&mut env_rng(1));
        assert!(s.contains(&img));
        assert!(!s.contains(&ImageObs::zeros(3, 4, 5)));
        assert!(ImageSpace::new(0, 4, 5).is_err());
        assert!(
            ImageSpace::new(1, 4, 5)
                .unwrap()
                .with_frame_stack(0)
                .is_err()
        );
    }

    #[test]
    fn dict_check_names_the_failing_part() {
        let space = Space::dict([
            ("state", Space::Box(BoxSpace::cube(2, -1.0, 1.0).unwrap())),
            ("goal", Space::Image(ImageSpace::new(1, 2, 2).unwrap())),
        ]);
        assert_eq!(space.flat_dim(), None);
        let good = space.sample(&mut env_rng(3));
        assert!(space.contains(&good));

        let mut parts = good.as_dict().unwrap().clone();
        parts.insert("state".into(), Observation::Vector(vec![0.0, 2.0]));
        let err = space
            .check(&Observation::Dict(parts.clone()))
            .unwrap_err()
            .to_string();
        assert!(err.contains("/state") && err.contains("index 1"), "{err}");

        parts.remove("goal");
        let err = space
            .check(&Observation::Dict(parts.clone()))
            .unwrap_err()
            .to_string();
        assert!(err.contains("/goal: missing"), "{err}");

        parts.insert("goal".into(), Observation::Vector(vec![0.0]));
        let err = space
            .check(&Observation::Dict(parts))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("vector observation where the space is image"),
            "{err}"
        );

        assert!(!space.contains(&Observation::Vector(vec![0.0, 0.0])));
    }
}
