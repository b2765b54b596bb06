//! A fused kernel for HCCL's centralised critic w (eqs. 16–20): the state–action embedding
//! (two layers, the first formed block by block), the group layer of the global cognition
//! z^G, its mean and clipped log σ, the sampled cognition C^G and the Q head, forward and
//! backward, on slices.
//!
//! Why it exists: composed of burn ops ([`crate::hccl::HcclCritic::forward_composed`]), the
//! critic is ~40 small operations (weight slices, broadcast adds, ReLUs, the group products,
//! masks, cats), each with its allocation and autodiff node, three passes an update (TD, PG,
//! target). `cargo run --release -p roundup-learn --example critic_cost` gives each pass
//! beside its matrix products alone (docs/hccl.md, "Performance"). The inputs other than the
//! joint action are data, so the pass is one backend operation with two differentiable
//! parents: the parameters, flattened by a differentiable `cat`
//! ([`crate::hccl::HcclCritic`] builds it), and the joint action (the PG pass's gradient into
//! the actor). Tested against the composed pass (values, every parameter's gradient and the
//! joint action's); other backends keep the composed pass.
//!
//! Layout. `params` `[P]`, burn's `Linear` weights `[in, out]`, in this order ([`sizes`]):
//! `W_1` `[sd + aN + N, hc]`, `b_1`; `W_2` `[hc, hc]`, `b_2`; `W_c` `[N·od + aN + 2N, h]`,
//! `b_c`; `W_μ` `[h, c]`, `b_μ`; `W_σ` `[h, c]`, `b_σ`; `H_1` `[hc + c, h]`, `d_1`; `H_2`
//! `[h, 1]`, `d_2`. Inputs: `joint` `[B·N, aN]` (the joint action row i is judged on),
//! `state` `[B, sd]`, `obs` `[B, N, od]`, `groups` `[B, N, N]`, `eps` `[B·N, c]` (zeros: C^G =
//! μ). Output `[B·N, 1 + 3c]`: `[Q | μ | log σ | C^G]`.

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
    buffer_for_overwrite, flat_flex, flex_f32, matmul, traced_output, wide_simd_dispatch,
};

/// The fused critic pass as a backend operation. `widths` are `[hc, h, c]`: the embedding's
/// width, the cognition's hidden layer and the cognition.
#[backend_extension(Flex, Autodiff)]
pub trait CriticBackend: Backend {
    /// Forward pass → `[B·N, 1 + 3c]`.
    #[allow(clippy::too_many_arguments)]
    fn critic_pass(
        params: FloatTensor<Self>,
        joint: FloatTensor<Self>,
        state: FloatTensor<Self>,
        obs: FloatTensor<Self>,
        groups: FloatTensor<Self>,
        eps: FloatTensor<Self>,
        hc: usize,
        h: usize,
        c: usize,
    ) -> FloatTensor<Self>;
    /// [`Self::critic_pass`] keeping what the backward pass needs: the output (first
    /// `B·N·(1 + 3c)` entries) followed by the activations, flattened.
    #[allow(clippy::too_many_arguments)]
    fn critic_pass_traced(
        params: FloatTensor<Self>,
        joint: FloatTensor<Self>,
        state: FloatTensor<Self>,
        obs: FloatTensor<Self>,
        groups: FloatTensor<Self>,
        eps: FloatTensor<Self>,
        hc: usize,
        h: usize,
        c: usize,
    ) -> FloatTensor<Self>;
    /// The gradients for output gradient `grad` `[B·N, 1 + 3c]` from the `trace` of
    /// [`Self::critic_pass_traced`], flattened and packed: the parameters' `[P]` if
    /// `want_params`, then the joint action's `[B·N·aN]` if `want_joint`.
    #[allow(clippy::too_many_arguments)]
    fn critic_pass_backward(
        trace: FloatTensor<Self>,
        params: FloatTensor<Self>,
        joint: FloatTensor<Self>,
        state: FloatTensor<Self>,
        obs: FloatTensor<Self>,
        groups: FloatTensor<Self>,
        eps: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        hc: usize,
        h: usize,
        c: usize,
        want_params: bool,
        want_joint: bool,
    ) -> FloatTensor<Self>;
}

/// [`CriticBackend::critic_pass`] on tensors (differentiable in `params` and `joint`; the
/// rest is data). `widths` `[hc, h, c]`.
pub fn critic_pass(
    params: Tensor<1>,
    joint: Tensor<2>,
    state: Tensor<2>,
    obs: Tensor<3>,
    groups: Tensor<3>,
    eps: Tensor<2>,
    [hc, h, c]: [usize; 3],
) -> Tensor<2> {
    Tensor::from_dispatch(<Dispatch as CriticBackend>::critic_pass(
        params.into_dispatch(),
        joint.into_dispatch(),
        state.detach().into_dispatch(),
        obs.detach().into_dispatch(),
        groups.detach().into_dispatch(),
        eps.detach().into_dispatch(),
        hc,
        h,
        c,
    ))
}

/// Sizes: samples, agents, state, observation, actions per agent, and the widths.
#[derive(Clone, Copy, Debug)]
struct Dims {
    b: usize,
    n: usize,
    sd: usize,
    od: usize,
    a: usize,
    hc: usize,
    h: usize,
    c: usize,
}

impl Dims {
    fn rows(&self) -> usize {
        self.b * self.n
    }
    /// Entries of a joint action row, aN.
    fn an(&self) -> usize {
        self.a * self.n
    }
    /// Entries of an output row, `1 + 3c`.
    fn out(&self) -> usize {
        1 + 3 * self.c
    }
    /// Entries of the trace blocks, in [`Trace`]'s order.
    fn blocks(&self) -> [usize; 9] {
        let (r, an) = (self.rows(), self.an());
        [
            r * self.out(),
            r * self.hc,
            r * self.hc,
            self.b * self.n * self.h,
            r * (an + self.n),
            r * self.h,
            r * self.c,
            r * (self.hc + self.c),
            r * self.h,
        ]
    }
}

/// Entries of the 14 parameter blocks, in the order of the module docs.
fn sizes(d: Dims) -> [usize; 14] {
    let (an, n) = (d.an(), d.n);
    [
        (d.sd + an + n) * d.hc,
        d.hc,
        d.hc * d.hc,
        d.hc,
        (n * d.od + an + 2 * n) * d.h,
        d.h,
        d.h * d.c,
        d.c,
        d.h * d.c,
        d.c,
        (d.hc + d.c) * d.h,
        d.h,
        d.h,
        1,
    ]
}

/// Splits `v` into blocks of the given lengths.
fn split<'a, const K: usize>(mut v: &'a [f32], lens: [usize; K]) -> [&'a [f32]; K] {
    lens.map(|len| {
        let (head, rest) = v.split_at(len);
        v = rest;
        head
    })
}

/// [`split`] for a mutable slice.
fn split_mut<'a, const K: usize>(mut v: &'a mut [f32], lens: [usize; K]) -> [&'a mut [f32]; K] {
    lens.map(|len| {
        let (head, rest) = std::mem::take(&mut v).split_at_mut(len);
        v = rest;
        head
    })
}

/// The inputs, as slices.
struct Inputs<'a> {
    joint: &'a [f32],
    state: &'a [f32],
    obs: &'a [f32],
    groups: &'a [f32],
    eps: &'a [f32],
}

/// `v[row] += bias` for every row of `v` `[rows, bias.len()]`, then ReLU if `relu`.
#[inline(always)]
fn add_bias(v: &mut [f32], bias: &[f32], relu: bool) {
    for row in v.chunks_exact_mut(bias.len()) {
        for (x, &b) in row.iter_mut().zip(bias) {
            let y = *x + b;
            *x = if relu { y.max(0.0) } else { y };
        }
    }
}

/// `g[i] = 0` where the ReLU's output `y[i]` is not positive (a select, so that it vectorises).
#[inline(always)]
fn relu_backward(g: &mut [f32], y: &[f32]) {
    for (gi, &yi) in g.iter_mut().zip(y) {
        *gi = if yi > 0.0 { *gi } else { 0.0 };
    }
}

/// `out[k] = Σ_rows v[row][k]` for `v` `[rows, out.len()]`.
#[inline(always)]
fn sum_rows(out: &mut [f32], v: &[f32]) {
    out.fill(0.0);
    for row in v.chunks_exact(out.len()) {
        for (o, &x) in out.iter_mut().zip(row) {
            *o += x;
        }
    }
}

/// The forward pass; `buf` is laid out as [`Dims::blocks`] and fully overwritten.
fn forward(p: &[f32], x: &Inputs, d: Dims, buf: &mut [f32]) {
    wide_simd_dispatch!(forward_portable(p, x, d, buf): (&[f32], &Inputs, Dims, &mut [f32]))
}

/// The body of [`forward`], inlined into each of its instruction-set variants.
#[inline(always)]
fn forward_portable(p: &[f32], x: &Inputs, d: Dims, buf: &mut [f32]) {
    let (b, n, r, an) = (d.b, d.n, d.rows(), d.an());
    let (hc, h, c, od, sd, o) = (d.hc, d.h, d.c, d.od, d.sd, d.out());
    let [w1, b1, w2, b2, wc, bc, wmu, bmu, wls, bls, hq1, dq1, hq2, dq2] = split(p, sizes(d));
    let [out, e1, e, proj, ag, z, lsr, xq, qh] = split_mut(buf, d.blocks());
    // Layer 1 on [s; A_i; id_i] = s·W_s (once per sample) + A_i·W_A + (W_id[i] + b_1).
    let mut s1 = buffer_for_overwrite(b * hc);
    matmul(
        &mut s1,
        hc,
        false,
        x.state,
        (sd, 1),
        w1,
        (hc, 1),
        (b, sd, hc),
    );
    matmul(
        e1,
        hc,
        false,
        x.joint,
        (an, 1),
        &w1[sd * hc..],
        (hc, 1),
        (r, an, hc),
    );
    for row in 0..r {
        let (bi, i) = (row / n, row % n);
        let id = &w1[(sd + an + i) * hc..(sd + an + i + 1) * hc];
        let s = &s1[bi * hc..(bi + 1) * hc];
        for (((v, &sv), &iv), &bv) in e1[row * hc..(row + 1) * hc]
            .iter_mut()
            .zip(s)
            .zip(id)
            .zip(b1)
        {
            *v = ((sv + *v) + (iv + bv)).max(0.0);
        }
    }
    matmul(e, hc, false, e1, (hc, 1), w2, (hc, 1), (r, hc, hc));
    add_bias(e, b2, true);
    // z^G = ReLU(Σ_j g_ij (o_j·W_o[j]) + [g_ij a_j …, g_i·]·W_ag + (W_id[i] + b_c)).
    for j in 0..n {
        matmul(
            &mut proj[j * h..],
            n * h,
            false,
            &x.obs[j * od..],
            (n * od, 1),
            &wc[j * od * h..],
            (h, 1),
            (b, od, h),
        );
    }
    let agw = an + n;
    for row in 0..r {
        let gi = &x.groups[row * n..(row + 1) * n];
        let dst = &mut ag[row * agw..(row + 1) * agw];
        for (j, &g) in gi.iter().enumerate() {
            for k in 0..d.a {
                dst[j * d.a + k] = x.joint[row * an + j * d.a + k] * g;
            }
            dst[an + j] = g;
        }
    }
    matmul(
        z,
        h,
        false,
        ag,
        (agw, 1),
        &wc[n * od * h..],
        (h, 1),
        (r, agw, h),
    );
    let mut from_obs = vec![0.0f32; h];
    for row in 0..r {
        let (bi, i) = (row / n, row % n);
        let gi = &x.groups[row * n..(row + 1) * n];
        let id = &wc[(n * od + agw + i) * h..(n * od + agw + i + 1) * h];
        from_obs.fill(0.0);
        for (j, &g) in gi.iter().enumerate() {
            let pj = &proj[(bi * n + j) * h..(bi * n + j + 1) * h];
            for (f, &pv) in from_obs.iter_mut().zip(pj) {
                *f += g * pv;
            }
        }
        let zr = &mut z[row * h..(row + 1) * h];
        for (((v, &f), &iv), &bv) in zr.iter_mut().zip(&from_obs).zip(id).zip(bc) {
            *v = ((f + *v) + (iv + bv)).max(0.0);
        }
    }
    // μ, log σ (clipped to [−5, 2]) and C^G = μ + σ·ε, into the output's columns.
    matmul(&mut out[1..], o, false, z, (h, 1), wmu, (c, 1), (r, h, c));
    matmul(lsr, c, false, z, (h, 1), wls, (c, 1), (r, h, c));
    add_bias(lsr, bls, false);
    for row in 0..r {
        let orow = &mut out[row * o..(row + 1) * o];
        for k in 0..c {
            let mu = orow[1 + k] + bmu[k];
            let ls = lsr[row * c + k].clamp(-5.0, 2.0);
            orow[1 + k] = mu;
            orow[1 + c + k] = ls;
            orow[1 + 2 * c + k] = mu + ls.exp() * x.eps[row * c + k];
        }
        xq[row * (hc + c)..row * (hc + c) + hc].copy_from_slice(&e[row * hc..(row + 1) * hc]);
        xq[row * (hc + c) + hc..(row + 1) * (hc + c)].copy_from_slice(&orow[1 + 2 * c..]);
    }
    // The Q head.
    matmul(qh, h, false, xq, (hc + c, 1), hq1, (h, 1), (r, hc + c, h));
    add_bias(qh, dq1, true);
    for row in 0..r {
        let q: f32 = qh[row * h..(row + 1) * h]
            .iter()
            .zip(hq2)
            .map(|(&a, &w)| a * w)
            .sum();
        out[row * o] = q + dq2[0];
    }
}

/// The backward pass through [`forward`], whose buffer `tr` holds: `(d params, d joint)`,
/// each empty unless wanted.
fn backward(
    p: &[f32],
    x: &Inputs,
    d: Dims,
    tr: &[f32],
    grad: &[f32],
    want_params: bool,
    want_joint: bool,
) -> (Vec<f32>, Vec<f32>) {
    wide_simd_dispatch!(backward_portable(p, x, d, tr, grad, want_params, want_joint):
        (&[f32], &Inputs, Dims, &[f32], &[f32], bool, bool) -> (Vec<f32>, Vec<f32>))
}

/// The body of [`backward`], inlined into each of its instruction-set variants.
#[inline(always)]
fn backward_portable(
    p: &[f32],
    x: &Inputs,
    d: Dims,
    tr: &[f32],
    grad: &[f32],
    want_params: bool,
    want_joint: bool,
) -> (Vec<f32>, Vec<f32>) {
    let (b, n, r, an) = (d.b, d.n, d.rows(), d.an());
    let (hc, h, c, od, sd, o) = (d.hc, d.h, d.c, d.od, d.sd, d.out());
    let agw = an + n;
    let [w1, _, w2, _, wc, _, wmu, _, wls, _, hq1, _, hq2, _] = split(p, sizes(d));
    let [out, e1, e, _, ag, z, lsr, xq, qh] = split(tr, d.blocks());
    let mut dp = if want_params {
        vec![0.0f32; sizes(d).iter().sum()]
    } else {
        vec![]
    };
    // The Q head.
    let mut dqh = buffer_for_overwrite(r * h);
    for row in 0..r {
        let dq = grad[row * o];
        let rows = dqh[row * h..(row + 1) * h]
            .iter_mut()
            .zip(&qh[row * h..(row + 1) * h]);
        for ((g, &y), &w) in rows.zip(hq2) {
            *g = if y > 0.0 { dq * w } else { 0.0 };
        }
    }
    let mut dxq = buffer_for_overwrite(r * (hc + c));
    matmul(
        &mut dxq,
        hc + c,
        false,
        &dqh,
        (h, 1),
        hq1,
        (1, h),
        (r, h, hc + c),
    );
    // C^G, μ, log σ.
    let mut dmu = buffer_for_overwrite(r * c);
    let mut dlsr = buffer_for_overwrite(r * c);
    for row in 0..r {
        let g = &grad[row * o..(row + 1) * o];
        let orow = &out[row * o..(row + 1) * o];
        for k in 0..c {
            let dcog = dxq[row * (hc + c) + hc + k] + g[1 + 2 * c + k];
            dmu[row * c + k] = g[1 + k] + dcog;
            let ls = orow[1 + c + k];
            let dls = g[1 + c + k] + dcog * x.eps[row * c + k] * ls.exp();
            let raw = lsr[row * c + k];
            dlsr[row * c + k] = if (-5.0..=2.0).contains(&raw) {
                dls
            } else {
                0.0
            };
        }
    }
    let mut dz = buffer_for_overwrite(r * h);
    matmul(&mut dz, h, false, &dmu, (c, 1), wmu, (1, c), (r, c, h));
    matmul(&mut dz, h, true, &dlsr, (c, 1), wls, (1, c), (r, c, h));
    relu_backward(&mut dz, z);
    // The embedding e: through layer 2 and layer 1.
    let mut de2 = buffer_for_overwrite(r * hc);
    for row in 0..r {
        de2[row * hc..(row + 1) * hc].copy_from_slice(&dxq[row * (hc + c)..row * (hc + c) + hc]);
    }
    relu_backward(&mut de2, e);
    let mut de1 = buffer_for_overwrite(r * hc);
    matmul(&mut de1, hc, false, &de2, (hc, 1), w2, (1, hc), (r, hc, hc));
    relu_backward(&mut de1, e1);
    let mut dj = vec![];
    if want_joint {
        // Through layer 1's joint block, then through the group layer's [g a] block.
        dj = buffer_for_overwrite(r * an);
        matmul(
            &mut dj,
            an,
            false,
            &de1,
            (hc, 1),
            &w1[sd * hc..],
            (1, hc),
            (r, hc, an),
        );
        let mut dag = buffer_for_overwrite(r * agw);
        matmul(
            &mut dag,
            agw,
            false,
            &dz,
            (h, 1),
            &wc[n * od * h..],
            (1, h),
            (r, h, agw),
        );
        for row in 0..r {
            let gi = &x.groups[row * n..(row + 1) * n];
            for (j, &g) in gi.iter().enumerate() {
                for k in 0..d.a {
                    dj[row * an + j * d.a + k] += dag[row * agw + j * d.a + k] * g;
                }
            }
        }
    }
    if want_params {
        let [dw1, db1, dw2, db2, dwc, dbc, dwmu, dbmu, dwls, dbls, dhq1, ddq1, dhq2, ddq2] =
            split_mut(&mut dp, sizes(d));
        // Q head.
        for row in 0..r {
            let dq = grad[row * o];
            for (a, &v) in dhq2.iter_mut().zip(&qh[row * h..(row + 1) * h]) {
                *a += v * dq;
            }
            ddq2[0] += dq;
        }
        matmul(
            dhq1,
            h,
            false,
            xq,
            (1, hc + c),
            &dqh,
            (h, 1),
            (hc + c, r, h),
        );
        sum_rows(ddq1, &dqh);
        // μ and log σ.
        matmul(dwmu, c, false, z, (1, h), &dmu, (c, 1), (h, r, c));
        sum_rows(dbmu, &dmu);
        matmul(dwls, c, false, z, (1, h), &dlsr, (c, 1), (h, r, c));
        sum_rows(dbls, &dlsr);
        // The group layer: W_o[j] from the projections' gradient Σ_i g_ij dz_i, W_ag, W_id.
        let mut dproj = vec![0.0f32; b * n * h];
        for row in 0..r {
            let bi = row / n;
            let gi = &x.groups[row * n..(row + 1) * n];
            for (j, &g) in gi.iter().enumerate() {
                if g != 0.0 {
                    let dst = &mut dproj[(bi * n + j) * h..(bi * n + j + 1) * h];
                    for (a, &v) in dst.iter_mut().zip(&dz[row * h..(row + 1) * h]) {
                        *a += g * v;
                    }
                }
            }
        }
        for j in 0..n {
            matmul(
                &mut dwc[j * od * h..],
                h,
                false,
                &x.obs[j * od..],
                (1, n * od),
                &dproj[j * h..],
                (n * h, 1),
                (od, b, h),
            );
        }
        matmul(
            &mut dwc[n * od * h..],
            h,
            false,
            ag,
            (1, agw),
            &dz,
            (h, 1),
            (agw, r, h),
        );
        per_agent_sums(&mut dwc[(n * od + agw) * h..], &dz, n, h);
        sum_rows(dbc, &dz);
        // Layers 2 and 1.
        matmul(dw2, hc, false, e1, (1, hc), &de2, (hc, 1), (hc, r, hc));
        sum_rows(db2, &de2);
        let mut ds1 = vec![0.0f32; b * hc];
        for row in 0..r {
            let bi = row / n;
            for (a, &v) in ds1[bi * hc..(bi + 1) * hc]
                .iter_mut()
                .zip(&de1[row * hc..(row + 1) * hc])
            {
                *a += v;
            }
        }
        matmul(dw1, hc, false, x.state, (1, sd), &ds1, (hc, 1), (sd, b, hc));
        matmul(
            &mut dw1[sd * hc..],
            hc,
            false,
            x.joint,
            (1, an),
            &de1,
            (hc, 1),
            (an, r, hc),
        );
        per_agent_sums(&mut dw1[(sd + an) * hc..], &de1, n, hc);
        sum_rows(db1, &de1);
    }
    (dp, dj)
}

/// `out[i] = Σ_b v[b·n + i]` for each agent i: the gradient of a per-agent row `[n, w]`.
#[inline(always)]
fn per_agent_sums(out: &mut [f32], v: &[f32], n: usize, w: usize) {
    out[..n * w].fill(0.0);
    for (row, vr) in v.chunks_exact(w).enumerate() {
        let i = row % n;
        for (a, &x) in out[i * w..(i + 1) * w].iter_mut().zip(vr) {
            *a += x;
        }
    }
}

fn dims_of(
    params: &[usize],
    joint: &[usize],
    state: &[usize],
    obs: &[usize],
    widths: [usize; 3],
) -> Dims {
    assert!(obs.len() == 3, "critic_pass: obs must be [B, N, od]");
    let (b, n, od) = (obs[0], obs[1], obs[2]);
    assert!(
        state.len() == 2 && state[0] == b,
        "critic_pass: state must be [B, sd]"
    );
    assert!(
        joint.len() == 2 && joint[0] == b * n && joint[1] % n == 0,
        "critic_pass: joint must be [B·N, aN]"
    );
    let [hc, h, c] = widths;
    let d = Dims {
        b,
        n,
        sd: state[1],
        od,
        a: joint[1] / n,
        hc,
        h,
        c,
    };
    assert_eq!(
        params,
        [sizes(d).iter().sum::<usize>()],
        "critic_pass: params of the wrong size for {d:?}"
    );
    d
}

/// Runs [`forward`] on flex tensors: the sizes and the whole trace buffer.
#[allow(clippy::too_many_arguments)]
fn traced_forward(
    params: &FlexTensor,
    joint: &FlexTensor,
    state: &FlexTensor,
    obs: &FlexTensor,
    groups: &FlexTensor,
    eps: &FlexTensor,
    widths: [usize; 3],
) -> (Dims, Vec<f32>) {
    let (pv, pd) = flex_f32(params);
    let (jv, jd) = flex_f32(joint);
    let (sv, sdims) = flex_f32(state);
    let (ov, odims) = flex_f32(obs);
    let (gv, _) = flex_f32(groups);
    let (ev, _) = flex_f32(eps);
    let d = dims_of(&pd, &jd, &sdims, &odims, widths);
    let x = Inputs {
        joint: &jv,
        state: &sv,
        obs: &ov,
        groups: &gv,
        eps: &ev,
    };
    let mut buf = buffer_for_overwrite(d.blocks().iter().sum());
    forward(&pv, &x, d, &mut buf);
    (d, buf)
}

impl CriticBackend for Flex {
    fn critic_pass(
        params: FloatTensor<Self>,
        joint: FloatTensor<Self>,
        state: FloatTensor<Self>,
        obs: FloatTensor<Self>,
        groups: FloatTensor<Self>,
        eps: FloatTensor<Self>,
        hc: usize,
        h: usize,
        c: usize,
    ) -> FloatTensor<Self> {
        let (d, mut buf) = traced_forward(&params, &joint, &state, &obs, &groups, &eps, [hc, h, c]);
        buf.truncate(d.rows() * d.out());
        FlexTensor::from_data(TensorData::new(buf, [d.rows(), d.out()]))
    }

    fn critic_pass_traced(
        params: FloatTensor<Self>,
        joint: FloatTensor<Self>,
        state: FloatTensor<Self>,
        obs: FloatTensor<Self>,
        groups: FloatTensor<Self>,
        eps: FloatTensor<Self>,
        hc: usize,
        h: usize,
        c: usize,
    ) -> FloatTensor<Self> {
        let (_, buf) = traced_forward(&params, &joint, &state, &obs, &groups, &eps, [hc, h, c]);
        flat_flex(buf)
    }

    fn critic_pass_backward(
        trace: FloatTensor<Self>,
        params: FloatTensor<Self>,
        joint: FloatTensor<Self>,
        state: FloatTensor<Self>,
        obs: FloatTensor<Self>,
        groups: FloatTensor<Self>,
        eps: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        hc: usize,
        h: usize,
        c: usize,
        want_params: bool,
        want_joint: bool,
    ) -> FloatTensor<Self> {
        let (tv, _) = flex_f32(&trace);
        let (pv, pd) = flex_f32(&params);
        let (jv, jd) = flex_f32(&joint);
        let (sv, sdims) = flex_f32(&state);
        let (ov, odims) = flex_f32(&obs);
        let (gv, _) = flex_f32(&groups);
        let (ev, _) = flex_f32(&eps);
        let (grv, _) = flex_f32(&grad);
        let d = dims_of(&pd, &jd, &sdims, &odims, [hc, h, c]);
        let x = Inputs {
            joint: &jv,
            state: &sv,
            obs: &ov,
            groups: &gv,
            eps: &ev,
        };
        let (mut dp, dj) = backward(&pv, &x, d, &tv, &grv, want_params, want_joint);
        dp.extend(dj);
        flat_flex(dp)
    }
}

#[derive(Debug)]
struct PassBackward {
    widths: [usize; 3],
}

impl<B: Backend + CriticBackend> Backward<B, 2> for PassBackward {
    /// The trace, the parameters, the joint action and the four data inputs.
    type State = [FloatTensor<B>; 7];

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [trace, params, joint, state, obs, groups, eps] = ops.state;
        let (p_shape, j_shape) = (params.shape(), joint.shape());
        let grad = grads.consume::<B>(&ops.node);
        let [pp, pj] = ops.parents.map(|p| p.map(|node| node.id));
        let [hc, h, c] = self.widths;
        let packed = B::critic_pass_backward(
            trace,
            params,
            joint,
            state,
            obs,
            groups,
            eps,
            grad,
            hc,
            h,
            c,
            pp.is_some(),
            pj.is_some(),
        );
        let np = if pp.is_some() {
            p_shape.num_elements()
        } else {
            0
        };
        if let Some(id) = pp {
            let dp = B::float_slice(packed.clone(), &[burn::tensor::Slice::from(0..np)]);
            grads.register::<B>(id, dp);
        }
        if let Some(id) = pj {
            let nj = j_shape.num_elements();
            let dj = B::float_reshape(
                B::float_slice(packed, &[burn::tensor::Slice::from(np..np + nj)]),
                j_shape,
            );
            grads.register::<B>(id, dj);
        }
    }
}

impl<B: Backend + CriticBackend, C: CheckpointStrategy> CriticBackend for Autodiff<B, C> {
    fn critic_pass(
        params: FloatTensor<Self>,
        joint: FloatTensor<Self>,
        state: FloatTensor<Self>,
        obs: FloatTensor<Self>,
        groups: FloatTensor<Self>,
        eps: FloatTensor<Self>,
        hc: usize,
        h: usize,
        c: usize,
    ) -> FloatTensor<Self> {
        let (pp, jp, sp, op, gp, ep) = (
            params.primitive().clone(),
            joint.primitive().clone(),
            state.primitive().clone(),
            obs.primitive().clone(),
            groups.primitive().clone(),
            eps.primitive().clone(),
        );
        match (PassBackward { widths: [hc, h, c] })
            .prepare::<C>([params.node(), joint.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let rows = jp.shape().dims::<2>()[0];
                let out_shape = burn::tensor::Shape::new([rows, 1 + 3 * c]);
                let trace = B::critic_pass_traced(
                    pp.clone(),
                    jp.clone(),
                    sp.clone(),
                    op.clone(),
                    gp.clone(),
                    ep.clone(),
                    hc,
                    h,
                    c,
                );
                let out = traced_output::<B>(trace.clone(), out_shape);
                prep.finish([trace, pp, jp, sp, op, gp, ep], out)
            }
            OpsKind::UnTracked(prep) => {
                prep.finish(B::critic_pass(pp, jp, sp, op, gp, ep, hc, h, c))
            }
        }
    }

    fn critic_pass_traced(
        _params: FloatTensor<Self>,
        _joint: FloatTensor<Self>,
        _state: FloatTensor<Self>,
        _obs: FloatTensor<Self>,
        _groups: FloatTensor<Self>,
        _eps: FloatTensor<Self>,
        _hc: usize,
        _h: usize,
        _c: usize,
    ) -> FloatTensor<Self> {
        unreachable!("the traced kernel runs on the inner backend")
    }

    fn critic_pass_backward(
        _trace: FloatTensor<Self>,
        _params: FloatTensor<Self>,
        _joint: FloatTensor<Self>,
        _state: FloatTensor<Self>,
        _obs: FloatTensor<Self>,
        _groups: FloatTensor<Self>,
        _eps: FloatTensor<Self>,
        _grad: FloatTensor<Self>,
        _hc: usize,
        _h: usize,
        _c: usize,
        _want_params: bool,
        _want_joint: bool,
    ) -> FloatTensor<Self> {
        unreachable!("the backward kernel runs on the inner backend")
    }
}
