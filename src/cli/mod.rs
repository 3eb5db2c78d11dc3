//! Command-line front end: one module per subcommand.

mod bench;
mod dataset_args;
mod demo;
mod eval;
mod progress;
mod render;
mod runner;
mod simulate;

use clap::builder::{PossibleValuesParser, TypedValueParser};
use clap::{Parser, Subcommand};
use std::process::ExitCode;
use trajtrack::options::OptionValue;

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

/// The parser of an option type of the library: its value names are the
/// possible values, parsed with [`OptionValue::from_name`].
pub fn option_parser<T: OptionValue + Send + Sync>() -> impl TypedValueParser<Value = T> {
    PossibleValuesParser::new(T::VALUES.iter().map(|v| v.value_name()))
        .try_map(|s| T::from_name(&s))
}

/// Points `XDG_RUNTIME_DIR` at a private directory when it is unset or not a
/// directory, before any Vulkan instance exists: otherwise Mesa prints
/// "error: XDG_RUNTIME_DIR is invalid or not set in the environment." on
/// every start of a headless machine, which reads as a failure. The
/// directory is `<temp>/trajtrack-runtime-<uid>`, mode 0700. Runs while the
/// process is still single-threaded.
fn ensure_runtime_dir() {
    use std::os::unix::fs::{DirBuilderExt, MetadataExt};
    let valid =
        std::env::var_os("XDG_RUNTIME_DIR").is_some_and(|d| std::path::Path::new(&d).is_dir());
    if valid {
        return;
    }
    let uid = std::fs::metadata("/proc/self").map_or(0, |m| m.uid());
    let dir = std::env::temp_dir().join(format!("trajtrack-runtime-{uid}"));
    let made = std::fs::DirBuilder::new().mode(0o700).create(&dir);
    if made.is_ok() || dir.is_dir() {
        // SAFETY: called first thing in `main`, before any thread is started.
        unsafe { std::env::set_var("XDG_RUNTIME_DIR", &dir) };
    }
}

/// Parses the command line, runs the subcommand and maps errors to exit code 1.
pub fn main() -> ExitCode {
    ensure_runtime_dir();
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
