//! skinctl against configurations, a mock control socket and the in-process daemon, and the
//! by-hand run of the three programs. One binary, one module per concern.

mod by_hand;
mod skinctl_config;
mod skinctl_socket;
mod status_daemon;
mod tune_daemon;
