//! Limits checked before work starts, so that an input too large for this machine is
//! refused with a message instead of aborting the process later: the memory a request
//! needs against the memory available, the size of a configuration-like file before it is
//! read (a symlink to `/dev/zero` must not be read until memory runs out), and the
//! `RAYON_NUM_THREADS` the data-parallel pools are built with.

use crate::error::{invalid, Result};
use std::io::Read;
use std::path::Path;

/// Bytes of memory available to a new allocation: `MemAvailable` of /proc/meminfo
/// (`None` where it is not known, e.g. off Linux: then no check is made).
pub fn available_memory() -> Option<u128> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u128 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// `bytes` as GiB, one decimal, for messages.
pub fn gib(bytes: u128) -> String {
    format!("{:.1} GiB", bytes as f64 / (1u128 << 30) as f64)
}

/// Refuses `field = value` when the `bytes` it needs exceed the memory available
/// (checked before anything is allocated).
pub fn check_fits(field: &str, value: impl std::fmt::Display, bytes: u128) -> Result<()> {
    match available_memory() {
        Some(limit) if bytes > limit => Err(invalid(
            field,
            value,
            &format!(
                "a size that fits in memory: it needs about {}, {} is available",
                gib(bytes),
                gib(limit)
            ),
        )),
        _ => Ok(()),
    }
}

/// The largest configuration-like file (scenario, training config, manifest) read whole.
pub const MAX_CONFIG_BYTES: u64 = 16 << 20;

/// Reads a text file of at most `max_bytes`, refusing a larger one (or an endless one such
/// as `/dev/zero`) after reading `max_bytes + 1` bytes at most.
pub fn read_text_bounded(path: &Path, max_bytes: u64) -> std::io::Result<String> {
    let file = std::fs::File::open(path)?;
    if file.metadata()?.is_dir() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::IsADirectory,
            "is a directory, not a file",
        ));
    }
    let mut bytes = Vec::new();
    file.take(max_bytes + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > max_bytes {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("larger than {max_bytes} bytes, the most this file may hold"),
        ));
    }
    String::from_utf8(bytes)
        .map_err(|_| std::io::Error::new(std::io::ErrorKind::InvalidData, "not UTF-8 text"))
}

/// The most threads `RAYON_NUM_THREADS` may ask for: 4 per core, at least 256.
pub fn max_threads() -> usize {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    (4 * cores).max(256)
}

/// Checks `RAYON_NUM_THREADS` before a rayon pool is built: rayon ignores a value that is
/// not a number and hangs or panics on one far beyond the machine.
pub fn check_thread_env() -> Result<()> {
    let Some(raw) = std::env::var_os("RAYON_NUM_THREADS") else {
        return Ok(());
    };
    let text = raw.to_string_lossy();
    let max = max_threads();
    match text.trim().parse::<usize>() {
        Ok(n) if n <= max => Ok(()),
        _ => Err(invalid(
            "RAYON_NUM_THREADS",
            &text,
            &format!("an integer in [0, {max}] (0: one thread per core)"),
        )),
    }
}
