//! A fused kernel for the recurrence of HCCL's hard-attention Bi-LSTM (eqs. 8–9) on burn-flex.
//!
//! Why it exists: built from burn's tensor ops, one LSTM step is ~20 separate ops, each with its
//! own allocation and autodiff node; burn-flex evaluates `σ`/`tanh` with scalar libm calls and
//! differentiates a slice by writing a zero tensor of the full input size. Measured on this
//! machine (`roundup bench update --only bilstm`), that made the Bi-LSTM training step 3–4×
//! slower than JAX's (case e1 of `shared/bench/jax_update_anchor.py`). This module registers
//! one operation through burn's own backend-extension mechanism (`#[backend_extension]`): a
//! forward kernel for the whole recurrence of both directions and its backward (BPTT),
//! registered with burn's autodiff (`Backward`), so the rest of HCCL stays ordinary burn code.
//! It is tested against burn's `BiLstm` (outputs and gradients, `tests/hccl.rs`); on any
//! backend other than flex, [`crate::hccl::pair_bilstm`] uses the composition of burn ops.
//!
//! Layout. `p` `[B, N, 16L]`: per agent, its own-half projection plus biases (first 8L
//! columns) and its projection as a partner (last 8L); within each 8L, column blocks of width
//! L are direction (forward, reverse) × gate (input, forget, output, cell). The kernel
//! forms step t's pre-activation of agent i as `own_i + c_ij·partner_j` with j the t-th agent
//! ≠ i (forward blocks) or the (T−1−t)-th (reverse blocks); `links` `[B, N, T]` holds c_ij
//! and is a constant (no gradient). `w` `[2L, 4L]`: the recurrent weights U_fwd over U_rev.
//! Output `[B, N, T, 2L]`: position p holds the forward state after pair p and the reverse
//! state after pair p read from the end, as burn's `BiLstm` returns them.

use burn::backend::autodiff::checkpoint::{base::Checkpointer, strategy::CheckpointStrategy};
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::TensorMetadata;
use burn::backend::{backend_extension, Autodiff, Backend, Dispatch, DispatchDevice, Flex};
use burn::prelude::*;
use burn::tensor::TensorData;

/// Calls `portable(args)`, the body of a kernel (`#[inline(always)]`), compiled for AVX2 + FMA
/// where the CPU has them: the build targets baseline x86-64 (SSE2), so the kernels'
/// element-wise loops ran 4 lanes wide there; in the AVX2 copy they run 8 wide. Rust never
/// contracts a multiply and an add into one FMA, and the kernels' float reductions keep
/// their order in the source, so both copies give the same numbers bit for bit (each
/// kernel's test). Written `wide_simd_dispatch!(body(a, b): (TypeA, TypeB) -> Ret)`.
macro_rules! wide_simd_dispatch {
    ($portable:ident($($arg:ident),* $(,)?): ($($ty:ty),* $(,)?) $(-> $ret:ty)?) => {{
        #[cfg(target_arch = "x86_64")]
        if $crate::fused::wide_simd() {
            #[target_feature(enable = "avx2,fma")]
            fn wide($($arg: $ty),*) $(-> $ret)? {
                $portable($($arg),*)
            }
            // SAFETY: `wide_simd` has just found AVX2 and FMA on this CPU.
            return unsafe { wide($($arg),*) };
        }
        $portable($($arg),*)
    }};
}
pub(crate) use wide_simd_dispatch;

/// The fused pair Bi-LSTM recurrence as a backend operation.
#[backend_extension(Flex, Autodiff)]
pub trait PairBiLstmBackend: Backend {
    /// Forward recurrence: `p` `[B, N, 16L]`, `links` `[B, N, T]`, `w` `[2L, 4L]` → hidden
    /// states `[B, N, T, 2L]`.
    fn pair_bilstm_scan(
        p: FloatTensor<Self>,
        links: FloatTensor<Self>,
        w: FloatTensor<Self>,
    ) -> FloatTensor<Self>;
    /// [`Self::pair_bilstm_scan`] keeping what the backward pass needs: the output (first
    /// `B·N·T·2L` entries) followed by the activations, flattened.
    fn pair_bilstm_scan_traced(
        p: FloatTensor<Self>,
        links: FloatTensor<Self>,
        w: FloatTensor<Self>,
    ) -> FloatTensor<Self>;
    /// Gradients of [`Self::pair_bilstm_scan`] for output gradient `grad` `[B, N, T, 2L]`,
    /// from the `trace` of [`Self::pair_bilstm_scan_traced`]: `dp` and `dw` flattened and
    /// concatenated, `[B·N·16L + 2L·4L]`.
    fn pair_bilstm_scan_backward(
        trace: FloatTensor<Self>,
        p: FloatTensor<Self>,
        links: FloatTensor<Self>,
        w: FloatTensor<Self>,
        grad: FloatTensor<Self>,
    ) -> FloatTensor<Self>;
}

/// Whether the fused kernel serves `device` (burn-flex, with or without autodiff).
pub fn supported(device: &Device) -> bool {
    fn flex(d: &DispatchDevice) -> bool {
        match d {
            DispatchDevice::Flex(_) => true,
            DispatchDevice::Autodiff(a) => flex(&a.clone().inner()),
            #[allow(unreachable_patterns)]
            _ => false,
        }
    }
    flex(device.as_dispatch())
}

/// [`PairBiLstmBackend::pair_bilstm_scan`] on tensors (differentiable in `p` and `w`).
pub fn pair_bilstm_scan(p: Tensor<3>, links: Tensor<3>, w: Tensor<2>) -> Tensor<4> {
    Tensor::from_dispatch(<Dispatch as PairBiLstmBackend>::pair_bilstm_scan(
        p.into_dispatch(),
        links.detach().into_dispatch(),
        w.into_dispatch(),
    ))
}

// ---------------------------------------------------------------- the kernels (plain f32)

/// `e^x`, branch-free so that loops over it vectorise: Cody–Waite reduction by ln 2 and a
/// degree-6 Taylor polynomial on |r| ≤ ln2/2 (relative error < 2e-7); the input is clamped
/// to the finite range of f32.
#[inline(always)]
pub(crate) fn exp(x: f32) -> f32 {
    let x = x.clamp(-87.0, 88.0);
    // Round to nearest by the 1.5·2²³ trick (`round()` is a libm call on baseline x86-64);
    // the low bits of y then hold n, which gives 2ⁿ by integer ops alone (a float → int
    // cast would not vectorise: it saturates lane by lane).
    const MAGIC: f32 = 12_582_912.0;
    let y = x * std::f32::consts::LOG2_E + MAGIC;
    let n = y - MAGIC;
    let r = x - n * 0.693_145_75 - n * 1.428_606_8e-6;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    p * f32::from_bits(y.to_bits().wrapping_sub(0x4B40_0000 - 127) << 23)
}

#[inline(always)]
pub(crate) fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp(-x))
}

#[inline(always)]
pub(crate) fn tanh(x: f32) -> f32 {
    1.0 - 2.0 / (exp(2.0 * x) + 1.0)
}

/// `dst[m×n] (+)= a[m×k] · b[k×n]`; every operand is read through (row, column) strides
/// (`dst` with column stride 1). One thread (the kernels' products, and the examples' timings
/// of products alone).
#[allow(clippy::too_many_arguments)]
pub fn matmul(
    dst: &mut [f32],
    dst_row_stride: usize,
    accumulate: bool,
    a: &[f32],
    a_strides: (usize, usize),
    b: &[f32],
    b_strides: (usize, usize),
    (m, k, n): (usize, usize, usize),
) {
    if m == 0 || n == 0 {
        return;
    }
    assert!(dst.len() > (m - 1) * dst_row_stride + (n - 1));
    assert!(k == 0 || a.len() > (m - 1) * a_strides.0 + (k - 1) * a_strides.1);
    assert!(k == 0 || b.len() > (k - 1) * b_strides.0 + (n - 1) * b_strides.1);
    // SAFETY: the asserts above keep every index gemm touches inside the three slices.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            dst_row_stride as isize,
            accumulate,
            a.as_ptr(),
            a_strides.1 as isize,
            a_strides.0 as isize,
            b.as_ptr(),
            b_strides.1 as isize,
            b_strides.0 as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        )
    }
}

/// The forward pass's buffer `[out | gates | c | tanh_c | h]`: the output `[R, T, 2L]`, then
/// what the backward pass needs, time-major: gate activations `[T, R, 8L]` (direction-major:
/// d, then gate i, f, o, g), cell states, `tanh(c)` and joint hidden states `[T, R, 2L]`.
/// One allocation, kept whole by the autodiff node.
struct Trace<'a> {
    out: &'a mut [f32],
    gates: &'a mut [f32],
    c: &'a mut [f32],
    tanh_c: &'a mut [f32],
    h: &'a mut [f32],
}

impl<'a> Trace<'a> {
    /// The buffer's length; `keep: false` is the pass without a backward: the output, and of
    /// the rest only what the recurrence reads back (two steps of c and h, one of tanh c).
    fn len(d: Dims, keep: bool) -> usize {
        let step = d.rows() * 2 * d.l;
        if keep {
            8 * d.t * step
        } else {
            d.t * step + 5 * step
        }
    }
    fn split(buf: &'a mut [f32], d: Dims, keep: bool) -> Self {
        let step = d.rows() * 2 * d.l;
        let n_state = d.t * step;
        let (out, rest) = buf.split_at_mut(n_state);
        let (steps, gate_steps) = if keep { (d.t, d.t) } else { (2, 0) };
        let (gates, rest) = rest.split_at_mut(4 * gate_steps * step);
        let (c, rest) = rest.split_at_mut(steps * step);
        let (tanh_c, h) = rest.split_at_mut(if keep { n_state } else { step });
        assert_eq!(h.len(), steps * step, "trace buffer of the wrong size");
        Self {
            out,
            gates,
            c,
            tanh_c,
            h,
        }
    }
}

/// A [`Trace`] read back.
struct TraceView<'a> {
    gates: &'a [f32],
    c: &'a [f32],
    tanh_c: &'a [f32],
    h: &'a [f32],
}

impl<'a> TraceView<'a> {
    fn unpack(buf: &'a [f32], d: Dims) -> Self {
        let n_state = d.t * d.rows() * 2 * d.l;
        let (_, rest) = buf.split_at(n_state);
        let (gates, rest) = rest.split_at(4 * n_state);
        let (c, rest) = rest.split_at(n_state);
        let (tanh_c, h) = rest.split_at(n_state);
        assert_eq!(h.len(), n_state, "trace buffer of the wrong size");
        Self {
            gates,
            c,
            tanh_c,
            h,
        }
    }
}

/// A buffer of `len` floats, not zeroed, for a forward kernel that writes every entry before
/// it reads any (both kernels' traces: their wide-SIMD tests fill the buffer with NaN first and
/// compare it bit for bit with a zeroed one). Zeroing a traced pass's ~4 MB cost a memset and
/// the page clearing of fresh pages at every update (`perf` of `roundup bench update`).
pub(crate) fn buffer_for_overwrite(len: usize) -> Vec<f32> {
    let mut buf = Vec::with_capacity(len);
    // SAFETY: the capacity is `len`, f32 has no invalid bit patterns and no drop, and the
    // callers (the kernels' `forward`) write each entry before reading it (their tests).
    #[allow(clippy::uninit_vec)]
    unsafe {
        buf.set_len(len)
    };
    buf
}

/// `buf` as a flat `[len]` tensor (a kernel's trace or its packed gradients).
pub(crate) fn flat_flex(buf: Vec<f32>) -> FlexTensor {
    let len = buf.len();
    FlexTensor::from_data(TensorData::new(buf, [len]))
}

/// Sizes: batch rows, steps, agents, and the hidden size L of one direction.
#[derive(Clone, Copy)]
struct Dims {
    b: usize,
    t: usize,
    n: usize,
    l: usize,
}

impl Dims {
    fn rows(&self) -> usize {
        self.b * self.n
    }
    /// Row of the partner of row `r` (agent i of batch row b) at pair position `pos`, and
    /// the index of its link in `links` `[B, N, T]`.
    fn partner(&self, r: usize, pos: usize) -> (usize, usize) {
        let (bi, i) = (r / self.n, r % self.n);
        let j = if pos < i { pos } else { pos + 1 };
        (bi * self.n + j, r * self.t + pos)
    }
}

/// The recurrence; `buf` is laid out as [`Trace`] and fully overwritten.
/// With `keep`, every step's activations stay in the buffer for [`backward`]; without it
/// (a pass no gradient flows through: the target and acting actors) only the output does,
/// and c and h alternate between two step slots (an eighth of the memory traffic).
fn forward(p: &[f32], links: &[f32], w: &[f32], d: Dims, buf: &mut [f32], keep: bool) {
    wide_simd_dispatch!(forward_portable(p, links, w, d, buf, keep): (&[f32], &[f32], &[f32], Dims, &mut [f32], bool))
}

/// Whether this CPU has AVX2 and FMA (checked once; std caches the answer).
#[cfg(target_arch = "x86_64")]
pub(crate) fn wide_simd() -> bool {
    std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
}

/// The body of [`forward`], inlined into each of its instruction-set variants.
#[inline(always)]
fn forward_portable(p: &[f32], links: &[f32], w: &[f32], d: Dims, buf: &mut [f32], keep: bool) {
    let (rows, l) = (d.rows(), d.l);
    let (l2, l4, l8, l16) = (2 * l, 4 * l, 8 * l, 16 * l);
    let tr = Trace::split(buf, d, keep);
    // The step slot of c and h (and, for tanh c, its slot at step s is `at_tc`).
    let slot = |s: usize| if keep { s } else { s % 2 };
    // A traced pass forms each step's gates in its slot of the trace (no copy afterwards);
    // an untraced one in a scratch buffer of one step.
    let mut scratch = if keep {
        vec![]
    } else {
        vec![0.0f32; rows * l8]
    };
    let zeros = vec![0.0f32; rows * l2];
    for s in 0..d.t {
        let z: &mut [f32] = if keep {
            &mut tr.gates[s * rows * l8..(s + 1) * rows * l8]
        } else {
            &mut scratch
        };
        if s > 0 {
            // z_d = h_d(s−1) · U_d for each direction d (no block-diagonal zeros).
            let h_prev = &tr.h[slot(s - 1) * rows * l2..(slot(s - 1) + 1) * rows * l2];
            for dir in 0..2 {
                matmul(
                    &mut z[dir * l4..],
                    l8,
                    false,
                    &h_prev[dir * l..],
                    (l2, 1),
                    &w[dir * l * l4..],
                    (l4, 1),
                    (rows, l, l4),
                );
            }
        } else {
            z.fill(0.0);
        }
        // Slices of exactly one row's width, so that the loops below vectorise.
        let (c_step, c_prev_step): (&mut [f32], &[f32]) = if keep {
            let (c_done, c_rest) = tr.c.split_at_mut(s * rows * l2);
            let prev = if s > 0 {
                &c_done[(s - 1) * rows * l2..]
            } else {
                &zeros[..]
            };
            (&mut c_rest[..rows * l2], prev)
        } else {
            let (even, odd) = tr.c.split_at_mut(rows * l2);
            match (s % 2, s) {
                (_, 0) => (even, &zeros[..]),
                (0, _) => (even, &*odd),
                _ => (odd, &*even),
            }
        };
        for r in 0..rows {
            let zr = &mut z[r * l8..(r + 1) * l8];
            let (jf, lf) = d.partner(r, s);
            let (jr, lr) = d.partner(r, d.t - 1 - s);
            let (cf, cr) = (links[lf], links[lr]);
            let own = &p[r * l16..r * l16 + l8];
            let pf = &p[jf * l16 + l8..jf * l16 + l8 + l4];
            let pr = &p[jr * l16 + l8 + l4..(jr + 1) * l16];
            for ((zc, o), q) in zr[..l4].iter_mut().zip(&own[..l4]).zip(pf) {
                *zc += o + cf * q;
            }
            for ((zc, o), q) in zr[l4..].iter_mut().zip(&own[l4..]).zip(pr) {
                *zc += o + cr * q;
            }
            for dir in 0..2 {
                for v in zr[dir * l4..dir * l4 + 3 * l].iter_mut() {
                    *v = sigmoid(*v);
                }
                for v in zr[dir * l4 + 3 * l..(dir + 1) * l4].iter_mut() {
                    *v = tanh(*v);
                }
            }
            let base = (slot(s) * rows + r) * l2;
            let base_tc = if keep { base } else { r * l2 };
            for dir in 0..2 {
                let g = &zr[dir * l4..(dir + 1) * l4];
                let (ig, rest) = g.split_at(l);
                let (fg, rest) = rest.split_at(l);
                let (og, gg) = rest.split_at(l);
                let span = r * l2 + dir * l..r * l2 + (dir + 1) * l;
                let c = &mut c_step[span.clone()];
                let c_prev = &c_prev_step[span];
                for j in 0..l {
                    c[j] = fg[j] * c_prev[j] + ig[j] * gg[j];
                }
                let at = base + dir * l..base + (dir + 1) * l;
                let tc = &mut tr.tanh_c[base_tc + dir * l..base_tc + (dir + 1) * l];
                for (t, &cv) in tc.iter_mut().zip(c.iter()) {
                    *t = tanh(cv);
                }
                let h = &mut tr.h[at];
                for ((hv, &o), &t) in h.iter_mut().zip(og).zip(tc.iter()) {
                    *hv = o * t;
                }
                // Forward states go to position s, reverse states to T−1−s.
                let pos = if dir == 0 { s } else { d.t - 1 - s };
                let o_at = (r * d.t + pos) * l2 + dir * l;
                tr.out[o_at..o_at + l].copy_from_slice(h);
            }
        }
    }
}

/// BPTT through [`forward`], whose activations `tr` holds: returns `dp` (layout of `p`) and
/// `dw`.
fn backward(
    tr: TraceView,
    p: &[f32],
    links: &[f32],
    w: &[f32],
    d: Dims,
    grad: &[f32],
) -> (Vec<f32>, Vec<f32>) {
    wide_simd_dispatch!(backward_portable(tr, p, links, w, d, grad):
        (TraceView, &[f32], &[f32], &[f32], Dims, &[f32]) -> (Vec<f32>, Vec<f32>))
}

/// The body of [`backward`], inlined into each of its instruction-set variants.
#[inline(always)]
fn backward_portable(
    tr: TraceView,
    p: &[f32],
    links: &[f32],
    w: &[f32],
    d: Dims,
    grad: &[f32],
) -> (Vec<f32>, Vec<f32>) {
    let (rows, l) = (d.rows(), d.l);
    let (l2, l4, l8, l16) = (2 * l, 4 * l, 8 * l, 16 * l);
    let mut dp = vec![0.0f32; p.len()];
    let mut dw = vec![0.0f32; w.len()];
    let mut dh_next = vec![0.0f32; rows * l2];
    let mut dc_next = vec![0.0f32; rows * l2];
    let mut dz = vec![0.0f32; rows * l8];
    let zeros = vec![0.0f32; rows * l2];
    let mut dh = vec![0.0f32; l2];
    for s in (0..d.t).rev() {
        let c_prev_step = if s > 0 {
            &tr.c[(s - 1) * rows * l2..s * rows * l2]
        } else {
            &zeros[..]
        };
        for r in 0..rows {
            let base = (s * rows + r) * l2;
            // dh = ∂out at this step's two positions + the gradient from step s+1.
            let gf = (r * d.t + s) * l2;
            let gr = (r * d.t + d.t - 1 - s) * l2;
            dh[..l].copy_from_slice(&grad[gf..gf + l]);
            dh[l..].copy_from_slice(&grad[gr + l..gr + l2]);
            for (a, b) in dh.iter_mut().zip(&dh_next[r * l2..(r + 1) * l2]) {
                *a += b;
            }
            let g_row = &tr.gates[(s * rows + r) * l8..(s * rows + r + 1) * l8];
            let dz_row = &mut dz[r * l8..(r + 1) * l8];
            for dir in 0..2 {
                let g = &g_row[dir * l4..(dir + 1) * l4];
                let (ig, rest) = g.split_at(l);
                let (fg, rest) = rest.split_at(l);
                let (og, gg) = rest.split_at(l);
                let at = base + dir * l..base + (dir + 1) * l;
                let tc = &tr.tanh_c[at];
                let span = r * l2 + dir * l..r * l2 + (dir + 1) * l;
                let c_prev = &c_prev_step[span.clone()];
                let dc_row = &mut dc_next[span];
                let dh_d = &dh[dir * l..(dir + 1) * l];
                let dzd = &mut dz_row[dir * l4..(dir + 1) * l4];
                let (dzi, rest) = dzd.split_at_mut(l);
                let (dzf, rest) = rest.split_at_mut(l);
                let (dzo, dzg) = rest.split_at_mut(l);
                for j in 0..l {
                    let dc = dh_d[j] * og[j] * (1.0 - tc[j] * tc[j]) + dc_row[j];
                    dc_row[j] = dc * fg[j];
                    dzi[j] = dc * gg[j] * ig[j] * (1.0 - ig[j]);
                    dzf[j] = dc * c_prev[j] * fg[j] * (1.0 - fg[j]);
                    dzo[j] = dh_d[j] * tc[j] * og[j] * (1.0 - og[j]);
                    dzg[j] = dc * ig[j] * (1.0 - gg[j] * gg[j]);
                }
            }
            let dz_row = &dz[r * l8..(r + 1) * l8];
            let (jf, lf) = d.partner(r, s);
            let (jr, lr) = d.partner(r, d.t - 1 - s);
            let (cf, cr) = (links[lf], links[lr]);
            for (a, b) in dp[r * l16..r * l16 + l8].iter_mut().zip(dz_row) {
                *a += b;
            }
            let pf = &mut dp[jf * l16 + l8..jf * l16 + l8 + l4];
            for (x, y) in pf.iter_mut().zip(&dz_row[..l4]) {
                *x += cf * y;
            }
            let pr = &mut dp[jr * l16 + l8 + l4..(jr + 1) * l16];
            for (x, y) in pr.iter_mut().zip(&dz_row[l4..]) {
                *x += cr * y;
            }
        }
        if s > 0 {
            let h_prev = &tr.h[(s - 1) * rows * l2..s * rows * l2];
            for dir in 0..2 {
                // dU_d += h_d(s−1)ᵀ dz_d ; dh_d(s−1) = dz_d U_dᵀ.
                matmul(
                    &mut dw[dir * l * l4..],
                    l4,
                    true,
                    &h_prev[dir * l..],
                    (1, l2),
                    &dz[dir * l4..],
                    (l8, 1),
                    (l, rows, l4),
                );
                matmul(
                    &mut dh_next[dir * l..],
                    l2,
                    false,
                    &dz[dir * l4..],
                    (l8, 1),
                    &w[dir * l * l4..],
                    (1, l4),
                    (rows, l4, l),
                );
            }
        }
    }
    (dp, dw)
}

// ---------------------------------------------------------------- the backends

/// A contiguous f32 view of a flex tensor (copied only if it is strided) and its shape.
pub(crate) fn flex_f32(t: &FlexTensor) -> (std::borrow::Cow<'_, [f32]>, Vec<usize>) {
    let dims = t.layout().shape().to_vec();
    let values = match t.as_slice::<f32>() {
        Some(v) => std::borrow::Cow::Borrowed(v),
        None => std::borrow::Cow::Owned(
            t.to_contiguous()
                .as_slice::<f32>()
                .expect("pair_bilstm_scan: f32 tensors")
                .to_vec(),
        ),
    };
    (values, dims)
}

fn dims_of(p: &[usize], links: &[usize], w: &[usize]) -> Dims {
    assert_eq!(p.len(), 3, "pair_bilstm_scan: p must be [B, N, 16L]");
    assert_eq!(
        w,
        [p[2] / 8, p[2] / 4],
        "pair_bilstm_scan: w must be [2L, 4L]"
    );
    assert_eq!(
        links,
        [p[0], p[1], p[1] - 1],
        "pair_bilstm_scan: links must be [B, N, N−1]"
    );
    Dims {
        b: p[0],
        t: p[1] - 1,
        n: p[1],
        l: p[2] / 16,
    }
}

/// Runs [`forward`] on flex tensors: the sizes and the full [`Trace`] buffer.
fn traced_forward(
    p: &FlexTensor,
    links: &FlexTensor,
    w: &FlexTensor,
    keep: bool,
) -> (Dims, Vec<f32>) {
    let (pv, pd) = flex_f32(p);
    let (lv, ld) = flex_f32(links);
    let (wv, wd) = flex_f32(w);
    let d = dims_of(&pd, &ld, &wd);
    let mut buf = buffer_for_overwrite(Trace::len(d, keep));
    forward(&pv, &lv, &wv, d, &mut buf, keep);
    (d, buf)
}

impl PairBiLstmBackend for Flex {
    fn pair_bilstm_scan(
        p: FloatTensor<Self>,
        links: FloatTensor<Self>,
        w: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let (d, mut buf) = traced_forward(&p, &links, &w, false);
        buf.truncate(d.rows() * d.t * 2 * d.l);
        FlexTensor::from_data(TensorData::new(buf, [d.b, d.n, d.t, 2 * d.l]))
    }

    fn pair_bilstm_scan_traced(
        p: FloatTensor<Self>,
        links: FloatTensor<Self>,
        w: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let (_, buf) = traced_forward(&p, &links, &w, true);
        flat_flex(buf)
    }

    fn pair_bilstm_scan_backward(
        trace: FloatTensor<Self>,
        p: FloatTensor<Self>,
        links: FloatTensor<Self>,
        w: FloatTensor<Self>,
        grad: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let (tv, _) = flex_f32(&trace);
        let (pv, pd) = flex_f32(&p);
        let (lv, ld) = flex_f32(&links);
        let (wv, wd) = flex_f32(&w);
        let (gv, _) = flex_f32(&grad);
        let d = dims_of(&pd, &ld, &wd);
        let (mut dx, dw) = backward(TraceView::unpack(&tv, d), &pv, &lv, &wv, d, &gv);
        dx.extend(dw);
        flat_flex(dx)
    }
}

/// Registers the gradients of a kernel whose backward packs them as `[dx | dw]` (flattened):
/// `dx` for the parent `parents[0]` in `x_shape`, `dw` for `parents[1]` in `w_shape`.
pub(crate) fn register_packed<B: Backend>(
    grads: &mut Gradients,
    parents: [Option<burn::backend::autodiff::NodeId>; 2],
    packed: FloatTensor<B>,
    x_shape: burn::tensor::Shape,
    w_shape: burn::tensor::Shape,
) {
    let nx = x_shape.num_elements();
    let nw = w_shape.num_elements();
    let [px, pw] = parents;
    if let Some(id) = px {
        let dx = B::float_reshape(
            B::float_slice(packed.clone(), &[burn::tensor::Slice::from(0..nx)]),
            x_shape,
        );
        grads.register::<B>(id, dx);
    }
    if let Some(id) = pw {
        let dw = B::float_reshape(
            B::float_slice(packed, &[burn::tensor::Slice::from(nx..nx + nw)]),
            w_shape,
        );
        grads.register::<B>(id, dw);
    }
}

/// The output of a traced kernel: the first `shape.num_elements()` entries of its `trace`.
pub(crate) fn traced_output<B: Backend>(
    trace: FloatTensor<B>,
    shape: burn::tensor::Shape,
) -> FloatTensor<B> {
    let n = shape.num_elements();
    B::float_reshape(
        B::float_slice(trace, &[burn::tensor::Slice::from(0..n)]),
        shape,
    )
}

#[derive(Debug)]
struct ScanBackward;

impl<B: Backend + PairBiLstmBackend> Backward<B, 2> for ScanBackward {
    type State = (
        FloatTensor<B>,
        FloatTensor<B>,
        FloatTensor<B>,
        FloatTensor<B>,
    );

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
        let (trace, x, links, w) = ops.state;
        let (x_shape, w_shape) = (x.shape(), w.shape());
        let grad = grads.consume::<B>(&ops.node);
        let packed = B::pair_bilstm_scan_backward(trace, x, links, w, grad);
        let parents = ops.parents.map(|p| p.map(|node| node.id));
        register_packed::<B>(grads, parents, packed, x_shape, w_shape);
    }
}

impl<B: Backend + PairBiLstmBackend, C: CheckpointStrategy> PairBiLstmBackend for Autodiff<B, C> {
    fn pair_bilstm_scan(
        x: FloatTensor<Self>,
        links: FloatTensor<Self>,
        w: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let (xp, lp, wp) = (
            x.primitive().clone(),
            links.primitive().clone(),
            w.primitive().clone(),
        );
        match ScanBackward
            .prepare::<C>([x.node(), w.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let [b, n, p16] = xp.shape().dims::<3>();
                let out_shape = burn::tensor::Shape::new([b, n, n - 1, p16 / 8]);
                let trace = B::pair_bilstm_scan_traced(xp.clone(), lp.clone(), wp.clone());
                let out = traced_output::<B>(trace.clone(), out_shape);
                prep.finish((trace, xp, lp, wp), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::pair_bilstm_scan(xp, lp, wp)),
        }
    }

    fn pair_bilstm_scan_traced(
        _p: FloatTensor<Self>,
        _links: FloatTensor<Self>,
        _w: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        unreachable!("the traced kernel runs on the inner backend")
    }

    fn pair_bilstm_scan_backward(
        _trace: FloatTensor<Self>,
        _p: FloatTensor<Self>,
        _links: FloatTensor<Self>,
        _w: FloatTensor<Self>,
        _grad: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        unreachable!("the backward kernel runs on the inner backend")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_exp_matches_libm_over_the_lstm_range() {
        let mut worst = 0.0f32;
        for k in -20_000..=20_000 {
            let x = k as f32 * 1e-3 * 4.0;
            let rel = (exp(x) - x.exp()).abs() / x.exp();
            worst = worst.max(rel);
        }
        assert!(worst < 1e-6, "worst relative error {worst}");
        assert!(exp(-1000.0) >= 0.0 && exp(1000.0).is_finite());
        assert!((sigmoid(-200.0)).abs() < 1e-30 && (sigmoid(200.0) - 1.0).abs() < 1e-7);
        assert!((tanh(50.0) - 1.0).abs() < 1e-7 && (tanh(-50.0) + 1.0).abs() < 1e-7);
    }

    /// gemm sums each output element's products in blocks of kc along the inner dimension;
    /// upstream took kc from the machine's L1 data cache, so a 48 KiB 12-way L1 (kc up to 1024)
    /// and a 32 KiB 8-way one (512) gave one build two sets of bits: a short HCCL run under a
    /// faked 48 KiB L1 left this host's run at the first update (docs/learn.md,
    /// "Reproducible on other machines"). The vendored gemm-common takes kc from one fixed
    /// geometry; these are its blocks whatever this host's caches (f32, AVX2 16 × 6 kernel).
    #[test]
    fn the_gemm_block_of_the_inner_dimension_is_the_same_on_every_host() {
        for (k, kc) in [
            (300, 300),
            (512, 512),
            (513, 257),
            (1000, 500),
            (1920, 480),
            (5000, 500),
        ] {
            for (m, n) in [(65, 65), (256, 64), (384, 256), (4096, 4096)] {
                let p = gemm_common::cache::kernel_params(m, n, k, 16, 6, 4);
                assert_eq!(p.kc, kc, "m {m} n {n} k {k}");
            }
        }
    }

    /// The AVX2 + FMA build of the kernels must give the portable build's numbers bit for bit
    /// (runs stay reproducible from one CPU to another); on a CPU without AVX2 both calls run
    /// the portable kernel and the test checks nothing beyond determinism.
    #[test]
    fn wide_simd_kernels_give_the_portable_kernels_bit_for_bit() {
        let d = Dims {
            b: 5,
            t: 5,
            n: 6,
            l: 32,
        };
        let mut x = 0.11f32;
        let mut next = move || {
            x = (x * 7.13 + 0.61).fract();
            4.0 * x - 2.0
        };
        let p: Vec<f32> = (0..d.rows() * 16 * d.l).map(|_| next()).collect();
        let links: Vec<f32> = (0..d.rows() * d.t)
            .map(|k| (k % 4 != 2) as u8 as f32)
            .collect();
        let w: Vec<f32> = (0..2 * d.l * 4 * d.l).map(|_| 0.3 * next()).collect();
        let grad: Vec<f32> = (0..d.rows() * d.t * 2 * d.l).map(|_| next()).collect();
        for keep in [true, false] {
            // NaN first: the forward must overwrite every entry (`buffer_for_overwrite`).
            let mut wide = vec![f32::NAN; Trace::len(d, keep)];
            forward(&p, &links, &w, d, &mut wide, keep);
            let mut portable = vec![0.0; Trace::len(d, keep)];
            forward_portable(&p, &links, &w, d, &mut portable, keep);
            assert!(wide == portable, "forward, keep = {keep}");
            assert!(wide.iter().any(|&v| v != 0.0));
        }
        let mut tr = vec![0.0; Trace::len(d, true)];
        forward(&p, &links, &w, d, &mut tr, true);
        let wide = backward(TraceView::unpack(&tr, d), &p, &links, &w, d, &grad);
        let portable = backward_portable(TraceView::unpack(&tr, d), &p, &links, &w, d, &grad);
        assert!(wide == portable, "backward");
        assert!(wide.0.iter().any(|&v| v != 0.0) && wide.1.iter().any(|&v| v != 0.0));
    }

    /// The pass without a backward keeps two step slots of c and h instead of every step's:
    /// its output must be the traced pass's, bit for bit, at an even and an odd step count.
    #[test]
    fn untraced_forward_gives_the_traced_output_bit_for_bit() {
        for n in [4usize, 5] {
            let d = Dims {
                b: 3,
                t: n - 1,
                n,
                l: 4,
            };
            let mut x = 0.37f32;
            let mut next = move || {
                x = (x * 7.13 + 0.61).fract();
                2.0 * x - 1.0
            };
            let p: Vec<f32> = (0..d.rows() * 16 * d.l).map(|_| next()).collect();
            let links: Vec<f32> = (0..d.rows() * d.t)
                .map(|k| (k % 3 != 1) as u8 as f32)
                .collect();
            let w: Vec<f32> = (0..2 * d.l * 4 * d.l).map(|_| 0.5 * next()).collect();
            let mut traced = vec![0.0; Trace::len(d, true)];
            forward(&p, &links, &w, d, &mut traced, true);
            let mut plain = vec![f32::NAN; Trace::len(d, false)];
            forward(&p, &links, &w, d, &mut plain, false);
            let out = d.rows() * d.t * 2 * d.l;
            assert!(plain.len() < traced.len());
            assert_eq!(traced[..out], plain[..out], "n = {n}");
            assert!(traced[..out].iter().any(|&v| v != 0.0));
        }
    }
}
