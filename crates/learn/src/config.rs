//! Training configuration: one struct, every field documented, defaults from the spec
//! (A38–A42, §4.5, §4.7): the keys every learner reads at the top, each algorithm's own in
//! its section (`[commnet]`, `[qmix]`, `[ncc]`, `[maddpg]`, `[hccl]`). `configs/algo/<algo>.toml`
//! holds what an algorithm changes from these defaults; `--set key=value` (`--set
//! hccl.lambda_scd=0`) overrides single keys. Unknown keys and out-of-range values are
//! rejected with the field's name.

use serde::{Deserialize, Serialize};

use crate::error::{LearnError, Result};

/// The learning algorithms.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Algo {
    /// Independent DQN with individual rewards (no mixer).
    Idqn,
    /// VDN: `Q_tot = Σ_i Q_i`, team reward.
    Vdn,
    /// QMIX: monotonic hypernetwork mixer on the global state, team reward.
    Qmix,
    /// CommNet agents (mean of the neighbours' hidden states), trained like IDQN.
    #[serde(rename = "commnet")]
    CommNet,
    /// NCC-VDN: neighbourhood cognition consistency (GCN, cognition VAE, KL, reconstruction) on VDN.
    NccVdn,
    /// MADDPG: centralised critic, Gumbel straight-through actors, individual rewards.
    Maddpg,
    /// HCCL (the paper's method): MADDPG with dynamic communication (Bi-LSTM hard attention,
    /// soft attention), hierarchical cognitive consistency (SCD/TCD/GCD) and opponent graph
    /// reasoning with its intrinsic reward.
    Hccl,
}

/// Who moves the targets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TargetMode {
    /// The scenario's scripted escape strategy.
    Scripted,
    /// Targets co-trained by their own MADDPG actors while the UAVs train (spec §4.1.4; the
    /// paper's "learned strategy", Fig. 16); the scenario's strategy becomes `external`.
    Learned,
}

/// How HCCL forms the subtask groups of its global cognition and TCD.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Assignment {
    /// Balanced partition by local-cognition similarity (spec A28).
    Cognition,
    /// Each UAV joins its nearest active target's group, unbalanced (the paper's "with
    /// neighborhoods" ablation, A30).
    Nearest,
}

impl Algo {
    /// The algorithm's name as in configs and run directories.
    pub fn name(self) -> &'static str {
        match self {
            Algo::Idqn => "idqn",
            Algo::Vdn => "vdn",
            Algo::Qmix => "qmix",
            Algo::CommNet => "commnet",
            Algo::NccVdn => "ncc_vdn",
            Algo::Maddpg => "maddpg",
            Algo::Hccl => "hccl",
        }
    }

    /// Every algorithm, in the order of the paper's tables.
    pub const ALL: [Algo; 7] = [
        Algo::Idqn,
        Algo::Vdn,
        Algo::Qmix,
        Algo::CommNet,
        Algo::NccVdn,
        Algo::Maddpg,
        Algo::Hccl,
    ];

    /// The algorithm called `name`.
    pub fn from_name(name: &str) -> Option<Algo> {
        Algo::ALL.into_iter().find(|a| a.name() == name)
    }
}

/// Everything a training run needs (see the module doc).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Algorithm: `idqn`, `vdn`, `qmix`, `commnet`, `ncc_vdn`, `maddpg` or `hccl`.
    pub algo: Algo,
    /// Scenario id or TOML path (default `roundup_env::registry::DEFAULT_SCENARIO`, the
    /// paper's main scenario with its reward made learnable: docs/env.md, reward versions).
    pub scenario: String,
    /// Training episodes (paper Table 2: 2000).
    pub episodes: usize,
    /// Targets: `scripted` (the scenario's strategy) or `learned` (co-trained MADDPG actors,
    /// spec §4.1.4).
    pub targets: TargetMode,
    /// Master seed: env resets, exploration, replay sampling and network init derive from it.
    pub seed: u64,
    /// Adam learning rate (Table 2: 1e-3).
    pub lr: f64,
    /// Discount γ (Table 2: 0.9).
    pub gamma: f64,
    /// Minibatch size in transitions (Table 2: 64).
    pub batch_size: usize,
    /// Replay capacity in transitions (NCC demo: 1e5).
    pub buffer_size: usize,
    /// Transitions collected before the first update (A38: 2000).
    pub warmup: usize,
    /// One update every this many environment steps (A38: 1; 2–4 for speed). 2: the rate of
    /// the paper's experiments here (issue 37, docs/learn.md "Deviations"), where every learner
    /// does at least as well as at 4 and HCCL at 1 would take ~100 min a run.
    pub train_every: usize,
    /// Global gradient-norm clip (A38: 10).
    pub grad_clip: f64,
    /// Hidden width of the agent network (spec §4.7: 64).
    pub hidden: usize,
    /// ε-greedy: initial exploration rate.
    pub eps_start: f64,
    /// ε-greedy: final exploration rate (A38: 0.05).
    pub eps_end: f64,
    /// ε-greedy: episodes of linear decay (A38: 1000).
    pub eps_episodes: usize,
    /// Hard target-network copy every this many episodes (A38: 20).
    pub target_update_episodes: usize,
    /// Double-Q targets (pymarl); false = the NCC demo's plain max.
    pub double_q: bool,
    /// Greedy evaluation every this many training episodes (A40: 50).
    pub eval_every: usize,
    /// Episodes per periodic evaluation (A40: 20, fixed seeds).
    pub eval_episodes: usize,
    /// Episodes of the final greedy evaluation (A40: 200).
    pub final_eval_episodes: usize,
    /// Full checkpoint for `--resume` (weights, optimiser, replay, random streams) every this
    /// many episodes (0 = only at the end).
    pub checkpoint_every: usize,
    /// Decisions every this many steps (not in the paper; 1 = every step, the paper): a UAV's
    /// action is held for `action_repeat` steps, a transition spans them (rewards summed with
    /// γ, bootstrapping with γ^k), in training and evaluation alike. Scripted targets only.
    pub action_repeat: usize,
    /// n-step returns (not in the paper; 1 = one-step TD, the paper): a replay row holds the
    /// γ-discounted rewards of the next `n_step` decisions and bootstraps from the state
    /// after them with γ^n (fewer at an episode's end; none at a terminal state). Scripted
    /// targets only.
    pub n_step: usize,
    /// The share of the team's reward in the reward each UAV is trained on (not in the
    /// paper; 0 = its own, eqs. 35-41): every UAV learns from `(1 − w)·r_i + w·mean_j r_j`,
    /// so `1` (or `true`) is the shared reward of cooperative MARL suites. It matters to the
    /// learners that train each UAV on its own reward (IDQN, CommNet, MADDPG, HCCL); VDN,
    /// NCC-VDN and QMIX train on the team sum already (for them it changes only rounding).
    /// HCCL's intrinsic reward stays each UAV's own. Logged returns are the environment's.
    #[serde(deserialize_with = "share_or_bool")]
    pub team_reward: f64,
    /// Teacher episodes (not in the paper; 0 = off): every this many training episodes one
    /// is played by the scripted heuristic team instead of the learner; its transitions go
    /// to the replay like any other (the learners are off-policy), so successful roundups
    /// are in the data from the start. Their outcomes are logged as `charts/teacher`, and
    /// they are left out of `charts/success_rate`. Evaluations are the learner's alone.
    pub teacher_every: usize,
    /// Teacher episodes stop after this many training episodes (0 = never).
    pub teacher_until: usize,
    /// Guided starts (not in the paper; 0 = off; Jump-Start RL, Uchendu et al. 2023): over
    /// the first this many training episodes, the scripted heuristic team acts for the first
    /// `h` steps of an episode and the learner (ε-greedy) from then on, so the learner meets
    /// rings the heuristic has formed long before it could form one itself. `h` is drawn
    /// uniformly from `[0, guide_steps·(1 − episode/guide_episodes)]`: the head start
    /// shrinks to nothing. The guide's transitions go to the replay like the learner's.
    /// Evaluations are the learner's alone. Scripted targets only.
    pub guide_episodes: usize,
    /// Guided starts: the longest head start, at episode 0 (steps).
    pub guide_steps: usize,
    /// Joint back-off exploration (not in the paper; 0 = off; results/learnability.md,
    /// "Would backing off free them?"): over the first this many training episodes, an
    /// episode is played with [`roundup_env::unpin::UnpinBackoff`] with probability
    /// `1 − episode/unpin_episodes`: once an active target has been pinned at a wall
    /// (within `reward.round_wall_margin`, 0.05 if that is 0) for `unpin_after` steps, every
    /// UAV within `unpin_reach` of it backs straight off for `unpin_steps` steps, the joint
    /// move that frees a target fleeing deterministically and that per-UAV noise almost
    /// never makes. The played (overridden) actions go to the replay; evaluations are the
    /// learner's alone.
    pub unpin_episodes: usize,
    /// Joint back-off: pinned steps before the UAVs back off.
    pub unpin_after: usize,
    /// Joint back-off: steps each back-off lasts.
    pub unpin_steps: usize,
    /// Joint back-off: UAVs within this distance of the pinned target back off (the
    /// targets' perception range is 0.5).
    pub unpin_reach: f64,
    /// Warm start (not in the paper; "" = off): the learner's weights (and its target
    /// networks') are loaded from this file before the first episode: the `model.safetensors`
    /// of a run of the same algorithm and sizes, or a behaviour-cloned policy written by
    /// `roundup imitate --save-model` (VDN/IDQN). A relative path is read from the working
    /// directory.
    pub init_weights: String,
    /// Refuse a run whose estimated memory (replay at capacity, networks, optimiser) exceeds
    /// this many MiB (0 = the memory the machine has available, `MemAvailable`).
    pub max_memory_mib: u64,
    /// Curriculum (not in the paper; 0 = off, default 1000 — a documented deviation, see
    /// results/learnability.md): over the first this many training episodes
    /// the targets' perception range rises linearly from `curriculum_perception_start` to the
    /// scenario's value (then stays there). Evaluations always use the full scenario.
    pub curriculum_episodes: usize,
    /// Curriculum: the targets' perception range at episode 0 (0.01: they wander and
    /// never flee).
    pub curriculum_perception_start: f64,
    /// CommNet's own keys (`[commnet]`).
    pub commnet: CommNetConfig,
    /// QMIX's own keys (`[qmix]`).
    pub qmix: QmixConfig,
    /// NCC-VDN's own keys (`[ncc]`).
    pub ncc: NccConfig,
    /// The actor-critic keys of MADDPG, which HCCL shares (`[maddpg]`).
    pub maddpg: MaddpgConfig,
    /// HCCL's own keys (`[hccl]`).
    pub hccl: HcclConfig,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            algo: Algo::Vdn,
            scenario: roundup_env::registry::DEFAULT_SCENARIO.into(),
            episodes: 2000,
            targets: TargetMode::Scripted,
            seed: 0,
            lr: 1e-3,
            gamma: 0.9,
            batch_size: 64,
            buffer_size: 100_000,
            warmup: 2000,
            train_every: 2,
            grad_clip: 10.0,
            hidden: 64,
            eps_start: 1.0,
            eps_end: 0.05,
            eps_episodes: 1000,
            target_update_episodes: 20,
            double_q: true,
            eval_every: 50,
            eval_episodes: 20,
            final_eval_episodes: 200,
            checkpoint_every: 100,
            action_repeat: 1,
            n_step: 1,
            team_reward: 0.0,
            teacher_every: 0,
            teacher_until: 0,
            guide_episodes: 0,
            guide_steps: 100,
            unpin_episodes: 0,
            unpin_after: 10,
            unpin_steps: 10,
            unpin_reach: 0.75,
            init_weights: String::new(),
            max_memory_mib: 0,
            curriculum_episodes: 1000,
            curriculum_perception_start: 0.01,
            commnet: CommNetConfig::default(),
            qmix: QmixConfig::default(),
            ncc: NccConfig::default(),
            maddpg: MaddpgConfig::default(),
            hccl: HcclConfig::default(),
        }
    }
}

/// CommNet (`[commnet]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CommNetConfig {
    /// Communication rounds (spec §4.7: 2).
    pub rounds: usize,
}

impl Default for CommNetConfig {
    fn default() -> Self {
        Self { rounds: 2 }
    }
}

/// QMIX (`[qmix]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QmixConfig {
    /// Mixing embedding width (pymarl: 32).
    pub embed: usize,
    /// Hypernetwork hidden width (pymarl: 64).
    pub hyper: usize,
}

impl Default for QmixConfig {
    fn default() -> Self {
        Self {
            embed: 32,
            hyper: 64,
        }
    }
}

/// NCC-VDN (`[ncc]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NccConfig {
    /// Cognition dimension (NCC demo: = hidden 32; spec §4.7: 32).
    pub cognition_dim: usize,
    /// Weight of the neighbour KL (NCC demo α_KL: 0.1).
    pub alpha_kl: f64,
    /// Weight of the observation reconstruction (NCC demo α_L2: 0.1).
    pub alpha_rec: f64,
}

impl Default for NccConfig {
    fn default() -> Self {
        Self {
            cognition_dim: 32,
            alpha_kl: 0.1,
            alpha_rec: 0.1,
        }
    }
}

/// MADDPG's actor-critic keys, shared by HCCL (`[maddpg]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MaddpgConfig {
    /// Critic hidden width (spec §4.7: 128).
    pub critic_hidden: usize,
    /// Polyak rate of the target networks (openai maddpg: 0.01).
    pub tau: f64,
}

impl Default for MaddpgConfig {
    fn default() -> Self {
        Self {
            critic_hidden: 128,
            tau: 0.01,
        }
    }
}

/// HCCL (`[hccl]`): sizes, loss weights and the switches of the paper's ablations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HcclConfig {
    /// soft-attention (query/key/value) width (spec A31: 32).
    pub attention_dim: usize,
    /// Bi-LSTM hidden width per direction of the hard attention (A31: 32).
    pub lstm_hidden: usize,
    /// cognition latent dimension d_c, local and global (A31: 16).
    pub cognition_dim: usize,
    /// width of the opponent graph-attention predictor (A31: 32).
    pub gat_dim: usize,
    /// weight of SCD, local ‖ sg(global) cognition, in the actor loss (eq. 27, A26: 1).
    pub lambda_scd: f64,
    /// weight of TCD, local ‖ same-group comm neighbours, in the actor loss (eq. 27: 1).
    pub lambda_tcd: f64,
    /// weight of GCD, global ‖ same-group agents, in the critic loss (eq. 20, A16: 0.2).
    pub lambda_gcd: f64,
    /// weight of each cognition reconstruction term (A27: 0.1).
    pub lambda_rec: f64,
    /// weight of each cognition's VAE prior KL(q ‖ N(0, I)) (not in the paper or spec:
    /// without it σ collapsed and SCD exploded, see docs/hccl.md; 0 = the spec's losses).
    pub lambda_prior: f64,
    /// weight λ_in of the opponent-prediction error in the reward (eq. 34, A16: 0.2).
    pub lambda_in: f64,
    /// sign of that term: -1 = penalty as eq. 34 (A17), +1 = curiosity bonus.
    pub intrinsic_sign: f64,
    /// opponent graph reasoning on (false = the "w/o opponent reasoning" ablation:
    /// no predictor, no prediction inputs, no intrinsic reward).
    pub opponent_reasoning: bool,
    /// groups by `cognition` (balanced partition, A28) or `nearest` target (A30).
    pub assignment: Assignment,
    /// Bi-LSTM hard attention on (false: every comm link is kept, W_h = c_ij).
    pub hard_attention: bool,
    /// soft attention on (false: uniform weights over the kept links).
    pub soft_attention: bool,
    /// Message weights renormalised over the kept hard links (not in the paper; false = the
    /// softmax over every comm neighbour times the 0/1 links, as eqs. 10–11 read, whose
    /// messages are smaller in training, with sampled links, than at evaluation).
    pub renormalise_messages: bool,
    /// Every this many updates, log the gradient norm of each actor-loss term
    /// (`diag/grad_actor_*`, from one extra pass per term; 0 = off). A diagnostic: the
    /// updates themselves are the same with it on or off.
    pub grad_terms_every: usize,
}

impl Default for HcclConfig {
    fn default() -> Self {
        Self {
            attention_dim: 32,
            lstm_hidden: 32,
            cognition_dim: 16,
            gat_dim: 32,
            lambda_scd: 1.0,
            lambda_tcd: 1.0,
            lambda_gcd: 0.2,
            lambda_rec: 0.1,
            lambda_prior: 0.1,
            lambda_in: 0.2,
            intrinsic_sign: -1.0,
            opponent_reasoning: true,
            assignment: Assignment::Cognition,
            hard_attention: true,
            soft_attention: true,
            renormalise_messages: false,
            grad_terms_every: 0,
        }
    }
}

/// The flat keys of configs written before the per-algorithm sections, and where each went
/// (`(old key, section, key)`): old run directories and `--set lambda_scd=0` keep working.
const MOVED_KEYS: [(&str, &str, &str); 23] = [
    ("commnet_rounds", "commnet", "rounds"),
    ("qmix_embed", "qmix", "embed"),
    ("qmix_hyper", "qmix", "hyper"),
    ("ncc_cognition_dim", "ncc", "cognition_dim"),
    ("ncc_alpha_kl", "ncc", "alpha_kl"),
    ("ncc_alpha_rec", "ncc", "alpha_rec"),
    ("critic_hidden", "maddpg", "critic_hidden"),
    ("tau", "maddpg", "tau"),
    ("hccl_attention_dim", "hccl", "attention_dim"),
    ("hccl_lstm_hidden", "hccl", "lstm_hidden"),
    ("hccl_cognition_dim", "hccl", "cognition_dim"),
    ("hccl_gat_dim", "hccl", "gat_dim"),
    ("lambda_scd", "hccl", "lambda_scd"),
    ("lambda_tcd", "hccl", "lambda_tcd"),
    ("lambda_gcd", "hccl", "lambda_gcd"),
    ("lambda_rec", "hccl", "lambda_rec"),
    ("lambda_prior", "hccl", "lambda_prior"),
    ("lambda_in", "hccl", "lambda_in"),
    ("intrinsic_sign", "hccl", "intrinsic_sign"),
    ("opponent_reasoning", "hccl", "opponent_reasoning"),
    ("assignment", "hccl", "assignment"),
    ("hard_attention", "hccl", "hard_attention"),
    ("soft_attention", "hccl", "soft_attention"),
];

/// Moves the old flat keys into their sections (a flat key given beside its section wins:
/// it is an override).
fn move_flat_keys(table: &mut toml::Table) {
    for (old, section, key) in MOVED_KEYS {
        if let Some(v) = table.remove(old) {
            let sec = table
                .entry(section.to_string())
                .or_insert_with(|| toml::Value::Table(Default::default()));
            if let toml::Value::Table(t) = sec {
                t.insert(key.to_string(), v);
            }
        }
    }
}

/// A share in [0, 1], or a boolean for 0 / 1 (the first runs wrote `team_reward = true`).
fn share_or_bool<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<f64, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum ShareOrBool {
        Share(f64),
        Flag(bool),
    }
    Ok(match ShareOrBool::deserialize(d)? {
        ShareOrBool::Share(w) => w,
        ShareOrBool::Flag(b) => b as u8 as f64,
    })
}

fn bad(field: &str, value: impl std::fmt::Display, allowed: &str) -> LearnError {
    LearnError::InvalidConfig {
        field: field.into(),
        value: value.to_string(),
        allowed: allowed.into(),
    }
}

impl TrainConfig {
    /// Parses TOML (unknown keys rejected) and validates.
    pub fn from_toml_str(text: &str) -> Result<Self> {
        let mut table: toml::Table = text
            .parse()
            .map_err(|e: toml::de::Error| LearnError::Parse(e.to_string()))?;
        move_flat_keys(&mut table);
        let c: TrainConfig = table
            .try_into()
            .map_err(|e: toml::de::Error| LearnError::Parse(e.to_string()))?;
        c.validate()?;
        Ok(c)
    }

    /// The configuration as TOML (`config.resolved.toml`).
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("a TrainConfig always serialises")
    }

    /// Applies `key=value` overrides, then validates.
    pub fn with_overrides(&self, overrides: &[String]) -> Result<Self> {
        // An old flat key (`lambda_scd=0`) names its new place (`hccl.lambda_scd=0`).
        let overrides: Vec<String> = overrides
            .iter()
            .map(|o| {
                let (key, value) = o.split_once('=').unwrap_or((o.as_str(), ""));
                match MOVED_KEYS.iter().find(|(old, _, _)| *old == key.trim()) {
                    Some((_, section, new)) => format!("{section}.{new}={value}"),
                    None => o.clone(),
                }
            })
            .collect();
        let text = roundup_env::config::apply_toml_overrides(&self.to_toml_string(), &overrides)?;
        Self::from_toml_str(&text)
    }

    /// Checks every value; the error names the field and the allowed range.
    pub fn validate(&self) -> Result<()> {
        let pos = |f: &str, v: usize| {
            if v >= 1 {
                Ok(())
            } else {
                Err(bad(f, v, "an integer >= 1"))
            }
        };
        pos("episodes", self.episodes)?;
        pos("batch_size", self.batch_size)?;
        pos("buffer_size", self.buffer_size)?;
        pos("train_every", self.train_every)?;
        pos("hidden", self.hidden)?;
        pos("target_update_episodes", self.target_update_episodes)?;
        pos("qmix.embed", self.qmix.embed)?;
        pos("commnet.rounds", self.commnet.rounds)?;
        pos("maddpg.critic_hidden", self.maddpg.critic_hidden)?;
        if !(self.maddpg.tau > 0.0 && self.maddpg.tau <= 1.0) {
            return Err(bad("maddpg.tau", self.maddpg.tau, "a number in (0, 1]"));
        }
        pos("ncc.cognition_dim", self.ncc.cognition_dim)?;
        for (f, v) in [
            ("ncc.alpha_kl", self.ncc.alpha_kl),
            ("ncc.alpha_rec", self.ncc.alpha_rec),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(f, v, "a finite number >= 0"));
            }
        }
        pos("qmix.hyper", self.qmix.hyper)?;
        pos("hccl.attention_dim", self.hccl.attention_dim)?;
        pos("hccl.lstm_hidden", self.hccl.lstm_hidden)?;
        pos("hccl.cognition_dim", self.hccl.cognition_dim)?;
        pos("hccl.gat_dim", self.hccl.gat_dim)?;
        for (f, v) in [
            ("hccl.lambda_scd", self.hccl.lambda_scd),
            ("hccl.lambda_tcd", self.hccl.lambda_tcd),
            ("hccl.lambda_gcd", self.hccl.lambda_gcd),
            ("hccl.lambda_rec", self.hccl.lambda_rec),
            ("hccl.lambda_prior", self.hccl.lambda_prior),
            ("hccl.lambda_in", self.hccl.lambda_in),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(f, v, "a finite number >= 0"));
            }
        }
        if self.hccl.intrinsic_sign != -1.0 && self.hccl.intrinsic_sign != 1.0 {
            return Err(bad(
                "hccl.intrinsic_sign",
                self.hccl.intrinsic_sign,
                "-1 or 1",
            ));
        }
        pos("eval_every", self.eval_every)?;
        // Zero would log an evaluation of no episodes (a success rate of 0 that was never measured).
        pos("eval_episodes", self.eval_episodes)?;
        if self.seed > i64::MAX as u64 {
            return Err(bad(
                "seed",
                self.seed,
                "an integer in [0, 9223372036854775807] (TOML's integers)",
            ));
        }
        pos("final_eval_episodes", self.final_eval_episodes)?;
        if !(self.lr > 0.0 && self.lr < 1.0) {
            return Err(bad("lr", self.lr, "a number in (0, 1)"));
        }
        if !(0.0..1.0).contains(&self.gamma) {
            return Err(bad("gamma", self.gamma, "a number in [0, 1)"));
        }
        if self.grad_clip.is_nan() || self.grad_clip <= 0.0 {
            return Err(bad("grad_clip", self.grad_clip, "a number > 0"));
        }
        for (f, v) in [("eps_start", self.eps_start), ("eps_end", self.eps_end)] {
            if !(0.0..=1.0).contains(&v) {
                return Err(bad(f, v, "a number in [0, 1]"));
            }
        }
        if self.warmup < self.batch_size {
            return Err(bad("warmup", self.warmup, "an integer >= batch_size"));
        }
        // The range the environment accepts for a target's perception (checked here, not
        // at the first episode, after the run directory was made).
        if !(self.curriculum_perception_start > 0.0 && self.curriculum_perception_start <= 1e6) {
            return Err(bad(
                "curriculum_perception_start",
                self.curriculum_perception_start,
                "a finite number in (0, 1e6]",
            ));
        }
        if !(1..=50).contains(&self.action_repeat) {
            return Err(bad(
                "action_repeat",
                self.action_repeat,
                "an integer in [1, 50]",
            ));
        }
        if self.action_repeat > 1 && self.targets == TargetMode::Learned {
            return Err(bad(
                "action_repeat",
                self.action_repeat,
                "1 with learned targets (they decide every step)",
            ));
        }
        if !(0.0..=1.0).contains(&self.team_reward) {
            return Err(bad(
                "team_reward",
                self.team_reward,
                "a number in [0, 1] (or true / false)",
            ));
        }
        if !(1..=100).contains(&self.n_step) {
            return Err(bad("n_step", self.n_step, "an integer in [1, 100]"));
        }
        if self.n_step > 1 && self.algo == Algo::Hccl {
            return Err(bad(
                "n_step",
                self.n_step,
                "1 for hccl (its opponent predictor learns the targets' one-step motion from the replay's next state)",
            ));
        }
        if self.n_step > 1 && self.targets == TargetMode::Learned {
            return Err(bad(
                "n_step",
                self.n_step,
                "1 with learned targets (their buffer is one-step)",
            ));
        }
        if self.teacher_every > 0 && self.targets == TargetMode::Learned {
            return Err(bad(
                "teacher_every",
                self.teacher_every,
                "0 with learned targets (the teacher plays against scripted targets)",
            ));
        }
        if self.guide_episodes > 0 && self.guide_steps == 0 {
            return Err(bad(
                "guide_steps",
                self.guide_steps,
                "an integer >= 1 when guide_episodes > 0",
            ));
        }
        if self.guide_episodes > 0 && self.targets == TargetMode::Learned {
            return Err(bad(
                "guide_episodes",
                self.guide_episodes,
                "0 with learned targets (the guide plays against scripted targets)",
            ));
        }
        if self.unpin_episodes > 0 {
            if self.unpin_after == 0 {
                return Err(bad(
                    "unpin_after",
                    self.unpin_after,
                    "an integer >= 1 when unpin_episodes > 0",
                ));
            }
            if self.unpin_steps == 0 {
                return Err(bad(
                    "unpin_steps",
                    self.unpin_steps,
                    "an integer >= 1 when unpin_episodes > 0",
                ));
            }
            if !(self.unpin_reach > 0.0 && self.unpin_reach.is_finite()) {
                return Err(bad(
                    "unpin_reach",
                    self.unpin_reach,
                    "a number > 0 when unpin_episodes > 0",
                ));
            }
        }
        if self.buffer_size < self.warmup {
            return Err(bad("buffer_size", self.buffer_size, "an integer >= warmup"));
        }
        Ok(())
    }

    /// Whether training episode `episode` (0-based) is played by the teacher.
    pub fn is_teacher_episode(&self, episode: usize) -> bool {
        self.teacher_every > 0
            && episode.is_multiple_of(self.teacher_every)
            && (self.teacher_until == 0 || episode < self.teacher_until)
    }

    /// The guide's head start (steps) in training episode `episode` (0-based) for a draw
    /// `u` in [0, 1): 0 when guided starts are off or over.
    pub fn guide_head_start(&self, episode: usize, u: f64) -> usize {
        if self.guide_episodes == 0 || episode >= self.guide_episodes {
            return 0;
        }
        let cap = self.guide_steps as f64 * (1.0 - episode as f64 / self.guide_episodes as f64);
        (u * cap).floor() as usize
    }

    /// Whether training episode `episode` (0-based) is played with the joint back-off, for
    /// a draw `u` in [0, 1): with probability `1 − episode/unpin_episodes`, never after.
    pub fn is_unpin_episode(&self, episode: usize, u: f64) -> bool {
        self.unpin_episodes > 0
            && episode < self.unpin_episodes
            && u < 1.0 - episode as f64 / self.unpin_episodes as f64
    }

    /// The targets' perception range at training episode `episode` (0-based) under the
    /// curriculum, given the scenario's `full` value; `full` when the curriculum is off.
    pub fn curriculum_perception(&self, episode: usize, full: f64) -> f64 {
        if self.curriculum_episodes == 0 || episode >= self.curriculum_episodes {
            return full;
        }
        let f = episode as f64 / self.curriculum_episodes as f64;
        let start = self.curriculum_perception_start;
        start + f * (full - start)
    }

    /// ε of the ε-greedy schedule at training episode `episode` (0-based): linear decay.
    pub fn epsilon(&self, episode: usize) -> f64 {
        if self.eps_episodes == 0 {
            return self.eps_end;
        }
        let f = (episode as f64 / self.eps_episodes as f64).min(1.0);
        self.eps_start + f * (self.eps_end - self.eps_start)
    }
}
