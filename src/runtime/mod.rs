//! Runtime: sockets, queues, slots, the real-time control thread, systemd.
//!
//! The pieces here are generic building blocks of the daemon's shape (docs/runtime.md):
//!
//! - [`slot`]: lock-free latest-value slot (robot state RTDE -> control, command control -> RTDE).
//! - [`queue`]: bounded wait-free SPSC record queue (ingress -> control) with counted drops.
//! - [`histogram`]: preallocated log-linear nanosecond histogram (wake-up lateness, compute time).
//! - [`doorbell`]: lock-free wake-ups: a futex for the resting control thread, an eventfd for a
//!   tokio task.
//! - [`rt`]: the control thread: pinning, SCHED_FIFO, mlockall, stack pre-fault, absolute deadlines.
//! - [`net`]: UDP (recvmmsg) and raw Ethernet (AF_PACKET) sockets with a source filter.
//! - [`notify`]: systemd `sd_notify` over `$NOTIFY_SOCKET`.
//! - [`logging`]: tracing to standard error, plain under the journal, colours only on a terminal.
//! - [`log_limit`]: repeated log lines folded into one with a count (fed the time).
//! - [`params`]: the runtime's parameters (periods, cores, queues, the control socket's path).

pub mod doorbell;
pub mod histogram;
pub mod log_limit;
pub mod logging;
pub mod net;
pub mod notify;
pub mod params;
pub mod queue;
pub mod rt;
pub mod slot;
