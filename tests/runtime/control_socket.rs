//! The control socket over a real Unix socket: requests, refusals, hostile input, and parameter
//! sets reaching a simulated control thread whole, at a tick boundary.

use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::fs::PermissionsExt;
use std::os::unix::net::UnixStream;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use skind::control::behaviour::Preset;
use skind::control_socket::mock::MockHandler;
use skind::control_socket::{
    Client, ClientError, ConnectionLimits, MAX_CONNECTIONS, MAX_REQUEST_BYTES, Params, ParamsReader,
    RESERVED_CONNECTIONS, Reply, Request, RequestCounters, bind, serve, serve_with,
};
use skind::skin::{Gains, SkinMode, Thresholds};

fn params() -> Params {
    Params {
        thresholds: Thresholds { f_c_th: 0.015, f_p_th: 0.05, f_z_th: 0.2, f_z_e_th: 0.05, q_e_th: 0.0005 },
        gains: Gains { alpha_c: 40.0, alpha_p: 5.0 },
    }
}

struct Server {
    path: PathBuf,
    handler: Arc<MockHandler>,
    _rt: tokio::runtime::Runtime,
}

fn start(name: &str) -> Server {
    start_with(name, ConnectionLimits::DEFAULT)
}

fn start_with(name: &str, limits: ConnectionLimits) -> Server {
    let dir = std::env::temp_dir().join(format!("skind-cs-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("skind.sock");
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    let handler = Arc::new(MockHandler::new(params(), &[1, 2, 3], None));
    let listener = rt.block_on(async { bind(&path) }).unwrap();
    rt.spawn(serve_with(listener, handler.clone(), limits));
    Server { path, handler, _rt: rt }
}

/// Timeouts no test outlasts: clients that stall hold their slots for the whole test.
const HOUR: Duration = Duration::from_secs(3600);

fn held_limits() -> ConnectionLimits {
    ConnectionLimits { idle: HOUR, request: HOUR, reserved_request: HOUR, ..ConnectionLimits::DEFAULT }
}

/// The request counters alone (the connection counters depend on how many clients a test used).
fn requests_of(c: RequestCounters) -> (u64, u64, u64) {
    (c.requests, c.malformed, c.refused)
}

/// Reads until the server closes the connection; panics if it stays open for `bound`.
fn closed_by_server(mut s: UnixStream, bound: Duration) {
    s.set_read_timeout(Some(bound)).unwrap();
    let mut rest = Vec::new();
    match s.read_to_end(&mut rest) {
        Ok(_) => {}
        Err(e) if e.kind() == std::io::ErrorKind::ConnectionReset => {}
        Err(e) => panic!("the server did not close the connection: {e} (read {rest:?})"),
    }
}

fn client(s: &Server) -> Client {
    Client::connect(&s.path, Duration::from_secs(10)).unwrap()
}

/// Sends raw bytes, returns the reply lines read until `n` replies arrived.
fn raw(s: &Server, bytes: &[u8], n: usize) -> Vec<Reply> {
    let mut st = UnixStream::connect(&s.path).unwrap();
    st.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    st.write_all(bytes).unwrap();
    let mut r = BufReader::new(st);
    (0..n)
        .map(|_| {
            let mut line = String::new();
            r.read_line(&mut line).unwrap();
            serde_json::from_str(&line).unwrap()
        })
        .collect()
}

#[test]
fn socket_is_0660_and_stale_sockets_are_replaced_but_live_ones_refused() {
    let s = start("mode");
    let mode = std::fs::metadata(&s.path).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o660);
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    let e = rt.block_on(async { bind(&s.path) }).unwrap_err();
    assert_eq!(e.kind(), std::io::ErrorKind::AddrInUse);
    // A socket file nobody listens on is replaced.
    let stale = s.path.with_file_name("stale.sock");
    drop(std::os::unix::net::UnixListener::bind(&stale).unwrap());
    assert!(rt.block_on(async { bind(&stale) }).is_ok());
    // A regular file is never removed.
    let file = s.path.with_file_name("regular");
    std::fs::write(&file, "x").unwrap();
    assert!(rt.block_on(async { bind(&file) }).is_err());
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "x");
}

#[test]
fn status_params_mode_behaviour_recover() {
    let s = start("basic");
    let mut c = client(&s);
    let st = c.call(&Request::Status).unwrap().status.unwrap();
    assert_eq!((st.state.as_str(), st.mode, st.behaviour), ("active", SkinMode::Data, Preset::Reactive));
    assert_eq!(st.cells_total, 3);

    let r = c.call(&Request::GetParams).unwrap();
    assert_eq!(r.params, Some(params()));

    let r = c
        .call(&Request::SetParams { values: [("f_c_th".into(), 0.02), ("gains.alpha_c".into(), 35.0)].into() })
        .unwrap();
    assert_eq!(r.version, Some(1));
    let p = r.params.unwrap();
    assert_eq!((p.thresholds.f_c_th, p.gains.alpha_c, p.thresholds.f_p_th), (0.02, 35.0, 0.05));
    assert_eq!(s.handler.slot.load(), (1, p));

    assert_eq!(c.call(&Request::SetMode { mode: SkinMode::Event }).unwrap().mode, Some(SkinMode::Event));
    let r = c.call(&Request::SetBehaviour { behaviour: Preset::Kinesthetic }).unwrap();
    assert_eq!(r.behaviour, Some(Preset::Kinesthetic));
    let st = c.call(&Request::Status).unwrap().status.unwrap();
    assert_eq!((st.mode, st.behaviour, st.params_version), (SkinMode::Event, Preset::Kinesthetic, 1));

    match c.call(&Request::Recover) {
        // Every refused change says so the same way.
        Err(ClientError::Refused(e)) => assert_eq!(e, "refused, nothing changed: not faulted"),
        other => panic!("{other:?}"),
    }
    *s.handler.faulted.lock().unwrap() = Some("skin silent for 100 ms".into());
    let st = c.call(&Request::Status).unwrap().status.unwrap();
    assert_eq!((st.state.as_str(), st.reason.as_deref()), ("faulted", Some("skin silent for 100 ms")));
    let m = c.call(&Request::Recover).unwrap().message.unwrap();
    assert_eq!(m, "recovering from: skin silent for 100 ms");
    assert_eq!(s.handler.calls(), ["set_params", "set_mode Event", "set_behaviour kinesthetic", "recover", "recover"]);
}

#[test]
fn invalid_values_are_refused_whole_with_a_message() {
    let s = start("invalid");
    let mut c = client(&s);
    let cases: [(&[(&str, f64)], &str); 4] = [
        (&[("f_c_th", 0.03), ("f_z_th", -0.1)], "f_z_th: must be a finite number in [0, 50] N ("),
        (&[("alpha_p", -2.0)], "alpha_p: must be a finite number in [0, 200] N ("),
        (&[("f_c_th", 0.03), ("speed", 1.0)], "unknown parameter `speed`"),
        (&[], "at least one value"),
    ];
    for (values, msg) in cases {
        let req = Request::SetParams { values: values.iter().map(|(k, v)| (k.to_string(), *v)).collect() };
        let r = c.call_raw(&req).unwrap();
        assert!(!r.ok);
        let e = r.error.unwrap();
        assert!(e.contains(msg), "{e}");
    }
    // Nothing was published: f_c_th = 0.03 of the refused sets never reached the slot.
    assert_eq!(s.handler.slot.load(), (0, params()));
    assert!(s.handler.calls().is_empty());
    // JSON cannot carry NaN; a huge number is refused by the parser.
    let r = raw(&s, b"{\"cmd\":\"set_params\",\"values\":{\"f_c_th\":1e999}}\n", 1);
    assert!(!r[0].ok);
    let r = raw(&s, b"{\"cmd\":\"set_baselines\",\"cells\":[{\"id\":1,\"baseline\":[0.1,2.0,0,0]}]}\n", 1);
    assert!(r[0].error.as_deref().unwrap().contains("cell 1: baselines are normalised"));
    // Event thresholds: a force threshold no change can exceed is refused before the boxes hear
    // of it; one over u16 does not parse; a valid pair reaches the handler.
    let r = raw(&s, b"{\"cmd\":\"set_event_deltas\",\"force\":1023,\"proximity\":96}\n", 1);
    assert!(r[0].error.as_deref().unwrap().contains("must be below 1023"), "{:?}", r[0]);
    let r = raw(&s, b"{\"cmd\":\"set_event_deltas\",\"force\":5,\"proximity\":70000}\n", 1);
    assert!(!r[0].ok);
    assert!(s.handler.calls().is_empty());
    let r = c.call_raw(&Request::SetEventDeltas { force: 6, proximity: 150 }).unwrap();
    assert!(r.ok && r.message.unwrap().contains("force > 6"));
    assert_eq!(s.handler.calls(), ["set_event_deltas 6 150"]);
    // Counted: nine lines answered before this status (two did not parse, six were refused).
    let status = client(&s).call(&Request::Status).unwrap().status.unwrap();
    assert_eq!(requests_of(status.control_socket), (10, 2, 6));
}

/// Gains of 1e300 and 1e308 (a touch would make F_z overflow to inf) are refused: every parameter
/// is held to its range, with the config file's message word for word.
#[test]
fn set_params_refuses_values_beyond_their_range_as_the_config_does() {
    let s = start("ranges");
    let mut c = client(&s);
    let minimal = std::fs::read_to_string("config/minimal.toml").unwrap();
    for (key, value, line) in [
        ("alpha_c", 1e300, "alpha_c = 40.0"),
        ("alpha_p", 1e308, "alpha_p = 5.0"),
        ("f_z_th", 1e9, "f_z_th = 0.2"),
        ("q_e_th", 0.5, "q_e_th = 0.0005"),
    ] {
        let name = line.split(' ').next().unwrap();
        let text = minimal.replace(line, &format!("{name} = {value:e}"));
        let errs = skind::config::parse(&text, "config/minimal.toml").expect_err("the config refuses it").0;
        assert_eq!(errs.len(), 1, "{errs:?}");
        let r = c.call_raw(&Request::SetParams { values: [(key.to_string(), value)].into() }).unwrap();
        assert!(!r.ok);
        assert_eq!(r.error.unwrap(), format!("refused, nothing changed: {key}: {}", errs[0].message));
    }
    assert_eq!(s.handler.slot.load(), (0, params()), "nothing was published");
    let r = c.call_raw(&Request::SetParams { values: [("alpha_c".to_string(), 200.0)].into() }).unwrap();
    assert!(r.ok, "the bound itself is allowed: {:?}", r.error);
}

/// Values that pass the range checks but would silently disable part of the skin: F_c,th = 15
/// (counts where normalised units belong; F_c of unit-scale cells is below 3) and a proximity
/// send-on-delta of 65535 (a 16-bit channel never changes by more). Refused, nothing changed.
#[test]
fn thresholds_and_event_deltas_no_reading_can_exceed_are_refused() {
    let s = start("unreachable");
    let mut c = client(&s);
    let r = c.call_raw(&Request::SetParams { values: [("f_c_th".to_string(), 15.0)].into() }).unwrap();
    let e = r.error.unwrap();
    assert!(!r.ok && e.contains("f_c_th") && e.contains("above the largest F_c any cell can report (2.9971"), "{e}");
    let r = c.call_raw(&Request::SetParams { values: [("f_p_th".to_string(), 1.5)].into() }).unwrap();
    assert!(!r.ok && r.error.unwrap().contains("above the largest F_p any cell can report (1.0000"));
    // The largest F_c a unit-scale cell reports is still a valid threshold.
    let r = c.call_raw(&Request::SetParams { values: [("f_c_th".to_string(), 2.99)].into() }).unwrap();
    assert!(r.ok, "{:?}", r.error);
    let r = c.call_raw(&Request::SetEventDeltas { force: 5, proximity: 65535 }).unwrap();
    assert!(!r.ok && r.error.as_deref().unwrap().contains("must be below 65535"), "{:?}", r.error);
    let r = c.call_raw(&Request::SetEventDeltas { force: 5, proximity: 65534 }).unwrap();
    assert!(r.ok, "{:?}", r.error);
    assert_eq!(s.handler.calls(), ["set_params", "set_event_deltas 5 65534"]);
    assert_eq!(s.handler.slot.load().1.thresholds.f_c_th, 2.99);
}

#[test]
fn malformed_and_oversized_lines_get_errors_and_the_connection_goes_on() {
    let s = start("hostile");
    let mut input = Vec::new();
    input.extend_from_slice(b"not json\n");
    input.extend_from_slice(b"{\"cmd\":\"status\"\n");
    input.extend_from_slice(b"{\"cmd\":\"warp\"}\n");
    input.extend(std::iter::repeat_n(b'x', MAX_REQUEST_BYTES + 10));
    input.push(b'\n');
    input.extend_from_slice(&[0xff, 0xfe, 0x00, b'\n']);
    input.extend_from_slice(b"\n   \n"); // blank lines get no reply
    input.extend_from_slice(b"{\"cmd\":\"get_params\"}\r\n");
    let replies = raw(&s, &input, 6);
    let errors: Vec<&str> = replies[..5].iter().map(|r| r.error.as_deref().unwrap_or("")).collect();
    assert!(errors[0].starts_with("bad request"), "{errors:?}");
    assert!(errors[1].starts_with("bad request"));
    assert!(errors[2].contains("unknown variant `warp`"), "{}", errors[2]);
    assert!(errors[3].contains("longer than 65536 bytes"), "{}", errors[3]);
    assert!(errors[4].starts_with("bad request"));
    assert!(replies[5].ok);
    assert_eq!(replies[5].params, Some(params()));
    // Every line but the blank ones was answered and counted; the five errors as malformed.
    let status = client(&s).call(&Request::Status).unwrap().status.unwrap();
    assert_eq!(requests_of(status.control_socket), (7, 5, 0));
    // A client that sends a huge line without a newline and hangs up does not hurt the server.
    let mut st = UnixStream::connect(&s.path).unwrap();
    let _ = st.write_all(&vec![b'{'; 4 * MAX_REQUEST_BYTES]);
    drop(st);
    assert!(client(&s).call(&Request::Status).is_ok());
}

/// NaN and the infinities have no JSON form: what clients write instead (`null`, as serde_json
/// writes NaN; Python's bare `NaN`, `-Infinity`; a number beyond f64's range) is a bad request
/// naming the key, and nothing changes.
#[test]
fn nan_and_infinities_are_named_as_such() {
    let s = start("nan");
    let mut c = client(&s);
    let r = c.call_raw(&Request::SetParams { values: [("f_c_th".to_string(), f64::NAN)].into() }).unwrap();
    let e = r.error.unwrap();
    assert!(!r.ok && e.starts_with("bad request: `f_c_th`: NaN and infinities are not allowed"), "{e}");
    for (value, key) in [("NaN", "alpha_c"), ("-Infinity", "q_e_th"), ("1e999", "f_z_th"), ("null", "f_p_th")] {
        let line = format!("{{\"cmd\":\"set_params\",\"values\":{{\"f_c_th\":0.02,\"{key}\":{value}}}}}\n");
        let e = raw(&s, line.as_bytes(), 1)[0].error.clone().unwrap();
        let expected =
            format!("bad request: `{key}`: NaN and infinities are not allowed (JSON has neither; got {value})");
        assert!(e.starts_with(&expected), "{line}: {e}");
    }
    assert_eq!(s.handler.slot.load(), (0, params()));
    assert!(s.handler.calls().is_empty());
}

/// One request on a reserved connection; it must then be closed (a second request fails), which
/// also means its slot is free again.
fn reserved_call(s: &Server, req: &Request) -> Result<Reply, ClientError> {
    let mut c = client(s);
    let reply = c.call(req);
    assert!(c.call(&Request::GetParams).is_err(), "a reserved connection answered twice");
    reply
}

/// 16 stuck clients, half of them holding half a request line, the others silent, hold every
/// ordinary connection (for the whole test: their timeouts are an hour). The operator's `status`,
/// `recover` and `set_mode` are still answered, each on a reserved connection; tuning requests
/// are refused there; and with the reserved ones held too, a client is told the socket is full.
#[test]
fn stuck_clients_leave_status_and_recover_reachable() {
    let s = start_with("stuck", held_limits());
    // One ordinary connection of a client that asked once and then waits (it reads the
    // counters at the end), 15 stuck ones.
    let mut watcher = client(&s);
    assert!(watcher.call(&Request::GetParams).unwrap().ok);
    let stuck: Vec<UnixStream> = (1..MAX_CONNECTIONS)
        .map(|i| {
            let mut st = UnixStream::connect(&s.path).unwrap();
            if i % 2 == 0 {
                st.write_all(b"{\"cmd\":\"sta").unwrap();
            }
            st
        })
        .collect();
    *s.handler.faulted.lock().unwrap() = Some("skin silence (box 1)".into());
    let st = reserved_call(&s, &Request::Status).unwrap().status.unwrap();
    assert_eq!((st.state.as_str(), st.reason.as_deref()), ("faulted", Some("skin silence (box 1)")));
    let m = reserved_call(&s, &Request::Recover).unwrap().message.unwrap();
    assert_eq!(m, "recovering from: skin silence (box 1)");
    assert_eq!(reserved_call(&s, &Request::SetMode { mode: SkinMode::Event }).unwrap().mode, Some(SkinMode::Event));
    match reserved_call(&s, &Request::NoiseStart) {
        Err(ClientError::Refused(e)) => assert_eq!(
            e,
            "every ordinary control connection is busy; this reserved one answers only status, get_params, \
             recover, set_mode, set_behaviour, not `noise_start`"
        ),
        other => panic!("{other:?}"),
    }
    assert!(reserved_call(&s, &Request::GetParams).unwrap().ok);
    assert_eq!(s.handler.calls(), ["recover", "set_mode Event"]);

    // The reserved connections held as well: the next client is told so, in one line.
    let reserved: Vec<UnixStream> = (0..RESERVED_CONNECTIONS).map(|_| UnixStream::connect(&s.path).unwrap()).collect();
    match client(&s).call(&Request::Recover) {
        Err(ClientError::Refused(e)) => {
            assert!(
                e.starts_with("control socket full: 18 connections busy (16 ordinary, 2 reserved for status"),
                "{e}"
            )
        }
        other => panic!("{other:?}"),
    }
    // The refused client's request is read before the server closes: what the client reads is
    // the refusal and a clean end, not a reset.
    let mut late = UnixStream::connect(&s.path).unwrap();
    late.write_all(b"{\"cmd\":\"status\"}\n").unwrap();
    let mut text = String::new();
    late.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
    late.read_to_string(&mut text).expect("the refusal, then the end of the stream");
    assert!(
        text.starts_with("{\"ok\":false,\"error\":\"control socket full: 18 connections busy") && text.ends_with("\n")
    );
    assert_eq!(text.lines().count(), 1, "{text}");
    let c = watcher.call(&Request::Status).unwrap().status.unwrap().control_socket;
    let served = (MAX_CONNECTIONS + 5 + RESERVED_CONNECTIONS) as u64;
    assert_eq!((c.connections, c.reserved_connections, c.turned_away), (served, 5 + RESERVED_CONNECTIONS as u64, 2));
    assert_eq!((c.idle_timeouts, c.stall_timeouts), (0, 0));
    drop((stuck, reserved));
}

/// A daemon that turns a connection away writes its refusal and closes, maybe before the
/// client's request arrived. The client's write then fails (EPIPE); it reads the refusal anyway
/// and returns it, instead of "Broken pipe".
#[test]
fn a_refusal_is_read_even_when_the_request_could_not_be_sent() {
    let dir = std::env::temp_dir().join(format!("skind-cs-{}-refusal", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("skind.sock");
    let _ = std::fs::remove_file(&path);
    let listener = std::os::unix::net::UnixListener::bind(&path).unwrap();
    let server = std::thread::spawn(move || {
        let (mut st, _) = listener.accept().unwrap();
        st.write_all(b"{\"ok\":false,\"error\":\"control socket full: 18 connections busy\"}\n").unwrap();
    });
    let mut c = Client::connect(&path, Duration::from_secs(10)).unwrap();
    server.join().unwrap(); // closed before the request is written
    match c.call(&Request::Status) {
        Err(ClientError::Refused(e)) => assert_eq!(e, "control socket full: 18 connections busy"),
        other => panic!("{other:?}"),
    }
    // With nothing to read, the write's own error is the answer.
    let listener = std::os::unix::net::UnixListener::bind(dir.join("silent.sock")).unwrap();
    let mut c = Client::connect(&dir.join("silent.sock"), Duration::from_secs(10)).unwrap();
    drop(listener.accept().unwrap());
    match c.call(&Request::Status) {
        Err(ClientError::Io(e)) => assert_eq!(e.kind(), std::io::ErrorKind::BrokenPipe),
        other => panic!("{other:?}"),
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// A client that sends half a line, or a byte every 20 ms of a line that never ends, is closed
/// once the request timeout (200 ms here) has passed since the line's first byte, though its idle
/// timeout is an hour; counted as stalled.
#[test]
fn half_lines_and_trickles_are_closed_after_the_request_timeout() {
    let limits = ConnectionLimits { request: Duration::from_millis(200), ..held_limits() };
    let s = start_with("trickle", limits);
    let mut watcher = client(&s);
    let mut half = UnixStream::connect(&s.path).unwrap();
    half.write_all(b"{\"cmd\":\"sta").unwrap();
    let mut trickle = UnixStream::connect(&s.path).unwrap();
    let line: Vec<u8> = [&b"{\"cmd\":"[..], &[b' '; 3000], b"\"status\"}\n"].concat();
    // 3000 bytes at 20 ms are a minute: the server must close it long before.
    let cut = line.iter().position(|b| {
        std::thread::sleep(Duration::from_millis(20));
        trickle.write_all(&[*b]).is_err()
    });
    assert!(cut.is_some(), "a line trickled in over a minute was served");
    closed_by_server(half, Duration::from_secs(60));
    let c = watcher.call(&Request::Status).unwrap().status.unwrap().control_socket;
    assert_eq!((c.stall_timeouts, c.idle_timeouts), (2, 0));
}

/// Forgotten clients cannot hold every slot: a connection on which no request begins for the idle
/// timeout (300 ms here) is closed, blank lines being no request; a reserved connection that sends
/// nothing is closed after its own timeout (300 ms here) though the ordinary ones wait an hour.
#[test]
fn idle_connections_are_closed_and_free_their_slots() {
    let s = start_with("idle", ConnectionLimits { idle: Duration::from_millis(300), ..held_limits() });
    let idle: Vec<UnixStream> = (0..MAX_CONNECTIONS).map(|_| UnixStream::connect(&s.path).unwrap()).collect();
    for st in idle {
        closed_by_server(st, Duration::from_secs(60));
    }
    // Every slot is free again; a client that sends only blank lines is closed as idle too.
    let mut blank = UnixStream::connect(&s.path).unwrap();
    let sent = (0..3000).position(|_| {
        std::thread::sleep(Duration::from_millis(20));
        blank.write_all(b"\n").is_err()
    });
    assert!(sent.is_some(), "blank lines kept a connection open for a minute");
    let mut c = client(&s);
    assert!(c.call(&Request::GetParams).unwrap().ok);
    let counters = c.call(&Request::Status).unwrap().status.unwrap().control_socket;
    assert_eq!((counters.idle_timeouts, counters.stall_timeouts), (MAX_CONNECTIONS as u64 + 1, 0));
    assert_eq!((counters.connections, counters.reserved_connections), (MAX_CONNECTIONS as u64 + 2, 0));

    let limits =
        ConnectionLimits { connections: 1, reserved: 1, reserved_request: Duration::from_millis(300), ..held_limits() };
    let s = start_with("idle-reserved", limits);
    let mut watcher = client(&s);
    assert!(watcher.call(&Request::GetParams).unwrap().ok);
    closed_by_server(UnixStream::connect(&s.path).unwrap(), Duration::from_secs(60));
    let counters = watcher.call(&Request::Status).unwrap().status.unwrap().control_socket;
    assert_eq!((counters.reserved_connections, counters.idle_timeouts, counters.turned_away), (1, 1, 0));
}

/// A simulated control thread polls its ParamsReader at the start of every tick while clients set
/// f_c_th = f_z_th = alpha_c = k together; every tick must run with a whole set (all three equal),
/// versions never go back, and after a set returns, the very next tick runs with it.
#[test]
fn sets_through_the_socket_reach_the_tick_whole_and_on_the_next_tick() {
    let s = start("ticks");
    let stop = Arc::new(AtomicBool::new(false));
    let tick = {
        let (slot, stop) = (s.handler.slot.clone(), stop.clone());
        std::thread::spawn(move || {
            let mut reader = ParamsReader::new(slot);
            let mut current = params();
            let (mut ticks, mut changes, mut last_version) = (0u64, 0u64, 0u64);
            while !stop.load(Ordering::Relaxed) {
                if let Some(p) = reader.poll() {
                    current = p;
                    changes += 1;
                    assert!(reader.version() > last_version);
                    last_version = reader.version();
                }
                let t = current.thresholds;
                if changes > 0 {
                    assert!(t.f_c_th == t.f_z_th && t.f_z_th == current.gains.alpha_c, "torn set {current:?}");
                }
                ticks += 1;
            }
            (ticks, changes)
        })
    };
    let writers: Vec<_> = (0..3)
        .map(|w| {
            let mut c = client(&s);
            std::thread::spawn(move || {
                for i in 0..300 {
                    // Below 2.997, the largest F_c unit-scale cells reach: every set is valid.
                    let k = f64::from(w * 1000 + i) * 1e-3;
                    let values = [("f_c_th".into(), k), ("f_z_th".into(), k), ("alpha_c".into(), k)].into();
                    c.call(&Request::SetParams { values }).unwrap();
                }
            })
        })
        .collect();
    for w in writers {
        w.join().unwrap();
    }
    stop.store(true, Ordering::Relaxed);
    let (ticks, changes) = tick.join().unwrap();
    assert!(ticks > 0 && changes > 0 && changes <= 900);
    assert_eq!(s.handler.slot.version(), 900);

    // Next-tick semantics, stepped by hand: after the reply, the first poll returns the new set.
    let mut reader = ParamsReader::new(s.handler.slot.clone());
    assert_eq!(reader.poll(), None);
    let r = client(&s).call(&Request::SetParams { values: [("q_e_th".into(), 0.001)].into() }).unwrap();
    let polled = reader.poll().expect("the next tick sees the new set");
    assert_eq!(Some(polled), r.params);
    assert_eq!(polled.thresholds.q_e_th, 0.001);
}

mod hostile {
    use proptest::prelude::*;

    use super::*;
    use skind::control_socket::Dispatcher;

    fn dispatcher() -> Dispatcher<MockHandler> {
        Dispatcher::new(Arc::new(MockHandler::new(params(), &[1, 2], None)))
    }

    proptest! {
        /// Any bytes give a reply, never a panic; random bytes never change the parameters.
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
            let d = dispatcher();
            let r = d.handle_line(&bytes);
            prop_assert!(r.ok || r.error.is_some());
        }

        /// JSON-shaped garbage around the real commands: a reply every time, and a set_params
        /// is either refused with nothing changed or publishes exactly the validated set.
        #[test]
        fn json_shaped_requests(
            cmd in prop::sample::select(vec!["status", "get_params", "set_params", "set_mode", "recover",
                                              "noise_fetch", "set_baselines", "set_behaviour", "x"]),
            key in prop::sample::select(vec!["f_c_th", "alpha_p", "q_e_th", "nope", "thresholds.f_p_th"]),
            value in prop::num::f64::ANY,
            extra in "[a-z]{0,6}",
        ) {
            let d = dispatcher();
            let v = if value.is_finite() { format!("{value:e}") } else { "null".into() };
            let line = format!(r#"{{"cmd":"{cmd}","values":{{"{key}":{v}}},"mode":"{extra}","cells":[]}}"#);
            let r = d.handle_line(line.as_bytes());
            prop_assert!(r.ok || r.error.is_some());
            let line = format!(r#"{{"cmd":"set_params","values":{{"{key}":{v}}}}}"#);
            let r = d.handle_line(line.as_bytes());
            // F_c,th and F_p,th no unit-scale cell can reach (3 * 1023/1024, 65535/65536) are
            // refused; alpha_p and q_e_th beyond their ranges (200 N, 0.1 rad) too.
            let reach = match key {
                "f_c_th" => 3.0 * 1023.0 / 1024.0,
                "thresholds.f_p_th" => 65535.0 / 65536.0,
                "alpha_p" => 200.0,
                "q_e_th" => 0.1,
                _ => f64::INFINITY,
            };
            let valid = key != "nope" && value.is_finite() && value >= 0.0 && value <= reach;
            prop_assert_eq!(r.ok, valid, "{} -> {:?}", line, r.error);
            if valid {
                // serde_json's default float parser may be 1 ulp off the shortest representation
                // (counted in ulps: a relative tolerance is 0 for a subnormal value).
                let got = r.params.unwrap().get(key.trim_start_matches("thresholds.")).unwrap();
                let ulps = (got.to_bits() as i64 - value.to_bits() as i64).abs();
                prop_assert!(got >= 0.0 && ulps <= 4, "{} vs {}", got, value);
            }
        }
    }
}

/// The socket's behaviour names are exactly the config's `control.behaviour` names.
#[test]
fn behaviour_names_match_the_config() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/config/minimal.toml");
    let text = std::fs::read_to_string(path).unwrap();
    for b in Preset::ALL {
        // joint-spline also needs its goal q_g (eq. 15).
        let goal = if b == Preset::JointSpline { "\nq_g = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]" } else { "" };
        let t = text.replace("behaviour = \"reactive\"", &format!("behaviour = \"{}\"{goal}", b.name()));
        assert!(skind::config::parse(&t, path).is_ok(), "{} refused by the config", b.name());
        let json = serde_json::to_string(&Request::SetBehaviour { behaviour: b }).unwrap();
        assert!(json.contains(&format!("\"behaviour\":\"{}\"", b.name())), "{json}");
    }
    let t = text.replace("behaviour = \"reactive\"", "behaviour = \"dance\"");
    assert!(skind::config::parse(&t, path).is_err());
}

/// A handler whose status takes 300 ms to build (as a noise report with histograms of a very
/// large skin does); everything else is the mock's.
struct SlowStatus(MockHandler);

impl skind::control_socket::ControlHandler for SlowStatus {
    fn status(&self) -> skind::control_socket::StatusReport {
        std::thread::sleep(Duration::from_millis(300));
        self.0.status()
    }
    fn params(&self) -> Params {
        self.0.params()
    }
    fn set_params(&self, p: Params) -> Result<u64, String> {
        self.0.set_params(p)
    }
    fn set_mode(&self, m: SkinMode) -> Result<(), String> {
        self.0.set_mode(m)
    }
    fn set_behaviour(&self, b: Preset) -> Result<(), String> {
        self.0.set_behaviour(b)
    }
    fn recover(&self) -> Result<String, String> {
        self.0.recover()
    }
    fn noise_start(&self) -> Result<(), String> {
        self.0.noise_start()
    }
    fn noise_stop(&self) -> Result<(), String> {
        self.0.noise_stop()
    }
    fn noise_report(&self, h: bool) -> Result<skind::calibration::NoiseReport, String> {
        self.0.noise_report(h)
    }
    fn set_baselines(&self, c: &[skind::control_socket::CellBaseline]) -> Result<(), String> {
        self.0.set_baselines(c)
    }
    fn set_event_deltas(&self, f: u16, p: u16) -> Result<String, String> {
        self.0.set_event_deltas(f, p)
    }
}

/// The daemon runs its control socket on the thread of the skin ingress (one current-thread
/// runtime). A request that takes long to answer must not stop that thread: replies are built
/// and serialised off it, and a task beside the server keeps ticking meanwhile.
#[test]
fn a_slow_request_does_not_hold_up_the_runtime_thread() {
    let dir = std::env::temp_dir().join(format!("skind-cs-{}-slow", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("skind.sock");
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    let ticks = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let handler = Arc::new(SlowStatus(MockHandler::new(params(), &[1, 2, 3], None)));
    let listener = rt.block_on(async { bind(&path) }).unwrap();
    let t2 = ticks.clone();
    let p2 = path.clone();
    let client = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(100));
        let mut c = Client::connect(&p2, Duration::from_secs(10)).unwrap();
        let before = t2.load(Ordering::Relaxed);
        assert!(c.call(&Request::Status).unwrap().ok);
        t2.load(Ordering::Relaxed) - before
    });
    let during = rt.block_on(async move {
        tokio::spawn(serve(listener, handler));
        let t = ticks.clone();
        tokio::spawn(async move {
            loop {
                tokio::time::sleep(Duration::from_millis(5)).await;
                t.fetch_add(1, Ordering::Relaxed);
            }
        });
        tokio::task::spawn_blocking(move || client.join().unwrap()).await.unwrap()
    });
    // 300 ms of 5 ms ticks is 60; a blocked thread gives none.
    assert!(during >= 20, "the runtime thread ticked {during} times during a 300 ms request");
}
