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
    /// On burn-flex the whole pass is the fused kernel of [`crate::fused_predictor`] (tested
    /// against [`Self::forward_composed`]); elsewhere the composed pass.
    pub fn forward(&self, p: &PredInputs, n: usize, k: usize, device: &Device) -> Tensor<3> {
        if !crate::fused::supported(device) {
            return self.forward_composed(p, n, k, device);
        }
        let rows = p.uav_mask.len() / n;
        let nodes = |v: &[f32], mask: &[f32], a: usize| {
            let mut out = Vec::with_capacity(rows * a * 5);
            for (x, &m) in v.chunks_exact(4).zip(mask) {
                out.extend_from_slice(x);
                out.push(m);
            }
            Tensor::<3>::from_data(TensorData::new(out, [rows, a, 5]), device)
        };
        crate::fused_predictor::predictor_pass(
            self.flat_params(),
            nodes(&p.uav_nodes, &p.uav_mask, n),
            nodes(&p.target_nodes, &p.target_mask, k),
        )
    }

    /// The parameters flattened in [`crate::fused_predictor`]'s layout (a differentiable
    /// `cat`: each parameter's gradient is its slice of the kernel's).
    fn flat_params(&self) -> Tensor<1> {
        let flat = |t: Tensor<2>| {
            let len = t.dims().iter().product::<usize>();
            t.reshape([len])
        };
        let bias = |l: &Linear| l.bias.as_ref().expect("a layer with a bias").val();
        let lstm = MergedLstm::of(&self.lstm);
        let [h1, h2] = self.head.layers() else {
            panic!("the predictor's head has two layers")
        };
        Tensor::cat(
            vec![
                flat(self.uav_embed.weight.val()),
                bias(&self.uav_embed),
                flat(self.target_embed.weight.val()),
                bias(&self.target_embed),
                flat(self.w.weight.val()),
                flat(self.att_dst.weight.val()),
                flat(self.att_src.weight.val()),
                flat(lstm.wx),
                flat(lstm.wh),
                flat(lstm.bias),
                flat(h1.weight.val()),
                bias(h1),
                flat(h2.weight.val()),
                bias(h2),
            ],
            0,
        )
    }

    /// [`Self::forward`] composed of burn ops (any backend; the fused kernel's reference).
    pub fn forward_composed(
        &self,
        p: &PredInputs,
        n: usize,
        k: usize,
        device: &Device,
    ) -> Tensor<3> {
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
        let gj = lstm_over_visible(&self.lstm, hk, tmask.clone()); // [R, K, G]
        let delta = self
            .head
            .forward(Tensor::cat(vec![gj, tar.clone()], 2).reshape([rows * k, g + 4]))
            .reshape([rows, k, 4]);
        (tar + delta) * tmask
    }
}

/// burn's [`Lstm`] weights with the four gates side by side, `[i | f | o | 2·g]`: `wx`
/// `[in, 4G]`, `wh` `[G, 4G]`, `bias` `[1, 4G]` (input and hidden biases summed). The cell
/// gate's columns are doubled so that one sigmoid serves all four gates, the candidate being
/// `tanh(x) = 2σ(2x) − 1` (scaling by 2 is exact in floating point).
pub(crate) struct MergedLstm {
    wx: Tensor<2>,
    wh: Tensor<2>,
    bias: Tensor<2>,
    g: usize,
}

impl MergedLstm {
    /// The merged layout of `lstm` (differentiable: gradients flow back to its gates).
    pub(crate) fn of(lstm: &Lstm) -> Self {
        let forget = lstm
            .forget_gate
            .as_ref()
            .expect("the predictor's LSTM has a forget gate");
        let gates = [&lstm.input_gate, forget, &lstm.output_gate, &lstm.cell_gate];
        let scale = |k: usize, t: Tensor<2>| if k == 3 { t.mul_scalar(2.0) } else { t };
        let (mut wx, mut wh, mut bias) = (vec![], vec![], vec![]);
        for (k, gate) in gates.iter().enumerate() {
            wx.push(scale(k, gate.input_transform.weight.val()));
            wh.push(scale(k, gate.hidden_transform.weight.val()));
            bias.push(scale(
                k,
                bias_row(&gate.input_transform) + bias_row(&gate.hidden_transform),
            ));
        }
        Self {
            wx: Tensor::cat(wx, 1),
            wh: Tensor::cat(wh, 1),
            bias: Tensor::cat(bias, 1),
            g: lstm.d_hidden,
        }
    }
}

/// The predictor's LSTM (eq. 32) over `x` `[R, K, in]` in target order, from the zero state;
/// where `mask` `[R, K, 1]` is 0 the state is carried past the target unchanged. Returns the
/// output at every target `[R, K, G]`. The same function as burn's `Lstm` one step at a time
/// (tested), with the input projection of all K steps in one GEMM; the recurrence runs in the
/// fused kernel of [`crate::fused_lstm`] on burn-flex, elsewhere as
/// [`lstm_over_visible_composed`].
pub(crate) fn lstm_over_visible(lstm: &Lstm, x: Tensor<3>, mask: Tensor<3>) -> Tensor<3> {
    if !crate::fused::supported(&x.device()) {
        return lstm_over_visible_composed(lstm, x, mask);
    }
    let [rows, k, din] = x.dims();
    let w = MergedLstm::of(lstm);
    let xproj: Tensor<3> =
        (x.reshape([rows * k, din]).matmul(w.wx) + w.bias).reshape([rows, k, 4 * w.g]);
    crate::fused_lstm::masked_lstm_scan(xproj, mask.reshape([rows, k]), w.wh)
}

/// [`lstm_over_visible`] composed of burn ops (any backend; the fused kernel's reference):
/// one GEMM per step for the recurrence (none from the zero state) and one sigmoid for the
/// four gates.
pub(crate) fn lstm_over_visible_composed(lstm: &Lstm, x: Tensor<3>, mask: Tensor<3>) -> Tensor<3> {
    let [rows, k, din] = x.dims();
    let w = MergedLstm::of(lstm);
    let g = w.g;
    let xproj: Tensor<3> =
        (x.reshape([rows * k, din]).matmul(w.wx) + w.bias).reshape([rows, k, 4 * g]);
    let mut state: Option<(Tensor<2>, Tensor<2>)> = None;
    let mut outs = Vec::with_capacity(k);
    for j in 0..k {
        let mut z: Tensor<2> = xproj
            .clone()
            .slice(s![.., j..j + 1, ..])
            .reshape([rows, 4 * g]);
        if let Some((_, h)) = &state {
            z = z + h.clone().matmul(w.wh.clone());
        }
        let act = sigmoid(z);
        let ifo = act.clone().slice(s![.., 0..3 * g]);
        let cand = act
            .slice(s![.., 3 * g..4 * g])
            .mul_scalar(2.0)
            .sub_scalar(1.0);
        let (ig, fg, og) = (
            ifo.clone().slice(s![.., 0..g]),
            ifo.clone().slice(s![.., g..2 * g]),
            ifo.slice(s![.., 2 * g..3 * g]),
        );
        let c_new = match &state {
            Some((c, _)) => fg * c.clone() + ig * cand,
            None => ig * cand,
        };
        let h_new = og * tanh_via_sigmoid(c_new.clone());
        let m: Tensor<2> = mask.clone().slice(s![.., j..j + 1, ..]).reshape([rows, 1]);
        outs.push(h_new.clone());
        state = Some(match state {
            Some((c, h)) => {
                let keep = m.clone().neg().add_scalar(1.0);
                (c_new * m.clone() + c * keep.clone(), h_new * m + h * keep)
            }
            // From the zero state the carried part is zero.
            None => (c_new * m.clone(), h_new * m),
        });
    }
    Tensor::stack(outs, 1)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::parity::{assert_close, linear_grads};
    use burn::nn::LstmState;
    use burn::optim::GradientsParams;
    use rand::SeedableRng;

    /// The LSTM step by step through burn's own `Lstm` (what the predictor ran before
    /// `lstm_over_visible`), the state carried past masked targets.
    fn reference(lstm: &Lstm, x: Tensor<3>, mask: Tensor<3>) -> Tensor<3> {
        let [rows, k, _] = x.dims();
        let g = lstm.d_hidden;
        let device = x.device();
        let mut state = LstmState::new(
            Tensor::<2>::zeros([rows, g], &device),
            Tensor::<2>::zeros([rows, g], &device),
        );
        let mut outs = vec![];
        for j in 0..k {
            let xj: Tensor<3> = x.clone().slice(s![.., j..j + 1, ..]);
            let (out, next) = lstm.forward(xj, Some(state.clone()));
            let m: Tensor<2> = mask.clone().slice(s![.., j..j + 1, ..]).reshape([rows, 1]);
            let keep = m.clone().neg().add_scalar(1.0);
            state = LstmState::new(
                next.cell * m.clone() + state.cell * keep.clone(),
                next.hidden * m + state.hidden * keep,
            );
            outs.push(out.reshape([rows, g]));
        }
        Tensor::stack(outs, 1)
    }

    /// Every parameter's gradient of `predictor` (weights, then biases where there are).
    fn predictor_grads(grads: &GradientsParams, predictor: &Predictor) -> Vec<f32> {
        let lstm = &predictor.lstm;
        let mut layers = vec![
            &predictor.uav_embed,
            &predictor.target_embed,
            &predictor.w,
            &predictor.att_dst,
            &predictor.att_src,
        ];
        for gate in [
            &lstm.input_gate,
            lstm.forget_gate.as_ref().unwrap(),
            &lstm.output_gate,
            &lstm.cell_gate,
        ] {
            layers.extend([&gate.input_transform, &gate.hidden_transform]);
        }
        layers.extend(predictor.head.layers());
        let mut out = vec![];
        for l in layers {
            out.extend(to_vec(
                grads.get::<2>(l.weight.id).expect("weight gradient"),
            ));
            if let Some(b) = &l.bias {
                out.extend(to_vec(grads.get::<1>(b.id).expect("bias gradient")));
            }
        }
        out
    }

    /// The fused predictor kernel against the composed pass: the same outputs and the same
    /// gradient of every parameter, at two and three targets, with hidden UAVs and targets;
    /// the pass without autodiff gives the same outputs.
    #[test]
    fn fused_predictor_matches_the_composed_pass_in_values_and_gradients() {
        let device = Device::flex().autodiff();
        let (n, g) = (4usize, 8usize);
        for k in [2usize, 3] {
            let od = 4 + 5 * (n - 1) + 5 * k;
            let rows = 9;
            let predictor = crate::nn::xavier_init(
                Predictor::new(g, &device),
                ChaCha8Rng::seed_from_u64(5 + k as u64),
            );
            let mut noise =
                roundup_env::rng::NormalStream::new(ChaCha8Rng::seed_from_u64(k as u64));
            let mut obs: Vec<f32> = (0..rows * od).map(|_| noise.sample() as f32).collect();
            // Visibility flags on and off by turns (the rest are normal features).
            for r in 0..rows {
                for slot in 0..(n - 1 + k) {
                    obs[r * od + 4 + 5 * slot] = ((r + slot) % 3 != 0) as u8 as f32;
                }
            }
            let p = pred_inputs(&obs, od, n, k);
            assert!(p.target_mask.contains(&0.0) && p.target_mask.contains(&1.0));
            let weights: Vec<f32> = (0..rows * k * 4).map(|_| noise.sample() as f32).collect();
            let weights = Tensor::<3>::from_data(TensorData::new(weights, [rows, k, 4]), &device);
            let run = |fused: bool| {
                let out = if fused {
                    predictor.forward(&p, n, k, &device)
                } else {
                    predictor.forward_composed(&p, n, k, &device)
                };
                let grads = (out.clone() * weights.clone()).sum().backward();
                let gp = GradientsParams::from_grads(grads, &predictor);
                (to_vec(out), predictor_grads(&gp, &predictor))
            };
            let (o1, g1) = run(false);
            let (o2, g2) = run(true);
            assert!(
                g1.iter().filter(|&&v| v != 0.0).count() > g1.len() / 2,
                "the test sees gradients"
            );
            assert_close(&o1, &o2, 1e-5, &format!("k = {k}: output"));
            assert_close(&g1, &g2, 1e-4, &format!("k = {k}: gradients"));
            let inner = device.clone().inner();
            let plain = predictor.valid().forward(&p, n, k, &inner);
            assert_close(
                &o1,
                &to_vec(plain),
                1e-5,
                &format!("k = {k}: untraced output"),
            );
        }
    }

    #[test]
    fn merged_lstm_matches_burns_lstm_in_values_and_gradients() {
        let device = Device::flex().autodiff();
        let (rows, k, g) = (7usize, 3usize, 8usize);
        let lstm = crate::nn::xavier_init(
            LstmConfig::new(g, g, true).init(&device),
            ChaCha8Rng::seed_from_u64(3),
        );
        let mut noise = roundup_env::rng::NormalStream::new(ChaCha8Rng::seed_from_u64(4));
        let xv: Vec<f32> = (0..rows * k * g).map(|_| noise.sample() as f32).collect();
        // Every pattern of visibility, the first target hidden in some rows.
        let mv: Vec<f32> = (0..rows * k)
            .map(|i| ((i * 5 + 1) % 3 != 0) as u8 as f32)
            .collect();
        let x = Tensor::<3>::from_data(TensorData::new(xv, [rows, k, g]), &device).require_grad();
        let mask = Tensor::<3>::from_data(TensorData::new(mv, [rows, k, 1]), &device);
        let weights: Vec<f32> = (0..rows * k * g).map(|_| noise.sample() as f32).collect();
        let weights = Tensor::<3>::from_data(TensorData::new(weights, [rows, k, g]), &device);
        let run = |f: fn(&Lstm, Tensor<3>, Tensor<3>) -> Tensor<3>| {
            let out = f(&lstm, x.clone(), mask.clone());
            let loss = (out.clone() * weights.clone()).sum();
            let grads = loss.backward();
            let gx = to_vec(x.grad(&grads).expect("input gradient"));
            let gp = GradientsParams::from_grads(grads, &lstm);
            let layers: Vec<&Linear> = [
                &lstm.input_gate,
                lstm.forget_gate.as_ref().unwrap(),
                &lstm.output_gate,
                &lstm.cell_gate,
            ]
            .into_iter()
            .flat_map(|gate| [&gate.input_transform, &gate.hidden_transform])
            .collect();
            (to_vec(out), gx, linear_grads(&gp, &layers))
        };
        let (o1, gx1, gw1) = run(reference);
        assert!(gw1.iter().any(|&v| v != 0.0), "the test sees gradients");
        // The composed formulation, and the fused kernel (the device is burn-flex).
        assert!(crate::fused::supported(&device));
        for (name, f) in [
            (
                "composed",
                lstm_over_visible_composed as fn(&Lstm, Tensor<3>, Tensor<3>) -> Tensor<3>,
            ),
            ("fused", lstm_over_visible),
        ] {
            let (o2, gx2, gw2) = run(f);
            assert_close(&o1, &o2, 1e-5, &format!("{name}: output"));
            assert_close(&gx1, &gx2, 1e-5, &format!("{name}: input gradient"));
            assert_close(&gw1, &gw2, 1e-5, &format!("{name}: weight gradient"));
        }
    }
}
