//! The command line a run or a table records, written so that it can be pasted back into a
//! POSIX shell: an argument with a space or a shell metacharacter (`hccl [train_every=8]`)
//! is single-quoted, where a plain `join(" ")` would record a command that no longer parses.

use std::borrow::Cow;

/// This process's command line, each argument quoted for a POSIX shell where it needs it.
pub fn invocation() -> String {
    let args: Vec<String> = std::env::args().collect();
    join_quoted(&args)
}

/// `args` joined by spaces, each quoted by [`quote`].
pub fn join_quoted<S: AsRef<str>>(args: &[S]) -> String {
    args.iter()
        .map(|a| quote(a.as_ref()))
        .collect::<Vec<_>>()
        .join(" ")
}

/// `arg` as a shell word: unchanged when it holds only characters no shell treats specially,
/// otherwise in single quotes (an embedded `'` written as `'\''`).
pub fn quote(arg: &str) -> Cow<'_, str> {
    let plain = |c: char| c.is_ascii_alphanumeric() || "_-./=:,+@%".contains(c);
    if !arg.is_empty() && arg.chars().all(plain) {
        Cow::Borrowed(arg)
    } else {
        Cow::Owned(format!("'{}'", arg.replace('\'', r"'\''")))
    }
}

/// The largest seed: seeds are recorded in TOML (`config.resolved.toml`), whose integers
/// are signed 64-bit.
pub const MAX_SEED: u64 = i64::MAX as u64;

/// Parses a `--seed`: an integer in [0, [`MAX_SEED`]], the same range in every command.
pub fn parse_seed(text: &str) -> Result<u64, String> {
    match text.trim().parse::<u64>() {
        Ok(s) if s <= MAX_SEED => Ok(s),
        _ => Err(format!("an integer in [0, {MAX_SEED}] is allowed")),
    }
}

/// The most episodes `simulate`, `eval` and `calibrate` play in one command (their
/// per-episode results are kept until the summary).
pub const MAX_EPISODES: usize = 10_000_000;

/// Refuses an `--episodes` outside [1, [`MAX_EPISODES`]].
pub fn check_episodes(episodes: usize) -> anyhow::Result<()> {
    if !(1..=MAX_EPISODES).contains(&episodes) {
        anyhow::bail!("--episodes {episodes}: an integer in [1, {MAX_EPISODES}] is allowed");
    }
    Ok(())
}

/// Training-config keys that have their own `train` flag: `--set` may not give them,
/// where a second value would silently win over (or lose to) the flag's.
pub const KEYS_WITH_FLAGS: [&str; 5] = ["algo", "scenario", "episodes", "seed", "targets"];

/// Refuses a `--set KEY=VALUE` whose key is one of [`KEYS_WITH_FLAGS`].
pub fn refuse_flag_keys(overrides: &[String]) -> anyhow::Result<()> {
    for o in overrides {
        let key = o.split_once('=').map_or(o.as_str(), |(k, _)| k).trim();
        if KEYS_WITH_FLAGS.contains(&key) {
            anyhow::bail!(
                "--set {o}: `{key}` is given with its own flag (--{key}), not with --set (--set takes the other training-config keys)"
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plain_arguments_stay_as_they_are() {
        let args = [
            "roundup",
            "train",
            "--set",
            "hccl.lambda_scd=0",
            "--out",
            "runs/a-b",
        ];
        assert_eq!(
            join_quoted(&args),
            "roundup train --set hccl.lambda_scd=0 --out runs/a-b"
        );
    }

    /// Regression: `roundup report --paired-with "hccl [train_every=8]"` was recorded as
    /// `--paired-with hccl [train_every=8]`, two words and a glob when pasted back.
    #[test]
    fn a_label_with_a_space_and_brackets_is_quoted_as_one_word() {
        let args = ["roundup", "report", "--paired-with", "hccl [train_every=8]"];
        assert_eq!(
            join_quoted(&args),
            "roundup report --paired-with 'hccl [train_every=8]'"
        );
    }

    #[test]
    fn seeds_beyond_toml_integers_are_refused_in_the_parser() {
        assert_eq!(parse_seed("0"), Ok(0));
        assert_eq!(parse_seed("9223372036854775807"), Ok(MAX_SEED));
        assert!(parse_seed("9223372036854775808").is_err());
        assert!(parse_seed("-1").is_err());
    }

    #[test]
    fn set_refuses_the_keys_that_have_flags() {
        assert!(refuse_flag_keys(&["train_every=2".into()]).is_ok());
        for k in KEYS_WITH_FLAGS {
            let e = refuse_flag_keys(&[format!("{k}=1")])
                .unwrap_err()
                .to_string();
            assert!(e.contains(&format!("--{k}")), "{e}");
        }
    }

    #[test]
    fn empty_arguments_and_single_quotes_survive_quoting() {
        assert_eq!(quote(""), "''");
        assert_eq!(quote("it's"), r"'it'\''s'");
        assert_eq!(quote("$HOME"), "'$HOME'");
    }
}
