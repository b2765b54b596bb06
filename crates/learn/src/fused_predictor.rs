//! A fused kernel for HCCL's whole opponent predictor φ (eqs. 28–33): the node embeddings,
//! the graph attention over what a UAV sees, the LSTM over the visible targets (the kernel of
//! [`crate::fused_lstm`]) and the head, forward and backward, on slices.
//!
//! Why it exists: composed of burn ops ([`crate::hccl::Predictor::forward_composed`]), the
//! predictor is ~45 small operations (embeddings, cats, slices, scores, masks, softmax, ELU,
//! 384 tiny batched products `α · Wh`, the head) each with its allocation and autodiff node:
//! its training pass took 3.4–4.6 ms and its pass without autodiff 0.75–1.1 ms for ~57 and
//! ~19 MFLOP (`cargo run --release -p roundup-learn --example critic_cost`, docs/hccl.md
//! "Performance"), about 3 ms of every HCCL update above what its products need. Its inputs
//! are data (no gradient flows into them) and its output is one tensor, so the whole pass is
//! one backend operation with one differentiable parent: the parameters, flattened by a
//! differentiable `cat` ([`crate::hccl::Predictor`] builds it), whose backward hands each
//! parameter its slice. Tested against the composed pass (values and every parameter's
//! gradient); other backends keep the composed pass.
//!
//! Layout. `params` `[P]`, P = 10G² + 25G + 4, in this order ([`sizes`]): the UAV embedding
//! `W_u` `[4, G]`, `b_u` `[G]`; the target embedding `W_t` `[4, G]`, `b_t` `[G]`; the shared
//! map `W` `[G, G]`; the attention vectors `a_dst`, `a_src` `[G]`; the LSTM in
//! [`crate::hccl::MergedLstm`]'s layout, `W_x` `[G, 4G]`, `W_h` `[G, 4G]`, `b` `[4G]`; the head,
//! `H_1` `[G + 4, G]`, `c_1` `[G]`, `H_2` `[G, 4]`, `c_2` `[4]` (burn's `Linear` weights are
//! `[in, out]`). `uav` `[R, N, 5]`: each UAV node's 4 features and its mask (1 = self or in
//! range); `tar` `[R, K, 5]`: each target's `x^tar` and its mask (1 = visible). Output
//! `[R, K, 4]`: `(x^tar + Δ) · mask`.

use burn::backend::autodiff::checkpoint::{base::Checkpointer, strategy::CheckpointStrategy};
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::TensorMetadata;
use burn::backend::{backend_extension, Autodiff, Backend, Dispatch, Flex};
use burn::prelude::*;
use burn::tensor::TensorData;

use crate::fused::{exp, flat_flex, flex_f32, matmul, traced_output, wide_simd_dispatch};
use crate::fused_lstm;

/// The fused predictor pass as a backend operation.
#[backend_extension(Flex, Autodiff)]
pub trait PredictorBackend: Backend {
    /// Forward pass: `params` `[P]`, `uav` `[R, N, 5]`, `tar` `[R, K, 5]` → `[R, K, 4]`.
    fn predictor_pass(
        params: FloatTensor<Self>,
        uav: FloatTensor<Self>,
        tar: FloatTensor<Self>,
    ) -> FloatTensor<Self>;
    /// [`Self::predictor_pass`] keeping what the backward pass needs: the output (first
    /// `R·K·4` entries) followed by the activations, flattened.
    fn predictor_pass_traced(
        params: FloatTensor<Self>,
        uav: FloatTensor<Self>,
        tar: FloatTensor<Self>,
    ) -> FloatTensor<Self>;
    /// The parameters' gradient `[P]` for output gradient `grad` `[R, K, 4]` from the
    /// `trace` of [`Self::predictor_pass_traced`].
    fn predictor_pass_backward(
        trace: FloatTensor<Self>,
        params: FloatTensor<Self>,
        uav: FloatTensor<Self>,
        tar: FloatTensor<Self>,
        grad: FloatTensor<Self>,
    ) -> FloatTensor<Self>;
}

/// [`PredictorBackend::predictor_pass`] on tensors (differentiable in `params`; `uav` and
/// `tar` are data).
pub fn predictor_pass(params: Tensor<1>, uav: Tensor<3>, tar: Tensor<3>) -> Tensor<3> {
    Tensor::from_dispatch(<Dispatch as PredictorBackend>::predictor_pass(
        params.into_dispatch(),
        uav.detach().into_dispatch(),
        tar.detach().into_dispatch(),
    ))
}

/// Entries of the 14 parameter blocks for hidden size `g`, in the order of the module docs.
pub(crate) fn sizes(g: usize) -> [usize; 14] {
    [
        4 * g,
        g,
        4 * g,
        g,
        g * g,
        g,
        g,
        4 * g * g,
        4 * g * g,
        4 * g,
        (g + 4) * g,
        g,
        4 * g,
        4,
    ]
}

/// The hidden size G of a parameter vector of `len` entries (P = 10G² + 25G + 4).
fn hidden_of(len: usize) -> usize {
    let g = (((625.0 + 40.0 * (len as f64 - 4.0)).sqrt() - 25.0) / 20.0).round() as usize;
    assert_eq!(
        sizes(g).iter().sum::<usize>(),
        len,
        "predictor_pass: params must hold 10G² + 25G + 4 entries"
    );
    g
}

/// The parameter blocks by name.
struct Params<'a> {
    wu: &'a [f32],
    bu: &'a [f32],
    wt: &'a [f32],
    bt: &'a [f32],
    w: &'a [f32],
    a_dst: &'a [f32],
    a_src: &'a [f32],
    wx: &'a [f32],
    wh: &'a [f32],
    b: &'a [f32],
    h1: &'a [f32],
    c1: &'a [f32],
    h2: &'a [f32],
    c2: &'a [f32],
}

/// `buf` cut into consecutive blocks of the given lengths.
fn blocks<const B: usize>(mut buf: &mut [f32], lens: [usize; B]) -> [&mut [f32]; B] {
    lens.map(|len| {
        let (block, rest) = std::mem::take(&mut buf).split_at_mut(len);
        buf = rest;
        block
    })
}

impl<'a> Params<'a> {
    fn split(mut p: &'a [f32], g: usize) -> Self {
        let [wu, bu, wt, bt, w, a_dst, a_src, wx, wh, b, h1, c1, h2, c2] = sizes(g).map(|len| {
            let (block, rest) = p.split_at(len);
            p = rest;
            block
        });
        Self {
            wu,
            bu,
            wt,
            bt,
            w,
            a_dst,
            a_src,
            wx,
            wh,
            b,
            h1,
            c1,
            h2,
            c2,
        }
    }
}

/// Sizes: agent rows, UAV nodes, targets, hidden size.
#[derive(Clone, Copy, Debug)]
struct Dims {
    r: usize,
    n: usize,
    k: usize,
    g: usize,
}

impl Dims {
    /// Graph nodes per row: the UAVs, then the targets.
    fn m(&self) -> usize {
        self.n + self.k
    }
    fn lstm(&self) -> fused_lstm::Dims {
        fused_lstm::Dims {
            r: self.r,
            k: self.k,
            g: self.g,
        }
    }
    /// Lengths of the forward buffer's blocks: the output `[R, K, 4]`; the embeddings after
    /// ReLU `hu` `[R·N, G]`, `ht` `[R·K, G]`; their images under `W`, `whu`, `wht`; the
    /// attention weights `alpha` and scores before the leaky ReLU `pre` `[R, K, N+K]`; the
    /// attention output after ELU `hk` `[R·K, G]`; the LSTM's trace (its output first); the
    /// head's hidden layer after ReLU `a1` `[R·K, G]`.
    fn blocks(&self, keep: bool) -> [usize; 10] {
        let (rn, rk, g) = (self.r * self.n, self.r * self.k, self.g);
        [
            rk * 4,
            rn * g,
            rk * g,
            rn * g,
            rk * g,
            rk * self.m(),
            rk * self.m(),
            rk * g,
            fused_lstm::trace_len(self.lstm(), keep),
            rk * g,
        ]
    }
}

/// Graph node `j` of agent row `ri`: the UAVs first, then the targets, each by its row in
/// its own matrix (`[R·N, ·]` or `[R·K, ·]`).
enum Node {
    Uav(usize),
    Target(usize),
}

impl Node {
    fn of(ri: usize, j: usize, d: Dims) -> Self {
        if j < d.n {
            Node::Uav(ri * d.n + j)
        } else {
            Node::Target(ri * d.k + j - d.n)
        }
    }
}

/// The targets' visibility mask `[R·K]` (the last entry of each `tar` row).
fn target_mask(tar: &[f32]) -> Vec<f32> {
    tar.chunks_exact(5).map(|x| x[4]).collect()
}

/// Zeroes the gradient `dx` where the ReLU output `y` is not positive.
fn relu_backward(dx: &mut [f32], y: &[f32]) {
    for (v, &a) in dx.iter_mut().zip(y) {
        if a <= 0.0 {
            *v = 0.0;
        }
    }
}

/// Row `i` (length `g`) of a row-major matrix.
#[inline(always)]
fn row(v: &[f32], i: usize, g: usize) -> &[f32] {
    &v[i * g..(i + 1) * g]
}

/// `a · b` in eight partial sums (so that it vectorises; the kernel's own summation order).
#[inline(always)]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f32 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (x, y) in ca.zip(cb) {
        for l in 0..8 {
            acc[l] += x[l] * y[l];
        }
    }
    ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7])) + tail
}

/// `dst[i] = relu(dst[i] + bias[i % len])` over rows of `bias.len()`.
fn add_bias_relu(dst: &mut [f32], bias: &[f32]) {
    for r in dst.chunks_exact_mut(bias.len()) {
        for (v, b) in r.iter_mut().zip(bias) {
            *v = (*v + b).max(0.0);
        }
    }
}

/// The forward pass; `buf` is laid out as [`Dims::blocks`] says and fully overwritten.
fn forward(p: &[f32], uav: &[f32], tar: &[f32], d: Dims, buf: &mut [f32], keep: bool) {
    wide_simd_dispatch!(forward_portable(p, uav, tar, d, buf, keep): (&[f32], &[f32], &[f32], Dims, &mut [f32], bool))
}

#[inline(always)]
fn forward_portable(p: &[f32], uav: &[f32], tar: &[f32], d: Dims, buf: &mut [f32], keep: bool) {
    let (r, n, k, g, m) = (d.r, d.n, d.k, d.g, d.m());
    let (rn, rk) = (r * n, r * k);
    let w = Params::split(p, g);
    let [out, hu, ht, whu, wht, alpha, pre, hk, lstm, a1] = blocks(buf, d.blocks(keep));
    // Node embeddings (eq. 28) and their images under the shared map W.
    matmul(hu, g, false, uav, (5, 1), w.wu, (g, 1), (rn, 4, g));
    add_bias_relu(hu, w.bu);
    matmul(ht, g, false, tar, (5, 1), w.wt, (g, 1), (rk, 4, g));
    add_bias_relu(ht, w.bt);
    matmul(whu, g, false, hu, (g, 1), w.w, (g, 1), (rn, g, g));
    matmul(wht, g, false, ht, (g, 1), w.w, (g, 1), (rk, g, g));
    // Graph attention (eqs. 29–31): each target attends over the row's visible nodes.
    let node = |ri: usize, j: usize| -> &[f32] {
        match Node::of(ri, j, d) {
            Node::Uav(i) => row(whu, i, g),
            Node::Target(i) => row(wht, i, g),
        }
    };
    let visible = |ri: usize, j: usize| -> bool {
        match Node::of(ri, j, d) {
            Node::Uav(i) => uav[i * 5 + 4] > 0.5,
            Node::Target(i) => tar[i * 5 + 4] > 0.5,
        }
    };
    let mut src = vec![0.0f32; m];
    let mut hk_pre = vec![0.0f32; g];
    for ri in 0..r {
        for (j, s) in src.iter_mut().enumerate() {
            *s = dot(node(ri, j), w.a_src);
        }
        for t in 0..k {
            let rt = ri * k + t;
            let dst = dot(row(wht, rt, g), w.a_dst);
            let (al, pr) = (
                &mut alpha[rt * m..(rt + 1) * m],
                &mut pre[rt * m..(rt + 1) * m],
            );
            let mut max = f32::NEG_INFINITY;
            for j in 0..m {
                pr[j] = dst + src[j];
                if visible(ri, j) {
                    let e = if pr[j] > 0.0 { pr[j] } else { 0.2 * pr[j] };
                    al[j] = e;
                    max = max.max(e);
                }
            }
            // Self is always a candidate, so the sum is at least 1; hidden nodes weigh 0
            // exactly (as e^(−10⁹) does in the composed pass).
            let mut sum = 0.0;
            for (j, a) in al.iter_mut().enumerate() {
                *a = if visible(ri, j) { exp(*a - max) } else { 0.0 };
                sum += *a;
            }
            for a in al.iter_mut() {
                *a /= sum;
            }
            hk_pre.fill(0.0);
            for (j, &a) in al.iter().enumerate() {
                for (h, v) in hk_pre.iter_mut().zip(node(ri, j)) {
                    *h += a * v;
                }
            }
            for (o, &h) in hk[rt * g..(rt + 1) * g].iter_mut().zip(&hk_pre) {
                // Branch-free, so that it vectorises.
                let below = exp(h.min(0.0)) - 1.0;
                *o = if h > 0.0 { h } else { below };
            }
        }
    }
    // The LSTM over the targets (eq. 32): input projection in one GEMM, then the recurrence.
    let mut xproj = crate::fused::buffer_for_overwrite(rk * 4 * g);
    matmul(
        &mut xproj,
        4 * g,
        false,
        hk,
        (g, 1),
        w.wx,
        (4 * g, 1),
        (rk, g, 4 * g),
    );
    for xr in xproj.chunks_exact_mut(4 * g) {
        for (v, b) in xr.iter_mut().zip(w.b) {
            *v += b;
        }
    }
    let tmask = target_mask(tar);
    fused_lstm::forward(&xproj, &tmask, w.wh, d.lstm(), lstm, keep);
    let gj = &lstm[..rk * g];
    // The head (eq. 33) on [g_j, x^tar]: the two parts of H_1 as two products.
    matmul(a1, g, false, gj, (g, 1), &w.h1[..g * g], (g, 1), (rk, g, g));
    matmul(a1, g, true, tar, (5, 1), &w.h1[g * g..], (g, 1), (rk, 4, g));
    add_bias_relu(a1, w.c1);
    matmul(out, 4, false, a1, (g, 1), w.h2, (4, 1), (rk, g, 4));
    for (i, o) in out.chunks_exact_mut(4).enumerate() {
        let x = &tar[i * 5..i * 5 + 5];
        for c in 0..4 {
            o[c] = (x[c] + (o[c] + w.c2[c])) * x[4];
        }
    }
}

/// The backward pass through [`forward`] with `trace` its `keep` buffer: the parameters'
/// gradient in their layout.
fn backward(p: &[f32], uav: &[f32], tar: &[f32], d: Dims, trace: &[f32], grad: &[f32]) -> Vec<f32> {
    wide_simd_dispatch!(backward_portable(p, uav, tar, d, trace, grad):
        (&[f32], &[f32], &[f32], Dims, &[f32], &[f32]) -> Vec<f32>)
}

/// Graph node `j` of agent row `ri` (the UAVs `u` `[R·N, G]`, then the targets `t` `[R·K, G]`)
/// and its gradient row in `du` / `dt`.
fn node_and_grad<'a>(
    u: &'a [f32],
    du: &'a mut [f32],
    t: &'a [f32],
    dt: &'a mut [f32],
    ri: usize,
    j: usize,
    d: Dims,
) -> (&'a [f32], &'a mut [f32]) {
    let (at, v, dv) = match Node::of(ri, j, d) {
        Node::Uav(i) => (i, u, du),
        Node::Target(i) => (i, t, dt),
    };
    (row(v, at, d.g), &mut dv[at * d.g..(at + 1) * d.g])
}

/// `acc[c] += Σ_rows v[row, c]` over rows of `acc.len()`.
fn sum_rows(acc: &mut [f32], v: &[f32]) {
    for r in v.chunks_exact(acc.len()) {
        for (a, x) in acc.iter_mut().zip(r) {
            *a += x;
        }
    }
}

#[inline(always)]
fn backward_portable(
    p: &[f32],
    uav: &[f32],
    tar: &[f32],
    d: Dims,
    trace: &[f32],
    grad: &[f32],
) -> Vec<f32> {
    let (r, n, k, g, m) = (d.r, d.n, d.k, d.g, d.m());
    let (rn, rk) = (r * n, r * k);
    let w = Params::split(p, g);
    let mut offsets = [0usize; 11];
    for (i, len) in d.blocks(true).into_iter().enumerate() {
        offsets[i + 1] = offsets[i] + len;
    }
    let block = |i: usize| &trace[offsets[i]..offsets[i + 1]];
    let (hu, ht, whu, wht) = (block(1), block(2), block(3), block(4));
    let (alpha, pre, hk, lstm, a1) = (block(5), block(6), block(7), block(8), block(9));
    let gj = &lstm[..rk * g];
    let mut dp = vec![0.0f32; p.len()];
    let [dwu, dbu, dwt, dbt, dw, da_dst, da_src, dwx, dwh, db, dh1, dc1, dh2, dc2] =
        blocks(&mut dp, sizes(g));
    // The head: out = (x + a1·H_2 + c_2)·mask.
    let tmask = target_mask(tar);
    let ddelta: Vec<f32> = grad
        .iter()
        .enumerate()
        .map(|(i, &v)| v * tmask[i / 4])
        .collect();
    matmul(dh2, 4, false, a1, (1, g), &ddelta, (4, 1), (g, rk, 4));
    sum_rows(dc2, &ddelta);
    let mut dz1 = crate::fused::buffer_for_overwrite(rk * g);
    matmul(
        &mut dz1,
        g,
        false,
        &ddelta,
        (4, 1),
        w.h2,
        (1, 4),
        (rk, 4, g),
    );
    relu_backward(&mut dz1, a1);
    matmul(dh1, g, false, gj, (1, g), &dz1, (g, 1), (g, rk, g));
    matmul(
        &mut dh1[g * g..],
        g,
        false,
        tar,
        (1, 5),
        &dz1,
        (g, 1),
        (4, rk, g),
    );
    sum_rows(dc1, &dz1);
    let mut dgj = crate::fused::buffer_for_overwrite(rk * g);
    matmul(
        &mut dgj,
        g,
        false,
        &dz1,
        (g, 1),
        &w.h1[..g * g],
        (1, g),
        (rk, g, g),
    );
    // The LSTM, then its input projection.
    let (dxproj, dwh_l) = fused_lstm::backward(lstm, &tmask, w.wh, d.lstm(), &dgj);
    dwh.copy_from_slice(&dwh_l);
    matmul(
        dwx,
        4 * g,
        false,
        hk,
        (1, g),
        &dxproj,
        (4 * g, 1),
        (g, rk, 4 * g),
    );
    sum_rows(db, &dxproj);
    let mut dhk = crate::fused::buffer_for_overwrite(rk * g);
    matmul(
        &mut dhk,
        g,
        false,
        &dxproj,
        (4 * g, 1),
        w.wx,
        (1, 4 * g),
        (rk, 4 * g, g),
    );
    // Through the ELU: its derivative is 1 above 0, e^x = hk + 1 below.
    for (v, &h) in dhk.iter_mut().zip(hk) {
        if h <= 0.0 {
            *v *= h + 1.0;
        }
    }
    // The graph attention, row by row.
    let mut dwhu = vec![0.0f32; rn * g];
    let mut dwht = vec![0.0f32; rk * g];
    let mut dalpha = vec![0.0f32; m];
    let mut dsrc = vec![0.0f32; m];
    for ri in 0..r {
        dsrc.fill(0.0);
        for t in 0..k {
            let rt = ri * k + t;
            let dh = row(&dhk, rt, g);
            let (al, pr) = (&alpha[rt * m..(rt + 1) * m], &pre[rt * m..(rt + 1) * m]);
            for j in 0..m {
                let (wv, dwv) = node_and_grad(whu, &mut dwhu, wht, &mut dwht, ri, j, d);
                dalpha[j] = dot(dh, wv);
                for (a, &x) in dwv.iter_mut().zip(dh) {
                    *a += al[j] * x;
                }
            }
            // Softmax, then the leaky ReLU (hidden nodes have α = 0, so no gradient).
            let s: f32 = al.iter().zip(&dalpha).map(|(a, b)| a * b).sum();
            let mut ddst = 0.0;
            for j in 0..m {
                let de = al[j] * (dalpha[j] - s);
                let ds = if pr[j] > 0.0 { de } else { 0.2 * de };
                ddst += ds;
                dsrc[j] += ds;
            }
            for (a, &x) in da_dst.iter_mut().zip(row(wht, rt, g)) {
                *a += ddst * x;
            }
            for (a, &x) in dwht[rt * g..(rt + 1) * g].iter_mut().zip(w.a_dst) {
                *a += ddst * x;
            }
        }
        for (j, &ds) in dsrc.iter().enumerate() {
            let (wv, dwv) = node_and_grad(whu, &mut dwhu, wht, &mut dwht, ri, j, d);
            for (a, &x) in da_src.iter_mut().zip(wv) {
                *a += ds * x;
            }
            for (a, &x) in dwv.iter_mut().zip(w.a_src) {
                *a += ds * x;
            }
        }
    }
    // The shared map W and the embeddings.
    matmul(dw, g, false, hu, (1, g), &dwhu, (g, 1), (g, rn, g));
    matmul(dw, g, true, ht, (1, g), &dwht, (g, 1), (g, rk, g));
    for (dx, h, x, dwe, dbe, rows) in [
        (&dwhu, hu, uav, dwu, dbu, rn),
        (&dwht, ht, tar, dwt, dbt, rk),
    ] {
        let mut dpre = crate::fused::buffer_for_overwrite(rows * g);
        matmul(&mut dpre, g, false, dx, (g, 1), w.w, (1, g), (rows, g, g));
        relu_backward(&mut dpre, h);
        matmul(dwe, g, false, x, (1, 5), &dpre, (g, 1), (4, rows, g));
        sum_rows(dbe, &dpre);
    }
    dp
}

fn dims_of(params: &[usize], uav: &[usize], tar: &[usize]) -> Dims {
    assert_eq!(params.len(), 1, "predictor_pass: params must be [P]");
    assert!(
        uav.len() == 3 && uav[2] == 5,
        "predictor_pass: uav must be [R, N, 5]"
    );
    assert!(
        tar.len() == 3 && tar[2] == 5 && tar[0] == uav[0],
        "predictor_pass: tar must be [R, K, 5]"
    );
    Dims {
        r: uav[0],
        n: uav[1],
        k: tar[1],
        g: hidden_of(params[0]),
    }
}

fn traced_forward(
    params: &FlexTensor,
    uav: &FlexTensor,
    tar: &FlexTensor,
    keep: bool,
) -> (Dims, Vec<f32>) {
    let (pv, pd) = flex_f32(params);
    let (uv, ud) = flex_f32(uav);
    let (tv, td) = flex_f32(tar);
    let d = dims_of(&pd, &ud, &td);
    let len = d.blocks(keep).iter().sum();
    let mut buf = crate::fused::buffer_for_overwrite(len);
    forward(&pv, &uv, &tv, d, &mut buf, keep);
    (d, buf)
}

impl PredictorBackend for Flex {
    fn predictor_pass(
        params: FloatTensor<Self>,
        uav: FloatTensor<Self>,
        tar: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let (d, mut buf) = traced_forward(&params, &uav, &tar, false);
        buf.truncate(d.r * d.k * 4);
        FlexTensor::from_data(TensorData::new(buf, [d.r, d.k, 4]))
    }

    fn predictor_pass_traced(
        params: FloatTensor<Self>,
        uav: FloatTensor<Self>,
        tar: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let (_, buf) = traced_forward(&params, &uav, &tar, true);
        flat_flex(buf)
    }

    fn predictor_pass_backward(
        trace: FloatTensor<Self>,
        params: FloatTensor<Self>,
        uav: FloatTensor<Self>,
        tar: FloatTensor<Self>,
        grad: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let (trv, _) = flex_f32(&trace);
        let (pv, pd) = flex_f32(&params);
        let (uv, ud) = flex_f32(&uav);
        let (tv, td) = flex_f32(&tar);
        let (gv, _) = flex_f32(&grad);
        let d = dims_of(&pd, &ud, &td);
        let dp = backward(&pv, &uv, &tv, d, &trv, &gv);
        flat_flex(dp)
    }
}

#[derive(Debug)]
struct PassBackward;

impl<B: Backend + PredictorBackend> Backward<B, 1> for PassBackward {
    /// The trace, the parameters and the two inputs.
    type State = (
        FloatTensor<B>,
        FloatTensor<B>,
        FloatTensor<B>,
        FloatTensor<B>,
    );

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let (trace, params, uav, tar) = ops.state;
        let grad = grads.consume::<B>(&ops.node);
        let [parent] = ops.parents;
        if let Some(node) = parent {
            let dp = B::predictor_pass_backward(trace, params, uav, tar, grad);
            grads.register::<B>(node.id, dp);
        }
    }
}

impl<B: Backend + PredictorBackend, C: CheckpointStrategy> PredictorBackend for Autodiff<B, C> {
    fn predictor_pass(
        params: FloatTensor<Self>,
        uav: FloatTensor<Self>,
        tar: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let (pp, up, tp) = (
            params.primitive().clone(),
            uav.primitive().clone(),
            tar.primitive().clone(),
        );
        match PassBackward
            .prepare::<C>([params.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let [r, k, _] = tp.shape().dims::<3>();
                let out_shape = burn::tensor::Shape::new([r, k, 4]);
                let trace = B::predictor_pass_traced(pp.clone(), up.clone(), tp.clone());
                let out = traced_output::<B>(trace.clone(), out_shape);
                prep.finish((trace, pp, up, tp), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::predictor_pass(pp, up, tp)),
        }
    }

    fn predictor_pass_traced(
        _params: FloatTensor<Self>,
        _uav: FloatTensor<Self>,
        _tar: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        unreachable!("the traced kernel runs on the inner backend")
    }

    fn predictor_pass_backward(
        _trace: FloatTensor<Self>,
        _params: FloatTensor<Self>,
        _uav: FloatTensor<Self>,
        _tar: FloatTensor<Self>,
        _grad: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        unreachable!("the backward kernel runs on the inner backend")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The pass without a backward must give the traced pass's output bit for bit, and the
    /// AVX2 build the portable build's numbers (forward and backward) bit for bit.
    #[test]
    fn untraced_and_wide_simd_passes_give_the_portable_traced_numbers_bit_for_bit() {
        for k in [2usize, 3] {
            let d = Dims {
                r: 5,
                n: 3,
                k,
                g: 8,
            };
            let mut v = 0.37f32;
            let mut next = move || {
                v = (v * 7.13 + 0.61).fract();
                2.0 * v - 1.0
            };
            let p: Vec<f32> = (0..sizes(d.g).iter().sum()).map(|_| 0.5 * next()).collect();
            let node = |rows: usize, next: &mut dyn FnMut() -> f32| -> Vec<f32> {
                (0..rows * 5)
                    .map(|i| {
                        if i % 5 == 4 {
                            // Self (node 0 of each UAV row) always seen; the rest by turns.
                            (i % 15 == 4 || (i / 5) % 3 != 1) as u8 as f32
                        } else {
                            next()
                        }
                    })
                    .collect()
            };
            let uav = node(d.r * d.n, &mut next);
            let tar = node(d.r * d.k, &mut next);
            let grad: Vec<f32> = (0..d.r * d.k * 4).map(|_| next()).collect();
            let mut traced = vec![0.0; d.blocks(true).iter().sum()];
            forward_portable(&p, &uav, &tar, d, &mut traced, true);
            let mut wide = vec![f32::NAN; traced.len()];
            forward(&p, &uav, &tar, d, &mut wide, true);
            let mut plain = vec![f32::NAN; d.blocks(false).iter().sum()];
            forward(&p, &uav, &tar, d, &mut plain, false);
            let out = d.r * d.k * 4;
            assert!(traced == wide, "k = {k}: wide forward");
            assert!(traced[..out] == plain[..out], "k = {k}: untraced forward");
            assert!(traced[..out].iter().any(|&v| v != 0.0));
            let a = backward(&p, &uav, &tar, d, &traced, &grad);
            let b = backward_portable(&p, &uav, &tar, d, &traced, &grad);
            assert!(a == b, "k = {k}: wide backward");
            assert!(a.iter().any(|&v| v != 0.0));
        }
    }
}
