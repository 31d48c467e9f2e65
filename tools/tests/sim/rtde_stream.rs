//! 10 s of streaming at 500 Hz with no lost package, and the dashboard over TCP.

use crate::common;

use std::time::Duration;

use common::*;
use skind::rtde::{CommandMode, RtdeSession, VelocityCommand};
use skind_tools::ursim::Flavour;
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::TcpStream;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ten_seconds_at_500_hz_without_a_lost_package() {
    let s = sim(Flavour::ESeries).await;
    let mut c = RtdeSession::connect(&session_config(&s, 500.0)).await.unwrap();
    let first = c.next_state().await.unwrap();
    let mut prev = first.timestamp;
    let n: i32 = 5000; // 10 s of controller time
    for k in 1..=n {
        let st = c.next_state().await.unwrap();
        // Exactly one controller step per package: none lost, none repeated.
        let step = st.timestamp - prev;
        assert!((step - 0.002).abs() < 1e-9, "package {k}: step {step} s");
        prev = st.timestamp;
        c.send(&VelocityCommand { qd: [0.0; 6], acceleration: 1.0, counter: k, mode: CommandMode::Run }).await.unwrap();
    }
    assert!((prev - first.timestamp - 10.0).abs() < 1e-6);
    assert_eq!(c.reader.received(), n as u64 + 1);
    assert_eq!(c.reader.ignored(), 0);
    // The simulator dropped nothing either.
    let overflows = s.with_controller(|ctl| ctl.conns.values().map(|c| c.overflows).sum::<u64>());
    assert_eq!(overflows, 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dashboard_answers_like_ur() {
    let s = sim(Flavour::Cb3).await;
    let d = TcpStream::connect(s.dashboard_addr().unwrap()).await.unwrap();
    let (r, mut w) = d.into_split();
    let mut lines = BufReader::new(r).lines();
    let next = async |lines: &mut tokio::io::Lines<BufReader<tokio::net::tcp::OwnedReadHalf>>| {
        tokio::time::timeout(Duration::from_secs(5), lines.next_line()).await.unwrap().unwrap().unwrap()
    };
    assert_eq!(next(&mut lines).await, "Connected: Universal Robots Dashboard Server");
    for (cmd, want) in [
        ("robotmode", "Robotmode: RUNNING"),
        ("safetystatus", "Safetystatus: NORMAL"),
        ("programState", "STOPPED <unnamed>"),
        ("get robot model", "UR5"),
        ("PolyscopeVersion", "URSoftware 3.15.7.0 (ur-sim)"),
        ("is in remote control", "true"),
        ("power off", "Powering off"),
        ("robotmode", "Robotmode: POWER_OFF"),
        ("power on", "Powering on"),
        ("brake release", "Brake releasing"),
        ("robotmode", "Robotmode: RUNNING"),
        ("quit", "Disconnected"),
    ] {
        w.write_all(format!("{cmd}\n").as_bytes()).await.unwrap();
        assert_eq!(next(&mut lines).await, want, "{cmd}");
    }
}
