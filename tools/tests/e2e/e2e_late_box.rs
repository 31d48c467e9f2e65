//! A box that comes up after the daemon still gets the daemon's skin mode: SET_MODE is repeated
//! every second until it is acknowledged (src/daemon/mod.rs). And a box at its default
//! addressing (SPEC 2.1: broadcast until its first command, as after every reboot) is heard.

use std::net::UdpSocket;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use skind::config::load;
use skind::daemon::{Daemon, Options};
use skind::skin::SkinMode;
use skind_tools::sim::skinsim::runner::{RunOptions, run_realtime};
use skind_tools::sim::skinsim::transport::Transport;
use skind_tools::sim::skinsim::{Scenario, SimOptions, SkinSim};

/// The example arm with its box on free loopback ports (listen, command) and no robot (the mode
/// hand-shake needs none); the listen address.
fn box_on_free_ports() -> (skind::config::Config, String) {
    let mut config = load(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/tomm-right-arm.toml")).expect("config");
    let free = || UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let listen = format!("127.0.0.1:{}", free());
    config = config
        .with_edits(|f| {
            f.skin.boxes[0].listen = Some(listen.clone());
            f.skin.boxes[0].command = Some(format!("127.0.0.1:{}", free()));
            f.rtde.port = 9;
        })
        .expect("a valid edit");
    (config, listen)
}

#[test]
fn a_box_that_boots_after_the_daemon_is_switched_into_event_mode() {
    let _turn = crate::support::whole_machine();
    let (config, listen) = box_on_free_ports();
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    rt.block_on(async {
        let opts = Options { mode: Some(SkinMode::Event), ..Options::default() };
        let daemon = Daemon::start(&config, &opts).await.expect("daemon");
        // The first SET_MODE attempts (300 ms) find nobody.
        tokio::time::sleep(Duration::from_millis(1500)).await;
        use skind::control_socket::ControlHandler;
        let report = daemon.handler.status();
        assert_eq!(report.boxes[0].last_heard_ms, None, "no frame yet: {:?}", report.boxes[0]);
        let cfg = config.clone();
        let stats = tokio::task::spawn_blocking(move || {
            let mut t = Transport::udp(&cfg.skin().boxes, Some(listen.parse().unwrap())).unwrap();
            let mut sim = SkinSim::new(&cfg, Scenario::idle(), SimOptions::default()).unwrap();
            let ro = RunOptions { duration: Some(Duration::from_millis(2500)), ..RunOptions::default() };
            run_realtime(&mut sim, &mut t, &ro, &AtomicBool::new(false));
            sim.stats()
        })
        .await
        .unwrap();
        assert!(stats.ack_records >= 1, "the late box was never commanded: {stats:?}");
        let heard = daemon.handler.status().boxes[0].last_heard_ms.expect("the box was heard");
        assert!((0.0..2000.0).contains(&heard), "its newest frame is {heard} ms old");
        // After the switch the samples go out as events (none on an idle skin), not as DATA.
        assert!(stats.data_records < stats.samples / 2, "{stats:?}");
        let _ = daemon.stop(Duration::from_millis(200)).await;
    });
}

/// One run of a box at SPEC 2.1's default addressing (a fresh start: RESTART on its first frame,
/// broadcast until its first command) for `ms`: its statistics, and whether it still broadcasts.
fn run_broadcasting_box(
    cfg: &skind::config::Config,
    listen: &str,
    ms: u64,
) -> (skind_tools::sim::skinsim::SimStats, bool) {
    let mut t = Transport::udp(&cfg.skin().boxes, Some(listen.parse().unwrap())).unwrap();
    t.broadcast_until_command().unwrap();
    let mut sim = SkinSim::new(cfg, Scenario::idle(), SimOptions::default()).unwrap();
    let ro = RunOptions { duration: Some(Duration::from_millis(ms)), ..RunOptions::default() };
    run_realtime(&mut sim, &mut t, &ro, &AtomicBool::new(false));
    let broadcasting = match &t {
        Transport::Udp(boxes) => boxes[0].awaiting_command,
        Transport::Ethernet(_) => unreachable!(),
    };
    (sim.stats(), broadcasting)
}

/// A box at SPEC 2.1's default addressing reboots while the daemon runs: it broadcasts (to
/// 127.255.255.255 here, 192.168.0.255 on the skin network) until its first command. The
/// daemon's ingress socket was bound to the listen address itself, which never receives a
/// broadcast, and after the first acknowledged SET_MODE it commands a box only when it hears
/// it restart: a box was never heard again after a power cycle. Bound to every address of the
/// listen port, the daemon hears the restart, commands the box, and it sends to the daemon again.
#[test]
fn a_box_that_reboots_and_broadcasts_is_heard_and_commanded_again() {
    let _turn = crate::support::whole_machine();
    let (config, listen) = box_on_free_ports();
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    rt.block_on(async {
        let opts = Options { mode: Some(SkinMode::Event), ..Options::default() };
        let daemon = Daemon::start(&config, &opts).await.expect("daemon");
        let (cfg, l) = (config.clone(), listen.clone());
        // First boot: the daemon's start-up SET_MODE (repeated until acknowledged) reaches it.
        let (first, _) = tokio::task::spawn_blocking(move || run_broadcasting_box(&cfg, &l, 1500)).await.unwrap();
        assert!(first.ack_records >= 1, "{first:?}");
        // The reboot: a fresh box, broadcasting again.
        let (cfg, l) = (config.clone(), listen.clone());
        let (second, broadcasting) =
            tokio::task::spawn_blocking(move || run_broadcasting_box(&cfg, &l, 1500)).await.unwrap();
        assert!(second.ack_records >= 1, "the rebooted box was never commanded again: {second:?}");
        assert!(!broadcasting, "the rebooted box still broadcasts");
        assert!(second.data_records < second.samples / 2, "switched to event mode: {second:?}");
        use skind::control_socket::ControlHandler;
        let b = daemon.handler.status().boxes[0].counters;
        assert!(b.frames > 10 && b.foreign_sources == 0, "{b:?}");
        let _ = daemon.stop(Duration::from_millis(200)).await;
    });
}
