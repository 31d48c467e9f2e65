//! skinctl subcommands, one module each.

pub mod check_config;
pub mod ctl;
pub mod dynamics;
pub mod layout;
pub mod replay;
pub mod status;
pub mod thresholds;
pub mod torque;
pub mod tune;
