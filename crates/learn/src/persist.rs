//! Saving and loading: modules (burnpack with parameter ids for checkpoints, safetensors for
//! portable weights), optimiser states, small JSON state files, atomic writes, and the one
//! checkpoint layout every learner uses ([`save_learner_checkpoint`]).

use std::fs::File;
use std::io::Write;
use std::path::Path;

use burn::module::Module;
use burn::store::{BurnpackStore, ModuleSnapshot, SafetensorsStore};

use crate::error::{bad_run, LearnError, Result};
use crate::optim::Adam;

/// The error of a failed read or write of `path`.
pub(crate) fn io(path: &Path) -> impl FnOnce(std::io::Error) -> LearnError + '_ {
    move |source| LearnError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// Writes `bytes` to `path` atomically: a sibling temporary file, fsync, then rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension(format!("tmp{}", std::process::id()));
    {
        let mut f = File::create(&tmp).map_err(io(&tmp))?;
        f.write_all(bytes).map_err(io(&tmp))?;
        f.sync_all().map_err(io(&tmp))?;
    }
    std::fs::rename(&tmp, path).map_err(io(path))
}

/// Saves a module with burn's burnpack store, which, unlike safetensors, keeps the parameter
/// ids that the optimiser state is keyed by.
pub fn save_pack<M: Module + ModuleSnapshot>(m: &M, path: &Path) -> Result<()> {
    let mut store = BurnpackStore::from_file(path)
        .auto_extension(false)
        .overwrite(true);
    m.save_into(&mut store)
        .map_err(|e| bad_run(path, format!("cannot save module: {e}")))
}

/// Loads a module saved by [`save_pack`] into a copy of `m` (parameter ids included).
pub fn load_pack<M: Module + ModuleSnapshot + Clone>(m: &M, path: &Path) -> Result<M> {
    if !path.exists() {
        return Err(bad_run(path, "missing from the checkpoint".into()));
    }
    let mut store = BurnpackStore::from_file(path).auto_extension(false);
    let mut out = m.clone();
    out.load_from(&mut store)
        .map_err(|e| bad_run(path, format!("cannot load module: {e}")))?;
    Ok(out)
}

/// Writes a small JSON state file.
pub fn save_json<T: serde::Serialize>(v: &T, path: &Path) -> Result<()> {
    let text = serde_json::to_string_pretty(v).map_err(|e| bad_run(path, e.to_string()))?;
    write_atomic(path, text.as_bytes())
}

/// Reads a JSON state file written by [`save_json`].
pub fn load_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let text = roundup_env::limits::read_text_bounded(path, roundup_env::limits::MAX_CONFIG_BYTES)
        .map_err(|e| bad_run(path, e.to_string()))?;
    serde_json::from_str(&text).map_err(|e| bad_run(path, e.to_string()))
}

/// Saves a module atomically with burn's safetensors store.
pub fn save_module<M: Module + ModuleSnapshot>(m: &M, path: &Path) -> Result<()> {
    // A hidden sibling ending in `.safetensors` (the store may add that extension), flushed,
    // then renamed: a kill or a full disk never leaves half a weights file under `path`.
    let name = path
        .file_name()
        .map_or_else(|| "model".into(), |n| n.to_string_lossy().into_owned());
    let tmp = path.with_file_name(format!(".{name}.tmp{}.safetensors", std::process::id()));
    let saved = (|| {
        let mut store = SafetensorsStore::from_file(&tmp).overwrite(true);
        m.save_into(&mut store).map_err(|e| LearnError::BadRun {
            path: path.display().to_string(),
            detail: format!("cannot save weights: {e}"),
        })?;
        File::open(&tmp)
            .and_then(|f| f.sync_all())
            .map_err(io(&tmp))?;
        std::fs::rename(&tmp, path).map_err(io(path))
    })();
    if saved.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    saved
}

/// Loads a module saved by [`save_module`] into a copy of `m`.
pub fn load_module<M: Module + ModuleSnapshot + Clone>(m: &M, path: &Path) -> Result<M> {
    if !path.exists() {
        return Err(LearnError::BadRun {
            path: path.display().to_string(),
            detail: "no weights file".into(),
        });
    }
    let mut store = SafetensorsStore::from_file(path);
    let mut out = m.clone();
    out.load_from(&mut store).map_err(|e| LearnError::BadRun {
        path: path.display().to_string(),
        detail: format!("cannot load weights: {e}"),
    })?;
    Ok(out)
}

/// What a learner's checkpoint holds: online and target networks (burnpack, so that the
/// optimiser state keyed by parameter ids still applies), its named optimisers and its
/// non-tensor state (`learner.json`). Every learner writes exactly this layout.
pub fn save_learner_checkpoint<M, T, S>(
    dir: &Path,
    nets: &M,
    target: &T,
    optims: &[(&str, &Adam)],
    state: &S,
) -> Result<()>
where
    M: Module + ModuleSnapshot,
    T: Module + ModuleSnapshot,
    S: serde::Serialize,
{
    save_pack(nets, &dir.join("nets.bpk"))?;
    save_pack(target, &dir.join("target.bpk"))?;
    for (name, o) in optims {
        o.save(&dir.join(format!("{name}.bpk")))?;
    }
    save_json(state, &dir.join("learner.json"))
}

/// Restores what [`save_learner_checkpoint`] wrote: `(nets, target, optimisers in the order
/// of `optim_names`, state)`; `nets`/`target` give the shapes.
pub fn load_learner_checkpoint<M, T, S>(
    dir: &Path,
    nets: &M,
    target: &T,
    optim_names: &[&str],
) -> Result<(M, T, std::vec::IntoIter<Adam>, S)>
where
    M: Module + ModuleSnapshot + Clone,
    T: Module + ModuleSnapshot + Clone,
    S: serde::de::DeserializeOwned,
{
    let state: S = load_json(&dir.join("learner.json"))?;
    let nets = load_pack(nets, &dir.join("nets.bpk"))?;
    let target = load_pack(target, &dir.join("target.bpk"))?;
    let optims = optim_names
        .iter()
        .map(|name| Adam::load(&dir.join(format!("{name}.bpk"))))
        .collect::<Result<Vec<_>>>()?;
    Ok((nets, target, optims.into_iter(), state))
}
