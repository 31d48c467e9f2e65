//! How many connections the control socket serves and how long each may take
//! (docs/control-socket.md, "Connections"). [`Deadline`] is the rule, fed the moments a connection
//! reaches; the server only waits for what it says. No clock is read here.

use std::time::{Duration, Instant};

/// Ordinary connections served at once.
pub const MAX_CONNECTIONS: usize = 16;

/// Connections kept beyond the ordinary ones for an operator: served only while every ordinary one
/// is busy, each for one request of [`super::Request::RESERVED`] (`status`, `recover`, ...) that
/// must arrive whole within [`RESERVED_TIMEOUT`] of the connect. Stuck clients that land here hold
/// one no longer than that.
pub const RESERVED_CONNECTIONS: usize = 2;

/// An ordinary connection on which no request begins for this long after the previous reply (or
/// the connect) is closed: a forgotten client (a leaking exporter, a suspended shell) does not hold
/// its slot. Blank lines do not count as a request. A reply (a noise report with histograms may be
/// tens of MB) must be taken within this of being ready. `skinctl status --watch` reconnects.
pub const IDLE_TIMEOUT: Duration = Duration::from_secs(10);

/// A request line must arrive whole this long after its first byte: a client that sends half a
/// line, or a byte now and then, holds an ordinary slot no longer. A line of 64 KiB crosses a Unix
/// socket in microseconds.
pub const REQUEST_TIMEOUT: Duration = Duration::from_secs(2);

/// A reserved connection's one request must arrive whole within this of the connect, and its
/// reply be taken within this of being ready; then it is closed.
pub const RESERVED_TIMEOUT: Duration = Duration::from_secs(1);

/// The connection limits; [`ConnectionLimits::DEFAULT`] in the daemon, shorter ones in tests.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConnectionLimits {
    /// [`MAX_CONNECTIONS`].
    pub connections: usize,
    /// [`RESERVED_CONNECTIONS`].
    pub reserved: usize,
    /// [`IDLE_TIMEOUT`].
    pub idle: Duration,
    /// [`REQUEST_TIMEOUT`].
    pub request: Duration,
    /// [`RESERVED_TIMEOUT`].
    pub reserved_request: Duration,
}

impl ConnectionLimits {
    pub const DEFAULT: ConnectionLimits = ConnectionLimits {
        connections: MAX_CONNECTIONS,
        reserved: RESERVED_CONNECTIONS,
        idle: IDLE_TIMEOUT,
        request: REQUEST_TIMEOUT,
        reserved_request: RESERVED_TIMEOUT,
    };

    /// The one-line refusal of a connection that finds every slot busy.
    pub fn full_message(&self) -> String {
        format!(
            "control socket full: {} connections busy ({} ordinary, {} reserved for {}); idle ones close after {} s, try again",
            self.connections + self.reserved,
            self.connections,
            self.reserved,
            super::Request::RESERVED.join(", "),
            self.idle.as_secs_f64()
        )
    }
}

impl Default for ConnectionLimits {
    fn default() -> Self {
        ConnectionLimits::DEFAULT
    }
}

/// Which kind of slot serves a connection.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Slot {
    Ordinary,
    /// Every ordinary slot was busy: one request of [`super::Request::RESERVED`], then closed.
    Reserved,
}

/// Why the server closes a connection whose deadline passed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Expiry {
    /// No request began in time.
    Idle,
    /// A request line was not complete in time, or its reply not taken.
    Stalled,
}

/// What a connection waits for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Wait {
    /// The first byte of the next request.
    Request,
    /// The rest of a request line.
    Line,
    /// The client to take the reply.
    Reply,
}

/// The deadline of one connection, moved on by what happens on it.
#[derive(Debug, Clone, Copy)]
pub struct Deadline {
    slot: Slot,
    limits: ConnectionLimits,
    wait: Wait,
    /// Where an ordinary connection's idle time runs from: the connect or the last reply.
    idle_from: Instant,
    until: Instant,
}

impl Deadline {
    /// A connection accepted at `now`.
    pub fn new(slot: Slot, limits: ConnectionLimits, now: Instant) -> Self {
        let until = match slot {
            Slot::Ordinary => now + limits.idle,
            Slot::Reserved => now + limits.reserved_request,
        };
        Self { slot, limits, wait: Wait::Request, idle_from: now, until }
    }

    /// The moment the connection is closed unless what it waits for happens first.
    pub fn until(&self) -> Instant {
        self.until
    }

    /// What passing [`Deadline::until`] counts as.
    pub fn expiry(&self) -> Expiry {
        match self.wait {
            Wait::Request => Expiry::Idle,
            Wait::Line | Wait::Reply => Expiry::Stalled,
        }
    }

    /// The first byte of a request line arrived at `now`. A reserved connection's deadline stays
    /// where the connect put it.
    pub fn line_started(&mut self, now: Instant) {
        if self.wait == Wait::Request && self.slot == Slot::Ordinary {
            self.until = now + self.limits.request;
        }
        self.wait = Wait::Line;
    }

    /// The line was blank (no reply): the next request is waited for, with the idle time still
    /// running from the last reply.
    pub fn blank_line(&mut self) {
        self.wait = Wait::Request;
        if self.slot == Slot::Ordinary {
            self.until = self.idle_from + self.limits.idle;
        }
    }

    /// The line is complete and its reply ready at `now`.
    pub fn replying(&mut self, now: Instant) {
        self.wait = Wait::Reply;
        self.until = now
            + match self.slot {
                Slot::Ordinary => self.limits.idle,
                Slot::Reserved => self.limits.reserved_request,
            };
    }

    /// The client took the reply at `now`. `false`: the connection is done (a reserved one serves
    /// one request).
    pub fn replied(&mut self, now: Instant) -> bool {
        self.wait = Wait::Request;
        self.idle_from = now;
        self.until = now + self.limits.idle;
        self.slot == Slot::Ordinary
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: Duration = Duration::from_secs(1);

    /// Ordinary: idle from the connect, a request line due two seconds after its first byte
    /// however slowly the rest trickles in, the reply due ten seconds after it is ready, then idle
    /// again from the reply.
    #[test]
    fn an_ordinary_connection_runs_idle_line_and_reply_deadlines() {
        let t0 = Instant::now();
        let mut d = Deadline::new(Slot::Ordinary, ConnectionLimits::DEFAULT, t0);
        assert_eq!((d.until(), d.expiry()), (t0 + 10 * S, Expiry::Idle));
        d.line_started(t0 + 9 * S);
        assert_eq!((d.until(), d.expiry()), (t0 + 11 * S, Expiry::Stalled));
        d.line_started(t0 + 10 * S); // more bytes of the same line move nothing
        assert_eq!(d.until(), t0 + 11 * S);
        d.replying(t0 + 10 * S);
        assert_eq!((d.until(), d.expiry()), (t0 + 20 * S, Expiry::Stalled));
        assert!(d.replied(t0 + 11 * S));
        assert_eq!((d.until(), d.expiry()), (t0 + 21 * S, Expiry::Idle));
    }

    /// Blank lines are no request: a client that sends nothing else is closed as idle on time.
    #[test]
    fn blank_lines_do_not_keep_a_connection_open() {
        let t0 = Instant::now();
        let mut d = Deadline::new(Slot::Ordinary, ConnectionLimits::DEFAULT, t0);
        for k in 1..10 {
            d.line_started(t0 + k * S);
            d.blank_line();
            assert_eq!((d.until(), d.expiry()), (t0 + 10 * S, Expiry::Idle), "after blank line {k}");
        }
    }

    /// Reserved: one request, due whole one second after the connect (a byte now and then does
    /// not extend it), its reply due one second after it is ready; then done.
    #[test]
    fn a_reserved_connection_serves_one_request_within_its_timeout() {
        let t0 = Instant::now();
        let mut d = Deadline::new(Slot::Reserved, ConnectionLimits::DEFAULT, t0);
        assert_eq!((d.until(), d.expiry()), (t0 + S, Expiry::Idle));
        d.line_started(t0 + S / 2);
        assert_eq!((d.until(), d.expiry()), (t0 + S, Expiry::Stalled));
        d.blank_line();
        d.line_started(t0 + S * 3 / 4);
        assert_eq!(d.until(), t0 + S);
        d.replying(t0 + S * 3 / 4);
        assert_eq!((d.until(), d.expiry()), (t0 + S * 7 / 4, Expiry::Stalled));
        assert!(!d.replied(t0 + S));
    }

    #[test]
    fn the_full_refusal_counts_every_slot() {
        assert_eq!(
            ConnectionLimits::DEFAULT.full_message(),
            "control socket full: 18 connections busy (16 ordinary, 2 reserved for status, get_params, recover, \
             set_mode, set_behaviour); idle ones close after 10 s, try again"
        );
    }
}
