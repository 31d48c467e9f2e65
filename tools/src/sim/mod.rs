//! The simulators that stand in for the hardware, and the demo that runs the daemon against
//! them. They speak the real wire protocols (RTDE, the skin protocol of protocol/SPEC.md), so the
//! daemon under test is the daemon that ships. They sit beside the daemon, not in its library:
//! the `skin-sim`, `ur-sim` and `demo` binaries and the end-to-end tests link them.
//!
//! - [`skinsim`]: skin interface boxes; [`ursim`]: a UR controller (RTDE, scripts, dashboard);
//! - [`demo`]: the paper-push experiment, daemon and both simulators in one process;
//! - [`generate`]: closed-loop runs on virtual time for skind's replayer;
//! - [`layout`]: cell layouts; [`plot`]: the PNG canvas of the demo's and skinctl's figures.

pub mod demo;
pub mod generate;
pub mod layout;
pub mod plot;
pub mod skinsim;
pub mod ursim;
