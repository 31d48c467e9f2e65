//! The sans-IO core's integration tests: configuration, the rigid-body model, the skin torque
//! controllers, the behaviours and the control pipeline. One binary, one module per concern.
//!
//! Every test that asserts "allocates nothing" counts through [`support::alloc_guard`], which
//! counts per thread: tests running in parallel do not disturb each other's counts.

#[path = "../support/mod.rs"]
mod support;

#[global_allocator]
static ALLOC: support::alloc_guard::CountingAlloc = support::alloc_guard::CountingAlloc::new();

mod behaviour_config;
mod behaviour_controllers;
mod behaviour_no_alloc;
mod config;
mod dynamics_golden;
mod dynamics_properties;
mod pipeline;
mod silent_cell;
mod stale_frames;
mod torque_alloc;
mod torque_direction;
mod torque_drift;
mod torque_equivalence;
mod torque_modes;
