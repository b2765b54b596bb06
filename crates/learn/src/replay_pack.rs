//! The replay buffer packed small enough to carry a run between machines: most of its rows
//! are rebuilt by replaying the stored actions through the simulator.
//!
//! A checkpoint's `replay.bin` is most of its size (2.7 KB per row at S2's sizes, 5.8 KB at
//! S3's: 269 / 581 MB for the default 100 000 rows). Every row of a training episode is
//! what the simulator gave for the actions taken, from `reset(mix_seed(seed, episode))` with
//! the episode's curriculum perception (the trainer's rollout, [`crate::trainer`]). So the
//! pack keeps, per episode, only the UAVs' actions (N bytes a row), and verbatim only the
//! oldest episode's rows, whose start the buffer has overwritten. Unpacking replays the
//! episodes and checks the result against the original's length and CRC-32C, so a pack
//! either gives the original bytes or an error, never a near copy: resuming from it is the
//! same run bit for bit.
//!
//! Episode boundaries are where a row's observation is not the previous row's next
//! observation (the rollout copies one into the other within an episode); the last row
//! ends an episode (checkpoints come at episode ends). Packing covers the default rollout:
//! scripted targets, `n_step = 1`, `action_repeat = 1`, no called back-off.

use std::path::{Path, PathBuf};

use roundup_env::rng::mix_seed;
use roundup_env::{RoundupEnv, ScenarioConfig};

use crate::config::{TargetMode, TrainConfig};
use crate::error::{bad_run, LearnError, Result};
use crate::persist::io;
use crate::replay::{bootstrap, learner_rewards, ReplayBuffer, TransitionRef};
use crate::run::{checkpoint_dir, read_run, Manifest, CHECKPOINT_COMPLETE};
use crate::tensorboard::crc32c;

const MAGIC: &[u8; 8] = b"RUPACK01";

/// The packed replay's file in a carried run's checkpoint, in place of `replay.bin`.
pub const PACK_FILE: &str = "replay.pack";

fn unsupported(field: &str, value: String, allowed: &str) -> LearnError {
    LearnError::InvalidConfig {
        field: field.into(),
        value,
        allowed: format!("{allowed} to pack the replay (`roundup pack`)"),
    }
}

/// Whether the run's rollout is one [`pack`] can rebuild.
fn check_packable(cfg: &TrainConfig, scenario: &ScenarioConfig) -> Result<()> {
    if cfg.targets == TargetMode::Learned {
        return Err(unsupported("targets", "learned".into(), "scripted"));
    }
    if cfg.n_step != 1 {
        return Err(unsupported("n_step", cfg.n_step.to_string(), "1"));
    }
    if cfg.action_repeat != 1 {
        return Err(unsupported(
            "action_repeat",
            cfg.action_repeat.to_string(),
            "1",
        ));
    }
    if scenario.uav.backoff_call_steps != 0 {
        let steps = scenario.uav.backoff_call_steps.to_string();
        return Err(unsupported("uav.backoff_call_steps", steps, "0"));
    }
    Ok(())
}

fn bits_equal(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

fn malformed(detail: &str) -> LearnError {
    LearnError::BadPack(detail.into())
}

/// Packs `replay` (the bytes of a checkpoint's `replay.bin`) of a run trained with `cfg` on
/// `scenario` whose checkpoint was taken after `episodes_done` episodes, and checks that
/// [`unpack`] gives the bytes back before returning the pack.
pub fn pack(
    replay: &[u8],
    cfg: &TrainConfig,
    scenario: &ScenarioConfig,
    episodes_done: usize,
) -> Result<Vec<u8>> {
    check_packable(cfg, scenario)?;
    let rb = ReplayBuffer::from_bytes(replay)
        .ok_or_else(|| malformed("replay.bin is not a replay buffer"))?;
    let (capacity, n, od, sd, head) = rb.shape();
    let len = rb.len();
    // Episode starts: row 0 and every row whose observation is not the previous next one.
    let mut starts = vec![0usize];
    for i in 1..len {
        if !bits_equal(rb.row(i).obs, rb.row(i - 1).next_obs) {
            starts.push(i);
        }
    }
    let segments = if len == 0 { 0 } else { starts.len() };
    let first_episode = episodes_done
        .checked_sub(segments)
        .ok_or_else(|| malformed("more episodes in the replay than the checkpoint has trained"))?;
    // A buffer that has wrapped lost the start of its oldest episode: keep those rows.
    let wrapped = len == capacity && len > 0;
    if !wrapped && first_episode != 0 {
        return Err(malformed(
            "an unwrapped replay that does not start at episode 0",
        ));
    }
    let raw_rows = if wrapped {
        starts.get(1).copied().unwrap_or(len)
    } else {
        0
    };
    let mut raw = ReplayBuffer::new(raw_rows.max(1), n, od, sd);
    for i in 0..raw_rows {
        raw.push(&rb.row(i));
    }
    let raw_bytes = if raw_rows > 0 {
        raw.to_bytes()
    } else {
        Vec::new()
    };
    let simulated: Vec<(usize, usize)> = starts
        .iter()
        .enumerate()
        .skip(usize::from(wrapped))
        .filter(|_| len > 0)
        .map(|(k, &s)| (s, starts.get(k + 1).copied().unwrap_or(len)))
        .collect();
    let mut out = Vec::new();
    out.extend_from_slice(MAGIC);
    let first_simulated = first_episode + usize::from(wrapped);
    for v in [
        capacity,
        len,
        head,
        n,
        od,
        sd,
        first_simulated,
        simulated.len(),
        raw_bytes.len(),
        replay.len(),
    ] {
        out.extend_from_slice(&(v as u64).to_le_bytes());
    }
    out.extend_from_slice(&crc32c(replay).to_le_bytes());
    out.extend_from_slice(&raw_bytes);
    for &(from, to) in &simulated {
        out.extend_from_slice(&((to - from) as u32).to_le_bytes());
        for i in from..to {
            out.extend_from_slice(rb.row(i).actions);
        }
    }
    let back = unpack(&out, cfg, scenario)?;
    if back != replay {
        return Err(malformed(
            "the packed replay does not rebuild to the original (not packed)",
        ));
    }
    Ok(out)
}

/// The `replay.bin` bytes a [`pack`] was made from, rebuilt by replaying its episodes; an
/// error where the rebuilt bytes are not the original's (length and CRC-32C).
pub fn unpack(packed: &[u8], cfg: &TrainConfig, scenario: &ScenarioConfig) -> Result<Vec<u8>> {
    check_packable(cfg, scenario)?;
    let mut at = 0usize;
    let mut take = |k: usize| -> Result<&[u8]> {
        let s = packed
            .get(at..at.checked_add(k).ok_or_else(|| malformed("truncated"))?)
            .ok_or_else(|| malformed("truncated"))?;
        at += k;
        Ok(s)
    };
    if take(8)? != MAGIC {
        return Err(malformed("not a replay pack (magic)"));
    }
    let mut h = [0usize; 10];
    for v in &mut h {
        *v = usize::try_from(u64::from_le_bytes(take(8)?.try_into().expect("8 bytes")))
            .map_err(|_| malformed("header"))?;
    }
    let [capacity, len, head, n, od, sd, first_episode, episodes, raw_len, orig_len] = h;
    let crc = u32::from_le_bytes(take(4)?.try_into().expect("4 bytes"));
    let mut env = RoundupEnv::new(scenario.clone())?;
    if (env.n_uavs(), env.obs_dim(), env.state_dim()) != (n, od, sd) || capacity != cfg.buffer_size
    {
        return Err(malformed("the pack's sizes are not the run's"));
    }
    let mut rb = ReplayBuffer::new(capacity, n, od, sd);
    if raw_len > 0 {
        let raw = ReplayBuffer::from_bytes(take(raw_len)?).ok_or_else(|| malformed("raw rows"))?;
        for i in 0..raw.len() {
            rb.push(&raw.row(i));
        }
    }
    let full = scenario.target.perception_range;
    let (mut obs, mut st, mut comm) = (vec![0f32; n * od], vec![0f32; sd], vec![0u8; n * n]);
    let mut shared = vec![0f32; n];
    for e in first_episode..first_episode + episodes {
        let steps = u32::from_le_bytes(take(4)?.try_into().expect("4 bytes")) as usize;
        let actions = take(steps.checked_mul(n).ok_or_else(|| malformed("steps"))?)?;
        if cfg.curriculum_episodes > 0 {
            env.set_target_perception_range(cfg.curriculum_perception(e, full))?;
        }
        env.reset(mix_seed(cfg.seed, e as u64))?;
        for (t, a) in actions.chunks_exact(n).enumerate() {
            obs.copy_from_slice(env.obs());
            st.copy_from_slice(env.state());
            comm.copy_from_slice(env.comm());
            let out = env.step(a)?;
            if env.taken_actions() != a || out.done() != (t + 1 == steps) {
                return Err(malformed(&format!(
                    "episode {e} does not replay as stored (step {t} of {steps})"
                )));
            }
            rb.push(&TransitionRef {
                obs: &obs,
                state: &st,
                comm: &comm,
                actions: a,
                rewards: learner_rewards(cfg.team_reward, env.rewards(), &mut shared),
                next_obs: env.obs(),
                next_state: env.state(),
                next_comm: env.comm(),
                discount: bootstrap(cfg, out.terminal, 1),
            });
        }
    }
    if at != packed.len() || rb.len() != len {
        return Err(malformed("rows left over or missing"));
    }
    let rb = if len == capacity && head != 0 {
        rb.rotated_to(head).ok_or_else(|| malformed("head"))?
    } else {
        rb
    };
    let bytes = rb.to_bytes();
    if bytes.len() != orig_len || crc32c(&bytes) != crc {
        return Err(malformed(&format!(
            "the rebuilt replay is not the packed one ({} bytes, CRC-32C {:08x}; packed {} bytes, {:08x}): \
             this build or machine simulates differently",
            bytes.len(),
            crc32c(&bytes),
            orig_len,
            crc
        )));
    }
    Ok(bytes)
}

/// The replay of checkpoint `ck` rebuilt from its [`PACK_FILE`] and checked against the
/// checksum `manifest` recorded for the `replay.bin` it was packed from.
pub(crate) fn unpack_checked(
    ck: &Path,
    manifest: &Manifest,
    cfg: &TrainConfig,
    scenario: &ScenarioConfig,
) -> Result<Vec<u8>> {
    let p = ck.join(PACK_FILE);
    let packed = std::fs::read(&p).map_err(io(&p))?;
    let bytes = unpack(&packed, cfg, scenario)?;
    if !is_recorded_replay(manifest, &bytes) {
        return Err(malformed(
            "the rebuilt replay is not the one the checkpoint's manifest recorded",
        ));
    }
    Ok(bytes)
}

/// Whether `bytes` are the `replay.bin` that `manifest` recorded (length and CRC-32C).
fn is_recorded_replay(manifest: &Manifest, bytes: &[u8]) -> bool {
    manifest
        .files
        .get("checkpoint/replay.bin")
        .is_some_and(|want| want.len == bytes.len() as u64 && want.crc32c == crc32c(bytes))
}

/// What [`pack_run`] wrote.
#[derive(Debug, Clone)]
pub struct PackedRun {
    /// The packed copy of the run directory.
    pub dir: PathBuf,
    /// Bytes of the checkpoint's `replay.bin`.
    pub replay_bytes: u64,
    /// Bytes of its pack.
    pub pack_bytes: u64,
    /// Bytes of the whole packed copy.
    pub total_bytes: u64,
    /// Training episodes the checkpoint holds.
    pub episodes_done: usize,
}

/// Copies `from` (a directory) to `to`, leaving out `lock` and the checkpoint's
/// `replay.bin`; returns the bytes copied.
fn copy_tree(from: &Path, to: &Path, skip: &dyn Fn(&Path) -> bool) -> Result<u64> {
    std::fs::create_dir_all(to).map_err(io(to))?;
    let mut bytes = 0;
    for entry in std::fs::read_dir(from).map_err(io(from))? {
        let p = entry.map_err(io(from))?.path();
        if skip(&p) {
            continue;
        }
        let dst = to.join(p.file_name().expect("a directory entry has a name"));
        if p.is_dir() {
            bytes += copy_tree(&p, &dst, skip)?;
        } else {
            bytes += std::fs::copy(&p, &dst).map_err(io(&p))?;
        }
    }
    Ok(bytes)
}

/// Writes a copy of run directory `run_dir` into `out_parent/<its name>/` with its last
/// checkpoint's replay packed ([`pack`], checked by rebuilding it), small enough to commit:
/// `roundup train --resume` continues the copy bit for bit, on this or another machine. The
/// run may still be training (its lock is not taken); the checkpoint is verified against its
/// manifest first, and the copy replaces an older one only once it is complete.
pub fn pack_run(run_dir: &Path, out_parent: &Path) -> Result<PackedRun> {
    let ck =
        checkpoint_dir(run_dir).ok_or_else(|| bad_run(run_dir, "no checkpoint to pack".into()))?;
    let manifest = Manifest::read(run_dir, &ck)?;
    // replay.bin (most of the bytes) is read once, below, and checked there.
    manifest.verify(run_dir, &ck, |rel| {
        !rel.starts_with("model") && rel != "checkpoint/replay.bin"
    })?;
    let (cfg, scenario) = read_run(run_dir)?;
    let state: serde_json::Value = crate::persist::load_json(&ck.join(CHECKPOINT_COMPLETE))?;
    let episodes_done = state["episodes_done"].as_u64().ok_or_else(|| {
        bad_run(
            run_dir,
            format!("{CHECKPOINT_COMPLETE} has no episodes_done"),
        )
    })? as usize;
    let replay_path = ck.join("replay.bin");
    let replay = std::fs::read(&replay_path).map_err(io(&replay_path))?;
    if !is_recorded_replay(&manifest, &replay) {
        return Err(bad_run(
            run_dir,
            "checkpoint/replay.bin is damaged or was changed after the checkpoint".into(),
        ));
    }
    let packed = pack(&replay, &cfg, &scenario, episodes_done)?;
    let name = run_dir
        .file_name()
        .ok_or_else(|| bad_run(run_dir, "a run directory has a name".into()))?;
    let dest = out_parent.join(name);
    let tmp = out_parent.join(format!(".{}.partial", name.to_string_lossy()));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(io(&tmp))?;
    }
    // The run's own files and the checkpoint it resumes from, as `checkpoint/`.
    let mut total = copy_tree(run_dir, &tmp, &|p: &Path| {
        p.is_dir() || p.file_name().is_some_and(|f| f == "lock")
    })?;
    total += copy_tree(&ck, &tmp.join("checkpoint"), &|p: &Path| {
        p.file_name().is_some_and(|f| f == "replay.bin")
    })?;
    // The copy is the checkpoint that was packed (not a newer one written meanwhile).
    let copied = tmp.join("checkpoint");
    if Manifest::read(&tmp, &copied)? != manifest {
        return Err(bad_run(
            run_dir,
            "a new checkpoint was written while packing; pack again".into(),
        ));
    }
    manifest.verify(&tmp, &copied, |rel| {
        rel.starts_with("checkpoint/") && rel != "checkpoint/replay.bin"
    })?;
    crate::run::write_atomic(&copied.join(PACK_FILE), &packed)?;
    total += packed.len() as u64;
    if dest.exists() {
        std::fs::remove_dir_all(&dest).map_err(io(&dest))?;
    }
    std::fs::rename(&tmp, &dest).map_err(io(&tmp))?;
    Ok(PackedRun {
        dir: dest,
        replay_bytes: replay.len() as u64,
        pack_bytes: packed.len() as u64,
        total_bytes: total,
        episodes_done,
    })
}
