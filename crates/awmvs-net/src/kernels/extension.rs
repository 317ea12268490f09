//! The burn backend extension that routes [`super::conv2d`],
//! [`super::grid_sample_bilinear_zeros`], the ConvLSTM gates, GroupNorm,
//! [`super::max_pool2x2`], the gated cost's arithmetic ([`super::sq_diff`],
//! [`super::gate_scale`]) and the sweep's sampling grid ([`super::plane_grid`]) to our kernels: a plain implementation on `Flex`
//! (inference, streaming) and one on `Autodiff<Flex, C>` that registers hand-written backward
//! steps (training), keeping the inputs through burn's checkpointer like burn's own conv2d.

use super::conv2d::{self as conv, ChannelParts, Conv2dGeometry};
use super::cost_terms::{self as ct, GateScaleGeometry};
use super::grid_sample::{self as gs, GridSampleGeometry};
use super::group_norm::{self as gn, GroupNormGeometry};
use super::lstm_gates::{self as lstm, GateGeometry};
use super::max_pool::{self as mp, MaxPoolGeometry};
use super::plane_grid::{self as pg, PlaneGridGeometry};
use super::winograd;
use burn::backend::autodiff::NodeId;
use burn::backend::autodiff::checkpoint::{base::Checkpointer, strategy::CheckpointStrategy};
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::{FlexTensor, Layout};
use burn::backend::ops::FloatTensorOps;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend, Flex, backend_extension};
use burn::tensor::{Bytes, DType, Shape};

#[backend_extension(Flex, Autodiff)]
pub trait AwmvsKernels: Backend {
    /// Stride-1, ungrouped conv2d with bias and symmetric zero padding.
    ///
    /// # Shapes
    /// `x [N, C_in, H, W]`, `weight [C_out, C_in, kh, kw]`, `bias [C_out]` → `[N, C_out, H_out, W_out]`
    fn awmvs_conv2d(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        dilation_h: usize,
        dilation_w: usize,
        pad_h: usize,
        pad_w: usize,
    ) -> FloatTensor<Self>;

    /// [`Self::awmvs_conv2d`] of the channel concatenation `cat([a, b], 1)`, without writing
    /// the concatenation where the kernel can read the parts in place.
    ///
    /// # Shapes
    /// `a [N, C_a, H, W]`, `b [N, C_b, H, W]`, `weight [C_out, C_a + C_b, kh, kw]`,
    /// `bias [C_out]` → `[N, C_out, H_out, W_out]`
    #[allow(clippy::too_many_arguments)]
    fn awmvs_conv2d_cat2(
        a: FloatTensor<Self>,
        b: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        dilation_h: usize,
        dilation_w: usize,
        pad_h: usize,
        pad_w: usize,
    ) -> FloatTensor<Self>;

    /// [`Self::awmvs_conv2d_cat2`] of three parts, `cat([a, b, c], 1)`.
    ///
    /// # Shapes
    /// `a, b, c [N, C_p, H, W]`, `weight [C_out, C_a + C_b + C_c, kh, kw]`, `bias [C_out]` →
    /// `[N, C_out, H_out, W_out]`
    #[allow(clippy::too_many_arguments)]
    fn awmvs_conv2d_cat3(
        a: FloatTensor<Self>,
        b: FloatTensor<Self>,
        c: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        dilation_h: usize,
        dilation_w: usize,
        pad_h: usize,
        pad_w: usize,
    ) -> FloatTensor<Self>;

    /// [`Self::awmvs_conv2d`] of the stack `stack([a, b, c], 2)` seen as `[N, 3C, H, W]`
    /// (channel `3·ci + k` is channel `ci` of part `k`: a 3x3x3 convolution's window of three
    /// depth slices), without writing the stack where the kernel can read the parts in place.
    ///
    /// # Shapes
    /// `a, b, c [N, C, H, W]`, `weight [C_out, 3C, kh, kw]`, `bias [C_out]` →
    /// `[N, C_out, H_out, W_out]`
    #[allow(clippy::too_many_arguments)]
    fn awmvs_conv2d_stack3(
        a: FloatTensor<Self>,
        b: FloatTensor<Self>,
        c: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        dilation_h: usize,
        dilation_w: usize,
        pad_h: usize,
        pad_w: usize,
    ) -> FloatTensor<Self>;

    /// [`Self::awmvs_conv2d`] (stride 1, undilated, unpadded) with its `4C` output channels
    /// the four phases of a stride-2 transposed convolution, interleaved: channel `(2a + b)·C
    /// + c` at `(y, x)` is channel `c` at `(2y + a, 2x + b)` of the output.
    ///
    /// # Shapes
    /// `x [N, C_in, H, W]`, `weight [4C, C_in, kh, kw]`, `bias [4C]` →
    /// `[N, C, 2·H_out, 2·W_out]`
    fn awmvs_conv2d_phases(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
    ) -> FloatTensor<Self>;

    /// Bilinear grid sample, zeros outside, `align_corners = true`.
    ///
    /// # Shapes
    /// `src [N, C, H_in, W_in]`, `grid [N, H, W, 2]` → `[N, C, H, W]`
    fn awmvs_grid_sample(src: FloatTensor<Self>, grid: FloatTensor<Self>) -> FloatTensor<Self>;

    /// A ConvLSTM step on the input `cat([a, h], 1)`: the gates `conv(cat, weight) + bias`
    /// (stride 1, dilation 1), then `c' = σ(f)·c + σ(i)·tanh(g)` and `h' = σ(o)·tanh(c')`,
    /// without writing the gates out where the kernel can. Returns `(h', c')`.
    ///
    /// # Shapes
    /// `a [N, C_a, H, W]`, `h [N, C, H, W]`, `c [N, C, H_out, W_out]`,
    /// `weight [4C, C_a + C, kh, kw]`, `bias [4C]` → `(h', c')`, both `[N, C, H_out, W_out]`
    fn awmvs_conv_lstm2(
        a: FloatTensor<Self>,
        h: FloatTensor<Self>,
        c: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        pad_h: usize,
        pad_w: usize,
    ) -> (FloatTensor<Self>, FloatTensor<Self>);

    /// [`Self::awmvs_conv_lstm2`] on the input `cat([a, b, h], 1)`.
    ///
    /// # Shapes
    /// `a [N, C_a, H, W]`, `b [N, C_b, H, W]`, `h [N, C, H, W]`, `c [N, C, H_out, W_out]`,
    /// `weight [4C, C_a + C_b + C, kh, kw]`, `bias [4C]` → `(h', c')`
    #[allow(clippy::too_many_arguments)]
    fn awmvs_conv_lstm3(
        a: FloatTensor<Self>,
        b: FloatTensor<Self>,
        h: FloatTensor<Self>,
        c: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        pad_h: usize,
        pad_w: usize,
    ) -> (FloatTensor<Self>, FloatTensor<Self>);

    /// `src` copied channel-last, for many [`Self::awmvs_grid_sample_channels_last`] calls.
    ///
    /// # Shapes
    /// `src [N, C, H, W]` → `[N, H, W, C]`
    fn awmvs_channels_last(src: FloatTensor<Self>) -> FloatTensor<Self>;

    /// [`Self::awmvs_grid_sample`] of a source already copied channel-last.
    ///
    /// # Shapes
    /// `src_t [N, H_in, W_in, C]`, `grid [N, H, W, 2]` → `[N, C, H, W]`
    fn awmvs_grid_sample_channels_last(
        src_t: FloatTensor<Self>,
        grid: FloatTensor<Self>,
    ) -> FloatTensor<Self>;

    /// `(sample − reference)²` of [`Self::awmvs_grid_sample_channels_last`]'s samples.
    ///
    /// # Shapes
    /// `src_t [N, H_in, W_in, C]`, `grid [N, H, W, 2]`, `reference [N, C, H, W]` → `[N, C, H, W]`
    fn awmvs_sq_diff_channels_last(
        src_t: FloatTensor<Self>,
        grid: FloatTensor<Self>,
        reference: FloatTensor<Self>,
    ) -> FloatTensor<Self>;

    /// The ConvLSTM cell state `c' = σ(f)·c + σ(i)·tanh(g)`.
    ///
    /// # Shapes
    /// `gates [N, 4C, H, W]` (i, f, o, g), `c [N, C, H, W]` → `[N, C, H, W]`
    fn awmvs_lstm_cell_state(gates: FloatTensor<Self>, c: FloatTensor<Self>) -> FloatTensor<Self>;

    /// The ConvLSTM output `h' = σ(o)·tanh(c')`.
    ///
    /// # Shapes
    /// `gates [N, 4C, H, W]`, `c_next [N, C, H, W]` → `[N, C, H, W]`
    fn awmvs_lstm_hidden(gates: FloatTensor<Self>, c_next: FloatTensor<Self>) -> FloatTensor<Self>;

    /// Affine GroupNorm of `groups` groups, with a ReLU after it when `relu`.
    ///
    /// # Shapes
    /// `x [N, C, H, W]`, `gamma, beta [C]` → `[N, C, H, W]`
    fn awmvs_group_norm(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        groups: usize,
        epsilon: f64,
        relu: bool,
    ) -> FloatTensor<Self>;

    /// 2x2 max pooling with stride 2 (`floor` sizes).
    ///
    /// # Shapes
    /// `x [N, C, H, W]` → `[N, C, ⌊H/2⌋, ⌊W/2⌋]`
    fn awmvs_max_pool2x2(x: FloatTensor<Self>) -> FloatTensor<Self>;

    /// `(a − b)²` elementwise (the gated cost's squared difference).
    ///
    /// # Shapes
    /// `a, b [N, C, H, W]` → `[N, C, H, W]`
    fn awmvs_sq_diff(a: FloatTensor<Self>, b: FloatTensor<Self>) -> FloatTensor<Self>;

    /// `sq · (1 + w)`, the gate's weight broadcast over the channels.
    ///
    /// # Shapes
    /// `sq [N, C, H, W]`, `w [N, 1, H, W]` → `[N, C, H, W]`
    fn awmvs_gate_scale(sq: FloatTensor<Self>, w: FloatTensor<Self>) -> FloatTensor<Self>;

    /// The plane sweep's sampling grid: `p = a·d + b`, `p_xy / max(p_z, min_depth) − 1`, or
    /// `outside` where `p_z ≤ min_depth`.
    ///
    /// # Shapes
    /// `a [N, H, W, 3]`, `b [N, 1, 1, 3]`, `depth [N]` → `[N, H, W, 2]`
    fn awmvs_plane_grid(
        a: FloatTensor<Self>,
        b: FloatTensor<Self>,
        depth: FloatTensor<Self>,
        min_depth: f64,
        outside: f64,
    ) -> FloatTensor<Self>;
}

/// The f32 values of a flex tensor in row-major order (copied only when not contiguous).
fn values(t: &FlexTensor) -> std::borrow::Cow<'_, [f32]> {
    match t.as_slice::<f32>() {
        Some(v) => std::borrow::Cow::Borrowed(v),
        None => {
            let c = t.to_contiguous();
            std::borrow::Cow::Owned(c.as_slice::<f32>().map(<[f32]>::to_vec).unwrap_or_default())
        }
    }
}

fn dims(t: &FlexTensor) -> Vec<usize> {
    t.layout().shape().iter().copied().collect()
}

fn tensor(values: Vec<f32>, shape: Vec<usize>) -> FlexTensor {
    FlexTensor::new(
        Bytes::from_elems(values),
        Layout::contiguous(Shape::from(shape)),
        DType::F32,
    )
}

/// Registers `grad` (of `shape`) as the gradient of parent `id`, where that parent is tracked.
fn register(grads: &mut Gradients, id: Option<NodeId>, grad: Vec<f32>, shape: Vec<usize>) {
    if let Some(id) = id {
        grads.register::<Flex>(id, tensor(grad, shape));
    }
}

fn conv_geometry(
    x: &FlexTensor,
    weight: &FlexTensor,
    dilation: [usize; 2],
    padding: [usize; 2],
) -> Conv2dGeometry {
    let xs = dims(x);
    let ws = dims(weight);
    Conv2dGeometry {
        batch: xs[0],
        c_in: xs[1],
        c_out: ws[0],
        height: xs[2],
        width: xs[3],
        kh: ws[2],
        kw: ws[3],
        dilation,
        padding,
    }
}

fn conv_forward(
    x: &FlexTensor,
    weight: &FlexTensor,
    bias: &FlexTensor,
    g: &Conv2dGeometry,
) -> FlexTensor {
    let out = conv::forward(g, &values(x), &values(weight), Some(&values(bias)));
    let (h_out, w_out) = (g.h_out().unwrap_or(0), g.w_out().unwrap_or(0));
    tensor(out, vec![g.batch, g.c_out, h_out, w_out])
}

/// The convolution of the concatenation of `parts` along the channels ([`conv_parts_forward`]).
fn conv_cat_forward(
    parts: &[&FlexTensor],
    weight: &FlexTensor,
    bias: &FlexTensor,
    dilation: [usize; 2],
    padding: [usize; 2],
) -> FlexTensor {
    conv_parts_forward(parts, false, weight, bias, dilation, padding)
}

/// The convolution of the concatenation of `parts` along the channels, or (`interleaved`) of
/// their stack along a new axis after the channels ([`ChannelParts::interleaved`]): Winograd
/// and the narrow kernel read the parts in place; the im2col GEMM gets them written out first.
fn conv_parts_forward(
    parts: &[&FlexTensor],
    interleaved: bool,
    weight: &FlexTensor,
    bias: &FlexTensor,
    dilation: [usize; 2],
    padding: [usize; 2],
) -> FlexTensor {
    let part_values: Vec<_> = parts.iter().map(|p| values(p)).collect();
    let slices: Vec<(&[f32], usize)> = part_values
        .iter()
        .zip(parts)
        .map(|(v, p)| (&v[..], dims(p)[1]))
        .collect();
    let g = cat_geometry(parts, &slices, weight, dilation, padding);
    let x = if interleaved {
        ChannelParts::interleaved(&g, &slices)
    } else {
        ChannelParts::new(&g, &slices)
    };
    let Some(x) = x else {
        panic!(
            "awmvs_conv2d_cat/stack: parts of shapes {:?} do not make the input of {g:?}",
            parts.iter().map(|p| dims(p)).collect::<Vec<_>>()
        );
    };
    let (w, b) = (values(weight), values(bias));
    let out = conv::forward_parts(&g, x, &w, Some(&b));
    let (h_out, w_out) = (g.h_out().unwrap_or(0), g.w_out().unwrap_or(0));
    tensor(out, vec![g.batch, g.c_out, h_out, w_out])
}

/// The ConvLSTM step on the concatenation of `parts` (the input's and `h`): Winograd with the
/// gate arithmetic block by block where it applies (`c'` written over `c` where no one else
/// holds it), the convolution and the two gate kernels otherwise. Returns `(h', c')`.
fn conv_lstm_forward(
    parts: &[&FlexTensor],
    mut c: FlexTensor,
    weight: &FlexTensor,
    bias: &FlexTensor,
    padding: [usize; 2],
) -> (FlexTensor, FlexTensor) {
    let part_values: Vec<_> = parts.iter().map(|p| values(p)).collect();
    let slices: Vec<(&[f32], usize)> = part_values
        .iter()
        .zip(parts)
        .map(|(v, p)| (&v[..], dims(p)[1]))
        .collect();
    let g = cat_geometry(parts, &slices, weight, [1, 1], padding);
    let state = dims(&c);
    let fused = winograd::enabled()
        && winograd::applies(&g)
        && g.c_out == 4 * state[1]
        && state
            == [
                g.batch,
                g.c_out / 4,
                g.h_out().unwrap_or(0),
                g.w_out().unwrap_or(0),
            ];
    if !fused {
        let gates = conv_cat_forward(parts, weight, bias, [1, 1], padding);
        let c_next = lstm_cell_state(&gates, &c);
        let h_next = lstm_hidden(&gates, &c_next);
        return (h_next, c_next);
    }
    let Some(x) = ChannelParts::new(&g, &slices) else {
        panic!("awmvs_conv_lstm: parts do not make the input of {g:?}");
    };
    let (w, b) = (values(weight), values(bias));
    let len = state.iter().product();
    if c.layout().contiguous_offsets() == Some((0, len))
        && let Some(buf) = c.try_storage_mut::<f32>()
    {
        let h_next = winograd::forward_lstm_in_place(&g, x, &w, Some(&b), &mut buf[..len]);
        return (tensor(h_next, state), c);
    }
    let (c_next, h_next) = winograd::forward_lstm(&g, x, &w, Some(&b), &values(&c));
    (tensor(h_next, state.clone()), tensor(c_next, state))
}

/// The geometry of a convolution of `weight` over the concatenation of `parts`.
fn cat_geometry(
    parts: &[&FlexTensor],
    slices: &[(&[f32], usize)],
    weight: &FlexTensor,
    dilation: [usize; 2],
    padding: [usize; 2],
) -> Conv2dGeometry {
    let first = dims(parts[0]);
    let ws = dims(weight);
    Conv2dGeometry {
        batch: first[0],
        c_in: slices.iter().map(|&(_, c)| c).sum(),
        c_out: ws[0],
        height: first[2],
        width: first[3],
        kh: ws[2],
        kw: ws[3],
        dilation,
        padding,
    }
}

fn grid_geometry(src: &FlexTensor, grid: &FlexTensor) -> GridSampleGeometry {
    let s = dims(src);
    let gr = dims(grid);
    GridSampleGeometry {
        batch: s[0],
        channels: s[1],
        h_in: s[2],
        w_in: s[3],
        h_out: gr[1],
        w_out: gr[2],
    }
}

fn grid_forward(src: &FlexTensor, grid: &FlexTensor) -> FlexTensor {
    let g = grid_geometry(src, grid);
    let out = gs::forward(&g, &values(src), &values(grid));
    tensor(out, vec![g.batch, g.channels, g.h_out, g.w_out])
}

/// The geometry of sampling the channel-last `src_t [N, H_in, W_in, C]` at `grid`.
fn grid_geometry_channels_last(src_t: &FlexTensor, grid: &FlexTensor) -> GridSampleGeometry {
    let s = dims(src_t);
    let gr = dims(grid);
    GridSampleGeometry {
        batch: s[0],
        channels: s[3],
        h_in: s[1],
        w_in: s[2],
        h_out: gr[1],
        w_out: gr[2],
    }
}

fn gate_geometry(gates: &FlexTensor, state: &FlexTensor) -> GateGeometry {
    let s = dims(state);
    debug_assert_eq!(dims(gates)[1], 4 * s[1]);
    GateGeometry {
        batch: s[0],
        channels: s[1],
        pixels: s[2..].iter().product(),
    }
}

fn lstm_cell_state(gates: &FlexTensor, c: &FlexTensor) -> FlexTensor {
    let g = gate_geometry(gates, c);
    tensor(lstm::cell_state(&g, &values(gates), &values(c)), dims(c))
}

fn lstm_hidden(gates: &FlexTensor, c_next: &FlexTensor) -> FlexTensor {
    let g = gate_geometry(gates, c_next);
    tensor(
        lstm::hidden(&g, &values(gates), &values(c_next)),
        dims(c_next),
    )
}

fn gn_geometry(x: &FlexTensor, groups: usize, epsilon: f64, relu: bool) -> GroupNormGeometry {
    let s = dims(x);
    GroupNormGeometry {
        batch: s[0],
        channels: s[1],
        pixels: s[2..].iter().product(),
        groups,
        epsilon,
        relu,
    }
}

fn gn_forward(
    x: &FlexTensor,
    gamma: &FlexTensor,
    beta: &FlexTensor,
    g: &GroupNormGeometry,
) -> FlexTensor {
    tensor(
        gn::forward(g, &values(x), &values(gamma), &values(beta)),
        dims(x),
    )
}

fn pool_geometry(x: &FlexTensor) -> MaxPoolGeometry {
    let s = dims(x);
    MaxPoolGeometry {
        batch: s[0],
        channels: s[1],
        height: s[2],
        width: s[3],
    }
}

fn pool_forward(x: &FlexTensor) -> FlexTensor {
    let g = pool_geometry(x);
    let (ho, wo) = g.out_hw();
    tensor(
        mp::forward(&g, &values(x)),
        vec![g.batch, g.channels, ho, wo],
    )
}

fn sq_diff_forward(a: &FlexTensor, b: &FlexTensor) -> FlexTensor {
    tensor(ct::sq_diff(&values(a), &values(b)), dims(a))
}

fn gate_scale_geometry(sq: &FlexTensor) -> GateScaleGeometry {
    let s = dims(sq);
    GateScaleGeometry {
        batch: s[0],
        channels: s[1],
        pixels: s[2..].iter().product(),
    }
}

fn gate_scale_forward(sq: &FlexTensor, w: &FlexTensor) -> FlexTensor {
    let g = gate_scale_geometry(sq);
    tensor(ct::gate_scale(&g, &values(sq), &values(w)), dims(sq))
}

fn plane_grid_geometry(a: &FlexTensor, min_depth: f64, outside: f64) -> PlaneGridGeometry {
    let s = dims(a);
    PlaneGridGeometry {
        pairs: s[0],
        points: s[1..s.len() - 1].iter().product(),
        min_depth: min_depth as f32,
        outside: outside as f32,
    }
}

fn plane_grid_forward(
    a: &FlexTensor,
    b: &FlexTensor,
    depth: &FlexTensor,
    g: &PlaneGridGeometry,
) -> FlexTensor {
    let mut shape = dims(a);
    if let Some(last) = shape.last_mut() {
        *last = 2;
    }
    tensor(
        pg::forward(g, &values(a), &values(b), &values(depth)),
        shape,
    )
}

impl AwmvsKernels for Flex {
    fn awmvs_conv2d(
        x: FlexTensor,
        weight: FlexTensor,
        bias: FlexTensor,
        dilation_h: usize,
        dilation_w: usize,
        pad_h: usize,
        pad_w: usize,
    ) -> FlexTensor {
        let g = conv_geometry(&x, &weight, [dilation_h, dilation_w], [pad_h, pad_w]);
        conv_forward(&x, &weight, &bias, &g)
    }

    fn awmvs_conv2d_cat2(
        a: FlexTensor,
        b: FlexTensor,
        weight: FlexTensor,
        bias: FlexTensor,
        dilation_h: usize,
        dilation_w: usize,
        pad_h: usize,
        pad_w: usize,
    ) -> FlexTensor {
        let (dilation, padding) = ([dilation_h, dilation_w], [pad_h, pad_w]);
        conv_cat_forward(&[&a, &b], &weight, &bias, dilation, padding)
    }

    fn awmvs_conv2d_cat3(
        a: FlexTensor,
        b: FlexTensor,
        c: FlexTensor,
        weight: FlexTensor,
        bias: FlexTensor,
        dilation_h: usize,
        dilation_w: usize,
        pad_h: usize,
        pad_w: usize,
    ) -> FlexTensor {
        let (dilation, padding) = ([dilation_h, dilation_w], [pad_h, pad_w]);
        conv_cat_forward(&[&a, &b, &c], &weight, &bias, dilation, padding)
    }

    fn awmvs_conv2d_stack3(
        a: FlexTensor,
        b: FlexTensor,
        c: FlexTensor,
        weight: FlexTensor,
        bias: FlexTensor,
        dilation_h: usize,
        dilation_w: usize,
        pad_h: usize,
        pad_w: usize,
    ) -> FlexTensor {
        let (dilation, padding) = ([dilation_h, dilation_w], [pad_h, pad_w]);
        conv_parts_forward(&[&a, &b, &c], true, &weight, &bias, dilation, padding)
    }

    fn awmvs_conv2d_phases(x: FlexTensor, weight: FlexTensor, bias: FlexTensor) -> FlexTensor {
        let g = conv_geometry(&x, &weight, [1, 1], [0, 0]);
        let out =
            conv::forward_direct_phases(&g, &values(&x), &values(&weight), Some(&values(&bias)));
        let (h_out, w_out) = (g.h_out().unwrap_or(0), g.w_out().unwrap_or(0));
        tensor(out, vec![g.batch, g.c_out / 4, 2 * h_out, 2 * w_out])
    }

    fn awmvs_grid_sample(src: FlexTensor, grid: FlexTensor) -> FlexTensor {
        grid_forward(&src, &grid)
    }

    fn awmvs_conv_lstm2(
        a: FlexTensor,
        h: FlexTensor,
        c: FlexTensor,
        weight: FlexTensor,
        bias: FlexTensor,
        pad_h: usize,
        pad_w: usize,
    ) -> (FlexTensor, FlexTensor) {
        conv_lstm_forward(&[&a, &h], c, &weight, &bias, [pad_h, pad_w])
    }

    fn awmvs_conv_lstm3(
        a: FlexTensor,
        b: FlexTensor,
        h: FlexTensor,
        c: FlexTensor,
        weight: FlexTensor,
        bias: FlexTensor,
        pad_h: usize,
        pad_w: usize,
    ) -> (FlexTensor, FlexTensor) {
        conv_lstm_forward(&[&a, &b, &h], c, &weight, &bias, [pad_h, pad_w])
    }

    fn awmvs_channels_last(src: FlexTensor) -> FlexTensor {
        let s = dims(&src);
        let g = GridSampleGeometry {
            batch: s[0],
            channels: s[1],
            h_in: s[2],
            w_in: s[3],
            h_out: s[2],
            w_out: s[3],
        };
        tensor(
            gs::channels_last(&g, &values(&src)),
            vec![s[0], s[2], s[3], s[1]],
        )
    }

    fn awmvs_grid_sample_channels_last(src_t: FlexTensor, grid: FlexTensor) -> FlexTensor {
        let g = grid_geometry_channels_last(&src_t, &grid);
        let out = gs::forward_channels_last(&g, &values(&src_t), &values(&grid));
        tensor(out, vec![g.batch, g.channels, g.h_out, g.w_out])
    }

    fn awmvs_sq_diff_channels_last(
        src_t: FlexTensor,
        grid: FlexTensor,
        reference: FlexTensor,
    ) -> FlexTensor {
        let g = grid_geometry_channels_last(&src_t, &grid);
        let out =
            gs::sq_diff_channels_last(&g, &values(&src_t), &values(&grid), &values(&reference));
        tensor(out, vec![g.batch, g.channels, g.h_out, g.w_out])
    }

    fn awmvs_lstm_cell_state(gates: FlexTensor, c: FlexTensor) -> FlexTensor {
        lstm_cell_state(&gates, &c)
    }

    fn awmvs_lstm_hidden(gates: FlexTensor, c_next: FlexTensor) -> FlexTensor {
        lstm_hidden(&gates, &c_next)
    }

    /// In place where `x` is held by no one else (at inference, most layers' input).
    fn awmvs_group_norm(
        mut x: FlexTensor,
        gamma: FlexTensor,
        beta: FlexTensor,
        groups: usize,
        epsilon: f64,
        relu: bool,
    ) -> FlexTensor {
        let g = gn_geometry(&x, groups, epsilon, relu);
        let len = g.batch * g.channels * g.pixels;
        if x.layout().contiguous_offsets() == Some((0, len))
            && let Some(buf) = x.try_storage_mut::<f32>()
        {
            gn::forward_in_place(&g, &mut buf[..len], &values(&gamma), &values(&beta));
            return x;
        }
        gn_forward(&x, &gamma, &beta, &g)
    }

    fn awmvs_max_pool2x2(x: FlexTensor) -> FlexTensor {
        pool_forward(&x)
    }

    fn awmvs_sq_diff(a: FlexTensor, b: FlexTensor) -> FlexTensor {
        sq_diff_forward(&a, &b)
    }

    /// In place where `sq` is held by no one else (at inference, the gated cost's `sq` once
    /// the gate has read it).
    fn awmvs_gate_scale(mut sq: FlexTensor, w: FlexTensor) -> FlexTensor {
        let g = gate_scale_geometry(&sq);
        let whole = sq.layout().contiguous_offsets() == Some((0, g.batch * g.channels * g.pixels));
        if whole && let Some(buf) = sq.try_storage_mut::<f32>() {
            ct::gate_scale_in_place(&g, &mut buf[..g.batch * g.channels * g.pixels], &values(&w));
            return sq;
        }
        gate_scale_forward(&sq, &w)
    }

    fn awmvs_plane_grid(
        a: FlexTensor,
        b: FlexTensor,
        depth: FlexTensor,
        min_depth: f64,
        outside: f64,
    ) -> FlexTensor {
        plane_grid_forward(&a, &b, &depth, &plane_grid_geometry(&a, min_depth, outside))
    }
}

/// The backward step of [`AwmvsKernels::awmvs_sq_diff`]: the gradients of both operands.
#[derive(Debug)]
struct SqDiffBackward;

impl Backward<Flex, 2> for SqDiffBackward {
    /// The checkpointed operands.
    type State = (NodeId, NodeId);

    fn backward(
        self,
        ops: Ops<Self::State, 2>,
        grads: &mut Gradients,
        checkpointer: &mut Checkpointer,
    ) {
        let [node_a, node_b] = ops.parents;
        let dy = grads.consume::<Flex>(&ops.node);
        let a: FlexTensor = checkpointer.retrieve_node_output(ops.state.0);
        let b: FlexTensor = checkpointer.retrieve_node_output(ops.state.1);
        let (da, db) = ct::sq_diff_backward(&values(&a), &values(&b), &values(&dy));
        register(grads, node_a.map(|n| n.id), da, dims(&a));
        register(grads, node_b.map(|n| n.id), db, dims(&b));
    }
}

/// The backward step of [`AwmvsKernels::awmvs_gate_scale`]: the gradients of `sq` and `w`.
#[derive(Debug)]
struct GateScaleBackward;

impl Backward<Flex, 2> for GateScaleBackward {
    /// The checkpointed `sq` and `w`.
    type State = (NodeId, NodeId);

    fn backward(
        self,
        ops: Ops<Self::State, 2>,
        grads: &mut Gradients,
        checkpointer: &mut Checkpointer,
    ) {
        let [node_sq, node_w] = ops.parents;
        let dy = grads.consume::<Flex>(&ops.node);
        let sq: FlexTensor = checkpointer.retrieve_node_output(ops.state.0);
        let w: FlexTensor = checkpointer.retrieve_node_output(ops.state.1);
        let g = gate_scale_geometry(&sq);
        let (d_sq, d_w) = ct::gate_scale_backward(&g, &values(&sq), &values(&w), &values(&dy));
        register(grads, node_sq.map(|n| n.id), d_sq, dims(&sq));
        register(grads, node_w.map(|n| n.id), d_w, dims(&w));
    }
}

/// The backward step of [`AwmvsKernels::awmvs_plane_grid`]: the gradients of `a`, `b` and
/// the depths.
#[derive(Debug)]
struct PlaneGridBackward;

impl Backward<Flex, 3> for PlaneGridBackward {
    /// The checkpointed `a`, `b` and depths, and the geometry.
    type State = (NodeId, NodeId, NodeId, PlaneGridGeometry);

    fn backward(
        self,
        ops: Ops<Self::State, 3>,
        grads: &mut Gradients,
        checkpointer: &mut Checkpointer,
    ) {
        let [node_a, node_b, node_d] = ops.parents;
        let dy = grads.consume::<Flex>(&ops.node);
        let (a_id, b_id, d_id, g) = ops.state;
        let a: FlexTensor = checkpointer.retrieve_node_output(a_id);
        let b: FlexTensor = checkpointer.retrieve_node_output(b_id);
        let d: FlexTensor = checkpointer.retrieve_node_output(d_id);
        let (da, db, dd) = pg::backward(&g, &values(&a), &values(&b), &values(&d), &values(&dy));
        register(grads, node_a.map(|n| n.id), da, dims(&a));
        register(grads, node_b.map(|n| n.id), db, dims(&b));
        register(grads, node_d.map(|n| n.id), dd, dims(&d));
    }
}

/// The autodiff wrapper of the two-operand elementwise ops (`sq_diff`, `gate_scale`).
fn binary_tracked<C: CheckpointStrategy, O: Backward<Flex, 2, State = (NodeId, NodeId)>>(
    op: O,
    x: FloatTensor<Autodiff<Flex, C>>,
    y: FloatTensor<Autodiff<Flex, C>>,
    run: fn(&FlexTensor, &FlexTensor) -> FlexTensor,
) -> FloatTensor<Autodiff<Flex, C>> {
    match op
        .prepare::<C>([x.node(), y.node()])
        .compute_bound()
        .stateful()
    {
        OpsKind::Tracked(mut prep) => {
            let x_id = prep.checkpoint(&x);
            let y_id = prep.checkpoint(&y);
            let out = run(x.primitive(), y.primitive());
            prep.finish((x_id, y_id), out)
        }
        OpsKind::UnTracked(prep) => prep.finish(run(x.primitive(), y.primitive())),
    }
}

/// The backward step of [`AwmvsKernels::awmvs_max_pool2x2`]: the input gradient.
#[derive(Debug)]
struct MaxPoolBackward;

impl Backward<Flex, 1> for MaxPoolBackward {
    /// The checkpointed input.
    type State = NodeId;

    fn backward(
        self,
        ops: Ops<Self::State, 1>,
        grads: &mut Gradients,
        checkpointer: &mut Checkpointer,
    ) {
        let [node_x] = ops.parents;
        let dy = grads.consume::<Flex>(&ops.node);
        let x: FlexTensor = checkpointer.retrieve_node_output(ops.state);
        if let Some(node) = node_x {
            let dx = mp::backward(&pool_geometry(&x), &values(&x), &values(&dy));
            grads.register::<Flex>(node.id, tensor(dx, dims(&x)));
        }
    }
}

/// The backward step of [`AwmvsKernels::awmvs_group_norm`]: input, gamma and beta gradients.
#[derive(Debug)]
struct GroupNormBackward;

impl Backward<Flex, 3> for GroupNormBackward {
    /// Checkpointed x, gamma and beta, and the geometry.
    type State = (NodeId, NodeId, NodeId, GroupNormGeometry);

    fn backward(
        self,
        ops: Ops<Self::State, 3>,
        grads: &mut Gradients,
        checkpointer: &mut Checkpointer,
    ) {
        let [node_x, node_gamma, node_beta] = ops.parents;
        let dy = grads.consume::<Flex>(&ops.node);
        let (x_id, gamma_id, beta_id, g) = ops.state;
        let x: FlexTensor = checkpointer.retrieve_node_output(x_id);
        let gamma: FlexTensor = checkpointer.retrieve_node_output(gamma_id);
        let beta: FlexTensor = checkpointer.retrieve_node_output(beta_id);
        let (dx, dgamma, dbeta) = gn::backward(
            &g,
            &values(&x),
            &values(&gamma),
            &values(&beta),
            &values(&dy),
        );
        register(grads, node_x.map(|n| n.id), dx, dims(&x));
        register(grads, node_gamma.map(|n| n.id), dgamma, vec![g.channels]);
        register(grads, node_beta.map(|n| n.id), dbeta, vec![g.channels]);
    }
}

/// The backward step of [`AwmvsKernels::awmvs_lstm_cell_state`] (`hidden == false`) or
/// [`AwmvsKernels::awmvs_lstm_hidden`] (`hidden == true`): gradients of the gates and the state.
#[derive(Debug)]
struct LstmGatesBackward {
    hidden: bool,
}

impl Backward<Flex, 2> for LstmGatesBackward {
    /// Checkpointed gates and state (`c` or `c'`).
    type State = (NodeId, NodeId);

    fn backward(
        self,
        ops: Ops<Self::State, 2>,
        grads: &mut Gradients,
        checkpointer: &mut Checkpointer,
    ) {
        let [node_gates, node_state] = ops.parents;
        let dout = grads.consume::<Flex>(&ops.node);
        let (gates_id, state_id) = ops.state;
        let gates: FlexTensor = checkpointer.retrieve_node_output(gates_id);
        let state: FlexTensor = checkpointer.retrieve_node_output(state_id);
        let g = gate_geometry(&gates, &state);
        let (gv, sv, dv) = (values(&gates), values(&state), values(&dout));
        let (d_gates, d_state) = if self.hidden {
            lstm::hidden_backward(&g, &gv, &sv, &dv)
        } else {
            lstm::cell_state_backward(&g, &gv, &sv, &dv)
        };
        register(grads, node_gates.map(|n| n.id), d_gates, dims(&gates));
        register(grads, node_state.map(|n| n.id), d_state, dims(&state));
    }
}

/// The autodiff wrapper of both LSTM gate ops.
fn lstm_tracked<C: CheckpointStrategy>(
    gates: FloatTensor<Autodiff<Flex, C>>,
    state: FloatTensor<Autodiff<Flex, C>>,
    hidden: bool,
) -> FloatTensor<Autodiff<Flex, C>> {
    let run = |g: &FlexTensor, s: &FlexTensor| {
        if hidden {
            lstm_hidden(g, s)
        } else {
            lstm_cell_state(g, s)
        }
    };
    match (LstmGatesBackward { hidden })
        .prepare::<C>([gates.node(), state.node()])
        .compute_bound()
        .stateful()
    {
        OpsKind::Tracked(mut prep) => {
            let gates_id = prep.checkpoint(&gates);
            let state_id = prep.checkpoint(&state);
            let out = run(gates.primitive(), state.primitive());
            prep.finish((gates_id, state_id), out)
        }
        OpsKind::UnTracked(prep) => prep.finish(run(gates.primitive(), state.primitive())),
    }
}

/// The backward step of [`AwmvsKernels::awmvs_conv2d`]: input, weight and bias gradients.
#[derive(Debug)]
struct Conv2dBackward;

impl Backward<Flex, 3> for Conv2dBackward {
    /// Checkpointed x and weight, and the dilation and padding.
    type State = (NodeId, NodeId, [usize; 2], [usize; 2]);

    fn backward(
        self,
        ops: Ops<Self::State, 3>,
        grads: &mut Gradients,
        checkpointer: &mut Checkpointer,
    ) {
        let [node_x, node_weight, node_bias] = ops.parents;
        let dy = grads.consume::<Flex>(&ops.node);
        let (x_id, weight_id, dilation, padding) = ops.state;
        let x: FlexTensor = checkpointer.retrieve_node_output(x_id);
        let weight: FlexTensor = checkpointer.retrieve_node_output(weight_id);
        let g = conv_geometry(&x, &weight, dilation, padding);
        let dy_v = values(&dy);
        if let Some(node) = node_x {
            let dx = conv::input_grad(&g, &values(&weight), &dy_v);
            grads.register::<Flex>(node.id, tensor(dx, dims(&x)));
        }
        if let Some(node) = node_weight {
            let dw = conv::weight_grad(&g, &values(&x), &dy_v);
            grads.register::<Flex>(node.id, tensor(dw, dims(&weight)));
        }
        if let Some(node) = node_bias {
            let db = conv::bias_grad(&g, &dy_v);
            grads.register::<Flex>(node.id, tensor(db, vec![g.c_out]));
        }
    }
}

/// The backward step of [`AwmvsKernels::awmvs_grid_sample`]: source and grid gradients.
#[derive(Debug)]
struct GridSampleBackward;

impl Backward<Flex, 2> for GridSampleBackward {
    /// Checkpointed source and grid.
    type State = (NodeId, NodeId);

    fn backward(
        self,
        ops: Ops<Self::State, 2>,
        grads: &mut Gradients,
        checkpointer: &mut Checkpointer,
    ) {
        let [node_src, node_grid] = ops.parents;
        let dout = grads.consume::<Flex>(&ops.node);
        let (src_id, grid_id) = ops.state;
        let src: FlexTensor = checkpointer.retrieve_node_output(src_id);
        let grid: FlexTensor = checkpointer.retrieve_node_output(grid_id);
        let g = grid_geometry(&src, &grid);
        let dout_v = values(&dout);
        let grid_v = values(&grid);
        if let Some(node) = node_src {
            let d = gs::src_grad(&g, &grid_v, &dout_v);
            grads.register::<Flex>(node.id, tensor(d, dims(&src)));
        }
        if let Some(node) = node_grid {
            let d = gs::grid_grad(&g, &values(&src), &grid_v, &dout_v);
            grads.register::<Flex>(node.id, tensor(d, dims(&grid)));
        }
    }
}

impl<C: CheckpointStrategy> AwmvsKernels for Autodiff<Flex, C> {
    fn awmvs_conv2d(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        dilation_h: usize,
        dilation_w: usize,
        pad_h: usize,
        pad_w: usize,
    ) -> FloatTensor<Self> {
        let dilation = [dilation_h, dilation_w];
        let padding = [pad_h, pad_w];
        let g = conv_geometry(x.primitive(), weight.primitive(), dilation, padding);
        match Conv2dBackward
            .prepare::<C>([x.node(), weight.node(), bias.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(mut prep) => {
                let x_id = prep.checkpoint(&x);
                let weight_id = prep.checkpoint(&weight);
                let out = conv_forward(x.primitive(), weight.primitive(), bias.primitive(), &g);
                prep.finish((x_id, weight_id, dilation, padding), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(conv_forward(
                x.primitive(),
                weight.primitive(),
                bias.primitive(),
                &g,
            )),
        }
    }

    /// Under autodiff: the concatenation and [`Self::awmvs_conv2d`], the ops training always
    /// ran (its backward splits the input gradient among the parts).
    fn awmvs_conv2d_cat2(
        a: FloatTensor<Self>,
        b: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        dilation_h: usize,
        dilation_w: usize,
        pad_h: usize,
        pad_w: usize,
    ) -> FloatTensor<Self> {
        let x = <Self as FloatTensorOps<Self>>::float_cat(vec![a, b], 1);
        Self::awmvs_conv2d(x, weight, bias, dilation_h, dilation_w, pad_h, pad_w)
    }

    /// Under autodiff: the concatenation and [`Self::awmvs_conv2d`], as for two parts.
    fn awmvs_conv2d_cat3(
        a: FloatTensor<Self>,
        b: FloatTensor<Self>,
        c: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        dilation_h: usize,
        dilation_w: usize,
        pad_h: usize,
        pad_w: usize,
    ) -> FloatTensor<Self> {
        let x = <Self as FloatTensorOps<Self>>::float_cat(vec![a, b, c], 1);
        Self::awmvs_conv2d(x, weight, bias, dilation_h, dilation_w, pad_h, pad_w)
    }

    /// Under autodiff: [`Self::awmvs_conv2d`] and the interleaving as reshapes and a permute,
    /// the ops training always ran.
    fn awmvs_conv2d_phases(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let y4 = Self::awmvs_conv2d(x, weight, bias, 1, 1, 0, 0);
        let [n, c4, h, w] = <[usize; 4]>::try_from(dims(y4.primitive()))
            .unwrap_or_else(|d| panic!("awmvs_conv2d_phases: an output of shape {d:?}, not 4-d"));
        let c = c4 / 4;
        let ops = |t, shape: Shape| <Self as FloatTensorOps<Self>>::float_reshape(t, shape);
        let y6 = ops(y4, Shape::new([n, 2, 2, c, h, w]));
        let y6 = <Self as FloatTensorOps<Self>>::float_permute(y6, &[0, 3, 4, 1, 5, 2]);
        ops(y6, Shape::new([n, c, 2 * h, 2 * w]))
    }

    /// Under autodiff: the stack and [`Self::awmvs_conv2d`], the ops training always ran.
    fn awmvs_conv2d_stack3(
        a: FloatTensor<Self>,
        b: FloatTensor<Self>,
        c: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        dilation_h: usize,
        dilation_w: usize,
        pad_h: usize,
        pad_w: usize,
    ) -> FloatTensor<Self> {
        let [n, ch, h, w] = <[usize; 4]>::try_from(dims(a.primitive()))
            .unwrap_or_else(|d| panic!("awmvs_conv2d_stack3: a part of shape {d:?}, not 4-d"));
        let unsqueeze =
            |t| <Self as FloatTensorOps<Self>>::float_reshape(t, Shape::new([n, ch, 1, h, w]));
        let stack = <Self as FloatTensorOps<Self>>::float_cat(
            vec![unsqueeze(a), unsqueeze(b), unsqueeze(c)],
            2,
        );
        let x = <Self as FloatTensorOps<Self>>::float_reshape(stack, Shape::new([n, 3 * ch, h, w]));
        Self::awmvs_conv2d(x, weight, bias, dilation_h, dilation_w, pad_h, pad_w)
    }

    fn awmvs_grid_sample(src: FloatTensor<Self>, grid: FloatTensor<Self>) -> FloatTensor<Self> {
        match GridSampleBackward
            .prepare::<C>([src.node(), grid.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(mut prep) => {
                let src_id = prep.checkpoint(&src);
                let grid_id = prep.checkpoint(&grid);
                let out = grid_forward(src.primitive(), grid.primitive());
                prep.finish((src_id, grid_id), out)
            }
            OpsKind::UnTracked(prep) => {
                prep.finish(grid_forward(src.primitive(), grid.primitive()))
            }
        }
    }

    /// Under autodiff: the concatenation, [`Self::awmvs_conv2d`] and the two gate ops, the
    /// ops training always ran.
    fn awmvs_conv_lstm2(
        a: FloatTensor<Self>,
        h: FloatTensor<Self>,
        c: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        pad_h: usize,
        pad_w: usize,
    ) -> (FloatTensor<Self>, FloatTensor<Self>) {
        conv_lstm_tracked::<C>(vec![a, h], c, weight, bias, [pad_h, pad_w])
    }

    /// Under autodiff: as [`Self::awmvs_conv_lstm2`].
    fn awmvs_conv_lstm3(
        a: FloatTensor<Self>,
        b: FloatTensor<Self>,
        h: FloatTensor<Self>,
        c: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        pad_h: usize,
        pad_w: usize,
    ) -> (FloatTensor<Self>, FloatTensor<Self>) {
        conv_lstm_tracked::<C>(vec![a, b, h], c, weight, bias, [pad_h, pad_w])
    }

    /// Under autodiff: a permuted view (the gradient flows through burn's permute).
    fn awmvs_channels_last(src: FloatTensor<Self>) -> FloatTensor<Self> {
        <Self as FloatTensorOps<Self>>::float_permute(src, &[0, 2, 3, 1])
    }

    /// Under autodiff: the view permuted back and [`Self::awmvs_grid_sample`].
    fn awmvs_grid_sample_channels_last(
        src_t: FloatTensor<Self>,
        grid: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let src = <Self as FloatTensorOps<Self>>::float_permute(src_t, &[0, 3, 1, 2]);
        Self::awmvs_grid_sample(src, grid)
    }

    /// Under autodiff: the view permuted back, [`Self::awmvs_grid_sample`] and
    /// [`Self::awmvs_sq_diff`].
    fn awmvs_sq_diff_channels_last(
        src_t: FloatTensor<Self>,
        grid: FloatTensor<Self>,
        reference: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let warped = Self::awmvs_grid_sample_channels_last(src_t, grid);
        Self::awmvs_sq_diff(warped, reference)
    }

    fn awmvs_lstm_cell_state(gates: FloatTensor<Self>, c: FloatTensor<Self>) -> FloatTensor<Self> {
        lstm_tracked::<C>(gates, c, false)
    }

    fn awmvs_lstm_hidden(gates: FloatTensor<Self>, c_next: FloatTensor<Self>) -> FloatTensor<Self> {
        lstm_tracked::<C>(gates, c_next, true)
    }

    fn awmvs_group_norm(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        groups: usize,
        epsilon: f64,
        relu: bool,
    ) -> FloatTensor<Self> {
        let g = gn_geometry(x.primitive(), groups, epsilon, relu);
        match GroupNormBackward
            .prepare::<C>([x.node(), gamma.node(), beta.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(mut prep) => {
                let x_id = prep.checkpoint(&x);
                let gamma_id = prep.checkpoint(&gamma);
                let beta_id = prep.checkpoint(&beta);
                let out = gn_forward(x.primitive(), gamma.primitive(), beta.primitive(), &g);
                prep.finish((x_id, gamma_id, beta_id, g), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(gn_forward(
                x.primitive(),
                gamma.primitive(),
                beta.primitive(),
                &g,
            )),
        }
    }

    fn awmvs_max_pool2x2(x: FloatTensor<Self>) -> FloatTensor<Self> {
        match MaxPoolBackward
            .prepare::<C>([x.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(mut prep) => {
                let x_id = prep.checkpoint(&x);
                let out = pool_forward(x.primitive());
                prep.finish(x_id, out)
            }
            OpsKind::UnTracked(prep) => prep.finish(pool_forward(x.primitive())),
        }
    }

    fn awmvs_sq_diff(a: FloatTensor<Self>, b: FloatTensor<Self>) -> FloatTensor<Self> {
        binary_tracked::<C, _>(SqDiffBackward, a, b, sq_diff_forward)
    }

    fn awmvs_gate_scale(sq: FloatTensor<Self>, w: FloatTensor<Self>) -> FloatTensor<Self> {
        binary_tracked::<C, _>(GateScaleBackward, sq, w, gate_scale_forward)
    }

    fn awmvs_plane_grid(
        a: FloatTensor<Self>,
        b: FloatTensor<Self>,
        depth: FloatTensor<Self>,
        min_depth: f64,
        outside: f64,
    ) -> FloatTensor<Self> {
        let g = plane_grid_geometry(a.primitive(), min_depth, outside);
        match PlaneGridBackward
            .prepare::<C>([a.node(), b.node(), depth.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(mut prep) => {
                let a_id = prep.checkpoint(&a);
                let b_id = prep.checkpoint(&b);
                let d_id = prep.checkpoint(&depth);
                let out = plane_grid_forward(a.primitive(), b.primitive(), depth.primitive(), &g);
                prep.finish((a_id, b_id, d_id, g), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(plane_grid_forward(
                a.primitive(),
                b.primitive(),
                depth.primitive(),
                &g,
            )),
        }
    }
}

/// A float tensor of the autodiff backend.
type AdTensor<C> = FloatTensor<Autodiff<Flex, C>>;

/// The ConvLSTM step under autodiff from the tracked ops: the concatenation, the gates'
/// convolution and the two gate kernels. Returns `(h', c')`.
fn conv_lstm_tracked<C: CheckpointStrategy>(
    parts: Vec<AdTensor<C>>,
    c: AdTensor<C>,
    weight: AdTensor<C>,
    bias: AdTensor<C>,
    padding: [usize; 2],
) -> (AdTensor<C>, AdTensor<C>) {
    type Ad<C> = Autodiff<Flex, C>;
    let x = <Ad<C> as FloatTensorOps<Ad<C>>>::float_cat(parts, 1);
    let gates =
        <Ad<C> as AwmvsKernels>::awmvs_conv2d(x, weight, bias, 1, 1, padding[0], padding[1]);
    let c_next = <Ad<C> as AwmvsKernels>::awmvs_lstm_cell_state(gates.clone(), c);
    let h_next = <Ad<C> as AwmvsKernels>::awmvs_lstm_hidden(gates, c_next.clone());
    (h_next, c_next)
}
