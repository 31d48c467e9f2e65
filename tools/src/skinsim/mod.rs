//! The skin interface-box simulator.
