//! The checks that run cargo itself on this package, so that the README's
//! one test command (`cargo test --release`, which CI runs) holds them:
//!
//! - the tracker builds alone: with `--no-default-features` the library
//!   depends on none of the tool crates (argument parsing, progress bars,
//!   logging back end, drawing) and compiles without the simulator and the
//!   renderer;
//! - `cargo clippy --all-targets -- -D warnings` is clean;
//! - `cargo doc` is clean with warnings denied, and `src/lib.rs` turns on
//!   `missing_docs`, so every public item of the library carries a doc
//!   comment.
//!
//! They share one target folder of their own (cargo holds the lock on the
//! one running these tests), which persists: only a fresh checkout checks
//! every dependency there, once for all three (the no-default-features
//! check alone took 166 s cold on the busy 2-core machine; warm they take
//! seconds). Clippy is a rustup component: `scripts/setup` installs it.

use std::collections::BTreeSet;
use std::path::PathBuf;
use std::process::{Command, Output};

/// Crates only the tools need.
const TOOL_CRATES: [&str; 4] = ["clap", "indicatif", "env_logger", "tiny-skia"];

/// The target folder the checks share, under cargo's scratch folder for
/// integration tests.
fn target_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("cargo-checks")
}

/// Runs `cargo <command>` on this package, offline (the dependencies are
/// already here), with `env` added to its environment; `args` go to the
/// command and `tool_args` after `--` (to the tool that cargo runs).
fn cargo(command: &str, args: &[&str], tool_args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut cmd = Command::new(env!("CARGO"));
    cmd.arg(command).args(args).arg("--offline");
    if !tool_args.is_empty() {
        cmd.arg("--").args(tool_args);
    }
    cmd.envs(env.iter().copied())
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("cargo runs")
}

/// [`cargo`] in the shared target folder.
fn cargo_in_target(
    command: &str,
    args: &[&str],
    tool_args: &[&str],
    env: &[(&str, &str)],
) -> Output {
    let target = target_dir();
    let target = target.to_str().expect("UTF-8 target path");
    let mut all = args.to_vec();
    all.extend(["--target-dir", target]);
    cargo(command, &all, tool_args, env)
}

fn assert_success(what: &str, out: &Output) {
    assert!(
        out.status.success(),
        "{what} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn dependency_tree_holds_no_tool_crate() {
    let out = cargo(
        "tree",
        &[
            "--no-default-features",
            "-e",
            "normal",
            "--prefix",
            "none",
            "--format",
            "{p}",
        ],
        &[],
        &[],
    );
    assert_success("cargo tree", &out);
    let tree = String::from_utf8_lossy(&out.stdout);
    let crates: BTreeSet<&str> = tree
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .collect();
    assert!(crates.contains("wgpu"), "unexpected tree:\n{tree}");
    let tools: Vec<&str> = TOOL_CRATES
        .into_iter()
        .filter(|c| crates.contains(c))
        .collect();
    assert!(tools.is_empty(), "the library alone depends on {tools:?}");
}

#[test]
fn library_compiles_alone() {
    let out = cargo_in_target("check", &["--lib", "--no-default-features"], &[], &[]);
    assert_success("cargo check --lib --no-default-features", &out);
}

#[test]
fn clippy_is_clean_on_all_targets() {
    let out = cargo_in_target("clippy", &["--all-targets"], &["-D", "warnings"], &[]);
    assert_success("cargo clippy --all-targets -- -D warnings", &out);
}

#[test]
fn docs_build_without_warnings() {
    // `missing_docs` (turned on in src/lib.rs) is a warning, denied here as
    // rustdoc's own lints (broken intra-doc links, bare URLs) are.
    let out = cargo_in_target(
        "doc",
        &["--no-deps", "--lib"],
        &[],
        &[("RUSTDOCFLAGS", "-D warnings")],
    );
    assert_success("cargo doc --no-deps --lib (RUSTDOCFLAGS=-D warnings)", &out);
}
