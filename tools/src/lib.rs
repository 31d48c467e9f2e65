//! skind-tools: the operator CLI (`skinctl`) and the simulators that stand in for the hardware
//! (`skin-sim`: skin interface boxes; `ur-sim`: a UR controller).

pub mod layout;
pub mod skinctl;
pub mod skinsim;
pub mod ursim;
