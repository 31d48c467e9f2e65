//! The supervisor's state in the log (docs/runtime.md, "Logging"): a line for each change of
//! the state line (`supervisor: faulted: stale robot state, data mode, reactive`), WARN while
//! faulted.
//!
//! A check that fails every other tick makes the state flap (Faulted, Recovering, Faulted, ...),
//! hundreds of changes a second. [`STATE_CHANGES_PER_WINDOW`] changes per window go through at
//! once (a start's connecting steps, a fault and its recovery); the others are counted, and once
//! the window has passed the state of that moment is logged with the count, so the newest line
//! always tells the present state. systemd's STATUS= gets every change.

use crate::runtime::log_limit::{Folded, LOG_WINDOW_NS, LogLimiter};

/// State lines logged at once per window ([`LOG_WINDOW_NS`]).
pub const STATE_CHANGES_PER_WINDOW: u32 = 8;

#[derive(Debug)]
pub struct SupervisorLog {
    limiter: LogLimiter,
    /// The state line last seen (logged or folded), and the whole status of it.
    line: String,
    status: String,
    faulted: bool,
}

impl Default for SupervisorLog {
    fn default() -> Self {
        Self {
            limiter: LogLimiter::with_burst(LOG_WINDOW_NS, STATE_CHANGES_PER_WINDOW),
            line: String::new(),
            status: String::new(),
            faulted: false,
        }
    }
}

impl SupervisorLog {
    /// The supervisor's state line at `now_ns`; `status` makes the whole status of it (the line
    /// with the mode and the behaviour). A changed line gives its status (for STATUS=), logged
    /// unless folded; an unchanged one gives `None`.
    pub fn observe(&mut self, line: &str, faulted: bool, now_ns: u64, status: impl FnOnce() -> String) -> Option<&str> {
        if line == self.line {
            return None;
        }
        self.line = line.to_string();
        self.status = status();
        self.faulted = faulted;
        if let Some(folded) = self.limiter.admit(now_ns) {
            self.log(folded);
        }
        Some(&self.status)
    }

    /// Once the window has passed with changes folded: the present state, with their count.
    pub fn flush(&mut self, now_ns: u64) {
        if let Some(folded) = self.limiter.flush(now_ns) {
            self.log(folded);
        }
    }

    fn log(&self, folded: Folded) {
        let folded = folded.of("state changes");
        if self.faulted {
            tracing::warn!("supervisor: {}{folded}", self.status);
        } else {
            tracing::info!("supervisor: {}{folded}", self.status);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runtime::logging::logged;

    const MS: u64 = 1_000_000;
    const S: u64 = 1_000 * MS;

    fn status_of(line: &str) -> String {
        format!("{line}, data mode, reactive")
    }

    /// A check failing every other tick for a second: the first changes are logged at once,
    /// the rest counted; after the window the present state comes with the count.
    #[test]
    fn a_flapping_state_is_folded_and_its_present_state_reported_after_the_window() {
        let mut log = SupervisorLog::default();
        let t0 = 50 * S;
        let mut statuses = 0;
        let text = logged(|| {
            for (i, line) in ["connecting, waiting: RTDE lost", "ready", "active"].into_iter().enumerate() {
                statuses +=
                    usize::from(log.observe(line, false, t0 + i as u64 * 100 * MS, || status_of(line)).is_some());
            }
            for i in 0..500u64 {
                let (line, faulted) =
                    if i % 2 == 0 { ("faulted: stale robot state", true) } else { ("recovering", false) };
                let now = t0 + S + i * 2 * MS;
                statuses += usize::from(log.observe(line, faulted, now, || status_of(line)).is_some());
                // The same line again changes nothing.
                assert!(log.observe(line, faulted, now + MS, || status_of(line)).is_none());
            }
            log.flush(t0 + 4 * S);
            log.flush(t0 + 5 * S + 500 * MS);
            log.flush(t0 + 6 * S);
        });
        assert_eq!(statuses, 503, "systemd's status gets every change");
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), STATE_CHANGES_PER_WINDOW as usize + 1, "{text}");
        assert!(
            lines[0].contains("INFO") && lines[0].contains("supervisor: connecting, waiting: RTDE lost, data mode")
        );
        assert!(lines[3].contains("WARN") && lines[3].contains("supervisor: faulted: stale robot state, data mode"));
        assert!(lines[4].contains("INFO") && lines[4].contains("supervisor: recovering"), "{text}");
        // The 500th change was "recovering"; 495 of the flapping changes were folded.
        let last = lines[STATE_CHANGES_PER_WINDOW as usize];
        assert!(last.contains("INFO"), "{text}");
        assert!(
            last.ends_with("supervisor: recovering, data mode, reactive (495 more state changes in the last 5.5 s)")
        );
    }

    #[test]
    fn a_fault_after_a_quiet_window_is_logged_at_once() {
        let mut log = SupervisorLog::default();
        let text = logged(|| {
            log.observe("active", false, 0, || status_of("active"));
            log.observe("faulted: missed heartbeats (box 2)", true, 60 * S, || status_of("faulted"));
            log.flush(70 * S);
        });
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 2, "{text}");
        assert!(lines[1].contains("WARN") && lines[1].ends_with("supervisor: faulted, data mode, reactive"), "{text}");
    }
}
