//! The GEMM peak of this CPU through the `gemm` crate that burn's flex backend runs its
//! matmuls and convolutions on: the physical limit the conv kernels are measured against
//! (`awmvs bench gemm`).

use gemm::Parallelism;
use std::time::Instant;

/// Which microkernels the `gemm` crate picks on this CPU, as it does at run time: AVX-512F where
/// it was built with `x86-v4` (this crate's feature of that name, on by default in the `awmvs`
/// binary) and the CPU has AVX-512F; AVX2 + FMA where the CPU has FMA; otherwise its generic
/// ones. Printed by `awmvs bench gemm` and `bench kernels`, so that peaks of two machines (or
/// two builds) are compared knowingly.
pub fn gemm_microkernels() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if cfg!(feature = "x86-v4") && std::arch::is_x86_feature_detected!("avx512f") {
            return "AVX-512F (gemm built with x86-v4)";
        }
        let fma = std::arch::is_x86_feature_detected!("fma");
        match (fma, cfg!(feature = "x86-v4")) {
            (true, true) => "AVX2 + FMA (gemm built with x86-v4; no AVX-512F on this CPU)",
            (true, false) => "AVX2 + FMA (gemm built without x86-v4)",
            (false, _) => "scalar (no FMA on this CPU)",
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        "the gemm crate's own choice for this architecture"
    }
}

/// One product `C (m x n) = A (m x k) · B (k x n)`, f32, all row-major.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct GemmShape {
    /// What the shape stands for (e.g. a conv layer as its im2col product).
    pub name: String,
    pub m: usize,
    pub n: usize,
    pub k: usize,
}

/// The best time of one shape at one thread count.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct GemmMeasurement {
    pub shape: GemmShape,
    pub threads: usize,
    /// Calls timed (after one warm-up call).
    pub calls: usize,
    /// The fastest call.
    pub best_seconds: f64,
    /// `2·m·n·k / best_seconds / 1e9`.
    pub gflops: f64,
}

/// `C = A · B` through `gemm::gemm` with `threads` (1: no parallelism; more: rayon with that
/// many tasks on the global pool).
///
/// # Shapes
/// `a`: m·k, `b`: k·n, `c`: m·n, row-major.
pub fn gemm_f32(m: usize, n: usize, k: usize, a: &[f32], b: &[f32], c: &mut [f32], threads: usize) {
    assert!(
        a.len() == m * k && b.len() == k * n && c.len() == m * n,
        "gemm_f32: slice sizes"
    );
    let parallelism = if threads <= 1 {
        Parallelism::None
    } else {
        Parallelism::Rayon(threads)
    };
    // SAFETY: the slices hold exactly m·k, k·n and m·n elements (checked above), the strides
    // describe row-major storage inside them, and `c` does not alias `a` or `b` (&mut).
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c.as_mut_ptr(),
            1,
            n as isize,
            false,
            a.as_ptr(),
            1,
            k as isize,
            b.as_ptr(),
            1,
            n as isize,
            0.0,
            1.0,
            false,
            false,
            false,
            parallelism,
        );
    }
}

/// Times `shape` at `threads`: one warm-up call, then calls until `min_seconds` have passed
/// (at least 3); reports the fastest.
pub fn measure_gemm(shape: &GemmShape, threads: usize, min_seconds: f64) -> GemmMeasurement {
    let (m, n, k) = (shape.m, shape.n, shape.k);
    // Deterministic, non-trivial inputs (no denormals, no zeros).
    let a: Vec<f32> = (0..m * k).map(|i| 1.0 + (i % 7) as f32 * 0.125).collect();
    let b: Vec<f32> = (0..k * n).map(|i| 0.5 + (i % 5) as f32 * 0.25).collect();
    let mut c = vec![0.0f32; m * n];
    gemm_f32(m, n, k, &a, &b, &mut c, threads);
    let start = Instant::now();
    let (mut calls, mut best) = (0usize, f64::INFINITY);
    while calls < 3 || start.elapsed().as_secs_f64() < min_seconds {
        let t = Instant::now();
        gemm_f32(m, n, k, &a, &b, &mut c, threads);
        best = best.min(t.elapsed().as_secs_f64());
        calls += 1;
    }
    std::hint::black_box(&c);
    GemmMeasurement {
        shape: shape.clone(),
        threads,
        calls,
        best_seconds: best,
        gflops: 2.0 * (m * n * k) as f64 / best / 1e9,
    }
}

/// The shapes `awmvs bench gemm` measures: a large square product (the peak) and the network's
/// convolutions at 160x128 as im2col products (k = 9·input channels; output channels by pixels,
/// and pixels by output channels). `quick` shrinks the pixels by 4 (and the square to 256).
pub fn default_shapes(quick: bool) -> Vec<GemmShape> {
    let (sq, px) = if quick {
        (256, 160 * 128 / 4)
    } else {
        (1024, 160 * 128)
    };
    let shape = |name: &str, m, n, k| GemmShape {
        name: name.into(),
        m,
        n,
        k,
    };
    let mut shapes = vec![shape(&format!("square {sq}"), sq, sq, sq)];
    // Each conv in both orientations: channels × pixels (NCHW weights · columns) and pixels ×
    // channels (NHWC columns · weights), which the gemm crate blocks differently.
    for (name, cout, k) in [
        ("conv3x3 32→32", 32, 9 * 32),
        ("conv3x3 16→16", 16, 9 * 16),
        ("conv3x3 8→8", 8, 9 * 8),
        ("conv1x1 32→8", 8, 32),
    ] {
        shapes.push(shape(&format!("{name} (C·P)"), cout, px, k));
        shapes.push(shape(&format!("{name} (P·C)"), px, cout, k));
    }
    shapes
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gemm_f32_is_the_row_major_product_at_any_thread_count() {
        let (m, n, k) = (3, 5, 4);
        let a: Vec<f32> = (0..m * k).map(|i| i as f32 - 4.0).collect();
        let b: Vec<f32> = (0..k * n).map(|i| 0.5 * i as f32).collect();
        let mut want = vec![0.0f32; m * n];
        for r in 0..m {
            for c in 0..n {
                want[r * n + c] = (0..k).map(|i| a[r * k + i] * b[i * n + c]).sum();
            }
        }
        for threads in [1, 2] {
            let mut c = vec![7.0f32; m * n];
            gemm_f32(m, n, k, &a, &b, &mut c, threads);
            assert_eq!(c, want, "threads {threads}");
        }
        let r = measure_gemm(
            &GemmShape {
                name: "tiny".into(),
                m,
                n,
                k,
            },
            1,
            0.0,
        );
        assert!(
            r.calls >= 3 && r.gflops > 0.0 && r.best_seconds > 0.0,
            "{r:?}"
        );
    }
}
