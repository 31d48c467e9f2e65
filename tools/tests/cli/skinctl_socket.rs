//! skinctl's socket subcommands against an in-process control-socket server with a mock handler
//! (skind's `control_socket::mock`), run as a user runs them.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::Arc;

use skind::calibration::NoiseCollector;
use skind::control::behaviour::Preset;
use skind::control_socket::mock::{Feeder, MockHandler};
use skind::control_socket::{ConnectionLimits, MAX_CONNECTIONS, Params, bind, serve_with};
use skind::skin::{Gains, SkinMode, Thresholds};

fn params() -> Params {
    Params {
        thresholds: Thresholds { f_c_th: 0.015, f_p_th: 0.05, f_z_th: 0.2, f_z_e_th: 0.05, q_e_th: 0.0005 },
        gains: Gains { alpha_c: 40.0, alpha_p: 5.0 },
    }
}

struct Server {
    dir: PathBuf,
    path: PathBuf,
    handler: Arc<MockHandler>,
    _rt: tokio::runtime::Runtime,
}

impl Drop for Server {
    fn drop(&mut self) {
        std::fs::remove_dir_all(&self.dir).ok();
    }
}

fn start(name: &str, ids: &[u16], feeder: Option<Feeder>) -> Server {
    start_with(name, ids, feeder, ConnectionLimits::DEFAULT)
}

fn start_with(name: &str, ids: &[u16], feeder: Option<Feeder>, limits: ConnectionLimits) -> Server {
    let dir = std::env::temp_dir().join(format!("skinctl-sock-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("skind.sock");
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    let handler = Arc::new(MockHandler::new(params(), ids, feeder));
    let listener = rt.block_on(async { bind(&path) }).unwrap();
    rt.spawn(serve_with(listener, handler.clone(), limits));
    Server { dir, path, handler, _rt: rt }
}

fn skinctl(s: &Server, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_skinctl")).args(args).arg("--socket").arg(&s.path).output().unwrap()
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn status_summary_and_json() {
    let s = start("status", &[1, 2, 3], None);
    let o = skinctl(&s, &["status"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let t = stdout(&o);
    assert!(t.contains("state      active"), "{t}");
    assert!(t.contains("mode       data   behaviour reactive"), "{t}");
    assert!(t.contains("cells      3 active of 3"), "{t}");
    assert!(
        t.contains("faults     3 since start: skin silence 2, stale robot state 1; newest 12 s ago (skin silence)"),
        "{t}"
    );
    assert!(t.contains("lateness   p50 31  p99 48  p99.9 210  max 950 us"), "{t}");
    assert!(t.contains("requests   1 answered   malformed 0   refused 0"), "{t}");
    assert!(
        t.contains(
            "connections 1 served (0 reserved)   turned away 0 (socket full)   closed idle 0   closed stalled 0"
        ),
        "{t}"
    );
    assert!(t.contains("rtde       connected   program running   safety normal"), "{t}");
    assert!(
        t.contains(
            "rtde errors streams lost 1   connect failures 3   upload failures 0   newest 42 s ago: the controller closed the RTDE connection"
        ),
        "{t}"
    );
    assert!(t.contains("box 1      heard 3 ms ago  frames 1000  records 25300"), "{t}");
    assert!(t.contains("unknown cells 0  unknown records 0  unknown flags 0  gaps 0"), "{t}");
    assert!(
        t.contains(
            "records: data 25290, force events 0, proximity events 0, other events 0, keyframe 0, heartbeats 10"
        ),
        "{t}"
    );
    assert!(t.contains("commanded: 250 Hz, events when force moves > 5 counts, proximity > 96 counts"), "{t}");
    assert!(t.contains("cpu        skind 1.2 %   skind-control 2.5 % (FIFO 80, core 1)"), "{t}");

    let o = skinctl(&s, &["status", "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["ok"], true);
    assert_eq!(v["status"]["ticks"], 6250);
    assert_eq!(
        (&v["status"]["boxes"][0]["unknown_records"], &v["status"]["boxes"][0]["unknown_flags"]),
        (&0.into(), &0.into())
    );

    let o = skinctl(&s, &["status", "--watch", "--interval", "0.05", "--count", "3", "--json"]);
    assert!(o.status.success());
    assert_eq!(stdout(&o).lines().count(), 3);
}

#[test]
fn thresholds_get_set_and_refusals() {
    let s = start("thresholds", &[1], None);
    let t = stdout(&skinctl(&s, &["thresholds", "get"]));
    assert!(t.contains("thresholds f_c_th     = 0.015"), "{t}");
    assert!(t.contains("gains    alpha_p    = 5"), "{t}");

    let o = skinctl(&s, &["thresholds", "set", "f_c_th=0.02", "gains.alpha_c=35", "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!((v["version"].as_u64(), v["params"]["gains"]["alpha_c"].as_f64()), (Some(1), Some(35.0)));
    let (version, p) = s.handler.slot.load();
    assert_eq!((version, p.thresholds.f_c_th, p.gains.alpha_c), (1, 0.02, 35.0));

    let o = skinctl(&s, &["thresholds", "set", "f_c_th=0.03", "f_z_th=-1"]);
    assert_eq!(o.status.code(), Some(1));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("refused, nothing changed: f_z_th: must be a finite number in [0, 50] N ("), "{e}");
    assert!(e.contains("got -1.0"), "{e}");
    assert_eq!(s.handler.slot.load().0, 1, "a refused set changes nothing");

    let o = skinctl(&s, &["thresholds", "set", "f_c_th"]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("expected KEY=VALUE"));
    // NaN and the infinities have no JSON form: a usage error naming the key, nothing sent.
    for v in ["NaN", "inf", "-inf", "1e999"] {
        let o = skinctl(&s, &["thresholds", "set", "alpha_c=1", &format!("f_c_th={v}")]);
        let e = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{e}");
        assert!(e.contains("`f_c_th`: NaN and infinities are not allowed"), "{e}");
    }
    assert!(s.handler.calls().iter().all(|c| c == "set_params"), "{:?}", s.handler.calls());
    let o = skinctl(&s, &["thresholds", "set", "f_c_th=0.1", "--write-config"]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("--write-config needs --config FILE"));
    assert_eq!(s.handler.slot.load().0, 1);
}

#[test]
fn thresholds_set_writes_the_config_keeping_comments() {
    let s = start("writeback", &[1], None);
    let cfg = s.dir.join("right.toml");
    let original = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/minimal.toml")).unwrap();
    std::fs::write(&cfg, &original).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_skinctl"))
        .args(["thresholds", "set", "q_e_th=0.001", "--write-config", "--config"])
        .arg(&cfg)
        .arg("--socket")
        .arg(&s.path)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = std::fs::read_to_string(&cfg).unwrap();
    let changed: Vec<(&str, &str)> = original.lines().zip(out.lines()).filter(|(a, b)| a != b).collect();
    // Only the values that differ from the daemon's set change; comments stay.
    for (before, after) in &changed {
        let key = before.split('=').next().unwrap().trim();
        assert!(after.starts_with(&format!("{key} = ")), "{before} -> {after}");
        assert_eq!(before.split_once('#').map(|x| x.1), after.split_once('#').map(|x| x.1));
    }
    assert!(out.lines().any(|l| l.starts_with("q_e_th = 0.001")), "{out}");
    assert!(skind::config::load(&cfg).is_ok());
}

#[test]
fn mode_behaviour_recover() {
    let s = start("mode", &[1], None);
    let o = skinctl(&s, &["mode", "event"]);
    assert_eq!(stdout(&o).trim(), "skin mode: event");
    assert_eq!(*s.handler.mode.lock().unwrap(), SkinMode::Event);
    let o = skinctl(&s, &["behaviour", "joint-spline", "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["behaviour"], "joint-spline");
    assert_eq!(*s.handler.behaviour.lock().unwrap(), Preset::JointSpline);
    let o = skinctl(&s, &["behaviour", "dance"]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("unknown behaviour `dance`"));
    let o = skinctl(&s, &["recover"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("skind refused, nothing changed: not faulted"));
    *s.handler.faulted.lock().unwrap() = Some("rtde lost".into());
    let o = skinctl(&s, &["recover"]);
    assert_eq!(stdout(&o).trim(), "recovering from: rtde lost");
    let o = Command::new(env!("CARGO_BIN_EXE_skinctl"))
        .args(["status", "--socket"])
        .arg(s.dir.join("nobody.sock"))
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&o.stderr).contains("cannot reach skind"));
}

/// Clients that stall hold their connections for the whole test (their timeouts are an hour).
fn held_limits() -> ConnectionLimits {
    let hour = std::time::Duration::from_secs(3600);
    ConnectionLimits { idle: hour, request: hour, reserved_request: hour, ..ConnectionLimits::DEFAULT }
}

/// 16 stuck clients (half a request line, or nothing) hold every ordinary connection: `skinctl
/// recover` and `status` still get through, on the reserved ones.
#[test]
fn recover_and_status_get_through_stuck_clients() {
    use std::io::Write as _;
    let s = start_with("stuck", &[1], None, held_limits());
    let stuck: Vec<std::os::unix::net::UnixStream> = (0..MAX_CONNECTIONS)
        .map(|i| {
            let mut st = std::os::unix::net::UnixStream::connect(&s.path).unwrap();
            if i % 2 == 0 {
                st.write_all(b"{\"cmd\":\"rec").unwrap();
            }
            st
        })
        .collect();
    *s.handler.faulted.lock().unwrap() = Some("rtde lost".into());
    let o = skinctl(&s, &["recover"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(stdout(&o).trim(), "recovering from: rtde lost");
    let o = skinctl(&s, &["status"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let t = stdout(&o);
    assert!(t.contains("state      active"), "recovered: {t}");
    assert!(t.contains("connections 18 served (2 reserved)   turned away 0"), "{t}");
    drop(stuck);
}

/// Every connection busy, the reserved one too: skinctl prints the daemon's refusal (not "Broken
/// pipe") and exits 1; with --json, as the reply's error.
#[test]
fn a_full_socket_is_reported_as_the_daemons_refusal() {
    let s = start_with("full", &[1], None, ConnectionLimits { connections: 1, reserved: 1, ..held_limits() });
    let held: Vec<std::os::unix::net::UnixStream> =
        (0..2).map(|_| std::os::unix::net::UnixStream::connect(&s.path).unwrap()).collect();
    let full = "skind refused: control socket full: 2 connections busy (1 ordinary, 1 reserved for status, \
                get_params, recover, set_mode, set_behaviour); idle ones close after 3600 s, try again";
    let o = skinctl(&s, &["status"]);
    assert_eq!(o.status.code(), Some(1));
    assert_eq!(String::from_utf8_lossy(&o.stderr).trim(), format!("skinctl: {full}"));
    let o = skinctl(&s, &["recover", "--json"]);
    assert_eq!(o.status.code(), Some(1));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!((v["ok"].as_bool(), v["error"].as_str()), (Some(false), Some(full)));
    drop(held);
}

/// xorshift64* and a sum of four uniforms: deterministic, roughly Gaussian noise.
struct Noise(u64);
impl Noise {
    fn gauss(&mut self, sigma: f64) -> f64 {
        let mut s = -2.0;
        for _ in 0..4 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            s += (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64;
        }
        s * sigma * 3f64.sqrt()
    }
}

const STUCK_ID: u16 = 7;

/// An idle skin of 12 cells at 250 Hz: each fetch adds one second of samples. Cell 7 is stuck.
fn idle_skin() -> Feeder {
    idle_skin_of(12, STUCK_ID)
}

fn idle_skin_of(cells: usize, stuck: u16) -> Feeder {
    let mut noise = Noise(0x1234_5678_9ABC_DEF1);
    Box::new(move |c: &mut NoiseCollector, _fetch| {
        for _ in 0..250 {
            for i in 0..cells {
                let id = i as u16 + 1;
                let s = if id == stuck {
                    [5, 5, 5, 700]
                } else {
                    let sig = 0.7 + 0.15 * (i % 4) as f64;
                    let f = |n: &mut Noise| (4.0 + n.gauss(sig)).round().clamp(0.0, 1023.0) as u16;
                    [f(&mut noise), f(&mut noise), f(&mut noise), (650.0 + noise.gauss(25.0)).round() as u16]
                };
                c.push(i, s);
            }
        }
        1.0
    })
}

fn tune(s: &Server, extra: &[&str], plot: &Path) -> (Output, serde_json::Value) {
    let mut args = vec!["tune", "--seconds", "5", "--poll-ms", "1", "--json", "--plot"];
    let plot = plot.to_str().unwrap();
    args.push(plot);
    args.extend_from_slice(extra);
    let o = skinctl(s, &args);
    let v = serde_json::from_slice(&o.stdout).unwrap_or(serde_json::Value::Null);
    (o, v)
}

#[test]
fn tune_flags_the_stuck_cell_proposes_thresholds_above_every_cells_noise_and_changes_nothing() {
    let ids: Vec<u16> = (1..=12).collect();
    let s = start("tune", &ids, Some(idle_skin()));
    let plot = s.dir.join("tune.png");
    let (o, v) = tune(&s, &[], &plot);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(v["elapsed_s"], 5.0);
    assert_eq!(v["applied"], false);
    let cells = v["proposal"]["cells"].as_array().unwrap();
    let broken: Vec<u64> = cells
        .iter()
        .filter(|c| !c["flags"].as_array().unwrap().is_empty())
        .map(|c| c["id"].as_u64().unwrap())
        .collect();
    assert_eq!(broken, vec![u64::from(STUCK_ID)]);
    assert_eq!(cells[6]["flags"][0], serde_json::json!({"flag": "stuck", "channel": 0}));
    let f_c_th = v["proposal"]["f_c_th"].as_f64().unwrap();
    let f_p_th = v["proposal"]["f_p_th"].as_f64().unwrap();
    for c in cells.iter().filter(|c| c["id"] != STUCK_ID) {
        assert_eq!(c["samples"], 1250);
        let force = c["force_noise"].as_f64().unwrap();
        let prox = c["proximity_noise"].as_f64().unwrap();
        assert!(force >= 1.0 && f_c_th * 1024.0 > force, "cell {}: {force} counts vs F_c,th {f_c_th}", c["id"]);
        assert!(prox >= 1.0 && f_p_th * 65536.0 > prox, "cell {}", c["id"]);
        let b = c["baseline"][0].as_f64().unwrap() * 1024.0;
        assert!((b - 4.0).abs() < 0.2, "baseline {b} counts");
    }
    // Progress went to stderr while collecting.
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("collecting") && err.contains("5.0 / 5.0 s"), "{err}");
    // Without --apply nothing changed.
    assert_eq!(s.handler.slot.load(), (0, params()));
    assert!(s.handler.baselines.lock().unwrap().is_empty());
    assert_eq!(s.handler.calls(), ["noise_start", "noise_stop"]);
    // The PNG is a real image of the documented size.
    let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&plot).unwrap()));
    let r = dec.read_info().unwrap();
    assert_eq!((r.info().width, r.info().height), (900, 640));
    if let Some(keep) = std::env::var_os("SKINCTL_KEEP_PLOT") {
        std::fs::copy(&plot, keep).unwrap();
    }
}

/// A hand on cell 3 in the collection's first second (a sixth of its samples): the cell is flagged as
/// touched, and `--apply` applies nothing (no baseline, no threshold, no event delta), exits 1,
/// and still shows the proposal it refused.
#[test]
fn tune_apply_refuses_a_collection_with_a_touched_cell() {
    let ids: Vec<u16> = (1..=12).collect();
    let mut idle = idle_skin_of(12, 0);
    let feeder: Feeder = Box::new(move |c: &mut NoiseCollector, fetch| {
        let t = idle(c, fetch);
        if fetch <= 1 {
            for _ in 0..250 {
                c.push(2, [300, 300, 300, 650]);
            }
        }
        t
    });
    let s = start("tune-touched", &ids, Some(feeder));
    let (o, v) = tune(&s, &["--apply", "--no-plot"], &s.dir.join("unused.png"));
    assert_eq!(o.status.code(), Some(1), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(v["ok"], false);
    assert!(v["error"].as_str().unwrap().contains("cell(s) 3 touched during the collection: nothing applied"), "{v}");
    let flags = &v["proposal"]["cells"][2]["flags"];
    assert_eq!(flags[0], serde_json::json!({"flag": "touched", "channel": 0}), "{flags}");
    assert_eq!(s.handler.slot.load(), (0, params()));
    assert!(s.handler.baselines.lock().unwrap().is_empty());
    assert_eq!(s.handler.calls(), ["noise_start", "noise_stop"]);
}

#[test]
fn tune_apply_sets_thresholds_and_healthy_baselines() {
    let ids: Vec<u16> = (1..=12).collect();
    let s = start("tune-apply", &ids, Some(idle_skin()));
    let (o, v) = tune(&s, &["--apply", "--no-plot"], &s.dir.join("unused.png"));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(v["applied"], true);
    assert_eq!(v["plot"], serde_json::Value::Null);
    let (version, p) = s.handler.slot.load();
    assert_eq!(version, 1);
    assert_eq!(Some(p.thresholds.f_c_th), v["proposal"]["f_c_th"].as_f64());
    assert_eq!(Some(p.thresholds.f_p_th), v["proposal"]["f_p_th"].as_f64());
    assert_eq!((p.thresholds.f_z_th, p.gains), (params().thresholds.f_z_th, params().gains));
    let b = s.handler.baselines.lock().unwrap().clone();
    assert_eq!(b.len(), 11);
    assert!(b.iter().all(|c| c.id != STUCK_ID));
    assert!(!s.dir.join("unused.png").exists());
    // The boxes' send-on-delta thresholds go out too, as proposed.
    let (force, proximity) =
        (v["proposal"]["event_delta_force"].as_u64(), v["proposal"]["event_delta_proximity"].as_u64());
    let sent = format!("set_event_deltas {} {}", force.unwrap(), proximity.unwrap());
    assert!(s.handler.calls().contains(&sent), "{:?}", s.handler.calls());

    // Event mode: tune says at once how to collect, and starts no collection.
    *s.handler.mode.lock().unwrap() = SkinMode::Event;
    let calls_before = s.handler.calls().len();
    let (o, v) = tune(&s, &[], &s.dir.join("x.png"));
    assert_eq!(o.status.code(), Some(1));
    let e = v["error"].as_str().unwrap();
    assert!(e.contains("event mode") && e.contains("`skinctl mode data`"), "{v}");
    assert!(!s.handler.calls()[calls_before..].iter().any(|c| c == "noise_start"), "{:?}", s.handler.calls());
}

/// The proposed thresholds sit just above the noise around the NEW baselines: applied while the
/// old baselines are in force, idle offsets would count as contact. `tune --apply` sends every
/// baseline first (300 cells: two requests of at most 256), the thresholds after them.
#[test]
fn tune_apply_sends_baselines_before_thresholds() {
    let ids: Vec<u16> = (1..=300).collect();
    let s = start("tune-order", &ids, Some(idle_skin_of(300, STUCK_ID)));
    let (o, v) = tune(&s, &["--apply", "--no-plot"], &s.dir.join("unused.png"));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(v["applied"], true);
    let calls = s.handler.calls();
    let applied: Vec<&str> = calls.iter().map(String::as_str).filter(|c| !c.starts_with("noise_")).collect();
    assert_eq!(applied[..3], ["set_baselines 256", "set_baselines 43", "set_params"], "{calls:?}");
    assert!(applied[3].starts_with("set_event_deltas"), "{calls:?}");
}

/// Duration arguments that are not positive finite seconds (NaN, infinity, zero, negative, one
/// `Duration` cannot hold) are usage errors, exit 2, naming the argument: never a panic (101).
#[test]
fn duration_arguments_that_are_not_seconds_are_usage_errors() {
    for args in [
        &["status", "--socket", "/x", "--timeout", "nan"][..],
        &["status", "--socket", "/x", "--timeout", "inf"],
        &["status", "--socket", "/x", "--watch", "--interval", "NaN"],
        &["status", "--socket", "/x", "--watch", "--interval", "0"],
        &["tune", "--socket", "/x", "--seconds", "1e300"],
        &["tune", "--socket", "/x", "--seconds=-5"],
    ] {
        let o = Command::new(env!("CARGO_BIN_EXE_skinctl")).args(args).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains("invalid value") && err.contains("seconds must be"), "{args:?}: {err}");
    }
}

#[test]
fn tune_table_is_readable() {
    let ids: Vec<u16> = (1..=12).collect();
    let s = start("tune-table", &ids, Some(idle_skin()));
    let o = skinctl(&s, &["tune", "--seconds", "2", "--poll-ms", "1", "--no-plot"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let t = stdout(&o);
    assert!(t.contains("2.0 s of samples from 12 cells"), "{t}");
    assert!(t.lines().any(|l| l.trim_start().starts_with("7 ") && l.contains("stuck force1, stuck force2")), "{t}");
    assert!(t.contains("broken     1 cell(s): 7"), "{t}");
    assert!(t.contains("proposed   f_c_th = 0.0"), "{t}");
    assert!(t.contains("proposed   event_delta_force = "), "{t}");
    assert!(t.contains("nothing changed (run with --apply to apply the proposal)"), "{t}");
}

/// The TOMM example (253 cells in a separate cells file): `--apply --write-config` writes the
/// thresholds into the config and the healthy cells' baselines into the cells file, keeping the
/// comments; the stuck cell keeps its old baseline; the result still loads.
#[test]
fn tune_apply_write_config_updates_the_files_of_the_tomm_example() {
    let ids: Vec<u16> = (1..=253).collect();
    let s = start("tune-files", &ids, Some(idle_skin_of(253, 100)));
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/");
    let cfg = s.dir.join("tomm-right-arm.toml");
    let cells = s.dir.join("tomm-right-arm.cells.toml");
    std::fs::copy(format!("{root}tomm-right-arm.toml"), &cfg).unwrap();
    std::fs::copy(format!("{root}tomm-right-arm.cells.toml"), &cells).unwrap();
    let before = std::fs::read_to_string(&cells).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_skinctl"))
        .args(["tune", "--seconds", "2", "--poll-ms", "1", "--no-plot", "--apply", "--write-config", "--json"])
        .arg("--config")
        .arg(&cfg)
        .arg("--socket")
        .arg(&s.path)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let f_c_th = v["proposal"]["f_c_th"].as_f64().unwrap();
    let loaded = skind::config::load(&cfg).unwrap();
    assert!((loaded.thresholds().f_c_th - f_c_th).abs() < 1e-12);
    let deltas = (v["proposal"]["event_delta_force"].as_u64(), v["proposal"]["event_delta_proximity"].as_u64());
    let written = (u64::from(loaded.skin().event_delta_force), u64::from(loaded.skin().event_delta_proximity));
    assert_eq!((deltas.0.unwrap(), deltas.1.unwrap()), written, "the event thresholds written to [skin]");
    assert_eq!(loaded.thresholds().f_z_th, 0.2, "untouched");
    let after = std::fs::read_to_string(&cells).unwrap();
    assert_eq!(before.lines().take(5).collect::<Vec<_>>(), after.lines().take(5).collect::<Vec<_>>(), "header kept");
    let stuck = loaded.skin().cells.iter().find(|c| c.id == 100).unwrap();
    assert_eq!(stuck.baseline, [0.004, 0.004, 0.004, 0.01], "the stuck cell keeps its baseline");
    let healthy = loaded.skin().cells.iter().find(|c| c.id == 1).unwrap();
    for k in 0..4 {
        let expected = v["proposal"]["cells"][0]["baseline"][k].as_f64().unwrap();
        assert!((healthy.baseline[k] - expected).abs() < 1e-6, "channel {k}: {} vs {expected}", healthy.baseline[k]);
    }
    assert_ne!(before, after);
    assert_eq!(s.handler.baselines.lock().unwrap().len(), 252);
    assert_eq!(s.handler.calls().iter().filter(|c| c.starts_with("set_baselines")).count(), 1);
}
