//! `control_socket_lines`: arbitrary bytes as what a client writes to the control socket. The
//! connection's line reader (`read_line_bounded`, over reads of a size the first byte picks)
//! splits them, and every line goes to the `Dispatcher` that parses the request and validates
//! it, with a handler that checks parameter sets as the daemon does (Alg. 1's thresholds
//! against what the config's cells can report, `Params::validate_within`) and publishes them to
//! a real `ParamsSlot`, and baselines to a real `BaselineSlot`.
//!
//! Invariants: every line gets a reply that serialises to one JSON line and reads back; a refusal
//! says why; the published set always validates; a refused `set_params` changes nothing and an
//! accepted one publishes exactly the values asked for; the counters add up.

use std::future::Future;
use std::pin::pin;
use std::sync::Arc;
use std::task::{Context, Poll, Waker};

use skind::calibration::NoiseReport;
use skind::config::FusionReach;
use skind::control_socket::mock::MockHandler;
use skind::control_socket::server::{Line, read_line_bounded};
use skind::control_socket::{
    BaselineSlot, CellBaseline, ControlHandler, Dispatcher, MAX_REQUEST_BYTES, Params, Reply, Request, StatusReport,
};
use skind::skin::SkinMode;

/// Lines per input at most.
const MAX_LINES: usize = 64;
/// Replies up to this long are always read back [bytes].
const READ_BACK_BYTES: usize = 16 * 1024;

use crate::minimal_config as config;

/// The daemon's checks behind the socket: parameters within the cells' reach, baselines of known
/// cells into a [`BaselineSlot`]; the rest answered by the mock (status, modes, noise).
struct Handler {
    mock: MockHandler,
    baselines: BaselineSlot,
    reach: Option<FusionReach>,
}

impl ControlHandler for Handler {
    fn status(&self) -> StatusReport {
        self.mock.status()
    }
    fn params(&self) -> Params {
        self.mock.params()
    }
    fn set_params(&self, params: Params) -> Result<u64, String> {
        params.validate_within(self.reach.as_ref())?;
        Ok(self.mock.slot.publish(params))
    }
    fn set_mode(&self, mode: SkinMode) -> Result<(), String> {
        self.mock.set_mode(mode)
    }
    fn set_behaviour(&self, behaviour: skind::control::behaviour::Preset) -> Result<(), String> {
        self.mock.set_behaviour(behaviour)
    }
    fn recover(&self) -> Result<String, String> {
        self.mock.recover()
    }
    fn noise_start(&self) -> Result<(), String> {
        self.mock.noise_start()
    }
    fn noise_stop(&self) -> Result<(), String> {
        self.mock.noise_stop()
    }
    fn noise_report(&self, histograms: bool) -> Result<NoiseReport, String> {
        self.mock.noise_report(histograms)
    }
    fn set_baselines(&self, cells: &[CellBaseline]) -> Result<(), String> {
        self.baselines.publish(cells).map(|_| ())
    }
    fn set_event_deltas(&self, force: u16, proximity: u16) -> Result<String, String> {
        self.mock.set_event_deltas(force, proximity)
    }
}

/// Polls a future over in-memory bytes, which never waits.
fn ready<F: Future>(f: F) -> F::Output {
    let mut f = pin!(f);
    match f.as_mut().poll(&mut Context::from_waker(Waker::noop())) {
        Poll::Ready(v) => v,
        Poll::Pending => unreachable!("reading from memory never waits"),
    }
}

pub fn control_socket_lines(data: &[u8]) {
    let Some((&opts, bytes)) = data.split_first() else { return };
    let cfg = config();
    let ids: Vec<u16> = cfg.skin().cells.iter().map(|c| c.id).collect();
    let rows: Vec<[f64; 4]> = cfg.skin().cells.iter().map(|c| c.baseline).collect();
    let reach = FusionReach::of_scales(cfg.skin().cells.iter().map(|c| c.scale));
    let initial = Params { thresholds: cfg.thresholds(), gains: cfg.gains() };
    let handler = Arc::new(Handler {
        mock: MockHandler::new(initial, &ids, None),
        baselines: BaselineSlot::new(&ids, &rows),
        reach,
    });
    let d = Dispatcher::new(handler.clone());
    // The connection's reads: a buffer of 1 .. 128 bytes, and the real line limit or a short one.
    let capacity = usize::from(opts & 0x7F) + 1;
    let max = if opts & 0x80 == 0 { MAX_REQUEST_BYTES } else { 48 };
    let mut reader = tokio::io::BufReader::with_capacity(capacity, bytes);
    let mut buf = Vec::new();
    let mut answered = 0u64;
    for _ in 0..MAX_LINES {
        let line = ready(read_line_bounded(&mut reader, &mut buf, max)).expect("reading memory does not fail");
        assert!(buf.len() <= max, "a line of {} bytes held past the limit {max}", buf.len());
        let reply = match line {
            Line::Eof => break,
            Line::TooLong => {
                assert!(buf.is_empty());
                d.too_long()
            }
            Line::Complete if buf.iter().all(u8::is_ascii_whitespace) => continue,
            Line::Complete => one_line(&d, &handler, &buf),
        };
        answered += 1;
        assert_eq!(reply.ok, reply.error.is_none(), "{reply:?}");
        if let Some(e) = &reply.error {
            assert!(!e.is_empty(), "a refusal says why");
        }
        let json = serde_json::to_vec(&reply).expect("a reply serialises");
        assert!(!json.contains(&b'\n'), "a reply is one line");
        // Read back as skinctl does (noise histograms, tens of kB, only now and then: reading
        // them back every time would be most of the target's work).
        if json.len() <= READ_BACK_BYTES || answered % 16 == 1 {
            let back: Reply = serde_json::from_slice(&json).expect("a reply reads back");
            assert_eq!(back.ok, reply.ok);
        }
        let (_, p) = handler.mock.slot.load();
        p.validate_within(handler.reach.as_ref()).expect("the published set validates");
    }
    let c = d.counters();
    assert_eq!(c.requests, answered, "every answered line counted");
    assert!(c.malformed + c.refused <= c.requests, "{c:?}");
}

/// One line through the dispatcher, with what `set_params` must have done.
fn one_line(d: &Dispatcher<Handler>, h: &Handler, line: &[u8]) -> Reply {
    let (version, before) = h.mock.slot.load();
    let reply = d.handle_line(line);
    let (after_version, after) = h.mock.slot.load();
    let request = serde_json::from_slice::<Request>(line.strip_suffix(b"\r").unwrap_or(line)).ok();
    match &request {
        Some(Request::SetParams { values }) if reply.ok => {
            assert_eq!(after_version, version + 1, "an accepted set is published once");
            assert_eq!(reply.params, Some(after));
            for (k, v) in values {
                assert_eq!(after.get(Params::key_of(k)).map(f64::to_bits), Some(v.to_bits()), "{k} published");
            }
        }
        _ => {
            assert_eq!(after_version, version, "only an accepted set_params publishes");
            assert_eq!(after, before);
        }
    }
    if request.is_none() {
        assert!(!reply.ok, "a line that is no request is refused");
    }
    reply
}
