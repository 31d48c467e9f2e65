//! skind-tools: the operator CLI (`skinctl`), the simulators (`skin-sim`: skin interface boxes;
//! `ur-sim`: a UR controller) and the demo that runs the daemon against them in one process
//! (`demo`). The simulators' libraries are [`sim`]; they sit beside the daemon, which links none
//! of them. `layout`, `skinsim` and `ursim` are also reachable at the top level.

pub mod sim;
pub mod skinctl;

pub use sim::{layout, skinsim, ursim};
