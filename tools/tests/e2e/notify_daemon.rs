//! The real `skind` binary under a systemd-style notify socket, against in-process ur-sim and
//! skin-sim (paper-push, joint positions live over RTDE): READY=1, WATCHDOG=1 and STOPPING=1
//! arrive in that order; SIGTERM while the arm moves ends in zero commanded velocity at ur-sim
//! within 100 ms, and the process exits 0. SIGHUP (an SSH session dropping while commissioning)
//! and SIGQUIT make the same controlled stop.
//!
//! "Commanded velocity" is what ur-sim's robot program reads from the input registers skind
//! writes over RTDE (the speedj target). It is sampled every 1 ms from the test, so the measured
//! time is at most ~1 ms (sampling) + one 2 ms controller cycle late; the 100 ms bound is checked
//! on the measured time as it is (no margin subtracted).

use std::os::unix::net::UnixDatagram;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use skind_tools::sim::demo::{SkinThread, free_udp_port, loopback_config, write_config_file};
use skind_tools::sim::skinsim::{Scenario, SimOptions};
use skind_tools::sim::ursim::{Flavour, ProgramPhase, SimConfig, UrSim};

fn root(p: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").join(p)
}

/// The speedj target ur-sim's program runs now (None while no skind program runs).
fn commanded(sim: &UrSim) -> Option<[f64; 6]> {
    sim.with_controller(|c| {
        let p = c.program.as_ref()?;
        if !matches!(c.phase, ProgramPhase::Running) {
            return None;
        }
        let b = p.in_base as usize;
        let mut qd = [0.0; 6];
        qd.copy_from_slice(&c.inputs.double[b..b + 6]);
        Some(qd)
    })
}

/// Kills the daemon if the test fails half-way (no orphaned skind holding the test's pipes).
struct KillOnDrop(std::process::Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        if self.0.try_wait().ok().flatten().is_none() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

fn norm(v: &[f64; 6]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// `skind --mode event` under a notify socket (WATCHDOG_USEC 1 s) against ur-sim (at the
/// paper-push scenario's start pose) and skin-sim playing paper-push.
struct Run {
    ursim: UrSim,
    child: KillOnDrop,
    /// The notify socket's datagrams, with their arrival times.
    rx: mpsc::Receiver<(Instant, String)>,
    listener: std::thread::JoinHandle<()>,
    skin: SkinThread,
    dir: PathBuf,
    // Last: ur-sim's tasks run on it.
    _rt: tokio::runtime::Runtime,
}

fn start(name: &str) -> Run {
    start_with(name, false)
}

/// [`start`], with SIGHUP ignored in the daemon as `nohup` leaves it when `nohup` is set.
fn start_with(name: &str, nohup: bool) -> Run {
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    let original = root("config/tomm-right-arm.toml");
    let config = skind::config::load(&original).unwrap();
    let scenario = Scenario::load(root("config/scenarios/paper-push.toml")).unwrap();
    let mut sim_cfg = SimConfig::loopback(Flavour::ESeries);
    sim_cfg.initial_q = scenario.robot.q.unwrap();
    let ursim = rt.block_on(UrSim::start(sim_cfg)).unwrap();

    let dir = std::env::temp_dir().join(format!("skind-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = loopback_config(&config, &ursim).unwrap();
    let cfg = cfg
        .with_edits(|f| {
            for b in &mut f.skin.boxes {
                b.listen = Some(format!("127.0.0.1:{}", free_udp_port().unwrap()));
            }
        })
        .expect("a valid edit");
    let cfg_path = dir.join("arm.toml");
    write_config_file(&original, &cfg, Some(&dir.join("skind.sock")), &cfg_path).unwrap();
    let cfg = skind::config::load(&cfg_path).unwrap();

    let notify_path = dir.join("notify.sock");
    let _ = std::fs::remove_file(&notify_path);
    let notify = UnixDatagram::bind(&notify_path).unwrap();
    notify.set_read_timeout(Some(Duration::from_millis(200))).unwrap();
    let (tx, rx) = mpsc::channel::<(Instant, String)>();
    let listener = std::thread::spawn(move || {
        let mut buf = [0u8; 4096];
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(60) {
            if let Ok(n) = notify.recv(&mut buf) {
                let msg = String::from_utf8_lossy(&buf[..n]).into_owned();
                let stop = msg.contains("STOPPING=1");
                if tx.send((Instant::now(), msg)).is_err() || stop {
                    return;
                }
            }
        }
    });

    let mut command = Command::new(crate::support::skind_binary());
    if nohup {
        use std::os::unix::process::CommandExt;
        // SAFETY: signal() is async-signal-safe; nothing else runs between fork and exec.
        unsafe {
            command.pre_exec(|| {
                libc::signal(libc::SIGHUP, libc::SIG_IGN);
                Ok(())
            });
        }
    }
    let child = command
        .arg("--config")
        .arg(&cfg_path)
        // Event mode: the daemon rests before and after the push, and must keep pinging.
        .arg("--mode")
        .arg("event")
        .env("NOTIFY_SOCKET", &notify_path)
        .env("WATCHDOG_USEC", "1000000")
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let child = KillOnDrop(child);
    let skin = SkinThread::start(&cfg, scenario, SimOptions::default(), Some(ursim.rtde_addr()), None).unwrap();

    Run { ursim, child, rx, listener, skin, dir, _rt: rt }
}

/// Waits for a notify message containing `what`, keeping every message in `msgs`.
fn wait_for(rx: &mpsc::Receiver<(Instant, String)>, msgs: &mut Vec<(Instant, String)>, what: &str, limit: Duration) {
    let t0 = Instant::now();
    while !msgs.iter().any(|(_, m)| m.contains(what)) {
        assert!(t0.elapsed() < limit, "no {what} within {limit:?}; got {msgs:?}");
        if let Ok(m) = rx.recv_timeout(Duration::from_millis(50)) {
            msgs.push(m);
        }
    }
}

/// Waits at most 10 s for the daemon to exit after `signal`.
fn exit_status(child: &mut KillOnDrop, signal: &str) -> std::process::ExitStatus {
    let t_exit = Instant::now();
    loop {
        if let Some(s) = child.0.try_wait().unwrap() {
            return s;
        }
        assert!(t_exit.elapsed() < Duration::from_secs(10), "skind did not exit after {signal}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

#[test]
fn notify_sequence_and_sigterm_during_motion() {
    // The daemons of these tests one at a time, and no other real-time test meanwhile: the
    // SIGTERM test's 100 ms bound is measured on a machine that runs no second daemon.
    let _turn = crate::support::whole_machine();
    let Run { ursim, mut child, rx, listener, skin, dir, _rt } = start("notify-daemon");

    let mut msgs: Vec<(Instant, String)> = Vec::new();
    wait_for(&rx, &mut msgs, "READY=1", Duration::from_secs(20));
    // Motion: the push of phase III (4.1 s - 6.4 s of the scenario) makes the daemon command
    // the arm away.
    let t0 = Instant::now();
    loop {
        if commanded(&ursim).is_some_and(|q| norm(&q) > 0.08) {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(20), "the arm never moved");
        std::thread::sleep(Duration::from_millis(1));
        while let Ok(m) = rx.try_recv() {
            msgs.push(m);
        }
    }
    let moving = commanded(&ursim).unwrap();
    let pid = child.0.id() as libc::pid_t;
    // SAFETY: kill has no memory-safety preconditions; pid is our child.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGTERM) }, 0);
    let t_term = Instant::now();
    let mut t_zero = None;
    while t_term.elapsed() < Duration::from_secs(2) {
        match commanded(&ursim) {
            Some(q) if q.iter().all(|v| *v == 0.0) => {
                t_zero = Some(t_term.elapsed());
                break;
            }
            // The program ended (stopj after the ramp): the last command it ran is what counts.
            None => {
                t_zero = Some(t_term.elapsed());
                break;
            }
            Some(_) => std::thread::sleep(Duration::from_millis(1)),
        }
    }
    let t_zero = t_zero.expect("commanded velocity never reached zero after SIGTERM");
    println!("moving at |qd| {:.3} rad/s; zero commanded velocity {:?} after SIGTERM", norm(&moving), t_zero);
    assert!(t_zero <= Duration::from_millis(100), "zero velocity only after {t_zero:?}");

    let status = exit_status(&mut child, "SIGTERM");
    assert!(status.success(), "exit status {status:?}");
    listener.join().unwrap();
    msgs.extend(rx.try_iter());
    skin.finish();

    // READY, then watchdog pings, then STOPPING last.
    let kinds: Vec<&str> = msgs.iter().map(|(_, m)| m.as_str()).collect();
    let ready = kinds.iter().position(|m| *m == "READY=1").unwrap();
    let stopping = kinds.iter().position(|m| *m == "STOPPING=1").expect("STOPPING=1");
    assert_eq!(stopping, kinds.len() - 1, "{kinds:?}");
    let pings_after_ready = kinds[ready..stopping].iter().filter(|m| **m == "WATCHDOG=1").count();
    assert!(pings_after_ready >= 2, "{kinds:?}");
    // systemd kills a service that does not ping within WATCHDOG_USEC (1 s here; skind pings at
    // half of it), resting or not.
    let pings: Vec<Instant> =
        msgs[ready..stopping].iter().filter(|(_, m)| m == "WATCHDOG=1").map(|(t, _)| *t).collect();
    let worst = pings.windows(2).map(|w| w[1] - w[0]).max().unwrap_or_default();
    assert!(worst < Duration::from_millis(1000), "a {worst:?} gap between watchdog pings: {kinds:?}");
    assert!(kinds.iter().filter(|m| **m == "READY=1").count() == 1, "{kinds:?}");
    assert!(kinds.iter().any(|m| m.starts_with("STATUS=active")), "{kinds:?}");
    // The robot program was stopped after the ramp.
    let events = ursim.events();
    assert!(events.iter().any(|e| matches!(e, skind_tools::sim::ursim::SimEvent::ProgramStopj { .. })), "{events:?}");
    std::fs::remove_dir_all(&dir).ok();
}

/// SIGHUP (the SSH session of a daemon started by hand dropped) and SIGQUIT make the controlled
/// stop that SIGTERM makes: STOPPING=1 last, the robot program ended with stopj after the ramp,
/// exit status 0. (Their default actions ended the process at once, by the signal.)
#[test]
fn sighup_and_sigquit_make_the_controlled_stop() {
    // The daemons of these tests one at a time, and no other real-time test meanwhile: the
    // SIGTERM test's 100 ms bound is measured on a machine that runs no second daemon.
    let _turn = crate::support::whole_machine();
    for (signal, name) in [(libc::SIGHUP, "SIGHUP"), (libc::SIGQUIT, "SIGQUIT")] {
        let Run { ursim, mut child, rx, listener, skin, dir, _rt } = start(&format!("notify-{name}"));
        let mut msgs: Vec<(Instant, String)> = Vec::new();
        wait_for(&rx, &mut msgs, "READY=1", Duration::from_secs(20));
        let pid = child.0.id() as libc::pid_t;
        // SAFETY: kill has no memory-safety preconditions; pid is our child.
        assert_eq!(unsafe { libc::kill(pid, signal) }, 0);
        let status = exit_status(&mut child, name);
        assert!(status.success(), "{name}: exit status {status:?}");
        listener.join().unwrap();
        msgs.extend(rx.try_iter());
        skin.finish();
        let kinds: Vec<&str> = msgs.iter().map(|(_, m)| m.as_str()).collect();
        assert_eq!(kinds.last(), Some(&"STOPPING=1"), "{name}: {kinds:?}");
        let events = ursim.events();
        assert!(
            events.iter().any(|e| matches!(e, skind_tools::sim::ursim::SimEvent::ProgramStopj { .. })),
            "{name}: the robot program was not stopped: {events:?}"
        );
        std::fs::remove_dir_all(&dir).ok();
    }
}

/// Started under `nohup` (SIGHUP ignored) a commissioning run must survive the SSH session that
/// started it: SIGHUP stays ignored, and SIGTERM still makes the controlled stop.
#[test]
fn under_nohup_a_hang_up_does_not_stop_the_daemon() {
    // The daemons of these tests one at a time, and no other real-time test meanwhile: the
    // SIGTERM test's 100 ms bound is measured on a machine that runs no second daemon.
    let _turn = crate::support::whole_machine();
    let Run { ursim, mut child, rx, listener, skin, dir, _rt } = start_with("notify-nohup", true);
    let mut msgs: Vec<(Instant, String)> = Vec::new();
    wait_for(&rx, &mut msgs, "READY=1", Duration::from_secs(20));
    let pid = child.0.id() as libc::pid_t;
    // SAFETY: kill has no memory-safety preconditions; pid is our child.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGHUP) }, 0);
    std::thread::sleep(Duration::from_secs(1));
    msgs.extend(rx.try_iter());
    assert!(child.0.try_wait().unwrap().is_none(), "skind ended on a hang-up under nohup");
    assert!(!msgs.iter().any(|(_, m)| m.contains("STOPPING=1")), "{msgs:?}");
    // SAFETY: as above.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGTERM) }, 0);
    let status = exit_status(&mut child, "SIGTERM");
    assert!(status.success(), "exit status {status:?}");
    listener.join().unwrap();
    skin.finish();
    drop(ursim);
    std::fs::remove_dir_all(&dir).ok();
}
