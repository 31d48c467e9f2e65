//! Helpers shared by the integration-test binaries (`tests/core`, `tests/runtime`): the counting
//! allocator behind every "allocates nothing" test, and the torque tests' stimuli.
#![allow(dead_code)]

pub mod alloc_guard;
pub mod torque;
