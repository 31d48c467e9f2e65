//! skind-tools: skinctl, skin-sim and ur-sim.
