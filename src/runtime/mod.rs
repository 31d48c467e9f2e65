//! Runtime: ingress, queues, the control thread, supervisor, control socket, systemd.
