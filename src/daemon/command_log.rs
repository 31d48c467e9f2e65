//! The log lines about one box's COMMAND frames (docs/runtime.md, "Logging").
//!
//! Every outcome of every request is a kind of line of its own (`runtime::log_limit`): a box
//! that never acknowledges gives one "mode switch not acknowledged" per window however fast the
//! modes are switched, with the count on the next, while a box that takes a command again is
//! logged at once. [`CommandLog::flush`] reports what was folded once the window has passed,
//! with the newest request of the kind, so the log ends with the mode the box last took.

use crate::runtime::log_limit::{LOG_WINDOW_NS, LogLimiter};
use crate::skin::SkinMode;

/// An acknowledged request to a box.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BoxRequest {
    /// SET_MODE with the set-up (a mode switch).
    Mode(SkinMode),
    /// SET_THRESHOLD of the send-on-delta thresholds.
    EventDeltas { force: u16, proximity: u16 },
}

/// What became of an acknowledged request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    Acknowledged,
    NotAcknowledged,
    NotSent,
}

/// A command sent without waiting for its ACK.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FireAndForget {
    /// SET_MODE again to a box seen in another mode.
    ModeResend,
    KeyframeRequest,
}

/// One kind of line: its limiter and the newest request it was about.
#[derive(Debug, Clone, Copy)]
struct Kind {
    limiter: LogLimiter,
    newest: Option<BoxRequest>,
}

/// The limiters of one box's command lines.
#[derive(Debug)]
pub struct CommandLog {
    box_id: u16,
    /// Per request (mode, event thresholds) and outcome.
    outcomes: [[Kind; 3]; 2],
    /// Per fire-and-forget command that could not be sent.
    unsent: [LogLimiter; 2],
}

impl CommandLog {
    pub fn new(box_id: u16) -> Self {
        let kind = Kind { limiter: LogLimiter::new(LOG_WINDOW_NS), newest: None };
        Self { box_id, outcomes: [[kind; 3]; 2], unsent: [LogLimiter::new(LOG_WINDOW_NS); 2] }
    }

    /// `request` ended in `outcome` at `now_ns` (`error`: why it was not sent).
    pub fn outcome(&mut self, request: BoxRequest, outcome: Outcome, error: Option<&std::io::Error>, now_ns: u64) {
        let kind = &mut self.outcomes[request_index(request)][outcome as usize];
        kind.newest = Some(request);
        if let Some(folded) = kind.limiter.admit(now_ns) {
            let why = error.map_or(String::new(), |e| format!(": {e}"));
            log_outcome(self.box_id, request, outcome, &format!("{why}{folded}"));
        }
    }

    /// A fire-and-forget command could not be sent.
    pub fn not_sent(&mut self, what: FireAndForget, e: &std::io::Error, now_ns: u64) {
        let Some(folded) = self.unsent[what as usize].admit(now_ns) else { return };
        match what {
            FireAndForget::ModeResend => tracing::warn!(box_id = self.box_id, "SET_MODE not sent: {e}{folded}"),
            FireAndForget::KeyframeRequest => {
                tracing::warn!(box_id = self.box_id, "keyframe request not sent: {e}{folded}")
            }
        }
    }

    /// Reports the lines folded in windows that have passed, each kind once, with its newest
    /// request (a box's newest mode, the thresholds it took last).
    pub fn flush(&mut self, now_ns: u64) {
        for kinds in &mut self.outcomes {
            for (kind, outcome) in kinds.iter_mut().zip(OUTCOMES) {
                if let (Some(folded), Some(request)) = (kind.limiter.flush(now_ns), kind.newest) {
                    log_outcome(self.box_id, request, outcome, &folded.to_string());
                }
            }
        }
        for (limiter, what) in self.unsent.iter_mut().zip([FireAndForget::ModeResend, FireAndForget::KeyframeRequest]) {
            let Some(folded) = limiter.flush(now_ns) else { continue };
            match what {
                FireAndForget::ModeResend => tracing::warn!(box_id = self.box_id, "SET_MODE not sent{folded}"),
                FireAndForget::KeyframeRequest => {
                    tracing::warn!(box_id = self.box_id, "keyframe request not sent{folded}")
                }
            }
        }
    }
}

/// In the order of [`CommandLog::outcomes`]' second index.
const OUTCOMES: [Outcome; 3] = [Outcome::Acknowledged, Outcome::NotAcknowledged, Outcome::NotSent];

fn request_index(r: BoxRequest) -> usize {
    match r {
        BoxRequest::Mode(_) => 0,
        BoxRequest::EventDeltas { .. } => 1,
    }
}

/// The line of one outcome; `tail` ends it (the error, the count).
fn log_outcome(box_id: u16, request: BoxRequest, outcome: Outcome, tail: &str) {
    match (request, outcome) {
        (BoxRequest::Mode(mode), Outcome::Acknowledged) => tracing::info!(box_id, ?mode, "box switched mode{tail}"),
        (BoxRequest::Mode(mode), Outcome::NotAcknowledged) => {
            tracing::warn!(box_id, ?mode, "mode switch not acknowledged{tail}")
        }
        (BoxRequest::Mode(mode), Outcome::NotSent) => tracing::warn!(box_id, ?mode, "mode switch not sent{tail}"),
        (BoxRequest::EventDeltas { force, proximity }, Outcome::Acknowledged) => {
            tracing::info!(box_id, force, proximity, "box took the event thresholds{tail}")
        }
        (BoxRequest::EventDeltas { force, proximity }, Outcome::NotAcknowledged) => {
            tracing::warn!(box_id, force, proximity, "event thresholds not acknowledged{tail}")
        }
        (BoxRequest::EventDeltas { force, proximity }, Outcome::NotSent) => {
            tracing::warn!(box_id, force, proximity, "event thresholds not sent{tail}")
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runtime::logging::logged;

    const MS: u64 = 1_000_000;
    const S: u64 = 1_000 * MS;

    /// The case on a virtual clock: 200 mode switches in one second to a box that
    /// acknowledges none give one WARN line; the next window's line carries the other 199, and a
    /// switch the box takes is logged at once meanwhile.
    #[test]
    fn two_hundred_unacknowledged_switches_in_a_second_give_one_line_and_a_count() {
        let mut log = CommandLog::new(3);
        let t0 = 100 * S;
        let mode = |i: u64| if i % 2 == 0 { SkinMode::Event } else { SkinMode::Data };
        let burst = logged(|| {
            for i in 0..200 {
                log.outcome(BoxRequest::Mode(mode(i)), Outcome::NotAcknowledged, None, t0 + i * 5 * MS);
            }
        });
        let lines: Vec<&str> = burst.lines().collect();
        assert_eq!(lines.len(), 1, "{burst}");
        assert!(lines[0].contains("WARN") && lines[0].contains("mode switch not acknowledged"), "{burst}");
        assert!(lines[0].contains("box_id=3") && lines[0].contains("mode=Event"), "{burst}");
        assert!(!lines[0].contains("more in the last"), "{burst}");

        let later = logged(|| {
            log.outcome(BoxRequest::Mode(SkinMode::Event), Outcome::Acknowledged, None, t0 + 2 * S);
            log.outcome(BoxRequest::Mode(SkinMode::Data), Outcome::NotAcknowledged, None, t0 + 6 * S);
        });
        let lines: Vec<&str> = later.lines().collect();
        assert_eq!(lines.len(), 2, "{later}");
        assert!(lines[0].contains("INFO") && lines[0].contains("box switched mode") && lines[0].contains("mode=Event"));
        assert!(lines[1].contains("mode switch not acknowledged (199 more in the last 6.0 s)"), "{later}");
    }

    /// Folded lines are reported once their window has passed, with the newest request: the log
    /// ends with the mode the box took last, not the first of a burst.
    #[test]
    fn a_flush_reports_the_folded_lines_with_the_newest_request() {
        let mut log = CommandLog::new(1);
        let t0 = 100 * S;
        let log_text = logged(|| {
            log.outcome(BoxRequest::Mode(SkinMode::Event), Outcome::Acknowledged, None, t0);
            log.outcome(BoxRequest::Mode(SkinMode::Data), Outcome::Acknowledged, None, t0 + 100 * MS);
            log.outcome(BoxRequest::Mode(SkinMode::Event), Outcome::Acknowledged, None, t0 + 200 * MS);
            log.outcome(BoxRequest::Mode(SkinMode::Data), Outcome::Acknowledged, None, t0 + 300 * MS);
            log.flush(t0 + 4 * S);
            log.flush(t0 + 5 * S);
            log.flush(t0 + 9 * S);
        });
        let lines: Vec<&str> = log_text.lines().collect();
        assert_eq!(lines.len(), 2, "{log_text}");
        assert!(lines[0].contains("mode=Event") && lines[0].contains("box switched mode"), "{log_text}");
        assert!(lines[1].contains("mode=Data") && lines[1].contains("box switched mode (3 more in the last 5.0 s)"));
    }

    #[test]
    fn an_unsent_command_names_the_error_and_each_kind_has_its_own_window() {
        let mut log = CommandLog::new(2);
        let e = std::io::Error::from(std::io::ErrorKind::ConnectionRefused);
        let text = logged(|| {
            for i in 0..50 {
                log.not_sent(FireAndForget::KeyframeRequest, &e, i * 100 * MS);
                log.not_sent(FireAndForget::ModeResend, &e, i * 100 * MS);
            }
            log.outcome(BoxRequest::EventDeltas { force: 7, proximity: 90 }, Outcome::NotSent, Some(&e), S);
            log.flush(6 * S);
        });
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 5, "{text}");
        assert!(lines[0].contains("keyframe request not sent: connection refused"), "{text}");
        assert!(lines[1].contains("SET_MODE not sent: connection refused"), "{text}");
        assert!(lines[2].contains("event thresholds not sent: connection refused") && lines[2].contains("force=7"));
        assert!(lines[3].contains("SET_MODE not sent (49 more in the last 6.0 s)"), "{text}");
        assert!(lines[4].contains("keyframe request not sent (49 more in the last 6.0 s)"), "{text}");
    }
}
