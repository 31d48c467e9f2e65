//! One TOML file per arm. This is the only module that knows TOML.
//!
//! [`load`] reads the file (and the cells file it names) through one bounded reader
//! ([`read_text`]: regular files only, at most [`MAX_CONFIG_BYTES`] / [`MAX_CELLS_BYTES`]),
//! deserialises it into [`schema`] types, validates every value (plain ranges: [`ranges`]) and
//! resolves it into a [`Config`], which builds the core's parameter types (`skin::SkinParams`,
//! `control::behaviour::BehaviourParams`, `pipeline::PipelineParams`, `rtde::RtdeParams`,
//! `runtime::params::RuntimeParams`). Every problem found becomes a [`ConfigError`] naming the
//! file, line, column, key and what is allowed; all of them are reported at once.

mod error;
mod host;
mod locate;
pub mod ranges;
mod reach;
mod read;
mod resolve;
pub mod schema;
mod validate;
mod validated;

pub use error::{ConfigError, ConfigErrors};
pub use host::configured_cpus;
pub use reach::FusionReach;
pub use read::{FileKind, MAX_CELLS_BYTES, MAX_CONFIG_BYTES, read_text};
pub use schema::{
    BoxEntry, CellEntry, ConfigFile, ControlGains, ControlLimits, ControlSection, ControlWeights, ResolverEntry,
    RtdeSection, RuntimeSection,
};
pub use validate::{CELL_OFFSET_MARGIN, MAX_BOXES, check_event_delta_force, check_event_delta_proximity};
pub use validated::{Config, behaviour_params, supervisor_config};

use std::path::Path;

/// Reads, validates and resolves the configuration at `path`.
pub fn load(path: impl AsRef<Path>) -> Result<Config, ConfigErrors> {
    resolve::load(path.as_ref())
}

/// Validates and resolves configuration text as if read from `path` (cells files are read
/// relative to it).
pub fn parse(text: &str, path: impl AsRef<Path>) -> Result<Config, ConfigErrors> {
    resolve::parse(text, path.as_ref())
}

/// [`parse`] without the file system: the cells file the text names (`skin.cells_file`, given as
/// the path it resolves to) comes from `cells_file`, whose `Err` says why it cannot be had.
pub fn parse_with(
    text: &str,
    path: impl AsRef<Path>,
    cells_file: &mut dyn FnMut(&Path) -> Result<String, String>,
) -> Result<Config, ConfigErrors> {
    resolve::parse_with(text, path.as_ref(), cells_file)
}
