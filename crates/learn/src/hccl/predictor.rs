//! Opponent graph reasoning φ (eqs. 28–33): graph attention over what a UAV sees, an LSTM
//! over the visible targets, and the head predicting their next relative motion.

use super::*;

/// The opponent predictor φ (graph attention + LSTM over visible targets + head).
#[derive(Module, Debug)]
pub struct Predictor {
    pub(crate) uav_embed: Linear,
    pub(crate) target_embed: Linear,
    pub(crate) w: Linear,
    pub(crate) att_dst: Linear,
    pub(crate) att_src: Linear,
    pub(crate) lstm: Lstm,
    pub(crate) head: Mlp,
}

/// The predictor's inputs for `R` agent rows, built from observations alone.
#[derive(Debug, Clone, Default)]
pub struct PredInputs {
    /// `[R, N, 4]`: self `[0, 0, v/vmax]`, then the other UAVs `[Δp/R_comm, v_j/vmax]` (0 if
    /// out of range).
    pub uav_nodes: Vec<f32>,
    /// `[R, N]`: 1 for self and in-range UAVs.
    pub uav_mask: Vec<f32>,
    /// `[R, K, 4]`: `x^tar = [Δp/R_det, v/vmax_t]` (0 if not visible).
    pub target_nodes: Vec<f32>,
    /// `[R, K]`: 1 where visible.
    pub target_mask: Vec<f32>,
}

/// Builds [`PredInputs`] from observation rows `[R, od]` of the roundup layout (spec §4.2).
pub fn pred_inputs(obs: &[f32], od: usize, n: usize, k: usize) -> PredInputs {
    let rows = obs.len() / od;
    let mut p = PredInputs {
        uav_nodes: vec![0.0; rows * n * 4],
        uav_mask: vec![0.0; rows * n],
        target_nodes: vec![0.0; rows * k * 4],
        target_mask: vec![0.0; rows * k],
    };
    let tb = 4 + 5 * (n - 1);
    for r in 0..rows {
        let o = &obs[r * od..(r + 1) * od];
        let u = &mut p.uav_nodes[r * n * 4..(r + 1) * n * 4];
        u[2] = o[2];
        u[3] = o[3];
        p.uav_mask[r * n] = 1.0;
        for sl in 0..n - 1 {
            let b = 4 + 5 * sl;
            if o[b] > 0.5 {
                let dst = &mut u[(sl + 1) * 4..(sl + 2) * 4];
                dst[0] = o[b + 1];
                dst[1] = o[b + 2];
                // The observation holds (v_j − v_i)/(2 vmax); the node wants v_j/vmax.
                dst[2] = 2.0 * o[b + 3] + o[2];
                dst[3] = 2.0 * o[b + 4] + o[3];
                p.uav_mask[r * n + sl + 1] = 1.0;
            }
        }
        for j in 0..k {
            let b = tb + 5 * j;
            if o[b] > 0.5 {
                p.target_nodes[(r * k + j) * 4..(r * k + j + 1) * 4]
                    .copy_from_slice(&o[b + 1..b + 5]);
                p.target_mask[r * k + j] = 1.0;
            }
        }
    }
    p
}

impl Predictor {
    /// A predictor of width `g`.
    pub fn new(g: usize, device: &Device) -> Self {
        let nobias = |i: usize, o: usize| LinearConfig::new(i, o).with_bias(false).init(device);
        Self {
            uav_embed: LinearConfig::new(4, g).init(device),
            target_embed: LinearConfig::new(4, g).init(device),
            w: nobias(g, g),
            att_dst: nobias(g, 1),
            att_src: nobias(g, 1),
            lstm: LstmConfig::new(g, g, true).init(device),
            head: Mlp::new(&[g + 4, g, 4], device),
        }
    }

    /// Predicted next `[Δp/R_det, v/vmax_t]` of every target `[R, K, 4]` (0 where not visible).
    pub fn forward(&self, p: &PredInputs, n: usize, k: usize, device: &Device) -> Tensor<3> {
        let rows = p.uav_mask.len() / n;
        let t3 = |v: &[f32], a: usize, c: usize| {
            Tensor::<3>::from_data(TensorData::new(v.to_vec(), [rows, a, c]), device)
        };
        let uav = t3(&p.uav_nodes, n, 4);
        let tar = t3(&p.target_nodes, k, 4);
        let tmask: Tensor<3> = t3(&p.target_mask, k, 1);
        let mask: Tensor<3> = Tensor::cat(vec![t3(&p.uav_mask, 1, n), t3(&p.target_mask, 1, k)], 2); // [R,1,N+K]
        let g = self.w.weight.dims()[0];
        let hu = relu(self.uav_embed.forward(uav.reshape([rows * n, 4]))).reshape([rows, n, g]);
        let ht = relu(
            self.target_embed
                .forward(tar.clone().reshape([rows * k, 4])),
        )
        .reshape([rows, k, g]);
        let all: Tensor<3> = Tensor::cat(vec![hu, ht], 1); // [R, N+K, G]
        let wh: Tensor<3> =
            self.w
                .forward(all.reshape([rows * (n + k), g]))
                .reshape([rows, n + k, g]);
        let wt: Tensor<3> = wh.clone().slice(s![.., n..n + k, ..]);
        let dst: Tensor<3> = self
            .att_dst
            .forward(wt.reshape([rows * k, g]))
            .reshape([rows, k, 1]);
        let src: Tensor<3> = self
            .att_src
            .forward(wh.clone().reshape([rows * (n + k), g]))
            .reshape([rows, 1, n + k]);
        let e = leaky_relu(dst + src, 0.2).mask_fill(mask.lower_equal_elem(0.5), -1.0e9);
        let alpha = softmax(e, 2); // [R, K, N+K]; self is always a candidate
        let hk = elu(alpha.matmul(wh), 1.0); // [R, K, G] (eq. 31, corrected as GAT)
                                             // LSTM over the visible targets in index order: an invisible target leaves the state.
        let mut state = LstmState::new(
            Tensor::<2>::zeros([rows, g], device),
            Tensor::<2>::zeros([rows, g], device),
        );
        let mut outs = vec![];
        for j in 0..k {
            let x: Tensor<3> = hk.clone().slice(s![.., j..j + 1, ..]);
            let (out, next) = self.lstm.forward(x, Some(state.clone()));
            let m: Tensor<2> = tmask.clone().slice(s![.., j..j + 1, ..]).reshape([rows, 1]);
            let keep = m.clone().neg().add_scalar(1.0);
            state = LstmState::new(
                next.cell * m.clone() + state.cell * keep.clone(),
                next.hidden * m + state.hidden * keep,
            );
            outs.push(out.reshape([rows, g]));
        }
        let gj: Tensor<3> = Tensor::stack(outs, 1); // [R, K, G]
        let delta = self
            .head
            .forward(Tensor::cat(vec![gj, tar.clone()], 2).reshape([rows * k, g + 4]))
            .reshape([rows, k, 4]);
        (tar + delta) * tmask
    }
}

/// Labels of the predictor for batch rows (b, i): `[(p_j' − p_i)/R_det, v_j'/vmax_t]` from the
/// global states at t and t+1 (layout of spec §4.2), `[B·N, K, 4]`.
pub fn pred_labels(
    state: &[f32],
    next_state: &[f32],
    sd: usize,
    n: usize,
    k: usize,
    l_over_rdet: f32,
) -> Vec<f32> {
    let b = state.len() / sd;
    let mut out = vec![0.0; b * n * k * 4];
    for bi in 0..b {
        let s = &state[bi * sd..(bi + 1) * sd];
        let s1 = &next_state[bi * sd..(bi + 1) * sd];
        for i in 0..n {
            for j in 0..k {
                let t = 4 * n + 5 * j;
                let o = &mut out[((bi * n + i) * k + j) * 4..((bi * n + i) * k + j + 1) * 4];
                o[0] = (s1[t + 1] - s[4 * i]) * l_over_rdet;
                o[1] = (s1[t + 2] - s[4 * i + 1]) * l_over_rdet;
                o[2] = s1[t + 3];
                o[3] = s1[t + 4];
            }
        }
    }
    out
}

/// `[B·N, K]`: 1 where target j is still active in the next global state (the state holds
/// `(active, p/L, v/vmax_t)` per target after the UAVs' `4N` entries), the same for every UAV
/// row of a sample: the predictor's labels count only there.
pub fn labels_alive(next_state: &[f32], sd: usize, n: usize, k: usize) -> Vec<f32> {
    let b = next_state.len() / sd;
    let mut out = Vec::with_capacity(b * n * k);
    for bi in 0..b {
        let s1 = &next_state[bi * sd..(bi + 1) * sd];
        for _ in 0..n {
            out.extend((0..k).map(|j| s1[4 * n + 5 * j]));
        }
    }
    out
}
