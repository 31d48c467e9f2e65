//! The whole daemon against an arm that is not a perfect plant: ur-sim reports `actual_q` /
//! `actual_qd` 4 controller cycles behind the commanded motion, with 5 mrad/s of noise on the
//! velocity, as a real UR's servos and encoders do. The resolver's inner loop and the joint
//! controller feed the measured velocity back; with a perfect plant nothing here could show
//! that they stay stable. Each behaviour must hold a still arm still and react to a push without
//! a growing or lasting oscillation. Measured here (peak joint speed): untouched 0.010-0.013
//! rad/s (0 on a perfect plant, 0.005-0.008 with the noise alone), after the release 0.003-0.004;
//! 8 cycles of lag with 2 mrad/s of noise: 0.003-0.005 and 0.0015.

use std::time::{Duration, Instant};

use skin_protocol::{Event, Modality, Record};
use skind::config::{Config, load};
use skind::control_socket::{ControlHandler, StatusReport};
use skind::daemon::Daemon;
use skind::skin::SkinMode;
use skind_tools::sim::demo::loopback_config;
use skind_tools::sim::ursim::{Flavour, SimConfig, UrSim};

use crate::support::daemon::{HandBox, poll_until, start_daemon};

fn force(cell: u16, value: u16) -> Vec<Record> {
    (0..3)
        .map(|channel| Record::Event(Event { cell, modality: Modality::Force, channel, value, time_offset_us: 0 }))
        .collect()
}

async fn until(daemon: &Daemon, b: &mut HandBox, what: &str, done: impl Fn(&StatusReport) -> bool) -> StatusReport {
    poll_until(what, Duration::from_millis(20), || {
        b.beat();
        let s = daemon.handler.status();
        if done(&s) { Ok(s) } else { Err(format!("{} {:?}", s.state, s.reason)) }
    })
    .await
}

/// Heartbeats (and `records` with the first) for `d`, sampling the arm's joint speeds every
/// 5 ms: the largest |qd| over all joints.
async fn watch(b: &mut HandBox, ur: &UrSim, d: Duration, records: &[Record]) -> f64 {
    let t0 = Instant::now();
    let mut peak: f64 = 0.0;
    let mut last_beat = Instant::now() - Duration::from_secs(1);
    b.send(records);
    while t0.elapsed() < d {
        if last_beat.elapsed() >= Duration::from_millis(20) {
            b.beat();
            last_beat = Instant::now();
        }
        peak = ur.snapshot().qd.iter().fold(peak, |m, v| m.max(v.abs()));
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    peak
}

async fn arm(behaviour: &str, lag_cycles: usize, qd_noise: f64) -> (std::net::UdpSocket, UrSim, Config) {
    let mut sim = SimConfig::loopback(Flavour::ESeries);
    sim.lag_cycles = lag_cycles;
    sim.qd_noise = qd_noise;
    let ur = UrSim::start(sim).await.expect("ur-sim");
    let mut config = load(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/tomm-right-arm.toml")).expect("config");
    config = config
        .with_edits(|f| {
            f.control.behaviour = behaviour.into();
        })
        .expect("a valid edit");
    let mut config = loopback_config(&config, &ur).expect("loopback config");
    let socket = std::net::UdpSocket::bind("127.0.0.1:0").expect("box socket");
    socket.set_nonblocking(true).expect("non-blocking");
    config = config
        .with_edits(|f| {
            f.skin.boxes[0].command = Some(socket.local_addr().unwrap().to_string());
        })
        .expect("a valid edit");
    (socket, ur, config)
}

#[test]
fn every_behaviour_stays_stable_on_a_lagging_noisy_arm() {
    let _turn = crate::support::whole_machine();
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    rt.block_on(async {
        for behaviour in ["reactive", "joint-compliant", "kinesthetic"] {
            let (socket, ur, config) = arm(behaviour, 4, 0.005).await;
            let daemon = start_daemon(&config, SkinMode::Event).await;
            let mut b = HandBox::new(socket, &daemon);
            until(&daemon, &mut b, "active", |s| s.state == "active").await;
            let q_start = ur.snapshot().q;

            // Untouched: the noise must not drive the arm.
            let still = watch(&mut b, &ur, Duration::from_millis(1500), &[]).await;
            let drift = ur.snapshot().q.iter().zip(&q_start).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
            // The noise reaches the commands (peaks of about twice its 5 mrad/s), and no more.
            assert!(still < 0.025, "{behaviour}: the untouched arm moved at {still:.4} rad/s");
            assert!(drift < 0.005, "{behaviour}: the untouched arm drifted {drift:.4} rad");

            // A push on a forearm cell for 0.6 s, then the release.
            let cell = &config.skin().cells[0];
            let rest: u16 = (cell.baseline[0] * 1023.0).round() as u16;
            let pushed = watch(&mut b, &ur, Duration::from_millis(600), &force(cell.id, rest + 200)).await;
            assert!(pushed > 0.01, "{behaviour}: the push did not move the arm ({pushed:.4} rad/s)");
            watch(&mut b, &ur, Duration::from_millis(1500), &force(cell.id, rest)).await;
            // After the release has settled: no lasting oscillation.
            let settled = watch(&mut b, &ur, Duration::from_millis(1000), &[]).await;
            assert!(
                settled < 0.015 && settled < 2.0 * still + 0.004,
                "{behaviour}: still moving at {settled:.4} rad/s a while after the release (push peak {pushed:.4}, \
                 untouched {still:.4})"
            );
            let s = daemon.handler.status();
            assert_eq!(s.state, "active", "{behaviour}: {s:?}");
            eprintln!("{behaviour}: still {still:.4} rad/s, push peak {pushed:.4}, settled {settled:.4}");
            let _ = daemon.stop(Duration::from_millis(500)).await;
            drop(ur);
        }
    });
}
