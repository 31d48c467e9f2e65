//! The simulators' tests: skin-sim (scenarios, modes, physics, commands, faults, transport, the
//! RTDE q feed) and ur-sim with skind's RTDE client (loopback, raw client and server, streams).
//! One binary, one module per concern.

mod common;
mod skinsim_common;

mod rtde_loopback;
mod rtde_raw_client;
mod rtde_raw_server;
mod rtde_stream;
mod skinsim_commands;
mod skinsim_faults;
mod skinsim_modes;
mod skinsim_physics;
mod skinsim_rtde;
mod skinsim_scenarios;
mod skinsim_transport;
