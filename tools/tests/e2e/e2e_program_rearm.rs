//! The whole daemon over real sockets: an operator stops the robot program (dashboard `stop`).
//! skind leaves it stopped (the supervisor is Faulted, `robot program not playing`) until the
//! operator decides otherwise: `recover` on the control socket re-arms the RTDE link, the program
//! is uploaded again and plays, and the supervisor recovers (`recovery = "auto"`).

use std::time::Duration;

use skind::control_socket::ControlHandler;
use skind::skin::SkinMode;
use skind_tools::sim::ursim::SimEvent;

use crate::support::daemon::{
    active_with_hand_driven_box, arm_with_hand_driven_box, poll_until, skind_starts, start_daemon, until_beating,
};

#[test]
fn recover_re_arms_a_program_an_operator_stopped() {
    let _turn = crate::support::whole_machine();
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    rt.block_on(async {
        let (daemon, mut b, ur, _config) = active_with_hand_driven_box(|_| {}).await;
        assert_eq!(skind_starts(&ur), 1);

        // The operator's stop: skind does not upload the program again on its own.
        ur.with_controller(|c| c.stop_program(4.0));
        let s = until_beating(&daemon, &mut b, "faulted", |s| s.state == "faulted").await;
        assert_eq!(s.reason.as_deref(), Some("robot program not playing"), "{s:?}");
        // Longer than the 2 s between two uploads.
        for _ in 0..125 {
            b.beat();
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        let s = daemon.handler.status();
        assert_eq!((s.state.as_str(), skind_starts(&ur)), ("faulted", 1), "an operator's stop was overridden");

        // The operator's decision.
        let reply = daemon.handler.recover().expect("recover is accepted while Faulted");
        assert!(reply.contains("uploaded again"), "{reply}");
        let s = until_beating(&daemon, &mut b, "active again after the re-arm", |s| s.state == "active").await;
        assert!(s.rtde.program_running, "{s:?}");
        assert_eq!(skind_starts(&ur), 2);
        let _ = daemon.stop(Duration::from_millis(500)).await;
        drop(ur);
    });
}

/// An operator stops the program before skind was ever Active (a box not heard yet keeps it
/// Connecting): `recover` still re-arms the link (it used to answer "nothing to recover from",
/// and only a restart brought the program back).
#[test]
fn recover_re_arms_while_still_connecting() {
    let _turn = crate::support::whole_machine();
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    rt.block_on(async {
        let (_socket, ur, config) = arm_with_hand_driven_box().await;
        let daemon = start_daemon(&config, SkinMode::Event).await;
        // No heartbeat: the box is never heard, the supervisor stays Connecting.
        poll_until("program playing", Duration::from_millis(20), || {
            let s = daemon.handler.status();
            if s.rtde.program_running { Ok(()) } else { Err(format!("{:?}", s.rtde)) }
        })
        .await;
        ur.with_controller(|c| c.stop_program(4.0));
        let s = poll_until("waiting for the program", Duration::from_millis(20), || {
            let s = daemon.handler.status();
            if s.reason.as_deref() == Some("robot program not playing") { Ok(s) } else { Err(format!("{s:?}")) }
        })
        .await;
        assert_eq!(s.state, "connecting");
        for _ in 0..125 {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        assert_eq!(skind_starts(&ur), 1, "an operator's stop was overridden");
        let reply = daemon.handler.recover().expect("recover re-arms while connecting");
        assert!(reply.contains("re-armed"), "{reply}");
        poll_until("uploaded again", Duration::from_millis(20), || {
            let s = daemon.handler.status();
            if skind_starts(&ur) == 2 && s.rtde.program_running { Ok(()) } else { Err(format!("{:?}", s.rtde)) }
        })
        .await;
        let _ = daemon.stop(Duration::from_millis(500)).await;
        drop(ur);
    });
}

/// A protective stop pauses skind's program. Once the operator cleared it and re-armed skind,
/// the first upload only stops the paused program: a controller with a paused program does not
/// start a script it is sent (UR Client Library issue #123). skind uploads again at once, not 2 s
/// later, and the arm is back under control within a second.
#[test]
fn recover_after_a_protective_stop_plays_without_waiting_out_the_upload_interval() {
    let _turn = crate::support::whole_machine();
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    rt.block_on(async {
        let (daemon, mut b, ur, _config) = active_with_hand_driven_box(|_| {}).await;
        // Past the 2 s between two uploads since the start's.
        for _ in 0..110 {
            b.beat();
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        ur.with_controller(|c| c.protective_stop("test"));
        until_beating(&daemon, &mut b, "faulted", |s| s.state == "faulted").await;
        ur.with_controller(|c| c.clear_safety());
        until_beating(&daemon, &mut b, "safety cleared", |s| s.reason.as_deref() == Some("robot program not playing"))
            .await;
        daemon.handler.recover().expect("recover is accepted");
        let s = until_beating(&daemon, &mut b, "active again", |s| s.state == "active").await;
        assert!(s.rtde.program_running, "{s:?}");
        assert_eq!(skind_starts(&ur), 2, "the first upload stopped the paused program, the second started");
        // On the controller's clock: the second upload followed the stop the first one caused
        // without waiting out the 2 s between uploads (before: 2.0 s later).
        let events = ur.events();
        let stopped = events.iter().rev().find_map(|e| match e {
            SimEvent::ProgramStopped { timestamp } => Some(*timestamp),
            _ => None,
        });
        let started = events.iter().rev().find_map(|e| match e {
            SimEvent::ProgramStarted { timestamp, skind: true } => Some(*timestamp),
            _ => None,
        });
        let gap = started.zip(stopped).map(|(a, b)| a - b);
        assert!(gap.is_some_and(|g| (0.0..1.0).contains(&g)), "stop -> start {gap:?} s: {events:?}");
        let _ = daemon.stop(Duration::from_millis(500)).await;
        drop(ur);
    });
}
