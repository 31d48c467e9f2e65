//! Runtime: ingress, queues, the control thread, supervisor, control socket, systemd.
pub mod control_socket;
