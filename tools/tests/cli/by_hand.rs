//! The README's "Running it against the simulators by hand", as a person types it: ur-sim
//! started in the background of an interactive shell that has a terminal (a pty, from
//! util-linux's `script`), then skin-sim with `--start-on-command --repeat`, then skind; then
//! `skinctl status` shows cells touched and the arm moved away, within the time the README
//! states (about 4 s after skind is active, less than 15 s here on a loaded machine).
//!
//! Before, ur-sim read its fault console from the terminal, and a background job that reads
//! the terminal is stopped by the shell ("Stopped (tty input)"): skin-sim then found no joint
//! positions and skind retried forever. The binaries are the debug builds of the workspace
//! (`cargo test --workspace` builds skind's too); ports are free ones, so the test can run
//! beside others.

use std::io::Write;
use std::net::{TcpListener, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(p)
}

fn tcp_port() -> u16 {
    TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

fn udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// Kills the child when dropped (a failing test leaves nothing running).
struct Running(Child);

impl Drop for Running {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The process's state letter from /proc (`T`: stopped).
fn proc_state(pid: u32) -> Option<char> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    stat.rsplit(')').next()?.split_whitespace().next()?.chars().next()
}

#[test]
fn the_readmes_by_hand_run_reacts_to_the_push() {
    let bin = Path::new(env!("CARGO_BIN_EXE_skinctl")).parent().unwrap().to_path_buf();
    let skind = bin.join("skind");
    assert!(skind.exists(), "{} missing: build the workspace (cargo test --workspace builds it)", skind.display());
    let dir = std::env::temp_dir().join(format!("skind-by-hand-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (rtde, primary, secondary, dashboard) = (tcp_port(), tcp_port(), tcp_port(), tcp_port());
    let (listen, command) = (udp_port(), udp_port());
    let socket = dir.join("skind.sock");
    let record = dir.join("run.csv");
    let config = std::fs::read_to_string(repo("config/tomm-right-arm.toml"))
        .unwrap()
        .replace(
            "cells_file = \"tomm-right-arm.cells.toml\"",
            &format!("cells_file = {:?}", repo("config/tomm-right-arm.cells.toml")),
        )
        .replace("listen = \"127.0.0.1:50100\"", &format!("listen = \"127.0.0.1:{listen}\""))
        .replace("command = \"127.0.0.1:50101\"", &format!("command = \"127.0.0.1:{command}\""))
        .replace("port = 30004", &format!("port = {rtde}"))
        .replace("script_port = 30001", &format!("script_port = {primary}"))
        .replace("dashboard_port = 29999", &format!("dashboard_port = {dashboard}"))
        .replace("[runtime]", &format!("[runtime]\ncontrol_socket = {socket:?}"));
    let cfg = dir.join("arm.toml");
    std::fs::write(&cfg, config).unwrap();

    // 1. ur-sim in the background of an interactive shell on a terminal.
    let mut shell = Running(
        Command::new("script")
            .args(["-q", "-e", "-c", "bash --norc --noprofile -i", "/dev/null"])
            .current_dir(&dir)
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("script (util-linux) runs an interactive shell on a pty"),
    );
    let line = format!(
        "{} --rtde-port {rtde} --primary-port {primary} --secondary-port {secondary} --dashboard-port {dashboard} > ur-sim.log 2>&1 &\necho $! > ur-sim.pid\n",
        bin.join("ur-sim").display()
    );
    shell.0.stdin.as_mut().unwrap().write_all(line.as_bytes()).unwrap();
    let pid_file = dir.join("ur-sim.pid");
    let started = Instant::now();
    let ur_pid: u32 = loop {
        if let Some(pid) = std::fs::read_to_string(&pid_file).ok().and_then(|s| s.trim().parse().ok()) {
            break pid;
        }
        assert!(started.elapsed() < Duration::from_secs(20), "the shell never started ur-sim");
        std::thread::sleep(Duration::from_millis(100));
    };
    let ur_listening = || std::net::TcpStream::connect(("127.0.0.1", rtde)).is_ok();
    while !ur_listening() {
        assert!(started.elapsed() < Duration::from_secs(30), "ur-sim never listened");
        std::thread::sleep(Duration::from_millis(100));
    }

    // 2. skin-sim, q live from ur-sim, the push once skind commands the boxes.
    let skin = Running(
        Command::new(bin.join("skin-sim"))
            .arg("--config")
            .arg(&cfg)
            .arg("--scenario")
            .arg(repo("config/scenarios/paper-push.toml"))
            .args(["--rtde", &format!("127.0.0.1:{rtde}"), "--start-on-command", "--repeat"])
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(dir.join("skin-sim.log")).unwrap())
            .spawn()
            .unwrap(),
    );
    // 3. skind.
    let daemon = Running(
        Command::new(&skind)
            .arg("--config")
            .arg(&cfg)
            .arg("--record")
            .arg(&record)
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(dir.join("skind.log")).unwrap())
            .spawn()
            .unwrap(),
    );

    // 4. skinctl status until a cell is active (the push), as `status --watch` would show.
    let status = || -> Option<serde_json::Value> {
        let out = Command::new(bin.join("skinctl")).args(["status", "--json", "--config"]).arg(&cfg).output().ok()?;
        serde_json::from_slice::<serde_json::Value>(&out.stdout).ok().map(|v| v["status"].clone())
    };
    let mut active_at = None;
    let mut touched_at = None;
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(45) && touched_at.is_none() {
        if let Some(s) = status() {
            if active_at.is_none() && s["state"] == "active" {
                active_at = Some(t0.elapsed());
            }
            if s["cells_active"].as_u64().unwrap_or(0) > 0 {
                touched_at = Some(t0.elapsed());
            }
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    // The push goes on: let the arm yield for a while (the first touch is its first moment).
    if touched_at.is_some() {
        std::thread::sleep(Duration::from_millis(1500));
    }
    let ur_state = proc_state(ur_pid);
    drop(daemon);
    drop(skin);
    let _ = Command::new("kill").arg(ur_pid.to_string()).status();
    drop(shell);
    let log = |f: &str| std::fs::read_to_string(dir.join(f)).unwrap_or_default();
    let tail = |s: String| s.lines().rev().take(15).collect::<Vec<_>>().join("\n");
    assert_ne!(ur_state, Some('T'), "ur-sim was stopped by the shell (tty input)");
    let active_at = active_at.unwrap_or_else(|| panic!("skind never became active:\n{}", tail(log("skind.log"))));
    let touched_at = touched_at.unwrap_or_else(|| {
        panic!("no cell active within 45 s:\n{}\n{}", tail(log("skind.log")), tail(log("skin-sim.log")))
    });
    let after = touched_at.saturating_sub(active_at);
    assert!(after < Duration::from_secs(15), "the first touch came {after:?} after skind was active");
    // The arm moved away: the recorded joint positions left their start.
    let csv = std::fs::read_to_string(&record).unwrap();
    let mut rows = csv.lines();
    let header: Vec<&str> = rows.next().unwrap().split(',').collect();
    let q1 = header.iter().position(|h| *h == "q1").unwrap();
    let q: Vec<Vec<f64>> = rows
        .filter_map(|r| {
            let f: Vec<&str> = r.split(',').collect();
            (q1..q1 + 6).map(|i| f.get(i)?.parse::<f64>().ok()).collect::<Option<Vec<f64>>>()
        })
        .collect();
    let first = q.first().expect("recorded states").clone();
    let moved =
        q.iter().map(|row| row.iter().zip(&first).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max)).fold(0.0, f64::max);
    std::fs::remove_dir_all(&dir).ok();
    assert!(moved > 0.01, "the arm moved {moved} rad at most");
}
