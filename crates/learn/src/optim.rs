//! Adam with global-norm gradient clipping, one pass over each parameter's values.
//!
//! The same step as `nn::clip_grad_norm` followed by burn's `AdamConfig::new()` optimiser
//! (β₁ 0.9, β₂ 0.999, ε 1e-5, no weight decay), the same float operations in the same order,
//! so the weights come out bit for bit equal on the flex backend (tested against burn's). burn
//! runs each of those ~10 element-wise operations as its own tensor op per parameter, plus a
//! sum and a read-back per parameter for the norm; HCCL's actor alone has ~50 parameter
//! tensors, so clipping and Adam cost ~1.2 ms of its update (docs/hccl.md "Performance").
//! Here each parameter's gradient and values are read once, updated in one loop and written
//! back once.
//!
//! The state is saved in burn's own optimiser record format (burnpack, tensors
//! `"{param_id}.momentum.moment_1"` / `moment_2`, scalars `"{param_id}.momentum.time"` and
//! `"{param_id}.__rank"`): checkpoints written by burn's `ModuleOptimizer` load here, and
//! these load into burn's.

use std::collections::HashMap;
use std::path::Path;

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::optim::GradientsParams;
use burn::prelude::*;
use burn::tensor::{DType, TensorData};
use burn_pack::{Reader, Scalar, Writer};

use crate::error::{bad_run, Result};

/// A tensor as it is stored: its values and its shape.
type StoredTensor = (Vec<f32>, Vec<usize>);

/// burn's `AdamConfig::new()` defaults.
const BETA_1: f32 = 0.9;
const BETA_2: f32 = 0.999;
const EPSILON: f32 = 1e-5;

/// One parameter's Adam state.
#[derive(Clone, Debug)]
struct Moments {
    /// Steps taken (burn counts per parameter).
    time: usize,
    /// First moment, in the parameter's row-major order.
    m1: Vec<f32>,
    /// Second moment.
    m2: Vec<f32>,
    /// The parameter's shape (for the record).
    shape: Vec<usize>,
    /// The parameter's module path (for the record; burn keeps it to match groups).
    path: String,
}

/// Adam with global-norm clipping over a module's parameters (module doc).
#[derive(Clone, Debug, Default)]
pub struct Adam {
    states: HashMap<ParamId, Moments>,
}

impl Adam {
    /// An optimiser with no state yet (the first step initialises each parameter's moments,
    /// as burn's does).
    pub fn new() -> Self {
        Self::default()
    }

    /// Clips `grads` to a global L2 norm of at most `max_norm` (as PyTorch's
    /// `clip_grad_norm_`; no clipping when the norm is not finite), then takes one Adam step
    /// of size `lr`; returns the module and the norm before clipping. Parameters without a
    /// gradient are left as they are.
    pub fn step<M: Module>(
        &mut self,
        lr: f64,
        module: M,
        mut grads: GradientsParams,
        max_norm: f64,
    ) -> (M, f64) {
        let mut take = TakeGrads {
            grads: &mut grads,
            out: HashMap::new(),
            sum_sq: 0.0,
        };
        module.visit(&mut take);
        let (mut grads, sum_sq) = (take.out, take.sum_sq);
        let norm = sum_sq.sqrt();
        if norm > max_norm && norm.is_finite() {
            let scale = (max_norm / (norm + 1e-6)) as f32;
            for g in grads.values_mut() {
                g.iter_mut().for_each(|x| *x *= scale);
            }
        }
        let mut apply = ApplyAdam {
            grads,
            states: &mut self.states,
            lr: lr as f32,
            path: vec![],
        };
        (module.map(&mut apply), norm)
    }

    /// One step down `loss` for a module held in place (a learner's field): its gradients
    /// with respect to `module`'s parameters, then [`Adam::step`]; returns the norm before
    /// clipping.
    pub fn minimise<M: Module>(
        &mut self,
        module: &mut M,
        loss: Tensor<1>,
        lr: f64,
        max_norm: f64,
    ) -> f64 {
        let grads = GradientsParams::from_grads(loss.backward(), module);
        let norm;
        (*module, norm) = self.step(lr, module.clone(), grads, max_norm);
        norm
    }

    /// Saves the state in burn's optimiser record format (burnpack; written to a temporary
    /// file and renamed, as burn's writer does).
    pub fn save(&self, path: &Path) -> Result<()> {
        let mut ids: Vec<&ParamId> = self.states.keys().collect();
        ids.sort_by_key(|id| id.val());
        let mut tensors = vec![];
        let mut scalars = vec![];
        let mut paths = vec![];
        for id in ids {
            let s = &self.states[id];
            let prefix = id.val().to_string();
            for (leaf, values) in [("moment_1", &s.m1), ("moment_2", &s.m2)] {
                let (bytes, shape, dtype) =
                    TensorData::new(values.clone(), s.shape.clone()).into_parts();
                tensors.push(burn_pack::Tensor::new(
                    format!("{prefix}.momentum.{leaf}"),
                    dtype,
                    shape,
                    Some(id.val()),
                    bytes,
                ));
            }
            scalars.push((format!("{prefix}.momentum.time"), Scalar::from(s.time)));
            scalars.push((format!("{prefix}.__rank"), Scalar::from(s.shape.len())));
            paths.push((prefix, s.path.clone()));
        }
        let mut w = Writer::new(tensors);
        for (k, v) in &scalars {
            w = w.with_scalar(k, *v);
        }
        for (k, v) in &paths {
            w = w.with_metadata(k, v);
        }
        w.overwrite(true)
            .write_to_file(path)
            .map_err(|e| bad_run(path, format!("cannot save optimiser state: {e}")))
    }

    /// Restores a state saved by [`Adam::save`] or by burn's `ModuleOptimizer` with Adam.
    pub fn load(path: &Path) -> Result<Self> {
        let bad = |detail: String| bad_run(path, detail);
        let reader = Reader::from_file(path)
            .map_err(|e| bad(format!("cannot load optimiser state: {e}")))?;
        let scalars = reader.scalars().clone();
        let paths = reader.metadata().clone();
        let tensors = reader
            .into_tensors()
            .map_err(|e| bad(format!("cannot load optimiser state: {e}")))?;
        let mut moments: HashMap<u64, [Option<StoredTensor>; 2]> = HashMap::new();
        for t in tensors {
            let (name, dtype, shape, id, bytes) = t
                .into_parts()
                .map_err(|e| bad(format!("cannot load optimiser state: {e}")))?;
            let id =
                id.ok_or_else(|| bad(format!("optimiser tensor `{name}` has no parameter id")))?;
            let slot = match name.strip_prefix(&format!("{id}.momentum.")) {
                Some("moment_1") => 0,
                Some("moment_2") => 1,
                _ => {
                    return Err(bad(format!(
                        "optimiser tensor `{name}` is not Adam's (allowed: \
                         `<id>.momentum.moment_1`, `<id>.momentum.moment_2`; no AMSGrad)"
                    )))
                }
            };
            if dtype != DType::F32 {
                return Err(bad(format!(
                    "optimiser tensor `{name}` is {dtype:?} (allowed: F32)"
                )));
            }
            let dims = shape.to_vec();
            let values = TensorData::from_bytes(bytes, shape, dtype)
                .try_into_vec::<f32>()
                .map_err(|e| bad(format!("optimiser tensor `{name}`: {e:?}")))?;
            moments.entry(id).or_default()[slot] = Some((values, dims));
        }
        let mut states = HashMap::new();
        for (id, [m1, m2]) in moments {
            let (Some((m1, shape)), Some((m2, shape2))) = (m1, m2) else {
                return Err(bad(format!(
                    "parameter {id}: one of Adam's two moments is missing"
                )));
            };
            if shape != shape2 {
                return Err(bad(format!(
                    "parameter {id}: moments of shapes {shape:?} and {shape2:?}"
                )));
            }
            let key = format!("{id}.momentum.time");
            let time = scalars
                .get(&key)
                .and_then(|s| usize::try_from(*s).ok())
                .ok_or_else(|| bad(format!("`{key}` missing or not a step count")))?;
            let path = paths.get(&id.to_string()).cloned().unwrap_or_default();
            states.insert(
                ParamId::from(id),
                Moments {
                    time,
                    m1,
                    m2,
                    shape,
                    path,
                },
            );
        }
        Ok(Self { states })
    }

    /// Steps taken so far (the largest per-parameter count; 0 before the first step).
    pub fn steps(&self) -> usize {
        self.states.values().map(|s| s.time).max().unwrap_or(0)
    }
}

/// Takes each parameter's gradient out of `grads` as values, summing their squares as
/// `nn::clip_grad_norm` does: each tensor's `Σ g²` in f32, the tensors' sums in f64.
struct TakeGrads<'a> {
    grads: &'a mut GradientsParams,
    out: HashMap<ParamId, Vec<f32>>,
    sum_sq: f64,
}

impl ModuleVisitor for TakeGrads<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.remove::<D>(param.id) {
            let g = g
                .into_data()
                .try_into_vec::<f32>()
                .expect("f32 gradients (every network here is f32)");
            self.sum_sq += sum_of_squares(&g) as f64;
            self.out.insert(param.id, g);
        }
    }
}

/// `Σ x²` in f32, added in order: what `x.powf_scalar(2.0).sum()` computes on burn-flex as
/// built here (without its `simd` feature its sum is a sequential fold; the test
/// `sum_of_squares_equals_flex_sum_bit_for_bit` says so if that changes).
fn sum_of_squares(x: &[f32]) -> f32 {
    x.iter().map(|&v| v * v).sum()
}

/// Applies one Adam step to every parameter with a gradient: burn's `AdaptiveMomentum`
/// element by element, the same operations in the same order (f32 throughout).
struct ApplyAdam<'a> {
    grads: HashMap<ParamId, Vec<f32>>,
    states: &'a mut HashMap<ParamId, Moments>,
    lr: f32,
    path: Vec<String>,
}

impl ModuleMapper for ApplyAdam<'_> {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_string());
    }

    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }

    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let Some(g) = self.grads.remove(&param.id) else {
            return param;
        };
        let (id, tensor, mapper) = param.consume();
        let require_grad = tensor.is_require_grad();
        let inner = tensor.inner();
        let shape = inner.dims().to_vec();
        let device = inner.device();
        let mut w = inner
            .into_data()
            .try_into_vec::<f32>()
            .expect("f32 parameters (every network here is f32)");
        let s = self.states.entry(id).or_insert_with(|| Moments {
            time: 0,
            m1: vec![0.0; g.len()],
            m2: vec![0.0; g.len()],
            shape: shape.clone(),
            path: self.path.join("."),
        });
        s.time += 1;
        adam_update(&mut w, s, &g, self.lr);
        let updated = Tensor::<D>::from_data(TensorData::new(w, shape), &device);
        let mut updated = Tensor::from_inner(updated);
        if require_grad {
            updated = updated.require_grad();
        }
        Param::from_mapped_value(id, updated, mapper)
    }
}

/// One Adam step of burn's `AdaptiveMomentum` over a parameter's values `w` with its moments
/// and step count `s` (already advanced: at step 1 the moments are set, not read) and
/// gradient `g`. The same operations in the same order as burn's tensor ops, element by
/// element.
fn adam_update(w: &mut [f32], s: &mut Moments, g: &[f32], lr: f32) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: AVX2 is present (checked above).
        return unsafe { adam_update_avx2(w, s, g, lr) };
    }
    adam_update_portable(w, s, g, lr)
}

/// [`adam_update_portable`] compiled for AVX2: the compiler vectorises its loops with 8-lane
/// IEEE operations (no fused multiply-add: Rust never contracts `a·b + c`), so each lane
/// rounds as the scalar code does and the results are the same bit for bit.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn adam_update_avx2(w: &mut [f32], s: &mut Moments, g: &[f32], lr: f32) {
    adam_update_portable(w, s, g, lr)
}

#[inline(always)]
fn adam_update_portable(w: &mut [f32], s: &mut Moments, g: &[f32], lr: f32) {
    let time = s.time;
    let n = w.len();
    let (m1, m2, g) = (&mut s.m1[..n], &mut s.m2[..n], &g[..n]);
    let (f1, f2) = (1.0 - BETA_1, 1.0 - BETA_2);
    let t = time as i32;
    let bias_correction2_sqrt = (1.0 - BETA_2.powi(t)).sqrt();
    let combined = bias_correction2_sqrt / (1.0 - BETA_1.powi(t));
    let eps = EPSILON * bias_correction2_sqrt;
    if time == 1 {
        // burn's first step: `g·(1 − β₁)` and `g²·(1 − β₂)` (not `0·β + …`, which would
        // turn a −0 into +0).
        for i in 0..n {
            let gi = g[i];
            m1[i] = gi * f1;
            m2[i] = (gi * gi) * f2;
        }
    } else {
        for i in 0..n {
            let gi = g[i];
            m1[i] = m1[i] * BETA_1 + gi * f1;
            m2[i] = m2[i] * BETA_2 + (gi * gi) * f2;
        }
    }
    for i in 0..n {
        w[i] -= ((m1[i] * combined) / (m2[i].sqrt() + eps)) * lr;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::{clip_grad_norm, xavier_init, Mlp};
    use burn::optim::{AdamConfig, ModuleOptimizer, OptimizerRecord};
    use burn::tensor::activation::relu;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn net(device: &Device) -> Mlp {
        xavier_init(
            Mlp::new(&[7, 33, 17, 3], device),
            ChaCha8Rng::seed_from_u64(4),
        )
    }

    /// A loss whose gradients change from step to step (inputs drawn per step).
    fn grads(m: &Mlp, step: usize, device: &Device) -> GradientsParams {
        let mut noise =
            roundup_env::rng::NormalStream::new(ChaCha8Rng::seed_from_u64(100 + step as u64));
        let x: Vec<f32> = (0..19 * 7).map(|_| 3.0 * noise.sample() as f32).collect();
        let x = Tensor::<2>::from_data(TensorData::new(x, [19, 7]), device);
        let loss = relu(m.forward(x)).powf_scalar(2.0).mean();
        GradientsParams::from_grads(loss.backward(), m)
    }

    fn values(m: &Mlp) -> Vec<u32> {
        crate::nn::flat_params(m)
            .into_iter()
            .flat_map(|t| crate::nn::to_vec(t).into_iter().map(f32::to_bits))
            .collect()
    }

    /// burn's path: `clip_grad_norm` then `ModuleOptimizer::step`.
    fn burn_step(o: &mut ModuleOptimizer, m: Mlp, g: GradientsParams, clip: f64) -> (Mlp, f64) {
        let mut g = g;
        let norm = clip_grad_norm(&m, &mut g, clip);
        (o.step(3e-3, m, g), norm)
    }

    #[test]
    fn flat_adam_equals_burns_clip_and_adam_bit_for_bit() {
        let device = Device::flex().autodiff();
        // 0.05 clips every step, 1e9 none: both branches.
        for clip in [0.05, 1e9] {
            let (mut ours, mut theirs) = (net(&device), net(&device));
            let (mut a, mut b) = (Adam::new(), AdamConfig::new().init());
            for step in 0..6 {
                let (g1, g2) = (grads(&ours, step, &device), grads(&theirs, step, &device));
                let (m, n1) = a.step(3e-3, ours, g1, clip);
                ours = m;
                let (m, n2) = burn_step(&mut b, theirs, g2, clip);
                theirs = m;
                assert_eq!(
                    n1.to_bits(),
                    n2.to_bits(),
                    "norm at step {step}, clip {clip}"
                );
                assert_eq!(
                    values(&ours),
                    values(&theirs),
                    "weights at step {step}, clip {clip}"
                );
            }
            assert!(clip > 1.0 || a.steps() == 6);
        }
    }

    /// Checkpoints: burn's record loads here and ours into burn's, and either way the next
    /// steps are the same as an optimiser that never stopped.
    #[test]
    fn flat_adam_state_round_trips_through_burns_record_format() {
        let device = Device::flex().autodiff();
        let dir = std::env::temp_dir().join(format!("roundup-optim-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (mut ours, mut theirs) = (net(&device), net(&device));
        let (mut a, mut b) = (Adam::new(), AdamConfig::new().init());
        for step in 0..3 {
            let (g1, g2) = (grads(&ours, step, &device), grads(&theirs, step, &device));
            ours = a.step(3e-3, ours, g1, 0.5).0;
            theirs = burn_step(&mut b, theirs, g2, 0.5).0;
        }
        let (ours_file, burns_file) = (dir.join("ours.bpk"), dir.join("burns.bpk"));
        a.save(&ours_file).unwrap();
        b.to_record().save(&burns_file).unwrap();
        // Resumed: ours from burn's file, burn's from ours (each with the module whose
        // parameter ids its record is keyed by).
        let mut a2 = Adam::load(&burns_file).unwrap();
        let mut b2 = AdamConfig::new()
            .init()
            .load_record(OptimizerRecord::load(&ours_file).unwrap());
        assert_eq!(a2.steps(), 3);
        let (mut from_burns, mut from_ours) = (theirs.clone(), ours.clone());
        for step in 3..6 {
            let g = |m: &Mlp| grads(m, step, &device);
            let (g1, g2) = (g(&ours), g(&theirs));
            let (g3, g4) = (g(&from_burns), g(&from_ours));
            ours = a.step(3e-3, ours, g1, 0.5).0;
            theirs = burn_step(&mut b, theirs, g2, 0.5).0;
            from_burns = a2.step(3e-3, from_burns, g3, 0.5).0;
            from_ours = burn_step(&mut b2, from_ours, g4, 0.5).0;
            let v = values(&ours);
            assert_eq!(v, values(&theirs), "step {step}");
            assert_eq!(
                v,
                values(&from_burns),
                "ours resumed from burn's record, step {step}"
            );
            assert_eq!(
                v,
                values(&from_ours),
                "burn's resumed from ours, step {step}"
            );
        }
        std::fs::remove_dir_all(&dir).ok();
    }

    /// The clipping norm's per-tensor sums are burn-flex's own (so the norm is bit for bit
    /// the norm of `nn::clip_grad_norm`); lengths around the SIMD widths and odd tails.
    #[test]
    fn sum_of_squares_equals_flex_sum_bit_for_bit() {
        let device = Device::flex();
        let mut noise = roundup_env::rng::NormalStream::new(ChaCha8Rng::seed_from_u64(9));
        for n in [1usize, 7, 8, 63, 64, 65, 1000, 4097, 70_001] {
            let x: Vec<f32> = (0..n).map(|_| noise.sample() as f32 * 0.3).collect();
            let t = Tensor::<1>::from_data(TensorData::new(x.clone(), [n]), &device);
            let flex: f32 = t.powf_scalar(2.0).sum().into_scalar();
            assert_eq!(sum_of_squares(&x).to_bits(), flex.to_bits(), "length {n}");
        }
    }

    #[test]
    fn a_record_that_is_not_adams_is_refused_naming_the_tensor() {
        let dir = std::env::temp_dir().join(format!("roundup-optim-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("sgd.bpk");
        let (bytes, shape, dtype) = TensorData::new(vec![0f32; 3], [3]).into_parts();
        Writer::new(vec![burn_pack::Tensor::new(
            "7.velocity".into(),
            dtype,
            shape,
            Some(7),
            bytes,
        )])
        .write_to_file(&path)
        .unwrap();
        let e = Adam::load(&path).unwrap_err().to_string();
        assert!(e.contains("7.velocity") && e.contains("moment_1"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
