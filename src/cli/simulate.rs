//! `trajtrack simulate` (owned by the simulator work; not built yet).

use super::CliResult;

/// Arguments of `trajtrack simulate`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `trajtrack simulate`.
pub fn run(_args: Args) -> CliResult {
    Err("`trajtrack simulate` is not built yet".into())
}
