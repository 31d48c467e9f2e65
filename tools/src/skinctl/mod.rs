//! skinctl subcommands, one module each.

pub mod check_config;
pub mod dynamics;
pub mod layout;
pub mod torque;
