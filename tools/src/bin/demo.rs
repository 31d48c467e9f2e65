//! demo: the first paper's paper-push experiment (Sec. III-A, Fig. 7) with the real daemon
//! between an in-process ur-sim and skin-sim, in data mode and then in event mode; a summary and
//! a Fig. 7-like PNG at the end (docs/demo.md). `cargo run --release -p skind-tools --bin demo`.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use skind_tools::sim::demo;

#[derive(Parser)]
#[command(
    name = "demo",
    version,
    about = "The paper-push experiment against in-process simulators, in data and event mode",
    after_help = "Examples:
  demo                                  the whole scenario in data mode, then in event mode
  demo --only event --duration 5        five seconds of event mode
  demo --config arm.toml --out fig.png  another arm's file, the plot elsewhere"
)]
struct Cli {
    /// The arm's configuration file (default: config/tomm-right-arm.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    #[command(flatten)]
    args: demo::Args,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    demo::run(cli.args, cli.config)
}
