//! Small building blocks on burn: an MLP, seeded Xavier initialisation, polyak (soft) and
//! hard target updates, global-norm gradient clipping, straight-through Gumbel-softmax and
//! the Gaussian KL, and tanh through the sigmoid. Everything else (autodiff, LSTM,
//! optimisers) is burn's own.

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::nn::{Linear, LinearConfig};
use burn::optim::GradientsParams;
use burn::prelude::*;
use burn::tensor::activation::{relu, sigmoid, softmax};
use burn::tensor::{s, TensorData};
use rand_chacha::ChaCha8Rng;
use roundup_env::rng::NormalStream;

/// A ReLU MLP: `in → hidden… → out` (no activation on the output).
#[derive(Module, Debug)]
pub struct Mlp {
    layers: Vec<Linear>,
}

impl Mlp {
    /// An MLP with the given layer widths, e.g. `[53, 64, 64, 5]`.
    pub fn new(widths: &[usize], device: &Device) -> Self {
        let layers = widths
            .windows(2)
            .map(|w| LinearConfig::new(w[0], w[1]).init(device))
            .collect();
        Self { layers }
    }

    /// The layers, input side first.
    pub(crate) fn layers(&self) -> &[Linear] {
        &self.layers
    }

    /// [`Self::forward`] with the first layer's output (before its ReLU) made by `first`
    /// (a first layer formed block by block, e.g. [`state_joint_id_layer`]).
    pub fn forward_with_first(&self, first: impl FnOnce(&Linear) -> Tensor<2>) -> Tensor<2> {
        let last = self.layers.len() - 1;
        let mut x = first(&self.layers[0]);
        for (i, l) in self.layers.iter().enumerate() {
            if i > 0 {
                x = l.forward(x);
            }
            if i < last {
                x = relu(x);
            }
        }
        x
    }

    /// Forward pass over rows `[R, in] → [R, out]`.
    pub fn forward(&self, mut x: Tensor<2>) -> Tensor<2> {
        let last = self.layers.len() - 1;
        for (i, l) in self.layers.iter().enumerate() {
            x = l.forward(x);
            if i < last {
                x = relu(x);
            }
        }
        x
    }
}

struct XavierInit {
    normal: NormalStream,
}

impl ModuleMapper for XavierInit {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        param.map(|t| {
            let dims = t.dims();
            let device = t.device();
            let require_grad = t.is_require_grad();
            let numel: usize = dims.iter().product();
            let values: Vec<f32> = if D >= 2 {
                // Linear weights are stored [fan_in, fan_out].
                let std = (2.0 / (dims[0] + dims[D - 1]) as f64).sqrt();
                (0..numel)
                    .map(|_| (std * self.normal.sample()) as f32)
                    .collect()
            } else {
                vec![0.0; numel]
            };
            Tensor::<D>::from_data(TensorData::new(values, dims.to_vec()), &device)
                .set_require_grad(require_grad)
        })
    }
}

/// Re-initialises every weight with Xavier-normal values and every bias with zeros, drawn
/// from `rng` (so initialisation is reproducible and independent of burn's global seed).
pub fn xavier_init<M: Module>(module: M, rng: ChaCha8Rng) -> M {
    module.map(&mut XavierInit {
        normal: NormalStream::new(rng),
    })
}

struct Flatten {
    out: Vec<Tensor<1>>,
}

impl ModuleVisitor for Flatten {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let t = param.val();
        let n: usize = t.dims().iter().product();
        self.out.push(t.reshape([n]));
    }
}

/// All float parameters of `module`, flattened, in visiting order.
pub fn flat_params<M: Module>(module: &M) -> Vec<Tensor<1>> {
    let mut v = Flatten { out: vec![] };
    module.visit(&mut v);
    v.out
}

struct Polyak {
    source: std::vec::IntoIter<Vec<f32>>,
    tau: f64,
}

impl ModuleMapper for Polyak {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let src = self
            .source
            .next()
            .expect("polyak: modules of the same structure");
        // `t·(1 − τ) + s·τ` with both factors rounded to f32, as the tensor ops
        // `t.mul_scalar(1 − τ) + s.mul_scalar(τ)` compute it (bit for bit), in one pass over
        // the values instead of three tensor ops per parameter.
        let (keep, take) = ((1.0 - self.tau) as f32, self.tau as f32);
        param.map(|t| {
            let (dims, device) = (t.dims(), t.device());
            let mut v = to_vec(t);
            assert_eq!(v.len(), src.len(), "polyak: modules of the same structure");
            for (v, &s) in v.iter_mut().zip(&src) {
                *v = *v * keep + s * take;
            }
            // On the target's own device (a target kept autodiff-free stays so), untracked.
            Tensor::<D>::from_data(TensorData::new(v, dims.to_vec()), &device)
        })
    }
}

/// Soft target update `θ' ← (1 − τ)θ' + τθ` (τ = 1 is a hard copy). Both modules must have
/// the same structure. The result does not require gradients: a target network is never
/// trained, and untracked parameters keep autodiff from recording its forward passes (for
/// HCCL's target actor that was a Bi-LSTM graph built and thrown away on every update).
pub fn soft_update<M: Module>(target: M, online: &M, tau: f64) -> M {
    let source: Vec<Vec<f32>> = flat_params(online).into_iter().map(to_vec).collect();
    target
        .map(&mut Polyak {
            source: source.into_iter(),
            tau,
        })
        .no_grad()
}

struct GradNorm<'a> {
    grads: &'a GradientsParams,
    sum_sq: f64,
}

impl ModuleVisitor for GradNorm<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.get::<D>(param.id) {
            let s: f32 = g.powf_scalar(2.0).sum().into_scalar();
            self.sum_sq += s as f64;
        }
    }
}

struct GradScale<'a> {
    grads: &'a mut GradientsParams,
    scale: f64,
}

impl ModuleVisitor for GradScale<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.remove::<D>(param.id) {
            self.grads.register::<D>(param.id, g.mul_scalar(self.scale));
        }
    }
}

/// Clips the gradients of `module` to a global L2 norm of at most `max_norm` (as PyTorch's
/// `clip_grad_norm_`); returns the norm before clipping.
pub fn clip_grad_norm<M: Module>(module: &M, grads: &mut GradientsParams, max_norm: f64) -> f64 {
    let mut v = GradNorm { grads, sum_sq: 0.0 };
    module.visit(&mut v);
    let norm = v.sum_sq.sqrt();
    if norm > max_norm && norm.is_finite() {
        let mut s = GradScale {
            grads,
            scale: max_norm / (norm + 1e-6),
        };
        module.visit(&mut s);
    }
    norm
}

/// The bias of `layer` as a `[1, out]` row, to add to the rows of a product formed outside
/// [`Linear::forward`] (merged or block-wise weights). Every layer here has a bias.
pub fn bias_row(layer: &Linear) -> Tensor<2> {
    let b = layer.bias.as_ref().expect("a layer with a bias").val();
    let d = b.dims()[0];
    b.reshape([1, d])
}

/// A critic's first layer on the rows `[s; A_i; id_i]` (agent i of each sample, `n` agents),
/// before its ReLU, formed block by block from the weight's row blocks instead of on the
/// concatenated rows: `s·W_s` once per sample + `A_i·W_A` + `(W_id[i] + b)`. The same function
/// with the state's product once per sample instead of once per agent row. `state` `[B, sd]`;
/// `joint` either `[B·N, aN]` (row `b·N + i`: the joint action agent i is judged on) or `[B,
/// aN]` (every agent judged on the same one: its product too once per sample). → `[B·N, out]`.
pub fn state_joint_id_layer(
    layer: &Linear,
    state: Tensor<2>,
    joint: Tensor<2>,
    n: usize,
) -> Tensor<2> {
    let [b, sd] = state.dims();
    let an = joint.dims()[1];
    let out = layer.weight.dims()[1];
    let w = layer.weight.val();
    let w_state = w.clone().slice(s![0..sd, ..]);
    let w_joint = w.clone().slice(s![sd..sd + an, ..]);
    let w_id = w.slice(s![sd + an..sd + an + n, ..]);
    let per_agent: Tensor<3> = (w_id + bias_row(layer)).reshape([1, n, out]);
    let from_state: Tensor<3> = state.matmul(w_state).reshape([b, 1, out]);
    // One product row per agent row, or one per sample shared by its agents.
    let rows_per_sample = if joint.dims()[0] == b * n {
        n
    } else {
        assert_eq!(
            joint.dims()[0],
            b,
            "state_joint_id_layer: joint must be [B·N, aN] or [B, aN]"
        );
        1
    };
    let from_joint: Tensor<3> = joint.matmul(w_joint).reshape([b, rows_per_sample, out]);
    (from_state + from_joint + per_agent).reshape([b * n, out])
}

/// `tanh(x) = 2·sigmoid(2x) − 1`, the same function through burn's sigmoid. burn flex's tanh
/// calls libm's `tanhf` (an `expm1f` inside) once forward and again in the backward pass;
/// CommNet spent ~45 % of its update there (perf), the sigmoid's `expf` is several times
/// cheaper. Absolute error within a few ulp of 1 (tested against `tanh`, values and
/// gradients), so tiny |x| lose relative precision, which no layer here needs.
pub fn tanh_via_sigmoid<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    sigmoid(x.mul_scalar(2.0)).mul_scalar(2.0).sub_scalar(1.0)
}

/// Straight-through Gumbel-softmax over the last dim: forward value `onehot(argmax(y))`,
/// gradient of `y = softmax((logits + g)/τ)`. `gumbel` holds the noise g (pass zeros for the
/// deterministic argmax); drawing it outside keeps runs reproducible.
pub fn gumbel_softmax_st<const D: usize>(
    logits: Tensor<D>,
    gumbel: Tensor<D>,
    tau: f64,
) -> Tensor<D> {
    let y = softmax((logits + gumbel).div_scalar(tau), D - 1);
    // The maximum of each row is 1, the rest 0 (ties have probability zero with noise).
    let hard: Tensor<D> = (y.clone() - y.clone().max_dim(D - 1))
        .greater_equal_elem(0.0)
        .float()
        .detach();
    hard - y.clone().detach() + y
}

/// Gumbel(0, 1) noise `−log(−log(U + 1e−20) + 1e−20)` of `shape`, from `rng`.
pub fn gumbel_noise(rng: &mut ChaCha8Rng, len: usize) -> Vec<f32> {
    use rand::RngExt;
    (0..len)
        .map(|_| {
            let u: f64 = rng.random::<f64>();
            (-(-(u + 1e-20).ln() + 1e-20).ln()) as f32
        })
        .collect()
}

/// KL(N(μ1, σ1²) ‖ N(μ2, σ2²)) summed over the last dim, from means and log-stds.
pub fn gaussian_kl<const D: usize>(
    mu1: Tensor<D>,
    logstd1: Tensor<D>,
    mu2: Tensor<D>,
    logstd2: Tensor<D>,
) -> Tensor<D> {
    let var1 = logstd1.clone().mul_scalar(2.0).exp();
    let var2 = logstd2.clone().mul_scalar(2.0).exp();
    let diff = (mu1 - mu2).powf_scalar(2.0);
    (logstd2 - logstd1 + (var1 + diff).div(var2.mul_scalar(2.0)) - 0.5).sum_dim(D - 1)
}

/// A `[rows, cols]` float tensor from a row-major slice.
pub fn tensor2(values: &[f32], rows: usize, cols: usize, device: &Device) -> Tensor<2> {
    Tensor::<2>::from_data(TensorData::new(values.to_vec(), [rows, cols]), device)
}

/// The values of a tensor as a `Vec<f32>`.
pub fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().expect("float tensor")
}

/// Network inputs `x_i = [o_i; onehot_N(i)]` for `rows` observations of size `od`, stored
/// agent-major within each joint observation (row r is agent r mod n).
pub fn with_ids(obs: &[f32], rows: usize, n: usize, od: usize) -> Vec<f32> {
    let mut x = Vec::with_capacity(rows * (od + n));
    for r in 0..rows {
        x.extend_from_slice(&obs[r * od..(r + 1) * od]);
        x.extend((0..n).map(|j| if j == r % n { 1.0 } else { 0.0 }));
    }
    x
}

/// One-hot rows `[len, a]` of discrete actions in `0..a` (the joint-action inputs of the
/// critics).
pub fn one_hot(actions: &[u8], a: usize) -> Vec<f32> {
    let mut v = vec![0.0; actions.len() * a];
    for (r, &x) in actions.iter().enumerate() {
        v[r * a + x as usize] = 1.0;
    }
    v
}

/// Checks of a rewritten computation against the formulation it replaced (unit tests).
#[cfg(test)]
pub(crate) mod parity {
    use super::*;

    /// `a` and `b` agree entry by entry within `tol·(1 + |a|)`.
    pub(crate) fn assert_close(a: &[f32], b: &[f32], tol: f32, what: &str) {
        assert_eq!(a.len(), b.len(), "{what}: lengths");
        for (i, (p, q)) in a.iter().zip(b).enumerate() {
            assert!(
                (p - q).abs() <= tol * (1.0 + p.abs()),
                "{what}[{i}]: {p} vs {q}"
            );
        }
    }

    /// The weight and bias gradients of `layers`, in order, as one vector.
    pub(crate) fn linear_grads(grads: &GradientsParams, layers: &[&Linear]) -> Vec<f32> {
        let mut out = vec![];
        for l in layers {
            out.extend(to_vec(
                grads.get::<2>(l.weight.id).expect("weight gradient"),
            ));
            let bias = l.bias.as_ref().expect("a layer with a bias");
            out.extend(to_vec(grads.get::<1>(bias.id).expect("bias gradient")));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// [`state_joint_id_layer`] is the layer on the concatenated rows `[s; A_i; id_i]` (what
    /// MADDPG's critic computed before): values, the weight and bias gradients and the joint
    /// action's, for per-row joint actions (the PG pass) and one per sample (TD, target).
    #[test]
    fn blockwise_first_layer_equals_the_layer_on_the_concatenated_rows() {
        use rand::SeedableRng;
        let device = Device::flex().autodiff();
        let (b, n, sd, an, out) = (3usize, 4usize, 7usize, 8usize, 5usize);
        let layer = xavier_init(
            LinearConfig::new(sd + an + n, out).init(&device),
            ChaCha8Rng::seed_from_u64(5),
        );
        let mut normal = NormalStream::new(ChaCha8Rng::seed_from_u64(6));
        let mut randn =
            |len: usize| -> Vec<f32> { (0..len).map(|_| normal.sample() as f32).collect() };
        let state = tensor2(&randn(b * sd), b, sd, &device);
        let ids: Vec<f32> = (0..b * n)
            .flat_map(|r| (0..n).map(move |k| (k == r % n) as u8 as f32))
            .collect();
        let ids = tensor2(&ids, b * n, n, &device);
        let weights = tensor2(&randn(b * n * out), b * n, out, &device);
        for per_row in [true, false] {
            let jrows = if per_row { b * n } else { b };
            let jv = randn(jrows * an);
            let run = |blockwise: bool| {
                let joint = tensor2(&jv, jrows, an, &device).require_grad();
                let y = if blockwise {
                    state_joint_id_layer(&layer, state.clone(), joint.clone(), n)
                } else {
                    let s_rows = state
                        .clone()
                        .reshape([b, 1, sd])
                        .repeat_dim(1, n)
                        .reshape([b * n, sd]);
                    let j_rows = if per_row {
                        joint.clone()
                    } else {
                        joint
                            .clone()
                            .reshape([b, 1, an])
                            .repeat_dim(1, n)
                            .reshape([b * n, an])
                    };
                    layer.forward(Tensor::cat(vec![s_rows, j_rows, ids.clone()], 1))
                };
                let grads = (y.clone() * weights.clone()).sum().backward();
                let gj = to_vec(joint.grad(&grads).expect("joint gradient"));
                let gp = GradientsParams::from_grads(grads, &layer);
                (to_vec(y), gj, parity::linear_grads(&gp, &[&layer]))
            };
            let (y1, gj1, gw1) = run(false);
            let (y2, gj2, gw2) = run(true);
            let what = if per_row {
                "per-row joint"
            } else {
                "per-sample joint"
            };
            parity::assert_close(&y1, &y2, 1e-5, &format!("{what}: values"));
            parity::assert_close(&gj1, &gj2, 1e-5, &format!("{what}: joint gradient"));
            parity::assert_close(&gw1, &gw2, 1e-5, &format!("{what}: weight gradients"));
            assert!(gj1.iter().any(|&v| v != 0.0));
        }
    }

    /// Regression test for burn-flex 0.22.1's `FlexTensor::empty` (vendor/README.md): it
    /// allocated a `Vec<u8>`, so every matmul output was allocated a second time, 16-aligned,
    /// and copied there. With the patch the output is allocated once with its elements'
    /// alignment, which `into_data` hands on without a copy (alignment 4, not 16).
    #[test]
    fn flex_matmul_output_is_allocated_once_with_the_elements_alignment() {
        let device = Device::flex();
        let a = tensor2(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], 2, 3, &device);
        let b = tensor2(&[1.0, 0.0, 0.0, 1.0, 1.0, 1.0], 3, 2, &device);
        let data = a.matmul(b).into_data();
        assert_eq!(data.bytes().align(), std::mem::align_of::<f32>());
        assert_eq!(
            data.try_to_vec::<f32>().expect("f32"),
            vec![4.0, 5.0, 10.0, 11.0]
        );
        let zeros = Tensor::<2>::zeros([3, 5], &device).into_data();
        assert_eq!(zeros.bytes().align(), std::mem::align_of::<f32>());
        assert!(zeros.try_to_vec::<f32>().expect("f32") == vec![0.0; 15]);
    }

    /// The vendored burn-flex leaves a matmul's output buffer unzeroed (`for_overwrite`,
    /// vendor/README.md) because gemm writes every element, zeros when the inner dimension
    /// is empty. Checked where it could fail: `k = 0`, after a product of the same size freed
    /// a buffer of non-zero values for the allocator to hand back, in 2-D and batched shapes.
    #[test]
    fn flex_matmul_writes_every_output_element_even_with_an_empty_inner_dimension() {
        let device = Device::flex();
        for _ in 0..3 {
            let ones = Tensor::<2>::ones([4, 3], &device);
            drop(
                ones.clone()
                    .matmul(Tensor::<2>::ones([3, 5], &device))
                    .into_data(),
            );
            let empty =
                Tensor::<2>::zeros([4, 0], &device).matmul(Tensor::<2>::zeros([0, 5], &device));
            assert!(empty.into_data().try_to_vec::<f32>().expect("f32") == vec![0.0; 20]);
            let batched = Tensor::<3>::zeros([2, 4, 0], &device)
                .matmul(Tensor::<3>::zeros([2, 0, 5], &device));
            assert!(batched.into_data().try_to_vec::<f32>().expect("f32") == vec![0.0; 40]);
        }
        let a = Tensor::<3>::ones([2, 2, 3], &device);
        let b = Tensor::<3>::ones([2, 3, 2], &device);
        assert!(a.matmul(b).into_data().try_to_vec::<f32>().expect("f32") == vec![3.0; 8]);
    }

    /// The vendored burn-flex adds a select's gradient back row by row in 3-D and higher
    /// (`select_update_rows`, vendor/README.md) instead of element by element: the same
    /// additions in the same order, so the gradient is the sequential sum bit for bit. Checked
    /// with repeated and unordered indices (the gradient of a repeated row is a sum), on the
    /// middle dimension (HCCL's `gather_others`) and the first, in place and on a shared
    /// buffer (both branches of the kernel), and with `select_assign`'s last-write-wins.
    #[test]
    fn select_gradient_in_3d_is_the_sequential_sum_of_its_rows() {
        let device = Device::flex().autodiff();
        let (b, n, f) = (3usize, 4usize, 5usize);
        let idx: Vec<i64> = vec![2, 0, 2, 3, 1, 2];
        let m = idx.len();
        let x: Vec<f32> = (0..b * n * f).map(|k| (k as f32 * 0.37).sin()).collect();
        let w: Vec<f32> = (0..b * m * f)
            .map(|k| (k as f32 * 0.91).cos() / 3.0)
            .collect();
        for dim in [1usize, 0] {
            let (shape, wshape) = if dim == 1 {
                ([b, n, f], [b, m, f])
            } else {
                ([n, b, f], [m, b, f])
            };
            let xt =
                Tensor::<3>::from_data(TensorData::new(x.clone(), shape), &device).require_grad();
            let wt = Tensor::<3>::from_data(TensorData::new(w.clone(), wshape), &device);
            let it = Tensor::<1, Int>::from_data(TensorData::new(idx.clone(), [m]), &device);
            let grads = (xt.clone().select(dim, it) * wt).sum().backward();
            let got = to_vec(xt.grad(&grads).expect("gradient"));
            // The reference: value element k of [outer, m, inner] adds into
            // [outer, idx, inner], in k's order, from zero.
            let (outer, rows, inner) = (shape[..dim].iter().product::<usize>(), shape[dim], {
                shape[dim + 1..].iter().product::<usize>()
            });
            let mut want = vec![0.0f32; b * n * f];
            for o in 0..outer {
                for (i, &r) in idx.iter().enumerate() {
                    for k in 0..inner {
                        want[(o * rows + r as usize) * inner + k] += w[(o * m + i) * inner + k];
                    }
                }
            }
            assert!(got == want, "dim {dim}: {got:?} != {want:?}");
        }
        // select_assign through the shared-buffer branch: the last write of a row wins.
        let inner = Device::flex();
        let base = Tensor::<3>::zeros([2, 3, 2], &inner);
        let keep = base.clone();
        let vals = Tensor::<3>::from_data(
            TensorData::new((1..=8).map(|v| v as f32).collect::<Vec<_>>(), [2, 2, 2]),
            &inner,
        );
        let it = Tensor::<1, Int>::from_data(TensorData::new(vec![1i64, 1], [2]), &inner);
        let out = to_vec(base.select_assign(1, it, vals, burn::tensor::IndexingUpdateOp::Assign));
        assert_eq!(out, vec![0., 0., 3., 4., 0., 0., 0., 0., 7., 8., 0., 0.]);
        assert!(to_vec(keep) == vec![0.0; 12]);
    }
}
