//! The robot link's parameters: where the UR controller is and how skind talks to it. Plain
//! values; `config` reads them from `[rtde]` and validates them.

use std::time::Duration;

/// The slowest RTDE output rate a controller may cap the requested frequency to: 125 Hz on a CB3
/// (`robot.model = "ur5"`), assumed too for `"custom"`. `stale_after_ms` must cover two periods of
/// `min(frequency, the model's controller rate)`.
pub const SLOWEST_CONTROLLER_HZ: f64 = 125.0;
/// The RTDE output rate of an e-Series controller (`robot.model = "ur5e"`): up to 500 Hz.
pub const E_SERIES_CONTROLLER_HZ: f64 = 500.0;

/// The UR controller and the RTDE session with it.
#[derive(Debug, Clone, PartialEq)]
pub struct RtdeParams {
    /// The robot controller's IP address or host name.
    pub host: String,
    pub port: u16,
    /// Where the robot program is uploaded: the primary interface (30001, default), which
    /// answers a script that does not compile with a runtime exception, or the secondary
    /// (30002), which takes scripts the same way but reports nothing.
    pub script_port: u16,
    pub dashboard_port: u16,
    /// Requested output frequency [Hz]; the controller's own maximum caps it.
    pub frequency: f64,
    /// First input register used for commands (24..=47 are free for RTDE clients).
    pub input_register_base: u8,
    /// First output register the robot program reports through.
    pub output_register_base: u8,
    pub connect_timeout_ms: u64,
    /// No data package for this long = stream lost; also the robot program's run watchdog (no
    /// new command for this long while running: the program stops). At least two package periods
    /// of `min(frequency, controller rate)`: 125 Hz ([`SLOWEST_CONTROLLER_HZ`]) for a CB3 `"ur5"`
    /// and for `"custom"`, 500 Hz ([`E_SERIES_CONTROLLER_HZ`]) for an e-Series `"ur5e"`.
    pub stale_after_ms: u64,
    /// The robot program's hold watchdog: while skind's control loop rests the program holds
    /// the arm still and only this watchdog applies, so skind writes a few times a second
    /// (docs/robot-program.md). At least `stale_after_ms` [ms].
    pub hold_watchdog_ms: u64,
    /// speedj acceleration [rad/s^2].
    pub acceleration: f64,
}

impl RtdeParams {
    /// How often skind writes to a holding program (its control loop rests): twice per rest
    /// period, so that the resting loop, which wakes once per rest period, finds a robot state at
    /// most half a period old; and at least three times per hold watchdog period, so that a stall
    /// of the I/O thread must last two thirds of it to trip the watchdog. Never below 1 ms.
    pub fn hold_exchange_period(&self, rest_period_ms: u64) -> Duration {
        let us = (rest_period_ms.saturating_mul(1000) / 2).min(self.hold_watchdog_ms.saturating_mul(1000) / 3);
        Duration::from_micros(us.max(1000))
    }
}

impl Default for RtdeParams {
    /// The `[rtde]` defaults; `host` is empty (the config requires one).
    fn default() -> Self {
        Self {
            host: String::new(),
            port: 30004,
            script_port: 30001,
            dashboard_port: 29999,
            frequency: 500.0,
            input_register_base: 24,
            output_register_base: 24,
            connect_timeout_ms: 2000,
            stale_after_ms: 50,
            hold_watchdog_ms: 500,
            acceleration: 4.0,
        }
    }
}
