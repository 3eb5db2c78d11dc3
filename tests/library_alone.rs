//! The tracker builds alone: with `--no-default-features` the library
//! depends on none of the tool crates (argument parsing, progress bars,
//! logging back end, drawing) and compiles without the simulator and the
//! renderer.

use std::collections::BTreeSet;
use std::path::Path;
use std::process::{Command, Output};

/// Crates only the tools need.
const TOOL_CRATES: [&str; 4] = ["clap", "indicatif", "env_logger", "tiny-skia"];

/// Runs cargo on this package, offline (the dependencies are already here).
fn cargo(args: &[&str]) -> Output {
    Command::new(env!("CARGO"))
        .args(args)
        .arg("--offline")
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("cargo runs")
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
    let out = cargo(&[
        "tree",
        "--no-default-features",
        "-e",
        "normal",
        "--prefix",
        "none",
        "--format",
        "{p}",
    ]);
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
    // Its own target folder: cargo holds the lock on the one running this
    // test. It persists, so only a fresh checkout checks every dependency
    // (166 s cold on a busy 2-core machine, about a second warm).
    let target = Path::new(env!("CARGO_TARGET_TMPDIR")).join("library-alone");
    let target = target.to_str().expect("UTF-8 target path");
    let out = cargo(&[
        "check",
        "--lib",
        "--no-default-features",
        "--target-dir",
        target,
    ]);
    assert_success("cargo check --lib --no-default-features", &out);
}
