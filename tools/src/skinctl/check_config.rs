//! `skinctl check-config`.

use std::process::ExitCode;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Configuration file.
    #[arg(long)]
    pub config: std::path::PathBuf,
}

pub fn run(_args: Args) -> ExitCode {
    eprintln!("skinctl check-config: not implemented yet");
    ExitCode::from(2)
}
