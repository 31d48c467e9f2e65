//! The control-socket task: accepts connections on a Unix socket and answers one JSON reply per
//! request line, calling into the daemon through [`ControlHandler`]. How many connections it
//! serves, the ones reserved for the operator and every connection's deadlines:
//! [`super::limits`].
//!
//! The handler's methods are called from tokio worker threads; they must not block (publish to a
//! slot, send on a bounded channel). Nothing here touches the control thread directly: parameter
//! sets reach it through [`super::ParamsSlot`].

use std::io;
use std::os::unix::fs::{FileTypeExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use tokio::io::{AsyncBufRead, AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::{UnixListener, UnixStream};
use tokio::sync::{OwnedSemaphorePermit, Semaphore};

use super::finite::non_finite_in;
use super::limits::{ConnectionLimits, Deadline, Expiry, Slot};
use super::params::Params;
use super::proto::{
    CellBaseline, MAX_BASELINES_PER_REQUEST, MAX_REQUEST_BYTES, Reply, Request, RequestCounters, StatusReport,
};
use crate::calibration::NoiseReport;
use crate::control::behaviour::Preset;
use crate::runtime::log_limit::{LOG_WINDOW_NS, LogLimiter};
use crate::runtime::params::RuntimeParams;
use crate::runtime::rt::monotonic_ns;
use crate::skin::SkinMode;

/// How every refused request that would change something begins (`set_params`, `set_mode`,
/// `recover`, ...): nothing of it was applied.
pub const REFUSED: &str = "refused, nothing changed: ";

/// What the daemon provides to the control socket. Every method returns quickly and never blocks
/// the control thread. `Err(message)` becomes `{"ok":false,"error":message}`.
pub trait ControlHandler: Send + Sync + 'static {
    fn status(&self) -> StatusReport;
    /// The set the control thread runs with (or is about to pick up).
    fn params(&self) -> Params;
    /// Publishes a validated, complete set (e.g. `ParamsSlot::publish`); returns its version. The
    /// control thread applies it at its next tick boundary.
    fn set_params(&self, params: Params) -> Result<u64, String>;
    /// Switches data/event mode: the controller and COMMAND frames to every box.
    fn set_mode(&self, mode: SkinMode) -> Result<(), String>;
    fn set_behaviour(&self, behaviour: Preset) -> Result<(), String>;
    /// Manual recovery from Faulted; `Ok` carries a message (e.g. "recovering").
    fn recover(&self) -> Result<String, String>;
    /// Starts (or restarts from zero) the noise collection on the ingress.
    fn noise_start(&self) -> Result<(), String>;
    fn noise_stop(&self) -> Result<(), String>;
    /// The collector's report (`NoiseCollector::report`).
    fn noise_report(&self, histograms: bool) -> Result<NoiseReport, String>;
    /// New per-cell baselines (ids and values checked already).
    fn set_baselines(&self, cells: &[CellBaseline]) -> Result<(), String>;
    /// New send-on-delta thresholds for every box (range checked already); `Ok` says what was
    /// sent.
    fn set_event_deltas(&self, force: u16, proximity: u16) -> Result<String, String>;
}

/// The socket path: `runtime.control_socket` if set, else `$RUNTIME_DIRECTORY/skind.sock`
/// (systemd's `RuntimeDirectory=`; the first entry if it lists several).
pub fn socket_path(runtime: &RuntimeParams, runtime_directory: Option<&str>) -> Result<PathBuf, String> {
    if let Some(p) = &runtime.control_socket {
        return Ok(PathBuf::from(p));
    }
    match runtime_directory.and_then(|d| d.split(':').next()).filter(|d| !d.is_empty()) {
        Some(d) => Ok(Path::new(d).join("skind.sock")),
        None => {
            Err("no control socket path: set runtime.control_socket or run under systemd (RUNTIME_DIRECTORY)".into())
        }
    }
}

/// Binds the socket at `path` with mode 0660. A stale socket file (nobody listening) is replaced;
/// a live one is an `AddrInUse` error; any other file at the path is left alone (an error).
pub fn bind(path: &Path) -> io::Result<UnixListener> {
    if let Ok(meta) = std::fs::symlink_metadata(path) {
        if !meta.file_type().is_socket() {
            return Err(io::Error::new(
                io::ErrorKind::AlreadyExists,
                format!("{} exists and is not a socket", path.display()),
            ));
        }
        if std::os::unix::net::UnixStream::connect(path).is_ok() {
            return Err(io::Error::new(
                io::ErrorKind::AddrInUse,
                format!("{} is in use by a running skind", path.display()),
            ));
        }
        std::fs::remove_file(path)?;
    }
    let listener = UnixListener::bind(path)?;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o660))?;
    Ok(listener)
}

/// Turns request lines into replies, and counts them by outcome (the status report's
/// `control_socket`), with the server's connections. Parameter changes are serialised among
/// themselves.
pub struct Dispatcher<H> {
    handler: Arc<H>,
    params_lock: Mutex<()>,
    requests: AtomicU64,
    malformed: AtomicU64,
    refused: AtomicU64,
    connections: AtomicU64,
    reserved_connections: AtomicU64,
    turned_away: AtomicU64,
    idle_timeouts: AtomicU64,
    stall_timeouts: AtomicU64,
}

impl<H: ControlHandler> Dispatcher<H> {
    pub fn new(handler: Arc<H>) -> Self {
        Self {
            handler,
            params_lock: Mutex::new(()),
            requests: AtomicU64::new(0),
            malformed: AtomicU64::new(0),
            refused: AtomicU64::new(0),
            connections: AtomicU64::new(0),
            reserved_connections: AtomicU64::new(0),
            turned_away: AtomicU64::new(0),
            idle_timeouts: AtomicU64::new(0),
            stall_timeouts: AtomicU64::new(0),
        }
    }

    /// One request line (without its newline) to one reply, on an ordinary connection. Never
    /// panics on any input.
    pub fn handle_line(&self, line: &[u8]) -> Reply {
        self.handle_line_on(Slot::Ordinary, line)
    }

    /// [`Dispatcher::handle_line`] on a connection of `slot`: a reserved one answers only
    /// [`Request::RESERVED`].
    pub fn handle_line_on(&self, slot: Slot, line: &[u8]) -> Reply {
        let line = line.strip_suffix(b"\r").unwrap_or(line);
        if line.len() > MAX_REQUEST_BYTES {
            return self.too_long();
        }
        match serde_json::from_slice::<Request>(line) {
            Ok(req) if slot == Slot::Reserved && !req.is_reserved() => {
                self.requests.fetch_add(1, Ordering::Relaxed);
                self.refused.fetch_add(1, Ordering::Relaxed);
                Reply::error(format!(
                    "every ordinary control connection is busy; this reserved one answers only {}, not `{}`",
                    Request::RESERVED.join(", "),
                    req.cmd()
                ))
            }
            Ok(req) => self.handle(req),
            // JSON has no NaN or infinity: what a client wrote for one is named as such.
            Err(e) => self.malformed(format!("bad request: {}", non_finite_in(line).unwrap_or_else(|| e.to_string()))),
        }
    }

    /// The reply to a line longer than [`MAX_REQUEST_BYTES`] (read and discarded).
    pub fn too_long(&self) -> Reply {
        self.malformed(format!("request longer than {MAX_REQUEST_BYTES} bytes, ignored"))
    }

    fn malformed(&self, message: String) -> Reply {
        self.requests.fetch_add(1, Ordering::Relaxed);
        self.malformed.fetch_add(1, Ordering::Relaxed);
        Reply::error(message)
    }

    fn served(&self, slot: Slot) {
        self.connections.fetch_add(1, Ordering::Relaxed);
        if slot == Slot::Reserved {
            self.reserved_connections.fetch_add(1, Ordering::Relaxed);
        }
    }

    fn timed_out(&self, expiry: Expiry) {
        match expiry {
            Expiry::Idle => &self.idle_timeouts,
            Expiry::Stalled => &self.stall_timeouts,
        }
        .fetch_add(1, Ordering::Relaxed);
    }

    /// Request lines answered so far, by outcome, and connections.
    pub fn counters(&self) -> RequestCounters {
        let n = |c: &AtomicU64| c.load(Ordering::Relaxed);
        RequestCounters {
            requests: n(&self.requests),
            malformed: n(&self.malformed),
            refused: n(&self.refused),
            connections: n(&self.connections),
            reserved_connections: n(&self.reserved_connections),
            turned_away: n(&self.turned_away),
            idle_timeouts: n(&self.idle_timeouts),
            stall_timeouts: n(&self.stall_timeouts),
        }
    }

    pub fn handle(&self, req: Request) -> Reply {
        self.requests.fetch_add(1, Ordering::Relaxed);
        let changes = req.changes_state();
        let mut reply = self.answer(req);
        if !reply.ok {
            self.refused.fetch_add(1, Ordering::Relaxed);
            // Every refused change says the same: it did not happen, in part or at all.
            if let Some(e) = reply.error.as_mut().filter(|e| changes && !e.starts_with(REFUSED)) {
                *e = format!("{REFUSED}{e}");
            }
        }
        reply
    }

    fn answer(&self, req: Request) -> Reply {
        let h = &*self.handler;
        let done = |r: Result<(), String>| r.map_or_else(Reply::error, |()| Reply::ok());
        match req {
            Request::Status => {
                // This request counts itself: its reply is an answered line.
                let status = StatusReport { control_socket: self.counters(), ..h.status() };
                Reply { status: Some(status), ..Reply::ok() }
            }
            Request::GetParams => Reply { params: Some(h.params()), ..Reply::ok() },
            Request::SetParams { values } => {
                let _g = self.params_lock.lock().unwrap_or_else(|e| e.into_inner());
                let mut p = h.params();
                if values.is_empty() {
                    return Reply::error("set_params needs at least one value");
                }
                // One parameter named twice (`f_c_th` and `thresholds.f_c_th`) has no one value.
                let mut named: Vec<(&str, &str)> = values.keys().map(|k| (Params::key_of(k), k.as_str())).collect();
                named.sort_unstable();
                if let Some(w) = named.windows(2).find(|w| w[0].0 == w[1].0) {
                    return Reply::error(format!(
                        "refused, nothing changed: `{}` is given twice (as `{}` and `{}`)",
                        w[0].0, w[0].1, w[1].1
                    ));
                }
                let errors: Vec<String> = values.iter().filter_map(|(k, &v)| p.set(k, v).err()).collect();
                if !errors.is_empty() {
                    return Reply::error(errors.join("; "));
                }
                if let Err(e) = p.validate() {
                    return Reply::error(e);
                }
                match h.set_params(p) {
                    Ok(v) => Reply { params: Some(p), version: Some(v), ..Reply::ok() },
                    Err(e) => Reply::error(e),
                }
            }
            Request::SetMode { mode } => match h.set_mode(mode) {
                Ok(()) => Reply { mode: Some(mode), ..Reply::ok() },
                Err(e) => Reply::error(e),
            },
            Request::SetBehaviour { behaviour } => match h.set_behaviour(behaviour) {
                Ok(()) => Reply { behaviour: Some(behaviour), ..Reply::ok() },
                Err(e) => Reply::error(e),
            },
            Request::Recover => match h.recover() {
                Ok(m) => Reply { message: Some(m), ..Reply::ok() },
                Err(e) => Reply::error(e),
            },
            Request::NoiseStart => done(h.noise_start()),
            Request::NoiseStop => done(h.noise_stop()),
            Request::NoiseFetch { histograms } => match h.noise_report(histograms) {
                Ok(n) => Reply { noise: Some(n), ..Reply::ok() },
                Err(e) => Reply::error(e),
            },
            Request::SetEventDeltas { force, proximity } => {
                if let Err(e) = crate::config::check_event_delta_force(force) {
                    return Reply::error(format!("force = {force}: {e}"));
                }
                if let Err(e) = crate::config::check_event_delta_proximity(proximity) {
                    return Reply::error(format!("proximity = {proximity}: {e}"));
                }
                match h.set_event_deltas(force, proximity) {
                    Ok(m) => Reply { message: Some(m), ..Reply::ok() },
                    Err(e) => Reply::error(e),
                }
            }
            Request::SetBaselines { cells } => {
                if cells.len() > MAX_BASELINES_PER_REQUEST {
                    return Reply::error(format!("at most {MAX_BASELINES_PER_REQUEST} baselines per request"));
                }
                if let Some(c) =
                    cells.iter().find(|c| c.baseline.iter().any(|b| !(b.is_finite() && (0.0..=1.0).contains(b))))
                {
                    return Reply::error(format!("cell {}: baselines are normalised, finite, in [0, 1]", c.id));
                }
                done(h.set_baselines(&cells))
            }
        }
    }
}

/// Serves the socket forever (until the task is dropped or accept fails fatally), with
/// [`ConnectionLimits::DEFAULT`].
pub async fn serve<H: ControlHandler>(listener: UnixListener, handler: Arc<H>) -> io::Result<()> {
    serve_with(listener, handler, ConnectionLimits::DEFAULT).await
}

/// [`serve`] with other limits (tests use shorter timeouts).
pub async fn serve_with<H: ControlHandler>(
    listener: UnixListener,
    handler: Arc<H>,
    limits: ConnectionLimits,
) -> io::Result<()> {
    let dispatcher = Arc::new(Dispatcher::new(handler));
    let ordinary = Arc::new(Semaphore::new(limits.connections));
    let reserved = Arc::new(Semaphore::new(limits.reserved));
    // Refusals that wait for the client's request before closing; beyond these, they close at once.
    let lingering = Arc::new(Semaphore::new(limits.connections));
    let full = line_of(&Reply::error(limits.full_message()));
    // Out of file descriptors, accept fails every 50 ms: one line per window, with the count.
    let mut accept_failures = LogLimiter::new(LOG_WINDOW_NS);
    loop {
        let (stream, _) = match listener.accept().await {
            Ok(s) => s,
            // Out of file descriptors and similar: keep serving the connections we have.
            Err(e) if is_transient(&e) => {
                if let Some(folded) = accept_failures.admit(monotonic_ns()) {
                    tracing::warn!(error = %e, "control socket: accept failed{folded}");
                }
                tokio::time::sleep(std::time::Duration::from_millis(50)).await;
                continue;
            }
            Err(e) => return Err(e),
        };
        let taken = match ordinary.clone().try_acquire_owned() {
            Ok(p) => Some((Slot::Ordinary, p)),
            Err(_) => reserved.clone().try_acquire_owned().ok().map(|p| (Slot::Reserved, p)),
        };
        match taken {
            Some((slot, permit)) => {
                let d = dispatcher.clone();
                d.served(slot);
                tokio::spawn(async move { connection(stream, &d, slot, limits, permit).await });
            }
            None => {
                dispatcher.turned_away.fetch_add(1, Ordering::Relaxed);
                tracing::debug!("control socket: every connection busy, one turned away");
                let linger = lingering.clone().try_acquire_owned().ok();
                tokio::spawn(turn_away(stream, full.clone(), limits.reserved_request, linger));
            }
        }
    }
}

/// Writes the refusal of a full server, then reads what the client sends up to its first newline
/// (for at most `linger`, only with a `permit`) before closing: its request write then succeeds
/// instead of failing with EPIPE, and it reads the refusal as the reply.
async fn turn_away(
    stream: UnixStream,
    refusal: Vec<u8>,
    linger: std::time::Duration,
    permit: Option<OwnedSemaphorePermit>,
) {
    let (mut r, mut w) = stream.into_split();
    if tokio::time::timeout(linger, w.write_all(&refusal)).await.is_err() || permit.is_none() {
        return;
    }
    let drain = async {
        let mut buf = [0u8; 4096];
        let mut total = 0;
        while total <= MAX_REQUEST_BYTES {
            match r.read(&mut buf).await {
                Ok(0) | Err(_) => return,
                Ok(n) if buf[..n].contains(&b'\n') => return,
                Ok(n) => total += n,
            }
        }
    };
    let _ = tokio::time::timeout(linger, drain).await;
}

fn is_transient(e: &io::Error) -> bool {
    matches!(e.raw_os_error(), Some(libc::EMFILE | libc::ENFILE | libc::ENOBUFS | libc::ENOMEM | libc::ECONNABORTED))
}

fn line_of(reply: &Reply) -> Vec<u8> {
    let mut v =
        serde_json::to_vec(reply).unwrap_or_else(|_| br#"{"ok":false,"error":"reply not serialisable"}"#.to_vec());
    v.push(b'\n');
    v
}

/// Serves one connection until the client closes it or a deadline passes. A timeout is counted,
/// and the slot's `permit` given back, before the connection closes: a client that sees it
/// closed finds both done.
async fn connection<H: ControlHandler>(
    stream: UnixStream,
    d: &Arc<Dispatcher<H>>,
    slot: Slot,
    limits: ConnectionLimits,
    permit: OwnedSemaphorePermit,
) {
    let (r, mut w) = stream.into_split();
    let mut r = BufReader::new(r);
    match exchange(&mut r, &mut w, d, slot, limits).await {
        Ok(Some(expiry)) => {
            d.timed_out(expiry);
            tracing::debug!(?slot, ?expiry, "control socket: connection timed out, closed");
        }
        Ok(None) => {}
        Err(e) => tracing::debug!(error = %e, "control socket: connection ended"),
    }
    drop(permit);
}

/// Requests and replies until the client closes (`None`) or a deadline passes (its [`Expiry`]);
/// the deadlines are [`Deadline`]'s.
async fn exchange<H: ControlHandler>(
    r: &mut BufReader<tokio::net::unix::OwnedReadHalf>,
    w: &mut tokio::net::unix::OwnedWriteHalf,
    d: &Arc<Dispatcher<H>>,
    slot: Slot,
    limits: ConnectionLimits,
) -> io::Result<Option<Expiry>> {
    let mut buf = Vec::with_capacity(1024);
    let mut deadline = Deadline::new(slot, limits, Instant::now());
    let until = |d: &Deadline| tokio::time::Instant::from_std(d.until());
    loop {
        // The first byte of the next request.
        match tokio::time::timeout_at(until(&deadline), r.fill_buf()).await {
            Err(_) => return Ok(Some(deadline.expiry())),
            Ok(Ok([])) => return Ok(None),
            Ok(read) => read.map(|_| deadline.line_started(Instant::now()))?,
        }
        let Ok(line) =
            tokio::time::timeout_at(until(&deadline), read_line_bounded(r, &mut buf, MAX_REQUEST_BYTES)).await
        else {
            return Ok(Some(deadline.expiry()));
        };
        let bytes = match line? {
            Line::Eof => return Ok(None),
            Line::TooLong => line_of(&d.too_long()),
            Line::Complete => {
                if buf.iter().all(u8::is_ascii_whitespace) {
                    deadline.blank_line();
                    continue;
                }
                // Off the async thread, which the daemon shares with the skin ingress: a large
                // reply (a noise report with histograms of 10,000 cells is tens of MB of JSON)
                // must not hold the ingress back for its building and serialisation.
                let (request, dispatcher) = (std::mem::take(&mut buf), d.clone());
                let (bytes, request) = tokio::task::spawn_blocking(move || {
                    let reply = dispatcher.handle_line_on(slot, &request);
                    (line_of(&reply), request)
                })
                .await
                .map_err(io::Error::other)?;
                buf = request;
                bytes
            }
        };
        deadline.replying(Instant::now());
        match tokio::time::timeout_at(until(&deadline), w.write_all(&bytes)).await {
            Ok(written) => written?,
            Err(_) => return Ok(Some(deadline.expiry())),
        }
        if !deadline.replied(Instant::now()) {
            return Ok(None);
        }
    }
}

/// Outcome of reading one line.
#[derive(Debug, PartialEq, Eq)]
pub enum Line {
    /// `buf` holds the line, without its newline (a last line without one counts too).
    Complete,
    /// The line exceeded the limit; it was read and discarded up to its newline.
    TooLong,
    Eof,
}

/// Reads one `\n`-terminated line into `buf` (cleared first) without ever holding more than `max`
/// bytes of it.
pub async fn read_line_bounded<R: AsyncBufRead + Unpin>(r: &mut R, buf: &mut Vec<u8>, max: usize) -> io::Result<Line> {
    buf.clear();
    let mut too_long = false;
    let mut any = false;
    loop {
        let avail = r.fill_buf().await?;
        if avail.is_empty() {
            return Ok(match (any, too_long) {
                (false, _) => Line::Eof,
                (true, true) => Line::TooLong,
                (true, false) => Line::Complete,
            });
        }
        any = true;
        let (chunk, found) = match avail.iter().position(|&b| b == b'\n') {
            Some(i) => (&avail[..i], Some(i + 1)),
            None => (avail, None),
        };
        if !too_long {
            if buf.len() + chunk.len() > max {
                too_long = true;
                buf.clear();
            } else {
                buf.extend_from_slice(chunk);
            }
        }
        let n = found.unwrap_or(avail.len());
        r.consume(n);
        if found.is_some() {
            return Ok(if too_long { Line::TooLong } else { Line::Complete });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn bounded_lines() {
        let data: &[u8] = b"short\n0123456789abc\nlast";
        let mut r = BufReader::with_capacity(4, data);
        let mut buf = Vec::new();
        assert_eq!(read_line_bounded(&mut r, &mut buf, 10).await.unwrap(), Line::Complete);
        assert_eq!(buf, b"short");
        assert_eq!(read_line_bounded(&mut r, &mut buf, 10).await.unwrap(), Line::TooLong);
        assert!(buf.is_empty());
        assert_eq!(read_line_bounded(&mut r, &mut buf, 10).await.unwrap(), Line::Complete);
        assert_eq!(buf, b"last");
        assert_eq!(read_line_bounded(&mut r, &mut buf, 10).await.unwrap(), Line::Eof);
    }

    /// A parameter named twice in one `set_params`, bare and with its section, has no one value:
    /// the request is refused whole and nothing is published.
    #[test]
    fn a_parameter_named_twice_is_refused() {
        use super::super::mock::MockHandler;
        let initial = Params::from_words([0.015, 0.05, 0.2, 0.05, 0.0005, 40.0, 5.0]);
        let handler = Arc::new(MockHandler::new(initial, &[1, 2], None));
        let d = Dispatcher::new(handler.clone());
        let reply = d.handle_line(br#"{"cmd":"set_params","values":{"f_c_th":0.02,"thresholds.f_c_th":0.03}}"#);
        assert!(!reply.ok, "{reply:?}");
        assert_eq!(
            reply.error.as_deref(),
            Some("refused, nothing changed: `f_c_th` is given twice (as `f_c_th` and `thresholds.f_c_th`)")
        );
        assert_eq!(handler.slot.load(), (0, initial), "nothing published");
        // Each once, one of them with its section: applied.
        let reply = d.handle_line(br#"{"cmd":"set_params","values":{"f_c_th":0.02,"gains.alpha_c":30}}"#);
        assert!(reply.ok, "{reply:?}");
        let (version, p) = handler.slot.load();
        assert_eq!((version, p.get("f_c_th"), p.get("alpha_c")), (1, Some(0.02), Some(30.0)));
        assert_eq!(
            d.counters(),
            RequestCounters { requests: 2, malformed: 0, refused: 1, ..RequestCounters::default() }
        );
    }

    #[test]
    fn socket_path_from_config_or_runtime_directory() {
        let mut rt = RuntimeParams::default();
        assert_eq!(socket_path(&rt, Some("/run/skind-right")).unwrap(), PathBuf::from("/run/skind-right/skind.sock"));
        assert_eq!(socket_path(&rt, Some("/run/a:/run/b")).unwrap(), PathBuf::from("/run/a/skind.sock"));
        assert!(socket_path(&rt, None).unwrap_err().contains("runtime.control_socket"));
        rt.control_socket = Some("/tmp/x.sock".into());
        assert_eq!(socket_path(&rt, Some("/run/y")).unwrap(), PathBuf::from("/tmp/x.sock"));
    }
}
