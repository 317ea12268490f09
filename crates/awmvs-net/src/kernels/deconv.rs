//! The HU-LSTM's 2x upsampling, `ConvTranspose2d(k 3, stride 2, padding 1, output padding 1)`,
//! as one stride-1 convolution on our conv2d kernel followed by a depth-to-space shuffle.
//!
//! burn has no transposed-convolution backward of its own on flex: its weight gradient was 7%
//! of a training step on an AVX2 EPYC and 17% on an AVX-512 Xeon (docs/performance.md). Every
//! output pixel `(2i + a, 2j + b)` of this transposed convolution (phase `a, b ∈ {0, 1}`) reads
//! input pixels `(i + dy, j + dx)` with `dy, dx ∈ {0, 1}` only:
//!
//! - even rows (`a = 0`) take kernel row 1 at `dy = 0`;
//! - odd rows (`a = 1`) take kernel row 2 at `dy = 0` and kernel row 0 at `dy = 1`;
//! - columns likewise with `b`, `dx` and the kernel's columns.
//!
//! So the four phases are one 2x2 convolution (stride 1, no padding) of the input with one zero
//! row and column appended, with `4·C_out` output channels, whose weights are the transposed
//! kernel's taps put in place (zeros where a phase has no tap): 16 taps per pair of channels
//! instead of 9, but one wide, well-shaped GEMM per pass through [`super::conv2d_tensors`]
//! (forward and both gradients by our kernels), where burn's generic weight gradient ran the
//! whole gradient map as a convolution kernel. The phases are then interleaved (`[N, 2, 2,
//! C_out, H, W] → [N, C_out, H, 2, W, 2]`). Everything is burn tensor ops around our conv, so
//! autodiff, checkpointing and the plain (no tape) path all work unchanged.
//!
//! # Shapes
//! `x [N, C_in, H, W]`, `weight [C_in, C_out, 3, 3]` (burn's and PyTorch's transposed layout),
//! `bias [C_out]` → `[N, C_out, 2H, 2W]`.

use super::extension::AwmvsKernels;
use burn::backend::Dispatch;
use burn::nn::conv::ConvTranspose2d;
use burn::tensor::ops::PadMode;
use burn::tensor::{DType, Tensor, TensorData};

/// The kernel row (or column) that phase `a` reads at offset `dy`: `None` where it reads none.
const fn tap(a: usize, dy: usize) -> Option<usize> {
    match (a, dy) {
        (0, 0) => Some(1),
        (1, 0) => Some(2),
        (1, 1) => Some(0),
        _ => None,
    }
}

/// The `[9, 16]` 0/1 matrix taking a 3x3 kernel (row-major taps) to the four phases' 2x2
/// kernels (column `((a·2 + b)·2 + dy)·2 + dx`).
fn phase_matrix() -> Vec<f32> {
    let mut m = vec![0.0f32; 9 * 16];
    for a in 0..2 {
        for b in 0..2 {
            for dy in 0..2 {
                for dx in 0..2 {
                    if let (Some(ky), Some(kx)) = (tap(a, dy), tap(b, dx)) {
                        let col = ((a * 2 + b) * 2 + dy) * 2 + dx;
                        m[(ky * 3 + kx) * 16 + col] = 1.0;
                    }
                }
            }
        }
    }
    m
}

/// Whether `conv` is the layer this kernel handles: 3x3, stride 2, padding 1, output padding 1,
/// undilated, one group, with bias.
pub fn applies(conv: &ConvTranspose2d) -> bool {
    conv.kernel_size == [3, 3]
        && conv.stride == [2, 2]
        && conv.padding == [1, 1]
        && conv.padding_out == [1, 1]
        && conv.dilation == [1, 1]
        && conv.groups == 1
        && conv.bias.is_some()
}

/// `conv.forward(x)` as described in the module's documentation where it [`applies`] and our
/// kernels run (flex, f32); burn's op otherwise.
///
/// # Shapes
/// `x [N, C_in, H, W]` → `[N, C_out, 2H, 2W]`
pub fn conv_transpose2d_x2(conv: &ConvTranspose2d, x: Tensor<4>) -> Tensor<4> {
    match (applies(conv), conv.bias.as_ref()) {
        (true, Some(bias)) if super::ours(&x.device()) && x.dtype() == DType::F32 => {
            phases(x.clone(), conv.weight.val(), bias.val()).unwrap_or_else(|| conv.forward(x))
        }
        _ => conv.forward(x),
    }
}

/// The four phases through our conv2d and their interleaving; `None` where the conv kernel
/// does not take the geometry.
///
/// # Shapes
/// `x [N, C_in, H, W]`, `weight [C_in, C_out, 3, 3]`, `bias [C_out]` → `[N, C_out, 2H, 2W]`
fn phases(x: Tensor<4>, weight: Tensor<4>, bias: Tensor<1>) -> Option<Tensor<4>> {
    let [n, c_in, h, w] = x.dims();
    let [c_in_w, c_out, kh, kw] = weight.dims();
    if c_in_w != c_in || (kh, kw) != (3, 3) || bias.dims()[0] != c_out {
        return None;
    }
    let device = x.device();
    let m = Tensor::<2>::from_data(TensorData::new(phase_matrix(), [9, 16]), &device);
    // [C_in, C_out, 3, 3] → [C_out·C_in, 9] → [C_out·C_in, 16] → [4·C_out, C_in, 2, 2].
    let taps = weight.permute([1, 0, 2, 3]).reshape([c_out * c_in, 9]);
    let weight4 = taps
        .matmul(m)
        .reshape([c_out, c_in, 4, 2, 2])
        .permute([2, 0, 1, 3, 4])
        .reshape([4 * c_out, c_in, 2, 2]);
    let bias4 = bias.repeat_dim(0, 4);
    let padded = x.pad([(0, 1), (0, 1)], PadMode::Constant(0.0));
    if !device.is_autodiff() && weight4.dtype() == DType::F32 {
        // Inference: the phases written straight to their places (no `y4`, no interleaving).
        return Some(Tensor::from_dispatch(
            <Dispatch as AwmvsKernels>::awmvs_conv2d_phases(
                padded.into_dispatch(),
                weight4.into_dispatch(),
                bias4.into_dispatch(),
            ),
        ));
    }
    let y4 = super::conv2d_tensors(padded, weight4, bias4, [1, 1], [0, 0])?;
    Some(
        y4.reshape([n, 2, 2, c_out, h, w])
            .permute([0, 3, 4, 1, 5, 2])
            .reshape([n, c_out, 2 * h, 2 * w]),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phase_matrix_places_each_of_the_nine_taps_by_parity() {
        // Each phase (a, b) has (1 + a)·(1 + b) taps; every 3x3 tap lands in exactly one phase.
        let m = phase_matrix();
        for a in 0..2 {
            for b in 0..2 {
                let ones: f32 = (0..9)
                    .flat_map(|t| (0..4).map(move |q| (t, (a * 2 + b) * 4 + q)))
                    .map(|(t, c)| m[t * 16 + c])
                    .sum();
                assert_eq!(ones as usize, (1 + a) * (1 + b), "phase ({a}, {b})");
            }
        }
        for t in 0..9 {
            let row: f32 = m[t * 16..(t + 1) * 16].iter().sum();
            assert_eq!(row, 1.0, "tap {t}");
        }
    }
}
