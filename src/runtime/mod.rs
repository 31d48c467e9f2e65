//! Runtime: ingress, queues, the control thread, control socket, systemd.
//!
//! The pieces here are generic building blocks of the daemon's shape (docs/runtime.md):
//!
//! - [`slot`]: lock-free latest-value slot (robot state RTDE -> control, command control -> RTDE).
//! - [`queue`]: bounded wait-free SPSC record queue (ingress -> control) with counted drops.
//! - [`histogram`]: preallocated log-linear nanosecond histogram (wake-up lateness, compute time).
//! - [`doorbell`]: lock-free wake-ups: a futex for the resting control thread, an eventfd for a
//!   tokio task.
//! - [`rt`]: the control thread: pinning, SCHED_FIFO, mlockall, stack pre-fault, absolute deadlines.
//! - [`stats`]: per-box ingress counters.
//! - [`sequence`]: sequence tracking of a box's frames (SPEC.md 3.3): gaps, duplicates, late frames.
//! - [`frame_accept`]: which frames of a box are applied and their records (ingress and replay).
//! - [`net`]: UDP (recvmmsg) and raw Ethernet (AF_PACKET) sockets with a source filter.
//! - [`notify`]: systemd `sd_notify` over `$NOTIFY_SOCKET`.
//! - [`logging`]: tracing to standard error, plain under the journal, colours only on a terminal.
//! - [`log_limit`]: repeated log lines folded into one with a count (fed the time).
//! - [`control_socket`]: the operator's Unix socket (line-delimited JSON) and its parameter slots.

pub mod control_socket;
pub mod daemon;
pub mod doorbell;
pub mod frame_accept;
pub mod histogram;
pub mod log_limit;
pub mod logging;
pub mod net;
pub mod notify;
pub mod params;
pub mod queue;
pub mod rt;
pub mod sequence;
pub mod slot;
pub mod stats;
