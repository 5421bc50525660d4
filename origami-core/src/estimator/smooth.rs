//! Savitzky-Golay smoothing of each keypoint over its runs of visible frames (§III-B).
//!
//! Each maximal run of consecutive visible frames is filtered on its own, so that a gap in
//! visibility never mixes positions across it; a run shorter than the window is left as is.
//! Ends of a run use the polynomial fitted to the first (last) window, as SciPy's
//! `savgol_filter(mode="interp")` does, so the two agree on every run.

use crate::error::{OrigamiError, Result};
use crate::tracks::Tracks;
use nalgebra::DMatrix;

/// Window and polynomial order of the filter.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SmoothConfig {
    /// Odd window length in frames; 0 or 1 disables smoothing.
    pub window: usize,
    /// Polynomial order, below the window length.
    pub order: usize,
}

impl Default for SmoothConfig {
    fn default() -> Self {
        Self {
            window: 9,
            order: 2,
        }
    }
}

/// Precomputed Savitzky-Golay weights: row k evaluates the window's least-squares polynomial
/// at window position k.
#[derive(Clone, Debug)]
pub struct SavGol {
    window: usize,
    weights: Vec<f64>,
}

impl SavGol {
    /// Builds the filter, checking that the window is odd and longer than the order.
    pub fn new(cfg: SmoothConfig) -> Result<Self> {
        let w = cfg.window;
        if w.is_multiple_of(2) || cfg.order >= w {
            return Err(OrigamiError::invalid(format!(
                "Savitzky-Golay window must be odd and larger than the order (window {w}, order {})",
                cfg.order
            )));
        }
        let h = (w / 2) as f64;
        let p = cfg.order + 1;
        let a = DMatrix::from_fn(w, p, |j, i| (j as f64 - h).powi(i as i32));
        let ata_inv = (a.transpose() * &a).try_inverse().ok_or_else(|| {
            OrigamiError::Numerical("Savitzky-Golay normal matrix is singular".into())
        })?;
        // C = A (A^T A)^-1 A^T: the hat matrix, row k gives the fit evaluated at position k.
        let c = &a * ata_inv * a.transpose();
        let weights = (0..w)
            .flat_map(|k| (0..w).map(move |j| (k, j)))
            .map(|(k, j)| c[(k, j)])
            .collect();
        Ok(Self { window: w, weights })
    }

    /// Window length.
    pub fn window(&self) -> usize {
        self.window
    }

    #[inline]
    fn row(&self, k: usize) -> &[f64] {
        &self.weights[k * self.window..(k + 1) * self.window]
    }

    /// Filters one run of samples in place (`scratch` is reused to avoid allocation).
    pub fn filter_run(&self, run: &mut [f64], scratch: &mut Vec<f64>) {
        let w = self.window;
        let n = run.len();
        if w <= 1 || n < w {
            return;
        }
        let h = w / 2;
        scratch.clear();
        scratch.extend_from_slice(run);
        let dot = |row: &[f64], start: usize| -> f64 {
            row.iter()
                .zip(&scratch[start..start + w])
                .map(|(a, b)| a * b)
                .sum()
        };
        for (k, out) in run.iter_mut().enumerate() {
            *out = if k < h {
                dot(self.row(k), 0)
            } else if k + h >= n {
                dot(self.row(w - (n - k)), n - w)
            } else {
                dot(self.row(h), k - h)
            };
        }
    }
}

/// Smooths every keypoint of `tracks` over its visible runs, in place.
pub fn smooth_tracks(tracks: &mut Tracks, cfg: SmoothConfig) -> Result<()> {
    if cfg.window <= 1 {
        return Ok(());
    }
    let sg = SavGol::new(cfg)?;
    let (nt, np) = (tracks.num_frames(), tracks.num_points());
    let mut buf = Vec::with_capacity(nt);
    let mut scratch = Vec::with_capacity(nt);
    for i in 0..np {
        let mut t = 0;
        while t < nt {
            if !tracks.is_visible(t, i) {
                t += 1;
                continue;
            }
            let start = t;
            while t < nt && tracks.is_visible(t, i) {
                t += 1;
            }
            if t - start < sg.window() {
                continue;
            }
            for axis in 0..3 {
                buf.clear();
                buf.extend((start..t).map(|s| tracks.point(s, i)[axis]));
                sg.filter_run(&mut buf, &mut scratch);
                for (k, s) in (start..t).enumerate() {
                    let mut p = tracks.point(s, i);
                    p[axis] = buf[k];
                    tracks.set_point(s, i, p);
                }
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reproduces_polynomials_up_to_its_order_exactly() {
        let sg = SavGol::new(SmoothConfig {
            window: 7,
            order: 2,
        })
        .unwrap();
        let mut run: Vec<f64> = (0..20)
            .map(|k| 0.3 - 0.1 * k as f64 + 0.02 * (k * k) as f64)
            .collect();
        let expected = run.clone();
        let mut scratch = Vec::new();
        sg.filter_run(&mut run, &mut scratch);
        for (a, b) in run.iter().zip(&expected) {
            assert!((a - b).abs() < 1e-10);
        }
    }

    #[test]
    fn central_weights_match_the_textbook_table() {
        // Savitzky & Golay (1964): window 5, order 2 -> (-3, 12, 17, 12, -3) / 35.
        let sg = SavGol::new(SmoothConfig {
            window: 5,
            order: 2,
        })
        .unwrap();
        let expected = [-3.0, 12.0, 17.0, 12.0, -3.0].map(|v| v / 35.0);
        for (a, b) in sg.row(2).iter().zip(expected) {
            assert!((a - b).abs() < 1e-12);
        }
    }

    #[test]
    fn gaps_split_runs_and_short_runs_stay_untouched() {
        // One point, 12 frames; frame 5 invisible -> runs of 5 and 6 frames; window 7 touches neither.
        let pts: Vec<[f64; 3]> = (0..12).map(|k| [(k as f64).sin(), 0.0, 1.0]).collect();
        let mut vis = vec![true; 12];
        vis[5] = false;
        let mut tr = Tracks::new(12, 1, pts.clone(), vis.clone()).unwrap();
        smooth_tracks(
            &mut tr,
            SmoothConfig {
                window: 7,
                order: 2,
            },
        )
        .unwrap();
        assert_eq!(tr.points(), &pts[..]);
        // Window 5 smooths each run separately: a step across the gap does not leak.
        let pts: Vec<[f64; 3]> = (0..12)
            .map(|k| [if k < 5 { 0.0 } else { 1.0 }, 0.0, 1.0])
            .collect();
        let mut tr = Tracks::new(12, 1, pts, vis).unwrap();
        smooth_tracks(
            &mut tr,
            SmoothConfig {
                window: 5,
                order: 2,
            },
        )
        .unwrap();
        for t in 0..5 {
            assert!(tr.point(t, 0)[0].abs() < 1e-12);
        }
        for t in 6..12 {
            assert!((tr.point(t, 0)[0] - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn rejects_even_windows() {
        assert!(
            SavGol::new(SmoothConfig {
                window: 6,
                order: 2
            })
            .is_err()
        );
        assert!(
            SavGol::new(SmoothConfig {
                window: 3,
                order: 3
            })
            .is_err()
        );
    }
}
