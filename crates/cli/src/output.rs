//! Standard output that never panics. `println!` panics when stdout is a closed pipe
//! (`roundup scenarios | head -1`) or a full device (`> /dev/full`); every line of the
//! binary goes through [`outln!`] / [`out!`] instead, which end the process the way a
//! command-line tool is expected to: quietly (status 0) when the reader has gone, with a
//! one-line error and status 2 when the output cannot be written.

use std::io::Write;
use std::path::Path;

/// Writes one line to standard output (see the module doc for the failure cases).
macro_rules! outln {
    ($($arg:tt)*) => { $crate::output::write(format_args!($($arg)*), true) };
}

/// Writes to standard output without a newline (see the module doc).
macro_rules! out {
    ($($arg:tt)*) => { $crate::output::write(format_args!($($arg)*), false) };
}

/// The body of [`outln!`] and [`out!`]: write, flush, and end the process on failure.
pub fn write(args: std::fmt::Arguments<'_>, newline: bool) {
    let mut stdout = std::io::stdout().lock();
    let written = stdout
        .write_fmt(args)
        .and_then(|()| {
            if newline {
                stdout.write_all(b"\n")
            } else {
                Ok(())
            }
        })
        .and_then(|()| stdout.flush());
    if let Err(e) = written {
        stdout_failed(&e);
    }
}

/// Ends the process after standard output failed: status 0 and no message when the
/// reader closed the pipe, status 2 and a message on standard error otherwise. Nothing a
/// command saved is lost: run directories and files are written atomically before their
/// summary is printed, and the run lock is released by the operating system.
pub fn stdout_failed(e: &std::io::Error) -> ! {
    if e.kind() == std::io::ErrorKind::BrokenPipe {
        std::process::exit(0);
    }
    errln(&format!("error: cannot write to standard output: {e}"));
    std::process::exit(2);
}

/// Writes one line to standard error, ignoring a failure (there is nowhere left to say it).
pub fn errln(line: &str) {
    let _ = writeln!(std::io::stderr().lock(), "{line}");
}

/// Writes `bytes` to `path` atomically (a temporary sibling, flushed, then renamed): an
/// interrupted or failed write (a full disk) leaves the old file or none, never a part.
pub fn write_file(path: &Path, bytes: impl AsRef<[u8]>) -> anyhow::Result<()> {
    Ok(roundup_learn::persist::write_atomic(path, bytes.as_ref())?)
}

/// Draws a figure to a temporary sibling with `draw` and renames it to `path` once whole
/// (see [`roundup_render::commit_figure`]).
pub fn write_figure(
    path: &Path,
    draw: impl FnOnce(&Path) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let tmp = roundup_render::temp_figure_path(path);
    roundup_render::commit_figure(draw(&tmp), &tmp, path).map_err(|e| match e {
        roundup_render::CommitError::Draw(e) => e,
        io => anyhow::Error::new(io),
    })
}
