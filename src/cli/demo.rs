//! `trajtrack demo`.

use super::CliResult;

/// Arguments of `trajtrack demo`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `trajtrack demo`.
pub fn run(_args: Args) -> CliResult {
    Err("`trajtrack demo` is not built yet".into())
}
