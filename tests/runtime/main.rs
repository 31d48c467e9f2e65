//! The runtime's integration tests: the control thread, the latest-value slot, the ingress
//! sockets, sd_notify, the control socket and the allocation-free control loop. One binary, one
//! module per concern.
//!
//! Every test that asserts "allocates nothing" counts through [`support::alloc_guard`], which
//! counts per thread: tests running in parallel do not disturb each other's counts.

#[path = "../support/mod.rs"]
mod support;

#[global_allocator]
static ALLOC: support::alloc_guard::CountingAlloc = support::alloc_guard::CountingAlloc::new();

mod control_loop_alloc;
mod control_socket;
mod runtime_alloc;
mod runtime_net;
mod runtime_notify;
mod runtime_rt;
mod runtime_slot;
