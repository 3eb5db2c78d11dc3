//! Command-line front end: one module per subcommand.

mod bench;
mod demo;
mod eval;
mod render;
mod runner;
mod simulate;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// Result type of every subcommand.
pub type CliResult = Result<(), Box<dyn std::error::Error>>;

#[derive(Parser)]
#[command(
    name = "trajtrack",
    version,
    about = "TrajTrack LiDAR 3D single-object tracker on wgpu"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Tracks simulated cars and pedestrians with the shipped weights and prints the table.
    Demo(demo::Args),
    /// Times the tracker end to end (headless): lite and full, batches of targets.
    Bench(bench::Args),
    /// Evaluates a tracker (one-pass Success/Precision) on a dataset.
    Eval(eval::Args),
    /// Generates a simulated LiDAR dataset on disk.
    Simulate(simulate::Args),
    /// Renders a bird's-eye-view PNG of a dataset frame or tracklet.
    Render(render::Args),
}

/// Parses the command line, runs the subcommand and maps errors to exit code 1.
pub fn main() -> ExitCode {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("info")).init();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo(args) => demo::run(args),
        Command::Bench(args) => bench::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Simulate(args) => simulate::run(args),
        Command::Render(args) => render::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            let mut source = e.source();
            while let Some(s) = source {
                eprintln!("  caused by: {s}");
                source = s.source();
            }
            ExitCode::FAILURE
        }
    }
}
