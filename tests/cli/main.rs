//! The `trajtrack` binary end to end (`demo`, `eval`, `simulate`, `render`,
//! `bench`) and the demo's pictures, one test binary. Each module was its
//! own test crate (tests/README.md).

#[path = "../cli_common/mod.rs"]
mod cli_common;
#[path = "../tracker_common/mod.rs"]
mod tracker_common;

mod cli_bench;
mod demo_cli;
mod demo_pictures;
mod eval_cli;
mod sim_cli;
