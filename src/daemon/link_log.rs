//! The RTDE link's log lines (docs/runtime.md, "Logging").
//!
//! A peer that takes the handshake and then sends no data package ends every session after
//! `stale_after_ms`, and the link reconnects at once (the handshake went through, so the backoff
//! starts again from zero): one "RTDE session started" and one "RTDE stream lost" about every
//! 52 ms. Each kind of line has a limiter here (`runtime::log_limit`): the first stall is logged
//! at once, its repeats once per window with the count. Robot states arriving again after a loss
//! are a line of their own, logged at once, with the losses and failed connection attempts not
//! logged since (`RTDE: robot states arrive again (37 more stream losses in the last 2.1 s)`);
//! while states flow, recoveries that were folded (a flapping link) are reported once their
//! window has passed, so the newest line tells the present state.

use std::time::Duration;

use crate::rtde::{RtdeError, SessionInfo};
use crate::runtime::log_limit::{Folded, LOG_WINDOW_NS, LogLimiter, Seconds};

#[derive(Debug)]
pub struct LinkLog {
    /// A connection attempt or handshake that failed and is retried with backoff.
    connect: LogLimiter,
    /// One that failed for a reason a retry does not fix (the configuration's), tried again in 1 s.
    refused: LogLimiter,
    session: LogLimiter,
    loss: LogLimiter,
    /// Robot states arrive again after a loss.
    recovery: LogLimiter,
    upload: LogLimiter,
    /// The program is not playing and is uploaded again.
    reupload: LogLimiter,
    /// The stream was lost since robot states last arrived.
    down: bool,
}

impl Default for LinkLog {
    fn default() -> Self {
        let limiter = LogLimiter::new(LOG_WINDOW_NS);
        Self {
            connect: limiter,
            refused: limiter,
            session: limiter,
            loss: limiter,
            recovery: limiter,
            upload: limiter,
            reupload: limiter,
            down: false,
        }
    }
}

impl LinkLog {
    /// A connection attempt failed: retried in `retry_in`, or (an error a retry does not fix, a
    /// configuration's) `None`, tried again a second later.
    pub fn connect_failed(&mut self, e: &RtdeError, retry_in: Option<Duration>, now_ns: u64) {
        self.down = true;
        match retry_in {
            Some(d) => {
                if let Some(folded) = self.connect.admit(now_ns) {
                    tracing::warn!("RTDE: {e}; retrying in {} ms{folded}", d.as_millis());
                }
            }
            None => {
                if let Some(folded) = self.refused.admit(now_ns) {
                    tracing::error!("RTDE: {e}{folded}");
                }
            }
        }
    }

    /// The handshake went through.
    pub fn session_started(&mut self, info: &SessionInfo, now_ns: u64) {
        let Some(folded) = self.session.admit(now_ns) else { return };
        let c = info.controller;
        tracing::info!(
            controller = %format!("{}.{}.{}.{}", c.major, c.minor, c.bugfix, c.build),
            protocol = info.protocol.number(),
            frequency = info.frequency,
            "RTDE session started{folded}"
        );
    }

    /// A session's stream was lost (closed, stalled, or bytes that do not decode).
    pub fn stream_lost(&mut self, e: &RtdeError, now_ns: u64) {
        self.down = true;
        let Some(folded) = self.loss.admit(now_ns) else { return };
        match e {
            RtdeError::Closed => tracing::error!("RTDE stream lost: the controller closed the connection{folded}"),
            e => tracing::error!("RTDE stream lost: {e}{folded}"),
        }
    }

    /// A robot state arrived (every one: a comparison unless there is something to say).
    pub fn state(&mut self, now_ns: u64) {
        if std::mem::take(&mut self.down) {
            if self.recovery.admit(now_ns).is_some() {
                self.log_recovery(now_ns);
            }
        } else if self.recovery.flush(now_ns).is_some() {
            self.log_recovery(now_ns);
        }
    }

    /// A program upload did not go through; tried again in `retry_in`.
    pub fn upload_failed(&mut self, e: &RtdeError, retry_in: Duration, now_ns: u64) {
        if let Some(folded) = self.upload.admit(now_ns) {
            tracing::error!("robot program upload failed: {e}; trying again in {} s{folded}", retry_in.as_secs());
        }
    }

    /// The program is not playing after an upload: it is uploaded again.
    pub fn uploading_again(&mut self, now_ns: u64) {
        if let Some(folded) = self.reupload.admit(now_ns) {
            tracing::warn!(
                "the robot program is not playing: uploading it again (an e-Series takes scripts from the network \
                 only in Remote Control: docs/install.md, \"Robot setup\"){folded}"
            );
        }
    }

    /// "Robot states arrive again", with the losses and retried connects not logged since their
    /// last lines (those counts start again from zero; their windows go on).
    fn log_recovery(&mut self, now_ns: u64) {
        let (losses, connects) = (self.loss.take(now_ns), self.connect.take(now_ns));
        tracing::info!("RTDE: robot states arrive again{}", Unlogged(losses, connects));
    }
}

/// ` (37 more stream losses, 4 more failed connection attempts in the last 5.0 s)`, or nothing.
struct Unlogged(Folded, Folded);

impl std::fmt::Display for Unlogged {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let Unlogged(losses, connects) = self;
        match (losses.count, connects.count) {
            (0, 0) => Ok(()),
            (_, 0) => write!(f, "{}", losses.of("stream losses")),
            (0, _) => write!(f, "{}", connects.of("failed connection attempts")),
            (l, c) => write!(
                f,
                " ({l} more stream losses, {c} more failed connection attempts in the last {})",
                Seconds(losses.span_ns.max(connects.span_ns))
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rtde::{ControllerVersion, ProtocolVersion};
    use crate::runtime::logging::logged;

    const MS: u64 = 1_000_000;
    const S: u64 = 1_000 * MS;

    fn info() -> SessionInfo {
        SessionInfo {
            protocol: ProtocolVersion::V2,
            controller: ControllerVersion { major: 5, minor: 11, bugfix: 0, build: 0 },
            frequency: 500.0,
            output_recipe_id: Some(1),
            input_recipe_id: 2,
        }
    }

    fn stalled() -> RtdeError {
        RtdeError::Stalled { after: Duration::from_millis(50) }
    }

    /// The case on a virtual clock: a peer that stalls every session 50 ms after a 2 ms
    /// handshake, for 12 s. At most one ERROR and one INFO per window, each after the first with
    /// the count; the recovery at once, with the losses since the last ERROR.
    #[test]
    fn a_stalled_peer_gives_one_error_and_one_session_line_per_window() {
        let mut log = LinkLog::default();
        let t0 = 1_000 * S;
        let mut t = t0;
        let text = logged(|| {
            log.state(t);
            while t < t0 + 12 * S {
                t += 2 * MS;
                log.session_started(&info(), t);
                t += 50 * MS;
                log.stream_lost(&stalled(), t);
            }
            t += 2 * MS;
            log.session_started(&info(), t);
            for _ in 0..10 {
                t += 2 * MS;
                log.state(t);
            }
        });
        let sessions = (12 * S).div_ceil(52 * MS);
        let lines: Vec<&str> = text.lines().collect();
        let errors: Vec<&str> = lines.iter().copied().filter(|l| l.contains("ERROR")).collect();
        let started: Vec<&str> = lines.iter().copied().filter(|l| l.contains("RTDE session started")).collect();
        // Windows open at 0, about 5 and 10 s.
        assert_eq!((errors.len(), started.len(), lines.len()), (3, 3, 7), "{text}");
        assert!(errors[0].ends_with("RTDE stream lost: RTDE stream stalled: no data package for 50 ms"), "{text}");
        // Losses 2 to 97 of a session every 52 ms, reported with the 98th, 97 x 52 ms after the first.
        assert!(errors[1].ends_with("(96 more in the last 5.1 s)"), "{text}");
        assert!(started[0].contains("controller=5.11.0.0") && started[0].contains("protocol=2"), "{text}");
        let recovery = lines[6];
        assert!(recovery.contains("INFO") && recovery.contains("RTDE: robot states arrive again ("), "{text}");
        // Every loss is counted once: the logged ones, the counts on them, the recovery's.
        let counted = |l: &str| -> u64 {
            l.split(" (").nth(1).and_then(|c| c.split(' ').next()).and_then(|n| n.parse().ok()).unwrap_or(0)
        };
        let losses: u64 = errors.iter().map(|l| 1 + counted(l)).sum::<u64>() + counted(recovery);
        assert_eq!(losses, sessions, "{text}");
        // States go on flowing: nothing more.
        let quiet = logged(|| (0..5000).for_each(|i| log.state(t + i * 2 * MS)));
        assert_eq!(quiet, "");
    }

    /// A link that flaps (states for a while, then a stall, again and again): the first loss and
    /// the first recovery are logged at once; the recoveries folded after it are reported once
    /// their window has passed, while states flow.
    #[test]
    fn a_flapping_link_reports_its_folded_recoveries_once_the_window_has_passed() {
        let mut log = LinkLog::default();
        let mut t = 10 * S;
        let text = logged(|| {
            for _ in 0..20 {
                log.stream_lost(&stalled(), t);
                t += 10 * MS;
                log.session_started(&info(), t);
                for _ in 0..50 {
                    t += 2 * MS;
                    log.state(t);
                }
            }
            for _ in 0..3000 {
                t += 2 * MS;
                log.state(t);
            }
        });
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 4, "{text}");
        assert!(lines[0].contains("RTDE stream lost") && lines[1].contains("RTDE session started"), "{text}");
        assert!(lines[2].ends_with("RTDE: robot states arrive again"), "the first recovery at once: {text}");
        // At the first state 5 s after the first recovery, 10.012 s: 5.012 s after the first loss.
        assert!(lines[3].ends_with("RTDE: robot states arrive again (19 more stream losses in the last 5.1 s)"));
    }

    #[test]
    fn failed_connects_are_folded_and_counted_on_the_recovery() {
        let mut log = LinkLog::default();
        let refused = RtdeError::Closed;
        let text = logged(|| {
            log.stream_lost(&RtdeError::Closed, 0);
            for i in 0..6u64 {
                log.connect_failed(&refused, Some(Duration::from_millis(100 << i)), i * 200 * MS);
            }
            log.connect_failed(&RtdeError::UnsupportedVersion, None, 1_300 * MS);
            log.session_started(&info(), 1_400 * MS);
            log.state(1_402 * MS);
        });
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 5, "{text}");
        assert!(lines[0].ends_with("RTDE stream lost: the controller closed the connection"), "{text}");
        assert!(lines[1].contains("WARN") && lines[1].ends_with("; retrying in 100 ms"), "{text}");
        // A configuration's error is a kind of its own: not hidden behind the retried ones.
        assert!(lines[2].contains("ERROR") && lines[2].ends_with("neither RTDE protocol version 2 nor 1"), "{text}");
        assert!(
            lines[4].ends_with("RTDE: robot states arrive again (5 more failed connection attempts in the last 1.5 s)")
        );
    }

    #[test]
    fn upload_failures_every_two_seconds_give_a_line_every_third_try() {
        let mut log = LinkLog::default();
        let e = RtdeError::Program("refused".into());
        let text = logged(|| {
            for i in 0..9u64 {
                log.upload_failed(&e, Duration::from_secs(2), i * 2 * S);
                log.uploading_again(i * 2 * S + MS);
            }
        });
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 6, "{text}");
        assert!(lines[0].ends_with("robot program upload failed: robot program: refused; trying again in 2 s"));
        assert!(lines[2].ends_with("trying again in 2 s (2 more in the last 6.0 s)"), "{text}");
        assert!(lines[3].contains("uploading it again") && lines[3].ends_with("(2 more in the last 6.0 s)"));
    }
}
