//! Logs that stay readable under faults (docs/runtime.md, "Logging"): a line that a fault repeats
//! at a high rate is logged once per window, the repeats counted. Over real sockets, the two
//! cases that flooded the log: 200 mode switches in a second to a box that acknowledges none
//! (200 WARN lines), and an RTDE peer that takes every handshake and then sends nothing (an
//! ERROR and two INFO lines about every 52 ms).

use std::collections::HashMap;
use std::io::Write;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use skin_protocol::{Command, MAX_FRAME, Record};
use skind::config::load;
use skind::control_socket::ControlHandler;
use skind::daemon::{LinkFlags, OutputCommand, RobotLink};
use skind::rtde::RobotState;
use skind::runtime::doorbell::TaskBell;
use skind::runtime::slot::slot;
use skind::skin::SkinMode;
use skind_tools::sim::demo::loopback_config;
use skind_tools::sim::ursim::{Flavour, SimConfig, UrSim};

use crate::support::daemon::{arm_with_hand_driven_box, poll_until, start_daemon};

/// The log lines written on this thread (at the daemon's default level, INFO).
#[derive(Clone, Default)]
struct Captured(Arc<Mutex<Vec<u8>>>);

impl Write for Captured {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(b);
        Ok(b.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Captured {
    fn start() -> (Self, tracing::subscriber::DefaultGuard) {
        let log = Captured::default();
        let out = log.clone();
        let subscriber = tracing_subscriber::fmt()
            .with_ansi(false)
            .with_max_level(tracing::Level::INFO)
            .with_writer(move || out.clone())
            .finish();
        (log, tracing::subscriber::set_default(subscriber))
    }

    /// The lines that contain `text`.
    fn lines(&self, text: &str) -> Vec<String> {
        self.lines_where(|l| l.contains(text))
    }

    fn lines_where(&self, keep: impl Fn(&str) -> bool) -> Vec<String> {
        let all = String::from_utf8(self.0.lock().unwrap().clone()).unwrap();
        all.lines().filter(|l| keep(l)).map(str::to_string).collect()
    }
}

/// How many lines a kind may give in `elapsed`: one per window of 5 s begun.
fn windows(elapsed: Duration) -> usize {
    1 + (elapsed.as_secs() / 5) as usize
}

/// The count a line carries, ` (37 more ... in the last 5.0 s)`; 0 without one.
fn folded(line: &str) -> u64 {
    line.rsplit_once(" (").and_then(|(_, c)| c.split(' ').next()).and_then(|n| n.parse().ok()).unwrap_or(0)
}

#[test]
fn two_hundred_mode_switches_in_a_second_to_a_box_that_never_acks_give_one_warning_per_window() {
    let _turn = crate::support::whole_machine();
    let (log, _guard) = Captured::start();
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    rt.block_on(async {
        let (socket, _ur, config) = arm_with_hand_driven_box().await;
        let daemon = start_daemon(&config, SkinMode::Data).await;
        // Each switch's COMMAND frame goes out three times, never ACKed (SPEC.md 4.5); the
        // start's retry loop adds its own few. Read as they come (the socket's buffer is small).
        let mut sent: HashMap<u32, usize> = HashMap::new();
        let read = |sent: &mut HashMap<u32, usize>| {
            let mut buf = [0u8; MAX_FRAME];
            while let Ok(n) = socket.recv(&mut buf) {
                let (header, records) = skin_protocol::decode(&buf[..n]).expect("a COMMAND frame");
                if records.into_iter().any(|r| matches!(r, Record::Command(Command::SetMode { .. }))) {
                    *sent.entry(header.sequence).or_default() += 1;
                }
            }
        };
        let t0 = Instant::now();
        for i in 0..200 {
            let mode = if i % 2 == 0 { SkinMode::Event } else { SkinMode::Data };
            daemon.handler.set_mode(mode).unwrap();
            tokio::time::sleep(Duration::from_millis(5)).await;
            read(&mut sent);
        }
        poll_until("every switch sent three times", Duration::from_millis(5), || {
            read(&mut sent);
            let done = sent.values().filter(|&&n| n >= 3).count();
            if done >= 200 { Ok(()) } else { Err(format!("{done} switches sent three times")) }
        })
        .await;
        // The last ones give up 100 ms after their third try.
        tokio::time::sleep(Duration::from_millis(500)).await;
        let elapsed = t0.elapsed();
        let warnings = log.lines("mode switch not acknowledged");
        assert!(
            !warnings.is_empty() && warnings.len() <= windows(elapsed),
            "{} warnings in {elapsed:?}: {warnings:#?}",
            warnings.len()
        );
        assert!(warnings.iter().all(|l| l.contains("WARN") && l.contains("box_id=1")), "{warnings:#?}");
        assert!(log.lines("box switched mode").is_empty(), "the box acknowledged nothing");
        assert_eq!(log.lines("interface box did not acknowledge the mode").len(), 1, "the start's retry loop");
        daemon.stop(Duration::from_secs(2)).await;
    });
}

/// ur-sim takes every handshake and sends no data package: each session ends after
/// `stale_after_ms` and the link reconnects at once. Before, every session gave an ERROR ("RTDE
/// stream lost") and two INFO lines ("RTDE: controller", "RTDE session started"). Then ur-sim
/// streams again: the recovery is logged at once, with the losses not logged one by one.
#[test]
fn a_peer_that_stalls_every_session_gives_one_error_per_window_and_the_recovery_at_once() {
    let _turn = crate::support::whole_machine();
    let (log, _guard) = Captured::start();
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    rt.block_on(async {
        let ur = UrSim::start(SimConfig { stalled: true, ..SimConfig::loopback(Flavour::ESeries) }).await.unwrap();
        let config = load(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/tomm-right-arm.toml")).unwrap();
        let config = loopback_config(&config, &ur).unwrap();
        let (state, _state_r) = slot::<RobotState>();
        let (_cmd, command) = slot::<OutputCommand>();
        let flags = Arc::new(LinkFlags::default());
        let link = RobotLink {
            rtde: config.rtde().clone(),
            state,
            command,
            flags: flags.clone(),
            bell: Arc::new(TaskBell::new().unwrap()),
            rest_period: config.rtde().hold_exchange_period(config.runtime().rest_period_ms),
        };
        let (_shutdown, shutdown_rx) = tokio::sync::watch::channel(false);
        let task = tokio::spawn(link.run(shutdown_rx));
        let losses = || flags.stream_losses.load(Ordering::Relaxed);

        let t0 = Instant::now();
        poll_until("20 stalled sessions", Duration::from_millis(10), || {
            if losses() >= 20 { Ok(()) } else { Err(format!("{} losses", losses())) }
        })
        .await;
        let elapsed = t0.elapsed();
        let errors = log.lines("ERROR");
        // The link's and the RTDE client's lines (ur-sim, on this thread too, has its own).
        let link_lines = log.lines_where(|l| l.contains(" skind::runtime::") || l.contains(" skind::rtde::"));
        assert!(
            !errors.is_empty() && errors.len() <= windows(elapsed),
            "{} ERROR lines for {} stalled sessions in {elapsed:?}: {errors:#?}",
            errors.len(),
            losses()
        );
        assert!(errors.iter().all(|l| l.contains("RTDE stream lost: RTDE stream stalled")), "{errors:#?}");
        let sessions = log.lines("RTDE session started");
        assert!(!sessions.is_empty() && sessions.len() <= windows(elapsed), "{sessions:#?}");
        assert!(link_lines.len() <= 2 * windows(elapsed), "{link_lines:#?}");

        // The stream comes back: states arrive again, and the line says so at once.
        let before = losses();
        ur.set_stall(false);
        let recovery = poll_until("the recovery logged", Duration::from_millis(10), || {
            log.lines("RTDE: robot states arrive again")
                .into_iter()
                .next()
                .ok_or_else(|| format!("{} states", flags.states.load(Ordering::Relaxed)))
        })
        .await;
        let after = losses();
        task.abort();
        // Every loss until the recovery is told once: the ERROR lines, their counts and the
        // recovery's.
        let errors = log.lines("RTDE stream lost");
        let told: u64 = errors.iter().map(|l| 1 + folded(l)).sum::<u64>() + folded(&recovery);
        assert!(
            (before..=after).contains(&told),
            "{told} losses told, {before}..={after} counted: {errors:#?} {recovery}"
        );
    });
}
