//! A fused kernel for the recurrence of HCCL's opponent predictor (eq. 32): one LSTM over the
//! K targets of each agent row, the state carried unchanged past targets that row cannot see.
//!
//! Why it exists: composed of burn ops ([`crate::hccl::lstm_over_visible`]), one step is ~25
//! small ops on `[B·N, 4G]` tensors, each with its allocation and autodiff node, and burn-flex
//! evaluates `σ` with a scalar libm call per entry; the predictor (three passes per update: with
//! gradients at t, its backward, without at t+1) was a fifth of an HCCL update
//! (`roundup bench update --algo hccl`, phase "predictor"). Like [`crate::fused`], this module
//! registers one operation through burn's backend-extension mechanism with its BPTT as the
//! autodiff backward, so the predictor stays ordinary burn code around it; it is tested against
//! the composed formulation (values and gradients), and other backends keep that formulation.
//!
//! Layout. `xproj` `[R, K, 4G]`: the input projection of every step plus both biases, gate
//! column blocks `[i | f | o | 2·g]` (the cell gate's pre-activation doubled, as
//! [`crate::hccl::MergedLstm`] lays it out, so that the candidate is `2σ(z) − 1 = tanh(z/2)`,
//! the composed formulation's arithmetic); `mask` `[R, K]` (1 = visible; a constant);
//! `wh` `[G, 4G]` the recurrent weights in the same column layout. Output `[R, K, G]`: the
//! cell's output at every step (also at masked steps, as burn's `Lstm` step gives it).

use burn::backend::autodiff::checkpoint::{base::Checkpointer, strategy::CheckpointStrategy};
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::TensorMetadata;
use burn::backend::{backend_extension, Autodiff, Backend, Dispatch, Flex};
use burn::prelude::*;
use burn::tensor::TensorData;

use crate::fused::{
    flat_flex, flex_f32, matmul, register_packed, sigmoid, tanh, traced_output, wide_simd_dispatch,
};

/// The fused masked LSTM recurrence as a backend operation.
#[backend_extension(Flex, Autodiff)]
pub trait MaskedLstmBackend: Backend {
    /// Forward recurrence: `xproj` `[R, K, 4G]`, `mask` `[R, K]`, `wh` `[G, 4G]` → outputs
    /// `[R, K, G]`.
    fn masked_lstm_scan(
        xproj: FloatTensor<Self>,
        mask: FloatTensor<Self>,
        wh: FloatTensor<Self>,
    ) -> FloatTensor<Self>;
    /// [`Self::masked_lstm_scan`] keeping what the backward pass needs: the output (first
    /// `R·K·G` entries) followed by the activations, flattened.
    fn masked_lstm_scan_traced(
        xproj: FloatTensor<Self>,
        mask: FloatTensor<Self>,
        wh: FloatTensor<Self>,
    ) -> FloatTensor<Self>;
    /// Gradients for output gradient `grad` `[R, K, G]` from the `trace` of
    /// [`Self::masked_lstm_scan_traced`]: `dxproj` and `dwh` flattened and concatenated.
    fn masked_lstm_scan_backward(
        trace: FloatTensor<Self>,
        mask: FloatTensor<Self>,
        wh: FloatTensor<Self>,
        grad: FloatTensor<Self>,
    ) -> FloatTensor<Self>;
}

/// [`MaskedLstmBackend::masked_lstm_scan`] on tensors (differentiable in `xproj` and `wh`).
pub fn masked_lstm_scan(xproj: Tensor<3>, mask: Tensor<2>, wh: Tensor<2>) -> Tensor<3> {
    Tensor::from_dispatch(<Dispatch as MaskedLstmBackend>::masked_lstm_scan(
        xproj.into_dispatch(),
        mask.detach().into_dispatch(),
        wh.into_dispatch(),
    ))
}

/// Sizes: agent rows, steps (targets), hidden size.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Dims {
    pub(crate) r: usize,
    pub(crate) k: usize,
    pub(crate) g: usize,
}

impl Dims {
    /// Entries of one step's `[R, G]` state.
    fn step(&self) -> usize {
        self.r * self.g
    }
}

/// The forward buffer `[out | gates | tanh_c | c | h]`: the output `[R, K, G]`, then,
/// step-major, the gate activations `[K, R, 4G]` (`i, f, o, s` with the candidate `2s − 1`),
/// `tanh` of the new cell `[K, R, G]`, and the carried cell and hidden states after each step
/// `[K, R, G]`. Without `keep` (no backward follows) only the output and two step slots of the
/// carried states.
pub(crate) fn trace_len(d: Dims, keep: bool) -> usize {
    let (n_out, step) = (d.k * d.step(), d.step());
    if keep {
        n_out + 4 * n_out + 3 * n_out
    } else {
        n_out + 4 * step
    }
}

/// The recurrence; `buf` is laid out as [`trace_len`] says and fully overwritten.
pub(crate) fn forward(x: &[f32], mask: &[f32], wh: &[f32], d: Dims, buf: &mut [f32], keep: bool) {
    wide_simd_dispatch!(forward_portable(x, mask, wh, d, buf, keep): (&[f32], &[f32], &[f32], Dims, &mut [f32], bool))
}

#[inline(always)]
fn forward_portable(x: &[f32], mask: &[f32], wh: &[f32], d: Dims, buf: &mut [f32], keep: bool) {
    let (r, k, g) = (d.r, d.k, d.g);
    let (g4, step) = (4 * g, d.step());
    let (out, rest) = buf.split_at_mut(k * step);
    let (gates, rest) = rest.split_at_mut(if keep { 4 * k * step } else { 0 });
    let (tanh_c, rest) = rest.split_at_mut(if keep { k * step } else { 0 });
    // Carried states: every step's with `keep`, else two alternating slots each.
    let slots = if keep { k } else { 2 };
    let (cs, hs) = rest.split_at_mut(slots * step);
    assert_eq!(
        hs.len(),
        slots * step,
        "masked LSTM trace of the wrong size"
    );
    let slot = |s: usize| if keep { s } else { s % 2 };
    let mut z = vec![0.0f32; r * g4];
    let mut tc_row = vec![0.0f32; g];
    let zeros = vec![0.0f32; step];
    for s in 0..k {
        // z = h(s−1) · Wh (nothing from the zero state), then + x_s per row.
        if s > 0 {
            let h_prev = &hs[slot(s - 1) * step..(slot(s - 1) + 1) * step];
            matmul(&mut z, g4, false, h_prev, (g, 1), wh, (g4, 1), (r, g, g4));
        }
        // The carried states before and after this step as disjoint slices (the zero state
        // before the first), so that the per-row loop below vectorises: indexing one slice
        // at two computed slots made the compiler assume they might overlap.
        let prev = (s > 0).then(|| slot(s - 1));
        let (c_prev_all, c_cur_all) = prev_and_current(cs, prev, slot(s), step, &zeros);
        let (h_prev_all, h_cur_all) = prev_and_current(hs, prev, slot(s), step, &zeros);
        for row in 0..r {
            let zr = &mut z[row * g4..(row + 1) * g4];
            let xr = &x[(row * k + s) * g4..(row * k + s + 1) * g4];
            if s > 0 {
                for (a, b) in zr.iter_mut().zip(xr) {
                    *a += b;
                }
            } else {
                zr.copy_from_slice(xr);
            }
            for v in zr.iter_mut() {
                *v = sigmoid(*v);
            }
            if keep {
                gates[(s * r + row) * g4..(s * r + row + 1) * g4].copy_from_slice(zr);
            }
            let (ig, rest) = zr.split_at(g);
            let (fg, rest) = rest.split_at(g);
            let (og, sg) = rest.split_at(g);
            let m = mask[row * k + s];
            let at = row * g..(row + 1) * g;
            let (c_prev, c_cur) = (&c_prev_all[at.clone()], &mut c_cur_all[at.clone()]);
            let (h_prev, h_cur) = (&h_prev_all[at.clone()], &mut h_cur_all[at]);
            let o = &mut out[(row * k + s) * g..(row * k + s + 1) * g];
            for j in 0..g {
                let cand = 2.0 * sg[j] - 1.0;
                let c_new = fg[j] * c_prev[j] + ig[j] * cand;
                let t = tanh(c_new);
                tc_row[j] = t;
                let h_new = og[j] * t;
                o[j] = h_new;
                // The state moves on only where the target is visible (m is 0 or 1).
                c_cur[j] = c_new * m + c_prev[j] * (1.0 - m);
                h_cur[j] = h_new * m + h_prev[j] * (1.0 - m);
            }
            if keep {
                tanh_c[(s * r + row) * g..(s * r + row + 1) * g].copy_from_slice(&tc_row);
            }
        }
    }
}

/// The state slot `prev` of `slots` (`zeros` where `None`: the zero state) and the slot `cur`
/// (≠ `prev`), each `step` long, as disjoint slices.
fn prev_and_current<'a>(
    slots: &'a mut [f32],
    prev: Option<usize>,
    cur: usize,
    step: usize,
    zeros: &'a [f32],
) -> (&'a [f32], &'a mut [f32]) {
    match prev {
        None => (&zeros[..step], &mut slots[cur * step..(cur + 1) * step]),
        Some(p) if p < cur => {
            let (before, from_cur) = slots.split_at_mut(cur * step);
            let before: &'a [f32] = before;
            (&before[p * step..(p + 1) * step], &mut from_cur[..step])
        }
        Some(p) => {
            assert!(
                p > cur,
                "a step's state slot must differ from the previous one's"
            );
            let (to_prev, from_prev) = slots.split_at_mut(p * step);
            let from_prev: &'a [f32] = from_prev;
            (
                &from_prev[..step],
                &mut to_prev[cur * step..(cur + 1) * step],
            )
        }
    }
}

/// BPTT through [`forward`] with `trace` its `keep` buffer: `(dxproj, dwh)`.
pub(crate) fn backward(
    trace: &[f32],
    mask: &[f32],
    wh: &[f32],
    d: Dims,
    grad: &[f32],
) -> (Vec<f32>, Vec<f32>) {
    wide_simd_dispatch!(backward_portable(trace, mask, wh, d, grad):
        (&[f32], &[f32], &[f32], Dims, &[f32]) -> (Vec<f32>, Vec<f32>))
}

#[inline(always)]
fn backward_portable(
    trace: &[f32],
    mask: &[f32],
    wh: &[f32],
    d: Dims,
    grad: &[f32],
) -> (Vec<f32>, Vec<f32>) {
    let (r, k, g) = (d.r, d.k, d.g);
    let (g4, step, n_out) = (4 * g, d.step(), d.k * d.step());
    let gates = &trace[n_out..5 * n_out];
    let tanh_c = &trace[5 * n_out..6 * n_out];
    let cs = &trace[6 * n_out..7 * n_out];
    let hs = &trace[7 * n_out..8 * n_out];
    let mut dx = vec![0.0f32; r * k * g4];
    let mut dwh = vec![0.0f32; wh.len()];
    // Gradients w.r.t. the carried state after step s, flowing back from the later steps.
    let mut dc = vec![0.0f32; step];
    let mut dh = vec![0.0f32; step];
    let mut dz = vec![0.0f32; r * g4];
    let mut dh_rec = vec![0.0f32; step];
    let zeros = vec![0.0f32; g];
    for s in (0..k).rev() {
        for row in 0..r {
            let m = mask[row * k + s];
            let gr = &gates[(s * r + row) * g4..(s * r + row + 1) * g4];
            let (ig, rest) = gr.split_at(g);
            let (fg, rest) = rest.split_at(g);
            let (og, sg) = rest.split_at(g);
            let tc = &tanh_c[(s * r + row) * g..(s * r + row + 1) * g];
            let dout = &grad[(row * k + s) * g..(row * k + s + 1) * g];
            let dzr = &mut dz[row * g4..(row + 1) * g4];
            let (dzi, rest) = dzr.split_at_mut(g);
            let (dzf, rest) = rest.split_at_mut(g);
            let (dzo, dzg) = rest.split_at_mut(g);
            let at = row * g..(row + 1) * g;
            // Row slices of one width (the zero state before the first step), so that the
            // loop vectorises.
            let c_prev = if s > 0 {
                &cs[(s - 1) * step + at.start..(s - 1) * step + at.end]
            } else {
                &zeros[..g]
            };
            let (dc_row, dh_row) = (&mut dc[at.clone()], &mut dh[at]);
            for j in 0..g {
                let c_prev = c_prev[j];
                let dcj = dc_row[j];
                let dhj = dh_row[j];
                let dh_new = dout[j] + m * dhj;
                let dc_new = m * dcj + dh_new * og[j] * (1.0 - tc[j] * tc[j]);
                let cand = 2.0 * sg[j] - 1.0;
                dzi[j] = dc_new * cand * ig[j] * (1.0 - ig[j]);
                dzf[j] = dc_new * c_prev * fg[j] * (1.0 - fg[j]);
                dzo[j] = dh_new * tc[j] * og[j] * (1.0 - og[j]);
                dzg[j] = dc_new * ig[j] * 2.0 * sg[j] * (1.0 - sg[j]);
                // To the carried state before this step: the masked-out share passes through.
                dc_row[j] = (1.0 - m) * dcj + dc_new * fg[j];
                dh_row[j] = (1.0 - m) * dhj;
            }
            dx[(row * k + s) * g4..(row * k + s + 1) * g4].copy_from_slice(dzr);
        }
        if s > 0 {
            let h_prev = &hs[(s - 1) * step..s * step];
            // dWh += h(s−1)ᵀ dz ; dh(s−1) += dz Whᵀ.
            matmul(&mut dwh, g4, true, h_prev, (1, g), &dz, (g4, 1), (g, r, g4));
            matmul(&mut dh_rec, g, false, &dz, (g4, 1), wh, (1, g4), (r, g4, g));
            for (a, b) in dh.iter_mut().zip(&dh_rec) {
                *a += b;
            }
        }
    }
    (dx, dwh)
}

fn dims_of(x: &[usize], mask: &[usize], wh: &[usize]) -> Dims {
    assert_eq!(x.len(), 3, "masked_lstm_scan: xproj must be [R, K, 4G]");
    let d = Dims {
        r: x[0],
        k: x[1],
        g: x[2] / 4,
    };
    assert_eq!(wh, [d.g, 4 * d.g], "masked_lstm_scan: wh must be [G, 4G]");
    assert_eq!(mask, [d.r, d.k], "masked_lstm_scan: mask must be [R, K]");
    d
}

fn traced_forward(
    x: &FlexTensor,
    mask: &FlexTensor,
    wh: &FlexTensor,
    keep: bool,
) -> (Dims, Vec<f32>) {
    let (xv, xd) = flex_f32(x);
    let (mv, md) = flex_f32(mask);
    let (wv, wd) = flex_f32(wh);
    let d = dims_of(&xd, &md, &wd);
    let mut buf = crate::fused::buffer_for_overwrite(trace_len(d, keep));
    forward(&xv, &mv, &wv, d, &mut buf, keep);
    (d, buf)
}

impl MaskedLstmBackend for Flex {
    fn masked_lstm_scan(
        xproj: FloatTensor<Self>,
        mask: FloatTensor<Self>,
        wh: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let (d, mut buf) = traced_forward(&xproj, &mask, &wh, false);
        buf.truncate(d.k * d.step());
        FlexTensor::from_data(TensorData::new(buf, [d.r, d.k, d.g]))
    }

    fn masked_lstm_scan_traced(
        xproj: FloatTensor<Self>,
        mask: FloatTensor<Self>,
        wh: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let (_, buf) = traced_forward(&xproj, &mask, &wh, true);
        flat_flex(buf)
    }

    fn masked_lstm_scan_backward(
        trace: FloatTensor<Self>,
        mask: FloatTensor<Self>,
        wh: FloatTensor<Self>,
        grad: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let (tv, _) = flex_f32(&trace);
        let (mv, md) = flex_f32(&mask);
        let (wv, wd) = flex_f32(&wh);
        let (gv, gd) = flex_f32(&grad);
        let d = dims_of(&[gd[0], gd[1], 4 * gd[2]], &md, &wd);
        let (mut dx, dwh) = backward(&tv, &mv, &wv, d, &gv);
        dx.extend(dwh);
        flat_flex(dx)
    }
}

#[derive(Debug)]
struct ScanBackward;

impl<B: Backend + MaskedLstmBackend> Backward<B, 2> for ScanBackward {
    /// The trace, the mask, the recurrent weights and the input's shape.
    type State = (
        FloatTensor<B>,
        FloatTensor<B>,
        FloatTensor<B>,
        burn::tensor::Shape,
    );

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
        let (trace, mask, wh, x_shape) = ops.state;
        let w_shape = wh.shape();
        let grad = grads.consume::<B>(&ops.node);
        let packed = B::masked_lstm_scan_backward(trace, mask, wh, grad);
        let parents = ops.parents.map(|p| p.map(|node| node.id));
        register_packed::<B>(grads, parents, packed, x_shape, w_shape);
    }
}

impl<B: Backend + MaskedLstmBackend, C: CheckpointStrategy> MaskedLstmBackend for Autodiff<B, C> {
    fn masked_lstm_scan(
        x: FloatTensor<Self>,
        mask: FloatTensor<Self>,
        wh: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let (xp, mp, wp) = (
            x.primitive().clone(),
            mask.primitive().clone(),
            wh.primitive().clone(),
        );
        match ScanBackward
            .prepare::<C>([x.node(), wh.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let [r, k, g4] = xp.shape().dims::<3>();
                let out_shape = burn::tensor::Shape::new([r, k, g4 / 4]);
                let trace = B::masked_lstm_scan_traced(xp.clone(), mp.clone(), wp.clone());
                let out = traced_output::<B>(trace.clone(), out_shape);
                prep.finish((trace, mp, wp, xp.shape()), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::masked_lstm_scan(xp, mp, wp)),
        }
    }

    fn masked_lstm_scan_traced(
        _x: FloatTensor<Self>,
        _mask: FloatTensor<Self>,
        _wh: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        unreachable!("the traced kernel runs on the inner backend")
    }

    fn masked_lstm_scan_backward(
        _trace: FloatTensor<Self>,
        _mask: FloatTensor<Self>,
        _wh: FloatTensor<Self>,
        _grad: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        unreachable!("the backward kernel runs on the inner backend")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The pass without a backward keeps two slots of the carried state: its output must be
    /// the traced pass's bit for bit, at an even and an odd number of steps; and the AVX2 build
    /// must give the portable build's numbers bit for bit.
    #[test]
    fn untraced_and_wide_simd_passes_give_the_portable_traced_output_bit_for_bit() {
        for k in [2usize, 3] {
            let d = Dims { r: 7, k, g: 8 };
            let mut v = 0.29f32;
            let mut next = move || {
                v = (v * 7.13 + 0.61).fract();
                4.0 * v - 2.0
            };
            let x: Vec<f32> = (0..d.r * k * 4 * d.g).map(|_| next()).collect();
            let mask: Vec<f32> = (0..d.r * k)
                .map(|i| ((i * 5 + 1) % 3 != 0) as u8 as f32)
                .collect();
            let wh: Vec<f32> = (0..d.g * 4 * d.g).map(|_| 0.4 * next()).collect();
            let grad: Vec<f32> = (0..d.r * k * d.g).map(|_| next()).collect();
            let mut traced = vec![0.0; trace_len(d, true)];
            forward_portable(&x, &mask, &wh, d, &mut traced, true);
            // NaN first: the forward must overwrite every entry (`buffer_for_overwrite`).
            let mut wide = vec![f32::NAN; trace_len(d, true)];
            forward(&x, &mask, &wh, d, &mut wide, true);
            let mut plain = vec![f32::NAN; trace_len(d, false)];
            forward(&x, &mask, &wh, d, &mut plain, false);
            let out = d.k * d.step();
            assert!(traced == wide, "k = {k}: wide forward");
            assert!(traced[..out] == plain[..out], "k = {k}: untraced forward");
            assert!(traced[..out].iter().any(|&v| v != 0.0));
            let a = backward(&traced, &mask, &wh, d, &grad);
            let b = backward_portable(&traced, &mask, &wh, d, &grad);
            assert!(a == b, "k = {k}: wide backward");
            assert!(a.0.iter().any(|&v| v != 0.0) && a.1.iter().any(|&v| v != 0.0));
        }
    }
}
