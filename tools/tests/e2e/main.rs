//! The end-to-end tests, one binary: the daemon against the simulators (ur-sim, skin-sim, the
//! demo's session) over loopback sockets, the closed-loop behaviour tests on the simulated arm,
//! and the replay of generated and captured skin traffic. One module per subject; [`support`]
//! is shared, and says how the real-time tests share the machine.

mod support;

mod behaviour_closed_loop;
mod behaviour_conditioning;
mod behaviour_limits;
mod daemon_failures;
mod demo_core;
mod e2e_box_mode;
mod e2e_foreign_program;
mod e2e_late_box;
mod e2e_lost_release;
mod e2e_manual_recover;
mod e2e_paper_push;
mod e2e_program_rearm;
mod e2e_record;
mod e2e_servo_lag;
mod e2e_two_boxes;
mod link_thread;
mod logs_under_faults;
mod notify_daemon;
mod replay_closed_loop;
mod replay_pcap;
mod robot_link_rest;
mod robot_link_restart;
