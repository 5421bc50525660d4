//! Forward and backward passes of one member of an [`EnsembleMlp`](crate::nets::EnsembleMlp)
//! on host memory, for the SAC update on the flex CPU device (`sac_host.rs`).
//!
//! Burn's flex backend spends about 40% of a SAC update outside its matrix products at these
//! sizes (batch 256, layers of 256): a zero-filled allocation for every product, the autodiff
//! graph, and one pass over memory per element-wise op. Here the products are `gemm` calls (the
//! crate flex itself uses, with its AVX-512 kernels) on the parameters' own storage, each
//! layer's bias and ReLU are one pass over the product, ReLU's gradient mask is applied in
//! place, and every buffer is reused from one update to the next.
//!
//! Parameters are laid out as `EnsembleMlp` stores them: per layer a weight tensor
//! `[members, in, out]` and a bias `[members, 1, out]`, row-major, member-major.

use gemm::Parallelism;

/// A matrix operand: values with the distance between rows and between columns.
#[derive(Clone, Copy)]
struct Operand<'a> {
    data: &'a [f32],
    row_stride: usize,
    col_stride: usize,
}

impl<'a> Operand<'a> {
    /// A row-major matrix with `cols` columns.
    fn rows(data: &'a [f32], cols: usize) -> Self {
        Self {
            data,
            row_stride: cols,
            col_stride: 1,
        }
    }

    /// The transpose of a row-major matrix with `cols` columns.
    fn transposed(data: &'a [f32], cols: usize) -> Self {
        Self {
            data,
            row_stride: 1,
            col_stride: cols,
        }
    }

    /// Whether an `rows x cols` matrix read with these strides stays inside `data`.
    fn fits(&self, rows: usize, cols: usize) -> bool {
        rows == 0
            || cols == 0
            || (rows - 1) * self.row_stride + (cols - 1) * self.col_stride < self.data.len()
    }
}

/// Parallelism of the products: none. At these sizes (256 x 256 x 256 and smaller) gemm's
/// threads cost more than they gain: on this project's 2-core machines an update on both cores
/// ran at 82-100 a second against 119-121 on one (`perf`, 2026-12-22). Runs use the second core
/// for a second seed instead.
fn parallelism() -> Parallelism {
    Parallelism::None
}

/// `dst = a b` (or `dst += a b` with `accumulate`), `a` being `m x k`, `b` `k x n` and `dst`
/// row-major `m x n`.
fn matmul(m: usize, n: usize, k: usize, dst: &mut [f32], accumulate: bool, a: Operand, b: Operand) {
    assert!(dst.len() >= m * n, "matmul: destination too small");
    assert!(a.fits(m, k) && b.fits(k, n), "matmul: operand too small");
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            dst[..m * n].fill(0.0);
        }
        return;
    }
    // SAFETY: the asserts above keep every index gemm reads or writes inside the slices, and
    // `dst` is borrowed mutably, so it overlaps neither operand.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            a.data.as_ptr(),
            a.col_stride as isize,
            a.row_stride as isize,
            b.data.as_ptr(),
            b.col_stride as isize,
            b.row_stride as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            parallelism(),
        );
    }
}

/// Widths and parameters of an ensemble MLP, read from host slices.
#[derive(Clone, Copy)]
pub(crate) struct Net<'a> {
    /// Layer widths, input first.
    pub sizes: &'a [usize],
    /// `[w0, b0, w1, b1, ...]` as `EnsembleMlp::params` holds them.
    pub params: &'a [&'a [f32]],
}

impl Net<'_> {
    fn layers(&self) -> usize {
        self.sizes.len() - 1
    }

    /// Member `e`'s weights (`in x out`, row-major) and bias of layer `l`.
    fn layer(&self, e: usize, l: usize) -> (&[f32], &[f32]) {
        let (fi, fo) = (self.sizes[l], self.sizes[l + 1]);
        (
            &self.params[2 * l][e * fi * fo..(e + 1) * fi * fo],
            &self.params[2 * l + 1][e * fo..(e + 1) * fo],
        )
    }

    /// Runs member `e` on `x` (`rows x sizes[0]`), leaving each layer's output (after ReLU on
    /// hidden layers) in `acts[l]`; the network's output is `acts.last()`.
    pub fn forward(&self, e: usize, x: &[f32], rows: usize, acts: &mut Vec<Vec<f32>>) {
        let layers = self.layers();
        acts.resize_with(layers, Vec::new);
        for l in 0..layers {
            let (fi, fo) = (self.sizes[l], self.sizes[l + 1]);
            let (w, b) = self.layer(e, l);
            let (done, rest) = acts.split_at_mut(l);
            let input: &[f32] = if l == 0 { x } else { &done[l - 1] };
            let out = &mut rest[0];
            out.resize(rows * fo, 0.0);
            matmul(
                rows,
                fo,
                fi,
                out,
                false,
                Operand::rows(input, fi),
                Operand::rows(w, fo),
            );
            // Bias and ReLU in one pass over the product, added after it as Burn adds them.
            let relu = l + 1 < layers;
            crate::simd::wide(|| {
                for row in out.chunks_exact_mut(fo) {
                    for (v, &bias) in row.iter_mut().zip(b) {
                        let z = *v + bias;
                        // As Burn's ReLU: a NaN passes on (so a diverged update shows).
                        *v = if relu && z < 0.0 { 0.0 } else { z };
                    }
                }
            });
        }
    }

    /// Back-propagates `delta` (the loss's gradient at member `e`'s output, `rows x out`,
    /// overwritten) through the forward pass that left `acts` for input `x`. Writes the
    /// weight and bias gradients of member `e` into its parts of `grads` (tensors shaped like
    /// `params`) when given, and the input's gradient (`rows x sizes[0]`) into `d_x` when
    /// given; `scratch` is reused.
    #[allow(clippy::too_many_arguments)]
    pub fn backward(
        &self,
        e: usize,
        x: &[f32],
        rows: usize,
        acts: &[Vec<f32>],
        delta: &mut Vec<f32>,
        mut grads: Option<&mut [Vec<f32>]>,
        d_x: Option<&mut Vec<f32>>,
        scratch: &mut Vec<f32>,
    ) {
        let layers = self.layers();
        let want_dx = d_x.is_some();
        for l in (0..layers).rev() {
            let (fi, fo) = (self.sizes[l], self.sizes[l + 1]);
            let input: &[f32] = if l == 0 { x } else { &acts[l - 1] };
            if let Some(g) = grads.as_deref_mut() {
                let (gw, gb) = {
                    let (left, right) = g.split_at_mut(2 * l + 1);
                    (
                        &mut left[2 * l][e * fi * fo..(e + 1) * fi * fo],
                        &mut right[0][e * fo..(e + 1) * fo],
                    )
                };
                matmul(
                    fi,
                    fo,
                    rows,
                    gw,
                    false,
                    Operand::transposed(input, fi),
                    Operand::rows(delta, fo),
                );
                gb.fill(0.0);
                crate::simd::wide(|| {
                    for row in delta.chunks_exact(fo) {
                        for (s, &d) in gb.iter_mut().zip(row) {
                            *s += d;
                        }
                    }
                });
            }
            if l == 0 && !want_dx {
                break;
            }
            let (w, _) = self.layer(e, l);
            scratch.resize(rows * fi, 0.0);
            matmul(
                rows,
                fi,
                fo,
                scratch,
                false,
                Operand::rows(delta, fo),
                Operand::transposed(w, fo),
            );
            if l > 0 {
                // ReLU's gradient: zero where the unit was off. A bit mask, not a branch: the
                // signs are as good as random, and a mispredicted branch per unit cost a
                // quarter of the update.
                crate::simd::wide(|| {
                    for (d, &h) in scratch.iter_mut().zip(input) {
                        // Zero where the unit's output was at most 0, as Burn's (NaN kept).
                        let on = u32::from(h > 0.0 || h.is_nan()).wrapping_neg();
                        *d = f32::from_bits(d.to_bits() & on);
                    }
                });
            }
            std::mem::swap(delta, scratch);
        }
        if let Some(d_x) = d_x {
            d_x.clear();
            d_x.extend_from_slice(&delta[..rows * self.sizes[0]]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nets::{EnsembleMlp, tensor_to_vec};
    use burn::tensor::{Device, Tensor, TensorData};
    use rand::{RngExt, SeedableRng};

    /// The host passes against Burn's autodiff on the same two-member network: outputs,
    /// every weight and bias gradient, and the input gradient, for a loss `sum(c * y)` with
    /// random `c` (so the output gradient is `c`).
    #[test]
    fn forward_and_backward_match_burn_autodiff() {
        let dev = Device::flex();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let sizes = [7, 33, 17, 2];
        let net = EnsembleMlp::new(&sizes, 2, &mut rng, &dev).unwrap();
        let rows = 19;
        let x: Vec<f32> = (0..rows * 7).map(|_| rng.random_range(-2.0..2.0)).collect();
        let c: Vec<f32> = (0..2 * rows * 2)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();

        let tracked = net.tracked();
        let xt = Tensor::<3>::from_data(TensorData::new(x.clone(), [1, rows, 7]), &dev)
            .autodiff()
            .require_grad();
        let y = EnsembleMlp::forward_with(&tracked, xt.clone());
        let ct = Tensor::<3>::from_data(TensorData::new(c.clone(), [2, rows, 2]), &dev).autodiff();
        let grads = (y.clone() * ct).sum().backward();
        let want_y = tensor_to_vec(&y.inner()).unwrap();
        let want_g: Vec<Vec<f32>> = tracked
            .iter()
            .map(|p| tensor_to_vec(&p.grad(&grads).unwrap().inner()).unwrap())
            .collect();
        let want_dx = tensor_to_vec(&xt.grad(&grads).unwrap().inner()).unwrap();

        let values = net.to_vecs().unwrap();
        let slices: Vec<&[f32]> = values.iter().map(Vec::as_slice).collect();
        let host = Net {
            sizes: &sizes,
            params: &slices,
        };
        let mut g: Vec<Vec<f32>> = values.iter().map(|v| vec![f32::NAN; v.len()]).collect();
        let mut dx_sum = vec![0.0f32; rows * 7];
        let (mut acts, mut delta, mut dx, mut scratch) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let close = |a: f32, b: f32| (a - b).abs() <= 1e-5 * (1.0 + b.abs());
        for e in 0..2 {
            host.forward(e, &x, rows, &mut acts);
            let out = acts.last().unwrap();
            let want = &want_y[e * rows * 2..(e + 1) * rows * 2];
            assert!(
                out.iter().zip(want).all(|(&a, &b)| close(a, b)),
                "member {e} output"
            );
            delta.clear();
            delta.extend_from_slice(&c[e * rows * 2..(e + 1) * rows * 2]);
            host.backward(
                e,
                &x,
                rows,
                &acts,
                &mut delta,
                Some(&mut g),
                Some(&mut dx),
                &mut scratch,
            );
            for (s, &d) in dx_sum.iter_mut().zip(&dx) {
                *s += d;
            }
        }
        for (i, (got, want)) in g.iter().zip(&want_g).enumerate() {
            let worst = got
                .iter()
                .zip(want)
                .map(|(a, b)| (a - b).abs() / (1.0 + b.abs()))
                .fold(0.0f32, f32::max);
            assert!(worst <= 1e-5, "gradient of tensor {i} off by {worst}");
        }
        assert!(
            dx_sum.iter().zip(&want_dx).all(|(&a, &b)| close(a, b)),
            "input gradient"
        );
        assert!(
            want_dx.iter().any(|v| v.abs() > 1e-3),
            "a gradient that can fail"
        );
    }
}
