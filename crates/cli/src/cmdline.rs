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
    fn empty_arguments_and_single_quotes_survive_quoting() {
        assert_eq!(quote(""), "''");
        assert_eq!(quote("it's"), r"'it'\''s'");
        assert_eq!(quote("$HOME"), "'$HOME'");
    }
}
