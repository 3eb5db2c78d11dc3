//! `trajtrack render` (owned by the simulator work; not built yet).

use super::CliResult;

/// Arguments of `trajtrack render`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `trajtrack render`.
pub fn run(_args: Args) -> CliResult {
    Err("`trajtrack render` is not built yet".into())
}
