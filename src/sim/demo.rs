//! `skind demo`: the first paper's paper-push experiment against in-process simulators.

use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, clap::Args)]
pub struct Args {}

pub fn run(_args: Args, _config: Option<PathBuf>) -> ExitCode {
    eprintln!("skind demo: being assembled");
    ExitCode::from(2)
}
