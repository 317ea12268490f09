//! `awmvs bench kernels`: each of the network's conv2d shapes, forward, input gradient and
//! weight gradient, through our kernels ([`crate::kernels::conv2d`]) and through burn-flex's own
//! ops (its forward and burn's generic backward defaults), in GFLOP/s and as a fraction of the
//! GEMM peak measured in the same run ([`crate::gemm_peak`]), and against the pass's
//! data-movement floor: the time to read its operands once and write its result once.

use crate::gemm_peak::{GemmShape, measure_gemm};
use crate::hu_lstm::{CELL_DIMS, H4_CHANNELS};
use crate::kernels::conv2d::{self as conv, Conv2dGeometry, ConvKernel};
use burn::backend::Flex;
use burn::backend::flex::{FlexTensor, Layout};
use burn::backend::ops::ModuleOps;
use burn::tensor::ops::ConvOptions;
use burn::tensor::{Bytes, DType, Shape};
use rayon::prelude::*;
use std::time::Instant;

/// One conv layer of the network at the bench's size.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct ConvCase {
    /// Which layer(s) (e.g. `DRENet 32→32 d3`).
    pub name: String,
    pub geometry: Conv2dGeometry,
}

/// The pass of a convolution.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum Pass {
    Forward,
    InputGrad,
    WeightGrad,
}

impl Pass {
    pub fn name(self) -> &'static str {
        match self {
            Pass::Forward => "forward",
            Pass::InputGrad => "input grad",
            Pass::WeightGrad => "weight grad",
        }
    }
}

/// The best time of one case and pass, ours and burn-flex's. GFLOP/s count the direct
/// convolution's multiplies, also where ours ran Winograd (so they may exceed the GEMM peak).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ConvTiming {
    pub case: ConvCase,
    pub pass: Pass,
    pub threads: usize,
    pub ours_seconds: f64,
    pub burn_seconds: f64,
    /// `2·N·C_out·H_out·W_out·K / seconds / 1e9` for each.
    pub ours_gflops: f64,
    pub burn_gflops: f64,
    /// Which of our kernels ran the pass.
    pub kernel: ConvKernel,
    /// Our im2col GEMM kernel's time where another of ours ran the pass (Winograd
    /// F(2x2, 3x3), or the narrow kernel for few output channels), `None` elsewhere.
    pub direct_seconds: Option<f64>,
    /// The pass's data-movement floor ([`data_floor_seconds`]): reading its two operands once
    /// and writing its result once, on the same thread pool and the same buffer sizes.
    pub floor_seconds: f64,
}

impl ConvTiming {
    /// The pass against the better of its two physical limits: the GEMM peak (compute) and
    /// the data-movement floor (memory), `max(ours_gflops / peak, floor / ours)` in [0, 1]
    /// (above 1 where Winograd does fewer multiplies than counted).
    pub fn of_bound(&self, peak_gflops: f64) -> f64 {
        (self.ours_gflops / peak_gflops).max(self.floor_seconds / self.ours_seconds)
    }
}

/// The network's distinct conv2d shapes for `views` images of `height`x`width` (DRENet on every
/// view, the gate on one source, the HU-LSTM cells at their scales, the depth logit).
pub fn network_conv_cases(height: usize, width: usize, views: usize) -> Vec<ConvCase> {
    let g = |batch, c_in, c_out, h, w, k, d: usize| Conv2dGeometry {
        batch,
        c_in,
        c_out,
        height: h,
        width: w,
        kh: k,
        kw: k,
        dilation: [d, d],
        padding: [d * (k - 1) / 2, d * (k - 1) / 2],
    };
    let case = |name: String, geometry| ConvCase { name, geometry };
    let (h, w) = (height, width);
    let mut cases = vec![
        case("DRENet 3→16".into(), g(views, 3, 16, h, w, 3, 1)),
        case("DRENet 16→32".into(), g(views, 16, 32, h, w, 3, 1)),
        case("DRENet 32→32".into(), g(views, 32, 32, h, w, 3, 1)),
        case("DRENet 32→32 d2".into(), g(views, 32, 32, h, w, 3, 2)),
        case("DRENet 32→32 d3".into(), g(views, 32, 32, h, w, 3, 3)),
        case("DRENet 32→32 d4".into(), g(views, 32, 32, h, w, 3, 4)),
        case("DRENet 96→32".into(), g(views, 96, 32, h, w, 3, 1)),
        case("gate 32→4".into(), g(1, 32, 4, h, w, 3, 1)),
        case("gate 1x1 4→4".into(), g(1, 4, 4, h, w, 1, 1)),
        case("gate 1x1 4→1".into(), g(1, 4, 1, h, w, 1, 1)),
    ];
    for (k, &(c_in, c_h, s)) in CELL_DIMS.iter().enumerate() {
        cases.push(case(
            format!("ConvLSTM {k} {}→{} /{s}", c_in + c_h, 4 * c_h),
            g(1, c_in + c_h, 4 * c_h, h / s, w / s, 3, 1),
        ));
    }
    cases.push(case(
        format!("logit {H4_CHANNELS}→1"),
        g(1, H4_CHANNELS, 1, h, w, 3, 1),
    ));
    cases
}

fn flex(values: Vec<f32>, shape: Vec<usize>) -> FlexTensor {
    FlexTensor::new(
        Bytes::from_elems(values),
        Layout::contiguous(Shape::from(shape)),
        DType::F32,
    )
}

fn pattern(len: usize, salt: usize) -> Vec<f32> {
    (0..len)
        .map(|i| ((i * 7 + salt) % 13) as f32 * 0.05 - 0.3)
        .collect()
}

/// Lanes of the floor's reads: 64 independent sums (eight AVX registers), enough to hide the
/// add latency, so the reads run at the load ports' or the memory's speed.
const FLOOR_LANES: usize = 64;
/// Elements per parallel chunk of the floor pass.
const FLOOR_CHUNK: usize = 1 << 14;

/// The sum of `c` in [`FLOOR_LANES`] lanes, compiled for AVX2 where the CPU has it (as our
/// kernels are), so the floor is not slower than the kernels' own loads.
fn chunk_sum(c: &[f32]) -> f32 {
    #[inline(always)]
    fn lanes(c: &[f32]) -> f32 {
        let mut acc = [0f32; FLOOR_LANES];
        let mut it = c.chunks_exact(FLOOR_LANES);
        for v in &mut it {
            for (a, x) in acc.iter_mut().zip(v) {
                *a += x;
            }
        }
        acc.iter().sum::<f32>() + it.remainder().iter().sum::<f32>()
    }
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx2")]
        fn avx2(c: &[f32]) -> f32 {
            lanes(c)
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked on the line above).
            return unsafe { avx2(c) };
        }
    }
    lanes(c)
}

/// `c.fill(v)`, compiled for AVX2 where the CPU has it.
fn chunk_fill(c: &mut [f32], v: f32) {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx2")]
        fn avx2(c: &mut [f32], v: f32) {
            c.fill(v)
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked on the line above).
            return unsafe { avx2(c, v) };
        }
    }
    c.fill(v)
}

/// Reads `a` and `b` once (summed into [`FLOOR_LANES`] lanes) and fills `out` once, in chunks
/// on the current rayon pool: the data movement every convolution pass must at least do, at
/// its sizes.
fn data_movement(a: &[f32], b: &[f32], out: &mut [f32]) -> f32 {
    fn sum(x: &[f32]) -> f32 {
        if x.len() <= FLOOR_CHUNK {
            return chunk_sum(x);
        }
        x.par_chunks(FLOOR_CHUNK).map(chunk_sum).sum()
    }
    let v = sum(a) + sum(b);
    if out.len() <= FLOOR_CHUNK {
        chunk_fill(out, v);
    } else {
        out.par_chunks_mut(FLOOR_CHUNK)
            .for_each(|c| chunk_fill(c, v));
    }
    v
}

/// The fastest time to read `reads.0` and `reads.1` once and write `write_len` floats once.
pub fn data_floor_seconds(reads: (&[f32], &[f32]), write_len: usize, min_seconds: f64) -> f64 {
    let mut out = vec![0f32; write_len];
    best_of(min_seconds, || {
        std::hint::black_box(data_movement(reads.0, reads.1, &mut out));
    })
}

/// The fastest of repeated calls of `f` (one warm-up, then at least 3 and `min_seconds`).
fn best_of(min_seconds: f64, mut f: impl FnMut()) -> f64 {
    f();
    let start = Instant::now();
    let (mut calls, mut best) = (0usize, f64::INFINITY);
    while calls < 3 || start.elapsed().as_secs_f64() < min_seconds {
        let t = Instant::now();
        f();
        best = best.min(t.elapsed().as_secs_f64());
        calls += 1;
    }
    best
}

/// Times the three passes of `case`, ours and burn-flex's, on the current rayon pool.
pub fn measure_conv(case: &ConvCase, min_seconds: f64) -> Vec<ConvTiming> {
    let g = case.geometry;
    let (h_out, w_out) = (g.h_out().unwrap_or(0), g.w_out().unwrap_or(0));
    let x = pattern(g.batch * g.c_in * g.height * g.width, 1);
    let wt = pattern(g.c_out * g.k(), 2);
    let b = pattern(g.c_out, 3);
    let dy = pattern(g.batch * g.c_out * h_out * w_out, 4);
    let x_shape = vec![g.batch, g.c_in, g.height, g.width];
    let w_shape = vec![g.c_out, g.c_in, g.kh, g.kw];
    let dy_shape = vec![g.batch, g.c_out, h_out, w_out];
    let options = ConvOptions::new([1, 1], g.padding, g.dilation, 1);
    let flops = 2.0 * (g.batch * g.c_out * h_out * w_out * g.k()) as f64;
    let mut out = Vec::with_capacity(3);
    let kernels = conv::pass_kernels(&g);
    for (pass, kernel) in [Pass::Forward, Pass::InputGrad, Pass::WeightGrad]
        .into_iter()
        .zip(kernels)
    {
        let ours = best_of(min_seconds, || {
            let r = match pass {
                Pass::Forward => conv::forward(&g, &x, &wt, Some(&b)),
                Pass::InputGrad => conv::input_grad(&g, &wt, &dy),
                Pass::WeightGrad => conv::weight_grad(&g, &x, &dy),
            };
            std::hint::black_box(r);
        });
        let direct = (kernel != ConvKernel::Im2col).then(|| {
            best_of(min_seconds, || {
                let r = match pass {
                    Pass::Forward => conv::forward_direct(&g, &x, &wt, Some(&b)),
                    Pass::InputGrad => conv::input_grad_direct(&g, &wt, &dy),
                    Pass::WeightGrad => conv::weight_grad_im2col(&g, &x, &dy),
                };
                std::hint::black_box(r);
            })
        });
        let floor = match pass {
            Pass::Forward => data_floor_seconds((&x, &wt), dy.len(), min_seconds),
            Pass::InputGrad => data_floor_seconds((&dy, &wt), x.len(), min_seconds),
            Pass::WeightGrad => data_floor_seconds((&x, &dy), wt.len(), min_seconds),
        };
        let burn = best_of(min_seconds, || {
            let (xt, w, dyt) = (
                flex(x.clone(), x_shape.clone()),
                flex(wt.clone(), w_shape.clone()),
                flex(dy.clone(), dy_shape.clone()),
            );
            let r = match pass {
                Pass::Forward => {
                    Flex::conv2d(xt, w, Some(flex(b.clone(), vec![g.c_out])), options.clone())
                }
                Pass::InputGrad => Flex::conv2d_x_backward(xt, w, dyt, options.clone()),
                Pass::WeightGrad => Flex::conv2d_weight_backward(xt, w, dyt, options.clone()),
            };
            std::hint::black_box(r);
        });
        out.push(ConvTiming {
            case: case.clone(),
            pass,
            threads: rayon::current_num_threads(),
            ours_seconds: ours,
            burn_seconds: burn,
            ours_gflops: flops / ours / 1e9,
            burn_gflops: flops / burn / 1e9,
            kernel,
            direct_seconds: direct,
            floor_seconds: floor,
        });
    }
    out
}

/// The GEMM peak (a 1024³ product) at `threads`, GFLOP/s, as `awmvs bench gemm` measures it.
pub fn gemm_peak_gflops(threads: usize, min_seconds: f64) -> f64 {
    let square = GemmShape {
        name: "square 1024".into(),
        m: 1024,
        n: 1024,
        k: 1024,
    };
    measure_gemm(&square, threads, min_seconds).gflops
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cases_are_supported_and_a_tiny_case_is_timed() {
        let cases = network_conv_cases(16, 12, 2);
        assert_eq!(cases.len(), 10 + CELL_DIMS.len() + 1);
        assert!(cases.iter().all(|c| c.geometry.supported()), "{cases:?}");
        let r = measure_conv(&cases[0], 0.0);
        assert_eq!(r.len(), 3);
        assert!(r.iter().all(|t| t.ours_gflops > 0.0 && t.burn_gflops > 0.0));
        assert!(r.iter().all(|t| t.floor_seconds > 0.0));
    }

    #[test]
    fn the_floor_reads_every_operand_and_writes_every_output() {
        let a: Vec<f32> = (0..40_001).map(|i| (i % 7) as f32).collect();
        let b = vec![0.5f32; 3 * FLOOR_CHUNK + 5];
        let mut out = vec![0f32; 2 * FLOOR_CHUNK + 3];
        let v = data_movement(&a, &b, &mut out);
        let expected = a.iter().map(|&x| x as f64).sum::<f64>() + 0.5 * b.len() as f64;
        assert_eq!(v as f64, expected);
        assert!(out.iter().all(|&o| o == v));
    }
}
