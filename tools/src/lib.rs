//! skind-tools: the operator CLI (`skinctl`) and the simulators' binaries (`skin-sim`: skin
//! interface boxes; `ur-sim`: a UR controller). The simulators' libraries live in
//! `skind::sim` so that the daemon's demo can run them in-process; they are re-exported here.

pub use skind::sim::{layout, skinsim, ursim};
pub mod skinctl;
