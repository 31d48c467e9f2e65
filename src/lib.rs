//! skind: reactive and compliant control of a robot arm covered with tactile skin.
//!
//! The crate is a sans-IO core (`model`, `skin`, `control`) wrapped by IO (`rtde`, `runtime`).
//! `config` is the only module that knows TOML. See ../README.md and docs/.

pub mod calibration;
pub mod config;
pub mod control;
pub mod model;
pub mod pipeline;
pub mod replay;
pub mod rtde;
pub mod runtime;
pub mod skin;
