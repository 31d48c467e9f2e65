//! `skinctl status` against the real daemon (in-process, control socket on) whose robot is off:
//! the operator sees `no robot state yet`, not an error about the daemon's own reply.

use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

use skind::daemon::{Daemon, Options};

fn root(p: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").join(p)
}

#[test]
fn status_of_a_daemon_whose_robot_is_off() {
    let dir = std::env::temp_dir().join(format!("skind-status-robot-off-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let socket = dir.join("skind.sock");
    let mut config = skind::config::load(root("config/minimal.toml")).unwrap();
    // A robot port nobody listens on; the box on any free port, its commands to the discard port.
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    config = config
        .with_edits(|f| {
            f.rtde.port = port;
            f.rtde.script_port = port;
            f.rtde.dashboard_port = port;
            f.skin.boxes[0].listen = Some("127.0.0.1:0".into());
            f.skin.boxes[0].command = Some("127.0.0.1:9".into());
            f.runtime.control_socket = Some(socket.to_string_lossy().into_owned());
        })
        .expect("a valid edit");
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    let opts = Options { control_socket: true, ..Options::default() };
    let daemon = rt.block_on(Daemon::start(&config, &opts)).expect("the daemon starts without its robot");
    let status = |json: bool| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_skinctl"));
        c.args(["status", "--socket"]).arg(&socket);
        if json {
            c.arg("--json");
        }
        c.output().unwrap()
    };
    let (text, json) = (status(false), status(true));
    rt.block_on(daemon.stop(Duration::from_millis(500)));
    let socket_left = socket.exists();
    std::fs::remove_dir_all(&dir).ok();
    assert!(!socket_left, "a clean stop leaves the control socket's file behind");
    let stdout = String::from_utf8_lossy(&text.stdout);
    assert!(text.status.success(), "skinctl status failed: {stdout}\n{}", String::from_utf8_lossy(&text.stderr));
    let rtde = stdout.lines().find(|l| l.starts_with("rtde ")).expect("an rtde line");
    assert!(rtde.contains("DISCONNECTED") && rtde.contains("no robot state yet"), "{rtde}");
    assert!(json.status.success(), "{}", String::from_utf8_lossy(&json.stderr));
    let v: serde_json::Value = serde_json::from_slice(&json.stdout).unwrap();
    assert_eq!(v["ok"], true);
    assert!(v["status"]["rtde"].get("state_age_ms").is_none(), "no age without a state: {}", v["status"]["rtde"]);
    // Figures as a person reads them: no float noise digits (2.9649319999999997).
    let mut noisy = Vec::new();
    numbers(&v, &mut noisy);
    assert!(noisy.is_empty(), "numbers with float noise in the status JSON: {noisy:?}");
}

/// Every number of `v` printed with more than 6 decimals.
fn numbers(v: &serde_json::Value, noisy: &mut Vec<String>) {
    match v {
        serde_json::Value::Number(n) => {
            let s = n.to_string();
            if s.split_once('.').is_some_and(|(_, d)| d.trim_end_matches(|c: char| !c.is_ascii_digit()).len() > 6) {
                noisy.push(s);
            }
        }
        serde_json::Value::Array(a) => a.iter().for_each(|x| numbers(x, noisy)),
        serde_json::Value::Object(o) => o.values().for_each(|x| numbers(x, noisy)),
        _ => {}
    }
}
