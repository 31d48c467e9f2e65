//! `skinctl torque`.

use std::process::ExitCode;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Configuration file.
    #[arg(long)]
    pub config: std::path::PathBuf,
}

pub fn run(_args: Args) -> ExitCode {
    eprintln!("skinctl torque: not implemented yet");
    ExitCode::from(2)
}
