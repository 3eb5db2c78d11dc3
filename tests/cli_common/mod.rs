//! Shared harness of the command-line tests: running the binary (in a
//! folder, or on a terminal through util-linux `script`), scratch folders,
//! and telling whether a progress bar was drawn.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Runs `trajtrack args` with stdout and stderr captured (not terminals).
pub fn trajtrack(args: &[&str]) -> Output {
    trajtrack_in(Path::new("."), args)
}

/// Runs `trajtrack args` in the folder `dir`.
pub fn trajtrack_in(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_trajtrack"))
        .args(args)
        .current_dir(dir)
        .output()
        .expect("run trajtrack")
}

/// Runs `trajtrack args` with stdout and stderr on a pseudo-terminal
/// (`script -qec`); the output is the terminal's transcript. The arguments
/// must not need shell quoting.
pub fn trajtrack_on_terminal(args: &[&str]) -> Output {
    let line = format!("{} {}", env!("CARGO_BIN_EXE_trajtrack"), args.join(" "));
    Command::new("script")
        .args(["-qec", &line, "/dev/null"])
        .output()
        .expect("run trajtrack under script (util-linux)")
}

/// A fresh, empty folder name under the temp dir for test `name`.
pub fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("trajtrack-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// Stdout and stderr of `out`, as text.
pub fn text(out: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// Asserts that `out` succeeded.
pub fn ok(out: &Output) {
    assert!(out.status.success(), "failed:\n{}", text(out));
}

/// Whether `text` holds a drawn progress bar (`… 3/8 frames, 2.0/s, 3s left …`).
pub fn shows_progress_bar(text: &str) -> bool {
    text.match_indices("/s, ").any(|(i, _)| {
        let after = &text[i + 4..];
        let eta = after.split(' ').next().unwrap_or("");
        !eta.is_empty() && after[eta.len()..].starts_with(" left")
    })
}

/// Asserts that `out` failed with exit code 1 and a stderr holding every
/// one of `needles`.
pub fn fails_with(out: &Output, needles: &[&str]) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    for needle in needles {
        assert!(err.contains(needle), "`{needle}` missing from: {err}");
    }
}

/// Runs `trajtrack args` on a terminal, then with `--quiet` added: asserts
/// that both succeed, that the first draws a progress bar and the second
/// none; returns both transcripts.
pub fn bar_on_terminal_unless_quiet(args: &[&str]) -> (String, String) {
    let shown = trajtrack_on_terminal(args);
    ok(&shown);
    let shown = text(&shown);
    assert!(shows_progress_bar(&shown), "no bar on a terminal:\n{shown}");
    let quiet = trajtrack_on_terminal(&[args, &["--quiet"]].concat());
    ok(&quiet);
    let quiet = text(&quiet);
    assert!(
        !shows_progress_bar(&quiet),
        "a bar despite --quiet:\n{quiet}"
    );
    (shown, quiet)
}
