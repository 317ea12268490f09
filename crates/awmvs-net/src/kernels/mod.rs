//! Our own CPU kernels for the ops that dominate the network on burn's flex backend (the
//! profile in docs/performance.md): 2-D convolution and bilinear grid sampling, forward and
//! backward, plugged into burn as a backend extension on `Flex` and `Autodiff<Flex>`.
//!
//! The network calls [`conv2d`] and [`grid_sample_bilinear_zeros`]; on a flex device (with or
//! without autodiff, any checkpointing strategy) these run the kernels of [`conv2d`](mod@conv2d)
//! and [`grid_sample`](mod@grid_sample) and register hand-written backward steps, on any other
//! device (wgpu, cuda) or an unsupported geometry they run burn's own op. Same numbers either
//! way (tests against burn's op and the PyTorch golden files, 1e-4 relative).

/// Defines a function whose body is compiled three times, for the build's baseline, for AVX2 +
/// FMA and for AVX-512, and picks at run time the best the CPU has (`is_x86_feature_detected!`,
/// cached by std): one binary that uses AVX-512 where it exists and still runs where it does
/// not. For elementwise loops the compiler vectorises; the GEMMs dispatch on their own (`gemm`).
macro_rules! simd_fn {
    ($(#[$m:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? $body:block) => {
        $(#[$m])*
        #[allow(clippy::too_many_arguments)]
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            #[inline(always)]
            #[allow(clippy::too_many_arguments)]
            fn body($($arg: $ty),*) $(-> $ret)? $body
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx512f,avx2,fma")]
            #[allow(clippy::too_many_arguments)]
            fn avx512($($arg: $ty),*) $(-> $ret)? {
                body($($arg),*)
            }
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2,fma")]
            #[allow(clippy::too_many_arguments)]
            fn avx2($($arg: $ty),*) $(-> $ret)? {
                body($($arg),*)
            }
            #[cfg(target_arch = "x86_64")]
            {
                if std::arch::is_x86_feature_detected!("avx512f") {
                    // SAFETY: the CPU has the features `avx512` is compiled for (just checked).
                    return unsafe { avx512($($arg),*) };
                }
                if std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
                {
                    // SAFETY: the CPU has the features `avx2` is compiled for (just checked).
                    return unsafe { avx2($($arg),*) };
                }
            }
            body($($arg),*)
        }
    };
}

pub mod conv2d;
pub mod cost_terms;
pub mod deconv;
mod extension;
pub mod grid_sample;
pub mod group_norm;
pub mod lstm_gates;
pub mod max_pool;
pub mod narrow;
pub mod plane_grid;
pub mod winograd;

use burn::backend::Dispatch;
use burn::nn::conv::{Conv2d, Conv3d};
use burn::nn::{GroupNorm, PaddingConfig2d, PaddingConfig3d};
use burn::tensor::activation::sigmoid;
use burn::tensor::ops::ConvOptions;
use burn::tensor::ops::{
    GridSampleOptions, GridSamplePaddingMode, InterpolateMode, MaxPoolOptions,
};
use burn::tensor::{DType, Device, Tensor};
pub use conv2d::Conv2dGeometry;
pub use deconv::conv_transpose2d_x2;
use extension::AwmvsKernels;
pub use grid_sample::GridSampleGeometry;

/// Whether tensors on `device` run on flex (the CPU backend), with or without autodiff.
pub fn is_flex(device: &Device) -> bool {
    device.clone().inner() == Device::flex()
}

/// The environment variable that switches our kernels off: `AWMVS_KERNELS=burn` runs burn's own
/// ops everywhere (for comparisons such as `benches/compare_kernels.sh`, or to rule our kernels
/// out when hunting a bug). Read once per process.
pub const KERNELS_ENV: &str = "AWMVS_KERNELS";

/// Whether our kernels are in use (`AWMVS_KERNELS` is not `burn`).
pub fn enabled() -> bool {
    static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ON.get_or_init(|| std::env::var(KERNELS_ENV).map_or(true, |v| v != "burn"))
}

/// Whether our kernels run for tensors on `device`: enabled and on flex.
fn ours(device: &Device) -> bool {
    enabled() && is_flex(device)
}

/// The symmetric padding of `conv` when our kernels can run it (stride 1, one group, a bias,
/// explicit symmetric padding); `None` otherwise.
fn plain_padding(conv: &Conv2d) -> Option<[usize; 2]> {
    let padding = match conv.padding.clone() {
        PaddingConfig2d::Explicit(top, left, bottom, right) if top == bottom && left == right => {
            Some([top, left])
        }
        _ => None,
    };
    let plain = conv.stride == [1, 1] && conv.groups == 1 && conv.bias.is_some();
    padding.filter(|_| plain)
}

/// `conv.forward(x)` through our kernel where it applies (flex, f32, stride 1, one group, bias,
/// explicit symmetric padding), burn's op otherwise.
///
/// # Shapes
/// `x [N, C_in, H, W]` → `[N, C_out, H_out, W_out]`
pub fn conv2d(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    if let (Some(padding), Some(bias)) = (plain_padding(conv), conv.bias.as_ref())
        && let Some(out) = conv2d_tensors(
            x.clone(),
            conv.weight.val(),
            bias.val(),
            conv.dilation,
            padding,
        )
    {
        return out;
    }
    conv.forward(x)
}

/// `conv2d(conv, Tensor::cat(parts, 1))`, the convolution of a channel concatenation. On flex
/// without autodiff (inference, streaming) with two or three parts, our kernel reads the parts
/// in place, so the concatenation is never written (at 1600x1200 the ConvLSTM cells' inputs
/// are 245–368 MB a slice, DRENet's last input 737 MB a view). Same numbers, bit for bit.
/// Under autodiff it is the concatenation and [`conv2d`], as before.
///
/// # Shapes
/// part `p`: `[N, C_p, H, W]` → `[N, C_out, H_out, W_out]` (`C_in = Σ C_p`)
pub fn conv2d_cat(conv: &Conv2d, parts: Vec<Tensor<4>>) -> Tensor<4> {
    if let Some(out) = conv2d_cat_ours(conv, &parts) {
        return out;
    }
    conv2d(conv, Tensor::cat(parts, 1))
}

/// The geometry of `conv` over the concatenation of `parts` when our kernels run it: flex,
/// two or three f32 parts of one batch and size whose channels add up to the layer's input, a
/// plain layer ([`plain_padding`]) and a supported geometry.
fn cat_geometry(conv: &Conv2d, parts: &[Tensor<4>]) -> Option<Conv2dGeometry> {
    let padding = plain_padding(conv)?;
    let first = parts.first()?;
    if !(2..=3).contains(&parts.len()) || !ours(&first.device()) {
        return None;
    }
    let [batch, _, height, width] = first.dims();
    let same = parts.iter().all(|p| {
        let [n, _, h, w] = p.dims();
        (n, h, w) == (batch, height, width)
            && p.dtype() == DType::F32
            && p.device() == first.device()
    });
    let [c_out, c_in, kh, kw] = conv.weight.dims();
    let g = Conv2dGeometry {
        batch,
        c_in,
        c_out,
        height,
        width,
        kh,
        kw,
        dilation: conv.dilation,
        padding,
    };
    let channels: usize = parts.iter().map(|p| p.dims()[1]).sum();
    let f32_weights = conv.weight.val().dtype() == DType::F32;
    (same && channels == c_in && g.supported() && f32_weights).then_some(g)
}

/// [`conv2d_cat`] through the extension op, where it applies.
fn conv2d_cat_ours(conv: &Conv2d, parts: &[Tensor<4>]) -> Option<Tensor<4>> {
    let g = cat_geometry(conv, parts)?;
    let weight = conv.weight.val().into_dispatch();
    let bias = conv.bias.as_ref()?.val().into_dispatch();
    let ([dh, dw], [ph, pw]) = (g.dilation, g.padding);
    let out = match parts {
        [a, b] => <Dispatch as AwmvsKernels>::awmvs_conv2d_cat2(
            a.clone().into_dispatch(),
            b.clone().into_dispatch(),
            weight,
            bias,
            dh,
            dw,
            ph,
            pw,
        ),
        [a, b, c] => <Dispatch as AwmvsKernels>::awmvs_conv2d_cat3(
            a.clone().into_dispatch(),
            b.clone().into_dispatch(),
            c.clone().into_dispatch(),
            weight,
            bias,
            dh,
            dw,
            ph,
            pw,
        ),
        _ => return None,
    };
    Some(Tensor::from_dispatch(out))
}

/// One ConvLSTM step, `lstm_update(conv2d_cat(conv, parts), c)` with `parts` the cell's input
/// blocks and its `h` last. On flex without autodiff, where Winograd runs the gates' conv, the
/// gate arithmetic is applied block by block and the gates `[N, 4C, H, W]` are never written
/// out (nor the concatenation). Same numbers, bit for bit. Returns `(h', c')`.
///
/// # Shapes
/// part `p`: `[N, C_p, H, W]`, `c [N, C, H_out, W_out]` → `(h', c')`, both `[N, C, H_out, W_out]`
pub fn conv_lstm_cat(conv: &Conv2d, parts: Vec<Tensor<4>>, c: Tensor<4>) -> (Tensor<4>, Tensor<4>) {
    match conv_lstm_applies(conv, &parts, &c) {
        Some((bias, padding)) => conv_lstm_cat_ours(conv, &parts, c, bias, padding),
        None => lstm_update(conv2d_cat(conv, parts), c),
    }
}

/// [`conv_lstm_cat`] through the extension op, with the layer's `bias` and `[ph, pw]` padding
/// that [`conv_lstm_applies`] found.
fn conv_lstm_cat_ours(
    conv: &Conv2d,
    parts: &[Tensor<4>],
    c: Tensor<4>,
    bias: &burn::module::Param<Tensor<1>>,
    [ph, pw]: [usize; 2],
) -> (Tensor<4>, Tensor<4>) {
    let weight = conv.weight.val().into_dispatch();
    let bias = bias.val().into_dispatch();
    // Moved, not cloned: where no one else holds `c`, the kernel writes `c'` over it.
    let c = c.into_dispatch();
    let (h, c) = match parts {
        [a, h] => <Dispatch as AwmvsKernels>::awmvs_conv_lstm2(
            a.clone().into_dispatch(),
            h.clone().into_dispatch(),
            c,
            weight,
            bias,
            ph,
            pw,
        ),
        [a, b, h] => <Dispatch as AwmvsKernels>::awmvs_conv_lstm3(
            a.clone().into_dispatch(),
            b.clone().into_dispatch(),
            h.clone().into_dispatch(),
            c,
            weight,
            bias,
            ph,
            pw,
        ),
        _ => unreachable!("conv_lstm_applies: two or three parts"),
    };
    (Tensor::from_dispatch(h), Tensor::from_dispatch(c))
}

/// The layer's bias and padding where [`conv_lstm_cat_ours`] runs the step: our kernels take
/// the concatenation ([`cat_geometry`]), undilated, with `4C` gates for an f32 state `c` of the
/// output's size.
fn conv_lstm_applies<'a>(
    conv: &'a Conv2d,
    parts: &[Tensor<4>],
    c: &Tensor<4>,
) -> Option<(&'a burn::module::Param<Tensor<1>>, [usize; 2])> {
    let g = cat_geometry(conv, parts)?;
    let state = [g.batch, g.c_out / 4, g.h_out()?, g.w_out()?];
    let fits = g.c_out % 4 == 0 && c.dims() == state && c.dtype() == DType::F32;
    let bias = conv
        .bias
        .as_ref()
        .filter(|_| fits && g.dilation == [1, 1])?;
    Some((bias, g.padding))
}

/// A stride-1, ungrouped conv2d with bias and symmetric zero padding through our kernel, when
/// it applies (flex, f32, a supported geometry); `None` otherwise (the caller runs burn's op).
///
/// # Shapes
/// `x [N, C_in, H, W]`, `weight [C_out, C_in, kh, kw]`, `bias [C_out]` → `[N, C_out, H_out, W_out]`
pub fn conv2d_tensors(
    x: Tensor<4>,
    weight: Tensor<4>,
    bias: Tensor<1>,
    dilation: [usize; 2],
    padding: [usize; 2],
) -> Option<Tensor<4>> {
    if !ours(&x.device()) || x.dtype() != DType::F32 || weight.dtype() != DType::F32 {
        return None;
    }
    let [batch, c_in, height, width] = x.dims();
    let [c_out, c_in_w, kh, kw] = weight.dims();
    let g = Conv2dGeometry {
        batch,
        c_in,
        c_out,
        height,
        width,
        kh,
        kw,
        dilation,
        padding,
    };
    if c_in_w != c_in || bias.dims()[0] != c_out || !g.supported() {
        return None;
    }
    Some(Tensor::from_dispatch(
        <Dispatch as AwmvsKernels>::awmvs_conv2d(
            x.into_dispatch(),
            weight.into_dispatch(),
            bias.into_dispatch(),
            dilation[0],
            dilation[1],
            padding[0],
            padding[1],
        ),
    ))
}

/// The weights of a stride-1, undilated, ungrouped `kd`x`kh`x`kw` conv3d with bias as a conv2d
/// over `C_in·kd` channels (channel `ci·kd + z`: the same memory), and its (h, w) padding; `None`
/// when the layer is anything else.
fn conv3d_as_2d(conv: &Conv3d) -> Option<(Tensor<4>, Tensor<1>, [usize; 3])> {
    let PaddingConfig3d::Explicit(pd, ph, pw) = conv.padding.clone() else {
        return None;
    };
    if conv.stride != [1, 1, 1] || conv.dilation != [1, 1, 1] || conv.groups != 1 {
        return None;
    }
    let bias = conv.bias.as_ref()?.val();
    let [c_out, c_in, kd, kh, kw] = conv.weight.dims();
    Some((
        conv.weight.val().reshape([c_out, c_in * kd, kh, kw]),
        bias,
        [pd, ph, pw],
    ))
}

/// `conv.forward(x)` for the offset head's 3x3x3 conv (zero padding `(kd−1)/2` in depth): on
/// flex, the `kd` depth-shifted copies of `x` stacked as channels and one conv2d per depth slice
/// through our kernel (batch `N·D`); burn's conv3d otherwise.
///
/// # Shapes
/// `x [N, C_in, D, H, W]` → `[N, C_out, D, H, W]`
pub fn conv3d(conv: &Conv3d, x: Tensor<5>) -> Tensor<5> {
    let Some((w2, bias, [pd, ph, pw])) = conv3d_as_2d(conv) else {
        return conv.forward(x);
    };
    let [n, c_in, d, h, w] = x.dims();
    let kd = conv.weight.dims()[2];
    if !ours(&x.device()) || 2 * pd + 1 != kd {
        return conv.forward(x);
    }
    let device = x.device();
    let pad = Tensor::<5>::zeros([n, c_in, pd, h, w], &device);
    let padded = Tensor::cat(vec![pad.clone(), x.clone(), pad], 2);
    // [N, C, kd, D, H, W] → [N, D, C, kd, H, W] → [N·D, C·kd, H, W]
    let shifted: Vec<Tensor<5>> = (0..kd).map(|z| padded.clone().narrow(2, z, d)).collect();
    let stacked = Tensor::stack::<6>(shifted, 2)
        .permute([0, 3, 1, 2, 4, 5])
        .reshape([n * d, c_in * kd, h, w]);
    let c_out = w2.dims()[0];
    match conv2d_tensors(stacked, w2, bias, [1, 1], [ph, pw]) {
        Some(out) => out.reshape([n, d, c_out, h, w]).permute([0, 2, 1, 3, 4]),
        None => conv.forward(x),
    }
}

/// The middle output slice of the offset head's 3x3x3 conv on a window of exactly `kd` slices
/// (no depth padding): on flex one conv2d over the window's `C_in·kd` channels through our
/// kernel, burn's conv3d otherwise.
///
/// # Shapes
/// `window [N, C_in, kd, H, W]` → `[N, C_out, H, W]`
pub fn conv3d_middle_slice(conv: &Conv3d, window: Tensor<5>) -> Tensor<4> {
    let [n, c_in, kd, h, w] = window.dims();
    if let Some((w2, bias, [_, ph, pw])) = conv3d_as_2d(conv)
        && kd == conv.weight.dims()[2]
        && ours(&window.device())
        && let Some(out) = conv2d_tensors(
            window.clone().reshape([n, c_in * kd, h, w]),
            w2,
            bias,
            [1, 1],
            [ph, pw],
        )
    {
        return out;
    }
    let (ph, pw) = match conv.padding.clone() {
        PaddingConfig3d::Explicit(_, ph, pw) => (ph, pw),
        _ => (1, 1),
    };
    let options = ConvOptions::new([1, 1, 1], [0, ph, pw], [1, 1, 1], 1);
    burn::tensor::module::conv3d(
        window,
        conv.weight.val(),
        conv.bias.as_ref().map(|b| b.val()),
        options,
    )
    .squeeze_dim(2)
}

/// [`conv3d_middle_slice`] of the window `stack([prev, cur, next], 2)`, the three depth slices
/// given apart. On flex, our kernel reads the slices in place, so the window is never written
/// (at 1600x1200 it is 184 MB a slice, twice in the offset head); under autodiff the op stacks
/// them, as before. Same numbers, bit for bit.
///
/// # Shapes
/// `prev, cur, next [N, C_in, H, W]` → `[N, C_out, H, W]`
pub fn conv3d_middle_slice_of(
    conv: &Conv3d,
    prev: Tensor<4>,
    cur: Tensor<4>,
    next: Tensor<4>,
) -> Tensor<4> {
    if let Some(out) = conv3d_middle_slice_ours(conv, [&prev, &cur, &next]) {
        return out;
    }
    conv3d_middle_slice(conv, Tensor::stack(vec![prev, cur, next], 2))
}

/// [`conv3d_middle_slice_of`] through the extension op, where it applies: flex, f32, a plain
/// 3x3x3 layer ([`conv3d_as_2d`]) and three slices of one shape that make its input.
fn conv3d_middle_slice_ours(conv: &Conv3d, window: [&Tensor<4>; 3]) -> Option<Tensor<4>> {
    let (w2, bias, [_, ph, pw]) = conv3d_as_2d(conv)?;
    let [c_out, c_in, kd, kh, kw] = conv.weight.dims();
    let first = window[0];
    let [batch, channels, height, width] = first.dims();
    let same = window.iter().all(|t| {
        t.dims() == first.dims() && t.dtype() == DType::F32 && t.device() == first.device()
    });
    let g = Conv2dGeometry {
        batch,
        c_in: c_in * kd,
        c_out,
        height,
        width,
        kh,
        kw,
        dilation: [1, 1],
        padding: [ph, pw],
    };
    let applies = kd == 3
        && channels == c_in
        && same
        && ours(&first.device())
        && w2.dtype() == DType::F32
        && g.supported();
    if !applies {
        return None;
    }
    let [a, b, c] = window.map(|t| t.clone().into_dispatch());
    Some(Tensor::from_dispatch(
        <Dispatch as AwmvsKernels>::awmvs_conv2d_stack3(
            a,
            b,
            c,
            w2.into_dispatch(),
            bias.into_dispatch(),
            1,
            1,
            ph,
            pw,
        ),
    ))
}

/// `grid_sample_2d` with bilinear taps, zeros outside and `align_corners = true`, through our
/// kernel on flex (f32), burn's op otherwise.
///
/// # Shapes
/// `src [N, C, H_in, W_in]`, `grid [N, H, W, 2]` → `[N, C, H, W]`
pub fn grid_sample_bilinear_zeros(src: Tensor<4>, grid: Tensor<4>) -> Tensor<4> {
    let [n, _, h_in, w_in] = src.dims();
    let [n_grid, _, _, two] = grid.dims();
    let use_ours = ours(&src.device())
        && src.dtype() == DType::F32
        && grid.dtype() == DType::F32
        && n == n_grid
        && two == 2
        && h_in > 0
        && w_in > 0;
    if use_ours {
        return Tensor::from_dispatch(<Dispatch as AwmvsKernels>::awmvs_grid_sample(
            src.into_dispatch(),
            grid.into_dispatch(),
        ));
    }
    let options = GridSampleOptions::new(InterpolateMode::Bilinear)
        .with_padding_mode(GridSamplePaddingMode::Zeros)
        .with_align_corners(true);
    src.grid_sample_2d(grid, options)
}

/// A source map to be sampled at many grids, as by [`grid_sample_bilinear_zeros`]. On flex
/// without autodiff (inference, streaming) it is copied channel-last once, here, where the
/// kernel would copy it at every call: the sweep samples each source view's features once a
/// slice, and at 1600x1200 each copy is a 245 MB block. Same numbers, bit for bit.
#[derive(Debug, Clone)]
pub struct SampleSource {
    /// `[N, C, H, W]`, or `[N, H, W, C]` when `channels_last`.
    tensor: Tensor<4>,
    channels_last: bool,
}

impl SampleSource {
    /// # Shapes
    /// `src [N, C, H, W]`
    pub fn new(src: Tensor<4>) -> Self {
        let device = src.device();
        let [n, c, h, w] = src.dims();
        if ours(&device) && !device.is_autodiff() && src.dtype() == DType::F32 && n * c * h * w > 0
        {
            let tensor = Tensor::from_dispatch(<Dispatch as AwmvsKernels>::awmvs_channels_last(
                src.into_dispatch(),
            ));
            return Self {
                tensor,
                channels_last: true,
            };
        }
        Self {
            tensor: src,
            channels_last: false,
        }
    }

    /// `grid_sample_bilinear_zeros(src, grid)`.
    ///
    /// # Shapes
    /// `grid [N, H, W, 2]` → `[N, C, H, W]`
    pub fn sample(&self, grid: Tensor<4>) -> Tensor<4> {
        if !self.channels_last {
            return grid_sample_bilinear_zeros(self.tensor.clone(), grid);
        }
        let [n, ..] = self.tensor.dims();
        let [n_grid, _, _, two] = grid.dims();
        if grid.dtype() == DType::F32 && n == n_grid && two == 2 {
            return Tensor::from_dispatch(
                <Dispatch as AwmvsKernels>::awmvs_grid_sample_channels_last(
                    self.tensor.clone().into_dispatch(),
                    grid.into_dispatch(),
                ),
            );
        }
        grid_sample_bilinear_zeros(self.tensor.clone().permute([0, 3, 1, 2]), grid)
    }

    /// `sq_diff(self.sample(grid), reference)`, in one pass where the source is channel-last
    /// (the samples are never written out). Same numbers, bit for bit.
    ///
    /// # Shapes
    /// `grid [N, H, W, 2]`, `reference [N, C, H, W]` → `[N, C, H, W]`
    pub fn sample_sq_diff(&self, grid: Tensor<4>, reference: Tensor<4>) -> Tensor<4> {
        let [n, h_in, w_in, c] = self.tensor.dims();
        let [n_grid, h, w, two] = grid.dims();
        let fused = self.channels_last
            && grid.dtype() == DType::F32
            && reference.dtype() == DType::F32
            && n == n_grid
            && two == 2
            && reference.dims() == [n, c, h, w]
            && h_in * w_in > 0;
        if fused {
            return Tensor::from_dispatch(<Dispatch as AwmvsKernels>::awmvs_sq_diff_channels_last(
                self.tensor.clone().into_dispatch(),
                grid.into_dispatch(),
                reference.into_dispatch(),
            ));
        }
        sq_diff(self.sample(grid), reference)
    }
}

/// `max_pool2d(x, 2x2, stride 2)` (`floor` sizes) through our kernel on flex (f32), burn's op
/// otherwise.
///
/// # Shapes
/// `x [N, C, H, W]` → `[N, C, ⌊H/2⌋, ⌊W/2⌋]`
pub fn max_pool2x2(x: Tensor<4>) -> Tensor<4> {
    let [n, c, h, w] = x.dims();
    let geometry = max_pool::MaxPoolGeometry {
        batch: n,
        channels: c,
        height: h,
        width: w,
    };
    if ours(&x.device()) && x.dtype() == DType::F32 && geometry.supported() {
        return Tensor::from_dispatch(<Dispatch as AwmvsKernels>::awmvs_max_pool2x2(
            x.into_dispatch(),
        ));
    }
    burn::tensor::module::max_pool2d(x, MaxPoolOptions::new([2, 2]))
}

/// The gated cost's per-source term from the squared difference and the gate's weight:
/// `sq · (1 + w)`, the weight broadcast over the channels; our fused kernel on flex (f32),
/// burn's ops otherwise.
///
/// # Shapes
/// `sq [N, C, H, W]`, `w [N, 1, H, W]` → `[N, C, H, W]`
pub fn gate_scale(sq: Tensor<4>, w: Tensor<4>) -> Tensor<4> {
    let [n, _, h, wd] = sq.dims();
    if ours(&sq.device())
        && sq.dtype() == DType::F32
        && w.dtype() == DType::F32
        && w.dims() == [n, 1, h, wd]
    {
        return Tensor::from_dispatch(<Dispatch as AwmvsKernels>::awmvs_gate_scale(
            sq.into_dispatch(),
            w.into_dispatch(),
        ));
    }
    sq * w.add_scalar(1.0)
}

/// `(a − b)²` elementwise; our fused kernel on flex (f32), burn's ops otherwise.
///
/// # Shapes
/// `a, b [N, C, H, W]` (equal) → `[N, C, H, W]`
pub fn sq_diff(a: Tensor<4>, b: Tensor<4>) -> Tensor<4> {
    if ours(&a.device())
        && a.dtype() == DType::F32
        && b.dtype() == DType::F32
        && a.dims() == b.dims()
    {
        return Tensor::from_dispatch(<Dispatch as AwmvsKernels>::awmvs_sq_diff(
            a.into_dispatch(),
            b.into_dispatch(),
        ));
    }
    let diff = a - b;
    diff.clone() * diff
}

/// The plane sweep's sampling grid of `N` camera pairs, each at its own depth:
/// `p = a·d + b`, grid `= p_xy / max(p_z, min_depth) − 1`, or `outside` where
/// `p_z ≤ min_depth`, in one pass of our kernel on flex (f32); `None` elsewhere (the caller
/// runs burn's ops: `warp::WarpGeometry`).
///
/// # Shapes
/// `a [N, H, W, 3]`, `b [N, 1, 1, 3]`, `depth [N]` → `[N, H, W, 2]`
pub fn plane_grid(
    a: &Tensor<4>,
    b: &Tensor<4>,
    depth: &Tensor<1>,
    min_depth: f64,
    outside: f32,
) -> Option<Tensor<4>> {
    let [n, _, _, three] = a.dims();
    let applies = ours(&a.device())
        && [a.dtype(), b.dtype(), depth.dtype()] == [DType::F32; 3]
        && three == 3
        && b.dims() == [n, 1, 1, 3]
        && depth.dims() == [n];
    applies.then(|| {
        Tensor::from_dispatch(<Dispatch as AwmvsKernels>::awmvs_plane_grid(
            a.clone().into_dispatch(),
            b.clone().into_dispatch(),
            depth.clone().into_dispatch(),
            min_depth,
            f64::from(outside),
        ))
    })
}

/// One ConvLSTM update from the cell's gate pre-activations: `c' = σ(f)·c + σ(i)·tanh(g)`,
/// `h' = σ(o)·tanh(c')`, returned as `(h', c')`; fused kernels on flex (f32), burn's
/// elementwise ops otherwise.
///
/// # Shapes
/// `gates [N, 4C, H, W]` (i, f, o, g blocks of C channels), `c [N, C, H, W]` → `(h', c')`, both
/// `[N, C, H, W]`
pub fn lstm_update(gates: Tensor<4>, c: Tensor<4>) -> (Tensor<4>, Tensor<4>) {
    let [_, four_c, _, _] = gates.dims();
    let use_ours = ours(&gates.device())
        && gates.dtype() == DType::F32
        && c.dtype() == DType::F32
        && four_c == 4 * c.dims()[1];
    if use_ours {
        let c_next = Tensor::<4>::from_dispatch(<Dispatch as AwmvsKernels>::awmvs_lstm_cell_state(
            gates.clone().into_dispatch(),
            c.into_dispatch(),
        ));
        let h_next = Tensor::from_dispatch(<Dispatch as AwmvsKernels>::awmvs_lstm_hidden(
            gates.into_dispatch(),
            c_next.clone().into_dispatch(),
        ));
        return (h_next, c_next);
    }
    let n = four_c / 4;
    let gate = |k: usize| gates.clone().narrow(1, k * n, n);
    let (i, f, o, g) = (gate(0), gate(1), gate(2), gate(3));
    let c_next = sigmoid(f) * c + sigmoid(i) * tanh(g);
    let h_next = sigmoid(o) * tanh(c_next.clone());
    (h_next, c_next)
}

/// `gn.forward(x)`, then a ReLU when `relu`, through our fused kernel on flex (f32, affine, 4-D
/// input), burn's ops otherwise.
///
/// # Shapes
/// `x [N, C, H, W]` → `[N, C, H, W]`
pub fn group_norm(gn: &GroupNorm, x: Tensor<4>, relu: bool) -> Tensor<4> {
    let [n, c, h, w] = x.dims();
    let geometry = group_norm::GroupNormGeometry {
        batch: n,
        channels: c,
        pixels: h * w,
        groups: gn.num_groups,
        epsilon: gn.epsilon,
        relu,
    };
    if let (Some(gamma), Some(beta), true) = (gn.gamma.as_ref(), gn.beta.as_ref(), gn.affine)
        && ours(&x.device())
        && x.dtype() == DType::F32
        && c == gn.num_channels
        && geometry.supported()
    {
        return Tensor::from_dispatch(<Dispatch as AwmvsKernels>::awmvs_group_norm(
            x.into_dispatch(),
            gamma.val().into_dispatch(),
            beta.val().into_dispatch(),
            gn.num_groups,
            gn.epsilon,
            relu,
        ));
    }
    let y = gn.forward(x);
    if relu {
        burn::tensor::activation::relu(y)
    } else {
        y
    }
}

/// `tanh(x)` as `2·σ(2x) − 1`: the same function, but burn-flex's fused sigmoid is ~3x faster
/// than its scalar `tanh` (which dominates the ConvLSTM gates on the CPU otherwise).
///
/// # Shapes
/// any shape → the same shape
fn tanh<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    sigmoid(x.mul_scalar(2.0)).mul_scalar(2.0).sub_scalar(1.0)
}

/// Deterministic test inputs for the kernels' unit tests: `len` values in `[lo, hi)` from a
/// small LCG seeded by `seed` and a per-test-module `salt` (no dependency).
#[cfg(test)]
pub(crate) fn test_values(len: usize, seed: u32, salt: u32, lo: f32, hi: f32) -> Vec<f32> {
    let mut s = seed.wrapping_mul(2654435761).wrapping_add(salt);
    (0..len)
        .map(|_| {
            s = s.wrapping_mul(1664525).wrapping_add(1013904223);
            lo + (hi - lo) * ((s >> 8) as f32 / (1u32 << 24) as f32)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::TensorData;

    fn tensor(dims: [usize; 4], seed: u32, device: &Device) -> Tensor<4> {
        let v = test_values(dims.iter().product(), seed, 91, -1.0, 1.0);
        Tensor::from_data(TensorData::new(v, dims), device)
    }

    fn vec_of(t: Tensor<4>) -> Vec<f32> {
        t.into_data()
            .convert::<f32>()
            .try_to_vec()
            .expect("f32 data")
    }

    /// `(part channels, C_out, dilation)`: a ConvLSTM cell's gates (two parts, Winograd), the
    /// last cell's three parts of 16, 16 and 8 (Winograd), and a dilated conv over two parts
    /// (not Winograd: the concatenation is written out for the other kernels).
    const CASES: [(&[usize], usize, usize); 3] =
        [(&[32, 16], 64, 1), (&[16, 16, 8], 32, 1), (&[8, 8], 16, 2)];

    #[test]
    fn conv_of_parts_is_the_conv_of_their_concatenation_bit_for_bit() {
        let device = Device::flex();
        for (i, &(channels, c_out, dilation)) in CASES.iter().enumerate() {
            let conv = crate::layers::conv2d(channels.iter().sum(), c_out, 3, dilation, &device);
            let parts: Vec<Tensor<4>> = channels
                .iter()
                .enumerate()
                .map(|(p, &c)| tensor([2, c, 9, 14], 10 * i as u32 + p as u32, &device))
                .collect();
            let ours = conv2d_cat_ours(&conv, &parts).expect("our kernel applies on flex");
            let ours = vec_of(ours);
            let cat = vec_of(conv2d(&conv, Tensor::cat(parts.clone(), 1)));
            assert!(
                ours == cat,
                "case {i}: against our conv of the concatenation"
            );
            let burn_op = vec_of(conv.forward(Tensor::cat(parts, 1)));
            let scale = burn_op.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            for (j, (a, b)) in ours.iter().zip(&burn_op).enumerate() {
                assert!(
                    (a - b).abs() <= 1e-5 * scale,
                    "case {i}[{j}]: {a} vs burn's {b}"
                );
            }
        }
    }

    /// A 3x3x3 conv3d with bias, padding 1, as the offset head's.
    fn conv3x3x3(c_in: usize, c_out: usize, device: &Device) -> Conv3d {
        burn::nn::conv::Conv3dConfig::new([c_in, c_out], [3, 3, 3])
            .with_padding(PaddingConfig3d::Explicit(1, 1, 1))
            .init(device)
    }

    #[test]
    fn conv_of_depth_slices_apart_is_the_conv_of_their_stack_bit_for_bit() {
        let device = Device::flex();
        // The offset head's 8→8 (padded rows) and 8→1 (in place, 16 lanes), odd sizes, one
        // input over 2 MiB (the in-place code's prefetch) and a 3→5.
        let cases = [
            (8, 8, [2, 7, 37]),
            (8, 1, [2, 9, 21]),
            (8, 1, [1, 260, 272]),
            (3, 5, [1, 6, 19]),
        ];
        for (i, &(c_in, c_out, [n, h, w])) in cases.iter().enumerate() {
            let conv = conv3x3x3(c_in, c_out, &device);
            let slices: Vec<Tensor<4>> = (0..3)
                .map(|k| tensor([n, c_in, h, w], 40 + 3 * i as u32 + k, &device))
                .collect();
            let [a, b, c] = [0, 1, 2].map(|k| slices[k].clone());
            let ours = vec_of(conv3d_middle_slice_of(&conv, a, b, c));
            let stacked = vec_of(conv3d_middle_slice(&conv, Tensor::stack(slices.clone(), 2)));
            assert!(ours == stacked, "case {i}: against the conv of the stack");
            let burn_op = conv
                .forward(Tensor::stack(slices, 2))
                .narrow(2, 1, 1)
                .squeeze_dim(2);
            let burn_op = vec_of(burn_op);
            let scale = burn_op.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            for (j, (a, b)) in ours.iter().zip(&burn_op).enumerate() {
                assert!(
                    (a - b).abs() <= 1e-5 * scale,
                    "case {i}[{j}]: {a} vs burn's {b}"
                );
            }
        }
    }

    #[test]
    fn conv_of_depth_slices_under_autodiff_gives_the_stack_s_gradients() {
        let device = Device::flex().autodiff();
        let conv = conv3x3x3(8, 1, &device);
        let slices: Vec<Tensor<4>> = (0..3)
            .map(|k| tensor([1, 8, 6, 19], 80 + k, &device).require_grad())
            .collect();
        let dout = tensor([1, 1, 6, 19], 90, &device);
        let grads_of = |out: Tensor<4>| (out * dout.clone()).sum().backward();
        let [a, b, c] = [0, 1, 2].map(|k| slices[k].clone());
        let g_ours = grads_of(conv3d_middle_slice_of(&conv, a, b, c));
        let g_stack = grads_of(conv3d_middle_slice(&conv, Tensor::stack(slices.clone(), 2)));
        for (k, slice) in slices.iter().enumerate() {
            let ours = vec_of(slice.grad(&g_ours).expect("grad"));
            let want = vec_of(slice.grad(&g_stack).expect("grad"));
            assert!(ours == want, "slice {k}: the gradients differ");
        }
        let w_ours = conv.weight.grad(&g_ours).expect("grad").into_data();
        let w_stack = conv.weight.grad(&g_stack).expect("grad").into_data();
        assert_eq!(w_ours, w_stack, "the weight gradients differ");
    }

    #[test]
    fn a_source_copied_channel_last_once_samples_as_the_kernel_does() {
        // Batch 2, odd sizes, grid points inside, on the border and outside.
        let grid_of = |device: &Device| {
            let v = test_values(2 * 5 * 6 * 2, 3, 17, -1.3, 1.3);
            Tensor::<4>::from_data(TensorData::new(v, [2, 5, 6, 2]), device)
        };
        let device = Device::flex();
        let src = tensor([2, 19, 7, 9], 1, &device);
        let source = SampleSource::new(src.clone());
        assert!(
            source.channels_last,
            "flex without autodiff: copied channel-last"
        );
        let reference = tensor([2, 19, 5, 6], 2, &device);
        for k in 0..2 {
            let grid = grid_of(&device).mul_scalar(1.0 - 0.3 * k as f64);
            let warped = grid_sample_bilinear_zeros(src.clone(), grid.clone());
            let sq = vec_of(sq_diff(warped.clone(), reference.clone()));
            assert!(
                vec_of(source.sample(grid.clone())) == vec_of(warped),
                "grid {k}"
            );
            let ours = vec_of(source.sample_sq_diff(grid, reference.clone()));
            assert!(ours == sq, "grid {k}: squared differences");
        }
        // Under autodiff: planar, and the gradient flows back to the source.
        let device = Device::flex().autodiff();
        let src = tensor([2, 19, 7, 9], 1, &device).require_grad();
        let source = SampleSource::new(src.clone());
        assert!(!source.channels_last, "autodiff: left planar");
        let dout = tensor([2, 19, 5, 6], 4, &device);
        let g_ours = (source.sample(grid_of(&device)) * dout.clone())
            .sum()
            .backward();
        let g_want = (grid_sample_bilinear_zeros(src.clone(), grid_of(&device)) * dout)
            .sum()
            .backward();
        let (a, b) = (
            src.grad(&g_ours).expect("grad"),
            src.grad(&g_want).expect("grad"),
        );
        assert!(vec_of(a) == vec_of(b), "source gradient");
    }

    #[test]
    fn a_conv_lstm_step_of_parts_is_the_cell_s_ops_bit_for_bit() {
        // The first cell's shape (two parts), the last one's (three), batch 2, odd sizes.
        let cases: [(&[usize], usize); 2] = [(&[32, 16], 16), (&[16, 16, 8], 8)];
        for (i, &(channels, state)) in cases.iter().enumerate() {
            let dev = Device::flex();
            let conv = crate::layers::conv2d(channels.iter().sum(), 4 * state, 3, 1, &dev);
            let parts: Vec<Tensor<4>> = channels
                .iter()
                .enumerate()
                .map(|(p, &c)| tensor([2, c, 9, 13], 80 + 10 * i as u32 + p as u32, &dev))
                .collect();
            let c = tensor([2, state, 9, 13], 99, &dev);
            let original = vec_of(c.clone());
            let (h_want, c_want) =
                lstm_update(conv2d(&conv, Tensor::cat(parts.clone(), 1)), c.clone());
            let (c_want, h_want) = (vec_of(c_want), vec_of(h_want));
            let Some((bias, padding)) = conv_lstm_applies(&conv, &parts, &c) else {
                panic!("case {i}: our kernel applies");
            };
            // Shared: `c'` a fresh tensor, the held `c` unchanged.
            let (h, c_next) = conv_lstm_cat_ours(&conv, &parts, c.clone(), bias, padding);
            assert!(
                vec_of(c.clone()) == original,
                "case {i}: a shared c was written"
            );
            assert!(vec_of(c_next) == c_want, "case {i}: c'");
            assert!(vec_of(h) == h_want, "case {i}: h'");
            // Held by no one else: `c'` written over `c`, the same values.
            let (h, c_next) = conv_lstm_cat_ours(&conv, &parts, c, bias, padding);
            assert!(vec_of(c_next) == c_want, "case {i}: c' in place");
            assert!(vec_of(h) == h_want, "case {i}: h' with c' in place");
        }
    }

    #[test]
    fn conv_lstm_steps_under_autodiff_give_the_cell_s_gradients() {
        let dev = Device::flex().autodiff();
        let conv = crate::layers::conv2d(40, 32, 3, 1, &dev);
        let parts: Vec<Tensor<4>> = [16, 16, 8]
            .iter()
            .enumerate()
            .map(|(p, &c)| tensor([1, c, 6, 7], 110 + p as u32, &dev).require_grad())
            .collect();
        let c = tensor([1, 8, 6, 7], 120, &dev).require_grad();
        let (dh, dc) = (
            tensor([1, 8, 6, 7], 121, &dev),
            tensor([1, 8, 6, 7], 122, &dev),
        );
        let loss = |(h, c_next): (Tensor<4>, Tensor<4>)| {
            (h * dh.clone()).sum() + (c_next * dc.clone()).sum()
        };
        let g_ours = loss(conv_lstm_cat(&conv, parts.clone(), c.clone())).backward();
        let g_want = loss(lstm_update(
            conv.forward(Tensor::cat(parts.clone(), 1)),
            c.clone(),
        ))
        .backward();
        for (what, t) in parts.iter().chain([&c]).enumerate() {
            let ours = vec_of(t.grad(&g_ours).expect("grad"));
            let want = vec_of(t.grad(&g_want).expect("grad"));
            let scale = want.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            for (a, b) in ours.iter().zip(&want) {
                assert!((a - b).abs() <= 1e-5 * scale, "input {what}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn the_gate_scale_writes_in_place_only_into_a_tensor_no_one_else_holds() {
        let device = Device::flex();
        let sq = tensor([2, 3, 5, 7], 5, &device);
        let w = tensor([2, 1, 5, 7], 6, &device);
        let original = vec_of(sq.clone());
        // Shared: a fresh output, the held tensor unchanged.
        let shared = vec_of(gate_scale(sq.clone(), w.clone()));
        assert!(vec_of(sq.clone()) == original, "a shared sq was written");
        // Held by no one else: written in place, the same values.
        let unique = vec_of(gate_scale(sq, w.clone()));
        assert!(unique == shared, "in place: other values");
        let wv = vec_of(w);
        for (i, (&s, &t)) in original.iter().zip(&unique).enumerate() {
            let (n, p) = (i / (3 * 35), i % 35);
            assert_eq!(t, s * (wv[n * 35 + p] + 1.0), "element {i}");
        }
    }

    #[test]
    fn group_norm_writes_in_place_only_into_a_tensor_no_one_else_holds() {
        let device = Device::flex();
        let gn = crate::layers::group_norm(16, &device);
        let x = tensor([2, 16, 5, 7], 7, &device);
        let original = vec_of(x.clone());
        let shared = vec_of(group_norm(&gn, x.clone(), true));
        assert!(vec_of(x.clone()) == original, "a shared x was written");
        assert!(
            vec_of(group_norm(&gn, x.clone(), true)) == shared,
            "again, shared"
        );
        let want = vec_of(gn.forward(x.clone()).clamp_min(0.0));
        let unique = vec_of(group_norm(&gn, x, true));
        assert!(unique == shared, "in place: other values");
        for (a, b) in unique.iter().zip(&want) {
            assert!(
                (a - b).abs() <= 1e-5,
                "against burn's GroupNorm: {a} vs {b}"
            );
        }
    }

    #[test]
    fn conv_of_parts_under_autodiff_gives_the_concatenation_s_gradients() {
        let device = Device::flex().autodiff();
        let (channels, c_out, dilation) = CASES[1];
        let conv = crate::layers::conv2d(channels.iter().sum(), c_out, 3, dilation, &device);
        let parts: Vec<Tensor<4>> = channels
            .iter()
            .enumerate()
            .map(|(p, &c)| tensor([1, c, 7, 10], 60 + p as u32, &device).require_grad())
            .collect();
        let dout = tensor([1, c_out, 7, 10], 70, &device);
        let grads_of = |out: Tensor<4>| (out * dout.clone()).sum().backward();
        let g_ours = grads_of(conv2d_cat(&conv, parts.clone()));
        let g_cat = grads_of(conv.forward(Tensor::cat(parts.clone(), 1)));
        for (p, part) in parts.iter().enumerate() {
            let ours = vec_of(part.grad(&g_ours).expect("grad"));
            let want = vec_of(part.grad(&g_cat).expect("grad"));
            let scale = want.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            for (a, b) in ours.iter().zip(&want) {
                assert!((a - b).abs() <= 1e-5 * scale, "part {p}: {a} vs {b}");
            }
        }
    }
}
