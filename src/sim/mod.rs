//! The simulators that stand in for the hardware, and the demo that runs the daemon against
//! them. They speak the real wire protocols (RTDE, the skin protocol of protocol/SPEC.md), so the
//! daemon under test is the daemon that ships. They live in this crate (not only in
//! skind-tools, which has their binaries) so that `skind demo` can run them in-process.

pub mod demo;
pub mod layout;
pub mod plot;
pub mod skinsim;
pub mod ursim;
