//! The UR controller simulator: RTDE server, secondary interface, dashboard.
