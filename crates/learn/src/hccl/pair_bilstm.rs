//! The hard attention's Bi-LSTM over each UAV's pair sequence `[h_i; c_ij·h_j]` (eq. 8):
//! the per-agent input projection, the fused recurrence of [`crate::fused`] on flex and the
//! op-by-op composition elsewhere (tested against burn's `BiLstm` in tests/hccl.rs).

use super::*;

/// Indices `j ≠ i` in index order for every i, flattened `[N·(N−1)]`, and the matching
/// flattened pair indices `i·N + j`.
pub(crate) fn others(n: usize, device: &Device) -> (Tensor<1, Int>, Tensor<1, Int>) {
    let mut js = Vec::with_capacity(n * (n - 1));
    let mut pairs = Vec::with_capacity(n * (n - 1));
    for i in 0..n {
        for j in (0..n).filter(|&j| j != i) {
            js.push(j as i64);
            pairs.push((i * n + j) as i64);
        }
    }
    let m = js.len();
    (
        Tensor::<1, Int>::from_data(TensorData::new(js, [m]), device),
        Tensor::<1, Int>::from_data(TensorData::new(pairs, [m]), device),
    )
}

/// `[B, N, F]` → `[B, N, N−1, F]`: for each i, the rows j ≠ i.
pub(crate) fn gather_others(t: Tensor<3>, js: &Tensor<1, Int>) -> Tensor<4> {
    let [b, n, f] = t.dims();
    t.select(1, js.clone()).reshape([b, n, n - 1, f])
}

/// `[B, N, N]` → `[B, N, N−1]`: the off-diagonal entries, row by row.
pub(crate) fn off_diagonal(t: Tensor<3>, pairs: &Tensor<1, Int>) -> Tensor<3> {
    let [b, n, _] = t.dims();
    t.reshape([b, n * n])
        .select(1, pairs.clone())
        .reshape([b, n, n - 1])
}

/// Both directions' LSTM weights fused for [`pair_bilstm`]. Columns come in 8 blocks of width
/// L: gate k (burn's order: input, forget, output, cell) × direction (forward, reverse), so a
/// gate of both directions is one contiguous `[R, 2L]` slice lined up with the joint state
/// `[h_fwd | h_rev]`. The cell blocks are scaled by 2 so that their `tanh` is `2σ(2z) − 1`
/// and all four gates share one `σ`.
pub(crate) struct FusedBiLstm {
    /// Projection of the agent's own half `h_i` of the pair, both directions `[H, 8L]`.
    pub(crate) own: Tensor<2>,
    /// Projection of the partner half `h_j`, forward blocks only (reverse blocks 0) `[H, 8L]`.
    pub(crate) partner_fwd: Tensor<2>,
    /// The same for the reverse blocks `[H, 8L]`.
    pub(crate) partner_rev: Tensor<2>,
    /// Block-diagonal recurrent weights `[2L, 8L]` (the forward state feeds forward blocks).
    pub(crate) hidden: Tensor<2>,
    /// Input plus hidden biases `[8L]`.
    pub(crate) bias: Tensor<1>,
}

/// One direction's gates in burn's order: input, forget, output, cell.
pub(crate) fn gate_list(l: &Lstm) -> [GateController; 4] {
    let forget = l
        .forget_gate
        .clone()
        .expect("the hard-attention LSTM has a forget gate");
    [
        l.input_gate.clone(),
        forget,
        l.output_gate.clone(),
        l.cell_gate.clone(),
    ]
}

pub(crate) fn fused_bilstm(lstm: &BiLstm, hd: usize, cell_scale: f64) -> FusedBiLstm {
    let (fw, rv) = (gate_list(&lstm.forward), gate_list(&lstm.reverse));
    let l = fw[0].hidden_transform.weight.dims()[1];
    let device = fw[0].hidden_transform.weight.device();
    let scale = |k: usize| if k == 3 { cell_scale } else { 1.0 };
    let bias = |lin: &Linear| {
        lin.bias
            .as_ref()
            .map(|b| b.val())
            .unwrap_or_else(|| Tensor::zeros([l], &device))
    };
    let (mut own, mut pf, mut pr, mut hf, mut hr, mut bs) =
        (vec![], vec![], vec![], vec![], vec![], vec![]);
    let zeros_h = Tensor::<2>::zeros([hd, l], &device);
    let zeros_l = Tensor::<2>::zeros([l, l], &device);
    for k in 0..4 {
        let s = scale(k);
        let (f, r) = (&fw[k], &rv[k]);
        let (wf, wr) = (
            f.input_transform.weight.val().mul_scalar(s),
            r.input_transform.weight.val().mul_scalar(s),
        );
        own.push(wf.clone().slice(s![0..hd, ..]));
        own.push(wr.clone().slice(s![0..hd, ..]));
        pf.push(wf.slice(s![hd..2 * hd, ..]));
        pf.push(zeros_h.clone());
        pr.push(zeros_h.clone());
        pr.push(wr.slice(s![hd..2 * hd, ..]));
        hf.push(f.hidden_transform.weight.val().mul_scalar(s));
        hf.push(zeros_l.clone());
        hr.push(zeros_l.clone());
        hr.push(r.hidden_transform.weight.val().mul_scalar(s));
        bs.push((bias(&f.input_transform) + bias(&f.hidden_transform)).mul_scalar(s));
        bs.push((bias(&r.input_transform) + bias(&r.hidden_transform)).mul_scalar(s));
    }
    FusedBiLstm {
        own: Tensor::cat(own, 1),
        partner_fwd: Tensor::cat(pf, 1),
        partner_rev: Tensor::cat(pr, 1),
        hidden: Tensor::cat(vec![Tensor::cat(hf, 1), Tensor::cat(hr, 1)], 0),
        bias: Tensor::cat(bs, 0),
    }
}

/// The hard-attention Bi-LSTM over the pair sequences of every agent: for agent i the
/// sequence is `[h_i; c_ij·h_j]`, j ≠ i in index order. `h` is `[B, N, H]`, `links`
/// `[B, N, N−1]` (constant: no gradient flows into it); returns `[B·N, N−1, 2L]` (forward
/// and reverse halves), what burn's `BiLstm::forward` gives on the explicit pairs.
///
/// Built for burn-flex, where every tensor op costs a dispatch and an allocation (profiled,
/// `results/bench_update.md`): the input projection is done once per agent, not per pair;
/// the two directions run as one recurrence (block-diagonal recurrent weights, a joint state
/// `[h_fwd | h_rev]`), halving the op count; each step gathers its partners' projections with
/// a small `select` instead of slicing a `[R, T, 4L]` tensor, whose backward would write a
/// full-size zero tensor per step.
pub fn pair_bilstm(lstm: &BiLstm, h: Tensor<3>, links: Tensor<3>) -> Tensor<3> {
    if crate::fused::supported(&h.device()) {
        return pair_bilstm_fused(lstm, h, links);
    }
    pair_bilstm_composed(lstm, h, links)
}

/// [`pair_bilstm`] with the recurrence in one fused operation ([`crate::fused`], burn-flex):
/// the pre-activations of all steps are gathered in one `select` per direction.
pub(crate) fn pair_bilstm_fused(lstm: &BiLstm, h: Tensor<3>, links: Tensor<3>) -> Tensor<3> {
    let hd = h.dims()[2];
    pair_bilstm_fused_with(&PairWeights::of(lstm, hd), h, links)
}

/// The hard-attention Bi-LSTM's weights in the fused kernel's layout. Made in a few ops
/// (each a node of the autodiff graph in training); the acting copy keeps one per weight
/// refresh, since re-laying the weights out took half of a rollout step's actor pass.
#[derive(Debug, Clone)]
pub(crate) struct PairWeights {
    /// Input projection `[H, 16L]`: own half, then partner half (direction-major, then gate).
    proj: Tensor<2>,
    /// Both directions' biases `[1, 16L]` (zeros on the partner half).
    bias: Tensor<2>,
    /// Block-diagonal recurrent weights `[2L, 4L]`.
    hidden: Tensor<2>,
}

impl PairWeights {
    /// The layout of `lstm` for inputs of `hd` features per agent (its input is `2·hd`).
    pub(crate) fn of(lstm: &BiLstm, hd: usize) -> Self {
        let (fw, rv) = (gate_list(&lstm.forward), gate_list(&lstm.reverse));
        let l = fw[0].hidden_transform.weight.dims()[1];
        let eight_l = 8 * l;
        let device = fw[0].hidden_transform.weight.device();
        let both = |f: &dyn Fn(&GateController) -> Tensor<2>| -> Vec<Tensor<2>> {
            fw.iter().chain(rv.iter()).map(f).collect()
        };
        let input = Tensor::cat(both(&|g| g.input_transform.weight.val()), 1); // [2H, 8L]
        let proj = Tensor::cat(
            vec![
                input.clone().slice(s![0..hd, ..]),
                input.slice(s![hd..2 * hd, ..]),
            ],
            1,
        ); // [H, 16L]: own half, partner half
        let recurrent = |gates: &[GateController; 4]| {
            Tensor::cat(
                gates
                    .iter()
                    .map(|g| g.hidden_transform.weight.val())
                    .collect(),
                1,
            )
        };
        let hidden = Tensor::cat(vec![recurrent(&fw), recurrent(&rv)], 0); // [2L, 4L]
        let bias_of = |lin: &Linear| -> Tensor<2> {
            lin.bias
                .as_ref()
                .map(|b| b.val())
                .unwrap_or_else(|| Tensor::zeros([l], &device))
                .reshape([1, l])
        };
        let bias = Tensor::cat(both(&|g| bias_of(&g.input_transform)), 1)
            + Tensor::cat(both(&|g| bias_of(&g.hidden_transform)), 1);
        let bias = Tensor::cat(vec![bias, Tensor::zeros([1, eight_l], &device)], 1);
        Self { proj, bias, hidden }
    }
}

/// [`pair_bilstm_fused`] on weights already laid out ([`PairWeights::of`]).
pub(crate) fn pair_bilstm_fused_with(w: &PairWeights, h: Tensor<3>, links: Tensor<3>) -> Tensor<3> {
    let [b, n, hd] = h.dims();
    let t_len = n - 1;
    let sixteen_l = w.proj.dims()[1];
    let p: Tensor<3> =
        (h.reshape([b * n, hd]).matmul(w.proj.clone()) + w.bias.clone()).reshape([b, n, sixteen_l]);
    crate::fused::pair_bilstm_scan(p, links, w.hidden.clone()).reshape([
        b * n,
        t_len,
        sixteen_l / 8,
    ])
}

/// [`pair_bilstm`] composed of burn ops (any backend; the reference for the fused kernel).
pub fn pair_bilstm_composed(lstm: &BiLstm, h: Tensor<3>, links: Tensor<3>) -> Tensor<3> {
    let [b, n, hd] = h.dims();
    let t_len = n - 1;
    let device = h.device();
    let w = fused_bilstm(lstm, hd, 2.0);
    let eight_l = w.hidden.dims()[1];
    let two_l = eight_l / 4;
    let flat: Tensor<2> = h.reshape([b * n, hd]);
    let own = flat.clone().matmul(w.own) + w.bias.reshape([1, eight_l]);
    let partner_fwd: Tensor<3> = flat.clone().matmul(w.partner_fwd).reshape([b, n, eight_l]);
    let partner_rev: Tensor<3> = flat.matmul(w.partner_rev).reshape([b, n, eight_l]);
    // Step t's partner of agent i: j = t-th index ≠ i (forward), (T−1−t)-th (reverse).
    let partner = |s: usize| -> Tensor<1, Int> {
        let js: Vec<i64> = (0..n)
            .map(|i| (if s < i { s } else { s + 1 }) as i64)
            .collect();
        Tensor::from_data(TensorData::new(js, [n]), &device)
    };
    let link = |s: usize| -> Tensor<3> { links.clone().slice(s![.., .., s..s + 1]) };
    let mut hcat: Option<Tensor<2>> = None;
    let mut c: Option<Tensor<2>> = None;
    let mut states = Vec::with_capacity(t_len);
    for t in 0..t_len {
        let r = t_len - 1 - t;
        let x: Tensor<3> = partner_fwd.clone().select(1, partner(t)) * link(t)
            + partner_rev.clone().select(1, partner(r)) * link(r);
        let mut z = own.clone() + x.reshape([b * n, eight_l]);
        if let Some(hp) = &hcat {
            z = z + hp.clone().matmul(w.hidden.clone());
        }
        let gates = sigmoid(z);
        let i = gates.clone().slice(s![.., 0..two_l]);
        let o = gates.clone().slice(s![.., 2 * two_l..3 * two_l]);
        let g = gates
            .clone()
            .slice(s![.., 3 * two_l..4 * two_l])
            .mul_scalar(2.0)
            .sub_scalar(1.0);
        let cn = match c {
            Some(cp) => gates.slice(s![.., two_l..2 * two_l]) * cp + i * g,
            None => i * g,
        };
        let hn = o * tanh_via_sigmoid(cn.clone());
        states.push(hn.clone());
        hcat = Some(hn);
        c = Some(cn);
    }
    // Position p: the forward half of step p and the reverse half of step T−1−p.
    let l = two_l / 2;
    let half: Vec<f32> = (0..two_l).map(|k| (k < l) as u8 as f32).collect();
    let fwd_mask =
        Tensor::<1>::from_data(TensorData::new(half, [two_l]), &device).reshape([1, 1, two_l]);
    let rev_mask = fwd_mask.clone().neg().add_scalar(1.0);
    let by_step: Tensor<3> = Tensor::stack(states.clone(), 1);
    let reversed: Tensor<3> = Tensor::stack(states.into_iter().rev().collect(), 1);
    by_step * fwd_mask + reversed * rev_mask
}
