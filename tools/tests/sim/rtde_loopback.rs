//! Our client against ur-sim over loopback: handshakes, speedj motion, watchdog, stopj, faults,
//! reconnect. Assertions use the controller timestamps and counts carried in the packets.

use crate::common;

use std::time::Duration;

use common::*;
use skind::rtde::program::{ProgramParams, render_program, upload_program};
use skind::rtde::state::{program_status, runtime_state, safety_mode};
use skind::rtde::{
    Backoff, CommandMode, ProtocolVersion, RegisterLayout, RobotState, RtdeError, RtdeSession, VelocityCommand,
    connect_with_backoff,
};
use skind_tools::ursim::{Flavour, SimConfig, SimEvent, UrSim};

fn steps(states: &[RobotState]) -> Vec<f64> {
    states.windows(2).map(|w| w[1].timestamp - w[0].timestamp).collect()
}

async fn collect(c: &mut RtdeSession, n: usize) -> Vec<RobotState> {
    let mut v = Vec::with_capacity(n);
    for _ in 0..n {
        v.push(c.next_state().await.unwrap());
    }
    v
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn handshakes_v1_v2_cb3_eseries() {
    // e-Series, v2, 500 Hz.
    let s = sim(Flavour::ESeries).await;
    let mut c = RtdeSession::connect(&session_config(&s, 500.0)).await.unwrap();
    assert_eq!(c.info.protocol, ProtocolVersion::V2);
    assert_eq!((c.info.controller.major, c.info.controller.minor), (5, 11));
    assert_eq!(c.info.frequency, 500.0);
    assert_eq!(c.info.output_recipe_id, Some(1));
    assert_eq!(c.info.input_recipe_id, 1);
    let st = collect(&mut c, 20).await;
    assert!(st[0].timestamp >= 40.0);
    assert!(steps(&st).iter().all(|d| (d - 0.002).abs() < 1e-9), "{:?}", steps(&st));
    assert_eq!(st[0].robot_mode, 7);
    assert_eq!(st[0].safety_mode, safety_mode::NORMAL);
    assert_eq!(st[0].runtime_state, runtime_state::STOPPED);
    assert_eq!(st[0].speed_scaling, 1.0);
    assert_eq!(st[0].actual_q, [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]);

    // CB3: 500 asked, 125 used.
    let s = sim(Flavour::Cb3).await;
    let mut c = RtdeSession::connect(&session_config(&s, 500.0)).await.unwrap();
    assert_eq!(c.info.controller.major, 3);
    assert_eq!(c.info.frequency, 125.0);
    let st = collect(&mut c, 10).await;
    assert!(steps(&st).iter().all(|d| (d - 0.008).abs() < 1e-9));
    // A lower configured rate wins: 50 Hz on a CB3 = every 2nd cycle (floor(125/50)).
    // The old session holds the input registers until the controller sees it close (IN_USE
    // meanwhile): reconnect through the backoff helper, as the daemon does.
    drop(c);
    let mut b = Backoff::new(Duration::from_millis(20), Duration::from_millis(200));
    let mut c = connect_with_backoff(&session_config(&s, 50.0), &mut b, Some(50), |_, _| {}).await.unwrap();
    assert_eq!(c.info.frequency, 50.0);
    let st = collect(&mut c, 5).await;
    assert!(steps(&st).iter().all(|d| (d - 0.016).abs() < 1e-9));

    // An old controller that only speaks v1: fall back, stream at 125 Hz.
    let mut cfg = SimConfig::loopback(Flavour::ESeries);
    cfg.max_protocol = 1;
    let s = UrSim::start(cfg).await.unwrap();
    let mut c = RtdeSession::connect(&session_config(&s, 500.0)).await.unwrap();
    assert_eq!(c.info.protocol, ProtocolVersion::V1);
    assert_eq!(c.info.output_recipe_id, None);
    assert_eq!(c.info.frequency, 125.0);
    let st = collect(&mut c, 5).await;
    assert!(steps(&st).iter().all(|d| (d - 0.008).abs() < 1e-9));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn in_use_across_clients_then_released() {
    let s = sim(Flavour::ESeries).await;
    let first = RtdeSession::connect(&session_config(&s, 500.0)).await.unwrap();
    let e = RtdeSession::connect(&session_config(&s, 500.0)).await.unwrap_err();
    assert!(matches!(&e, RtdeError::InUse { names } if names.len() == 9), "{e:?}");
    assert!(e.to_string().contains("fieldbus"));
    // Several clients may read at once: a different register base is fine.
    let mut other = session_config(&s, 125.0);
    other.layout = RegisterLayout::new(34, 34).unwrap();
    let mut c2 = RtdeSession::connect(&other).await.unwrap();
    c2.next_state().await.unwrap();
    drop(first);
    let mut b = Backoff::new(Duration::from_millis(50), Duration::from_millis(200));
    let mut c = connect_with_backoff(&session_config(&s, 500.0), &mut b, Some(40), |_, _| {}).await.unwrap();
    c.next_state().await.unwrap();
}

/// The run watchdog used by the tests: 5 Hz = 200 ms, so a scheduling hiccup of the loaded test
/// VM (the simulator catches up late cycles in a burst) does not fire it while the client streams.
const WATCHDOG_HZ: f64 = 5.0;
/// The hold watchdog (`rtde_set_watchdog`): 1 Hz.
const HOLD_WATCHDOG_HZ: f64 = 1.0;

fn program_params() -> ProgramParams {
    ProgramParams {
        layout: RegisterLayout::new(24, 24).unwrap(),
        watchdog_hz: WATCHDOG_HZ,
        hold_watchdog_hz: HOLD_WATCHDOG_HZ,
        stop_deceleration: 10.0,
    }
}

/// Connects, sends a first command, uploads the program and waits for PLAYING while commanding
/// zero velocity.
async fn start_program(s: &UrSim) -> (RtdeSession, i32) {
    let mut c = RtdeSession::connect(&session_config(s, 500.0)).await.unwrap();
    let mut counter = 1;
    let zero = VelocityCommand { qd: [0.0; 6], acceleration: 2.0, counter, mode: CommandMode::Run };
    c.send(&zero).await.unwrap();
    let params = program_params();
    let script = render_program(&params).unwrap();
    upload_program("127.0.0.1", s.secondary_addr().unwrap().port(), &script, Duration::from_secs(5)).await.unwrap();
    loop {
        let st = c.next_state().await.unwrap();
        counter += 1;
        c.send(&VelocityCommand { counter, ..zero }).await.unwrap();
        if st.is_playing() && st.program_status == program_status::RUNNING {
            return (c, counter);
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn speedj_motion_speed_scaling_and_watchdog_stop() {
    let s = sim(Flavour::ESeries).await;
    let (mut c, mut counter) = start_program(&s).await;
    let dt = 0.002;
    let a = 2.0;
    let target = [0.5, -0.3, 0.0, 0.0, 0.0, 0.2];
    let mut states = Vec::new();
    // 0.6 s of controller time: 0.5 rad/s at 2 rad/s^2 takes 0.25 s.
    while states.len() < 300 {
        let st = c.next_state().await.unwrap();
        counter += 1;
        c.send(&VelocityCommand { qd: target, acceleration: a, counter, mode: CommandMode::Run }).await.unwrap();
        states.push(st);
    }
    for w in states.windows(2) {
        assert!(((w[1].timestamp - w[0].timestamp) - dt).abs() < 1e-9);
        for j in 0..6 {
            let dqd = w[1].actual_qd[j] - w[0].actual_qd[j];
            assert!(dqd.abs() <= a * dt + 1e-12, "joint {j}: |dqd| {dqd} > a dt");
            // q integrates qd (explicit Euler on the new velocity).
            let dq = w[1].actual_q[j] - w[0].actual_q[j];
            assert!((dq - w[1].actual_qd[j] * dt).abs() < 1e-12, "joint {j}");
        }
    }
    let last = states.last().unwrap();
    for (j, (v, t)) in last.actual_qd.iter().zip(target).enumerate() {
        assert!((v - t).abs() < 1e-12, "joint {j}: {v}");
    }
    // The program echoes the counters it applies: never ahead of what was sent.
    assert!(last.program_counter > 0 && last.program_counter <= counter);

    // Speed scaling 0.5: speedj runs at half speed.
    s.set_speed_scaling(0.5);
    let mut st = last.to_owned();
    for _ in 0..200 {
        st = c.next_state().await.unwrap();
        counter += 1;
        c.send(&VelocityCommand { qd: target, acceleration: a, counter, mode: CommandMode::Run }).await.unwrap();
    }
    assert_eq!(st.speed_scaling, 0.5);
    assert!((st.actual_qd[0] - 0.25).abs() < 1e-12 && (st.actual_qd[1] + 0.15).abs() < 1e-12);

    // Go quiet: the run watchdog (1/f = 200 ms) stops the program within 1/f plus one cycle.
    let mut after = Vec::new();
    loop {
        let st = c.next_state().await.unwrap();
        after.push(st);
        if st.runtime_state == runtime_state::STOPPED {
            break;
        }
        assert!(after.len() < 5000, "never stopped");
    }
    let ev = s.events();
    let (fired, last_update) = ev
        .iter()
        .find_map(|e| match e {
            SimEvent::RunWatchdogStop { timestamp, last_change } => Some((*timestamp, *last_change)),
            _ => None,
        })
        .expect("run watchdog fired");
    assert!(!ev.iter().any(|e| matches!(e, SimEvent::WatchdogStop { .. })), "the hold watchdog is slower");
    let quiet = fired - last_update;
    let period = 1.0 / WATCHDOG_HZ;
    assert!(quiet > period - 1e-9 && quiet <= period + dt + 1e-9, "watchdog after {quiet} s");
    let rest = ev.iter().find_map(|e| match e {
        SimEvent::ArmAtRest { timestamp } => Some(*timestamp),
        _ => None,
    });
    // 0.25 rad/s at 10 rad/s^2: 25 ms of deceleration.
    let rest = rest.expect("arm at rest");
    assert!(rest - fired <= 0.025 + dt + 1e-9, "decelerated in {} s", rest - fired);
    // The client saw it too: the program's own stopj (still PLAYING) while decelerating, then
    // STOPPED at rest, with the run watchdog's status.
    assert!(
        after
            .iter()
            .any(|s| s.runtime_state == runtime_state::PLAYING && s.actual_qd[0] > 0.0 && s.actual_qd[0] < 0.25)
    );
    let end = after.last().unwrap();
    assert_eq!(end.actual_qd, [0.0; 6]);
    assert_eq!(end.program_status, program_status::STOPPED_BY_WATCHDOG);
    let more = c.next_state().await.unwrap();
    assert_eq!(more.actual_q, end.actual_q);
}

/// Mode hold: the program brings the arm to rest and ignores qd; writes far apart (every 300 ms,
/// longer than the run watchdog's 200 ms) keep it running; Run moves the arm again at once; and
/// without writes the hold watchdog (1 s) ends the program.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hold_mode_holds_still_on_sparse_writes_and_its_watchdog_ends_it() {
    let s = sim(Flavour::ESeries).await;
    let (mut c, mut counter) = start_program(&s).await;
    let dt = 0.002;
    let run = |counter| VelocityCommand { qd: [0.3; 6], acceleration: 4.0, counter, mode: CommandMode::Run };
    for _ in 0..100 {
        c.next_state().await.unwrap();
        counter += 1;
        c.send(&run(counter)).await.unwrap();
    }
    // Hold, with a nonzero qd in the registers (ignored): one write every 150 cycles, 2 s.
    let mut held = Vec::new();
    for i in 0..1000 {
        let st = c.next_state().await.unwrap();
        if i % 150 == 0 {
            counter += 1;
            c.send(&VelocityCommand { mode: CommandMode::Hold, ..run(counter) }).await.unwrap();
        }
        held.push(st);
    }
    assert!(held.iter().all(|st| st.is_playing() && st.program_status == program_status::RUNNING));
    // 0.3 rad/s at 4 rad/s^2: at rest after 75 ms (plus the package in flight).
    for st in &held[50..] {
        assert_eq!(st.actual_qd, [0.0; 6], "held still at t = {}", st.timestamp);
    }
    let q_held = held.last().unwrap().actual_q;
    assert!(held[50..].iter().all(|st| st.actual_q == q_held));
    // Run again: the arm accelerates at once.
    let mut moved = None;
    for i in 0..100 {
        let st = c.next_state().await.unwrap();
        counter += 1;
        c.send(&run(counter)).await.unwrap();
        if st.actual_qd[0] > 0.0 {
            moved = Some(i);
            break;
        }
    }
    assert!(moved.is_some_and(|i| i <= 3), "moved after {moved:?} packages");
    // Hold once more, then go quiet: the hold watchdog (1 s) ends the program; the run watchdog
    // does not apply while holding.
    counter += 1;
    c.send(&VelocityCommand { mode: CommandMode::Hold, ..run(counter) }).await.unwrap();
    loop {
        let st = c.next_state().await.unwrap();
        if st.runtime_state == runtime_state::STOPPED {
            break;
        }
    }
    let ev = s.events();
    assert!(!ev.iter().any(|e| matches!(e, SimEvent::RunWatchdogStop { .. })), "{ev:?}");
    let (fired, last_update) = ev
        .iter()
        .find_map(|e| match e {
            SimEvent::WatchdogStop { timestamp, last_update } => Some((*timestamp, *last_update)),
            _ => None,
        })
        .expect("hold watchdog fired");
    let quiet = fired - last_update;
    assert!(quiet > 1.0 / HOLD_WATCHDOG_HZ - 1e-9 && quiet <= 1.0 / HOLD_WATCHDOG_HZ + dt + 1e-9, "after {quiet} s");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stop_mode_runs_stopj_and_ends_the_program() {
    let s = sim(Flavour::ESeries).await;
    let (mut c, mut counter) = start_program(&s).await;
    for _ in 0..100 {
        c.next_state().await.unwrap();
        counter += 1;
        c.send(&VelocityCommand { qd: [0.4; 6], acceleration: 4.0, counter, mode: CommandMode::Run }).await.unwrap();
    }
    let st = loop {
        let st = c.next_state().await.unwrap();
        counter += 1;
        c.send(&VelocityCommand { qd: [0.4; 6], acceleration: 4.0, counter, mode: CommandMode::Stop }).await.unwrap();
        if st.runtime_state == runtime_state::STOPPED {
            break st;
        }
    };
    assert_eq!(st.program_status, program_status::STOPPED);
    assert_eq!(st.actual_qd, [0.0; 6]);
    let ev = s.events();
    assert!(ev.iter().any(|e| matches!(e, SimEvent::ProgramStopj { .. })));
    assert!(!ev.iter().any(|e| matches!(e, SimEvent::WatchdogStop { .. })));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn protective_stop_and_estop_are_reported() {
    let s = sim(Flavour::ESeries).await;
    let (mut c, mut counter) = start_program(&s).await;
    s.protective_stop();
    let st = loop {
        let st = c.next_state().await.unwrap();
        counter += 1;
        c.send(&VelocityCommand { qd: [0.1; 6], acceleration: 4.0, counter, mode: CommandMode::Run }).await.unwrap();
        if st.safety_mode == safety_mode::PROTECTIVE_STOP {
            break st;
        }
    };
    assert_eq!(st.runtime_state, runtime_state::PAUSED);
    assert!(!st.safety_ok());
    assert_eq!(st.safety_status_bits & skind::rtde::state::safety_bits::PROTECTIVE_STOPPED, 1 << 2);
    s.emergency_stop();
    let st = loop {
        let st = c.next_state().await.unwrap();
        if st.safety_mode == safety_mode::ROBOT_EMERGENCY_STOP {
            break st;
        }
    };
    assert_eq!(st.robot_mode, skind::rtde::state::robot_mode::POWER_OFF);
    assert_eq!(st.runtime_state, runtime_state::STOPPED);
    // A program cannot start while powered off: wait_playing names the reason.
    let params = program_params();
    upload_program(
        "127.0.0.1",
        s.secondary_addr().unwrap().port(),
        &render_program(&params).unwrap(),
        Duration::from_secs(5),
    )
    .await
    .unwrap();
    let e = c.wait_playing(Duration::from_millis(300)).await.unwrap_err();
    assert!(e.to_string().contains("safety_mode 7"), "{e}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stall_disconnect_and_restart() {
    let s = sim(Flavour::ESeries).await;
    let port = s.rtde_addr().port();
    let mut cfg = session_config(&s, 500.0);
    cfg.stale_after = Duration::from_millis(1000);
    let mut c = RtdeSession::connect(&cfg).await.unwrap();
    c.next_state().await.unwrap();
    // Stall: no data package within stale_after.
    s.set_stall(true);
    let e = loop {
        match c.next_state().await {
            Ok(_) => continue,
            Err(e) => break e,
        }
    };
    assert!(matches!(e, RtdeError::Stalled { after } if after == Duration::from_millis(1000)), "{e:?}");
    s.set_stall(false);
    drop(c);
    let mut b = Backoff::new(Duration::from_millis(20), Duration::from_millis(200));
    let mut c = connect_with_backoff(&cfg, &mut b, Some(50), |_, _| {}).await.unwrap();
    c.next_state().await.unwrap();
    // Disconnect by the controller.
    s.disconnect_all();
    let e = loop {
        match c.next_state().await {
            Ok(_) => continue,
            Err(e) => break e,
        }
    };
    assert!(matches!(e, RtdeError::Closed | RtdeError::Io(_)), "{e:?}");
    // Restart: the simulator goes away and comes back on the same port; the helper redoes the
    // whole handshake and data flows again (timestamps restart from 40 s).
    let t_before = c.next_state().await.err().map(|_| ());
    assert!(t_before.is_some());
    s.shutdown().await;
    let restart = tokio::spawn(async move {
        tokio::time::sleep(Duration::from_millis(400)).await;
        let mut sc = SimConfig::loopback(Flavour::ESeries);
        sc.rtde_addr = format!("127.0.0.1:{port}").parse().unwrap();
        UrSim::start(sc).await.unwrap()
    });
    let mut retries = 0;
    let mut b = Backoff::new(Duration::from_millis(50), Duration::from_millis(400));
    let mut c = connect_with_backoff(&cfg, &mut b, Some(100), |e, _| {
        assert!(e.is_retryable());
        retries += 1;
    })
    .await
    .unwrap();
    let sim2 = restart.await.unwrap();
    assert!(retries >= 1);
    let st = c.next_state().await.unwrap();
    assert!(st.timestamp >= 40.0 && st.timestamp < 40.0 + 30.0);
    drop(sim2);
}

/// A script the controller does not compile is answered on the primary interface with a
/// RUNTIME_EXCEPTION; the upload reports it, with the line, instead of "uploaded". The secondary
/// interface sends no robot messages (UR: "only robot state and the Version messages"): an upload
/// there learns nothing.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_script_the_controller_does_not_compile_fails_the_upload_with_its_line() {
    let s = sim(Flavour::ESeries).await;
    let primary = s.primary_addr().unwrap().port();
    let broken = "def skind_program():\n  in_base = twenty-four\nend\n";
    let e = upload_program("127.0.0.1", primary, broken, Duration::from_secs(5)).await.unwrap_err();
    assert!(matches!(e, RtdeError::ScriptRejected { line: 1, .. }), "{e:?}");
    assert!(e.to_string().contains("rejected the robot program at line 1"), "{e}");
    assert!(e.to_string().contains("a parameter is missing"), "{e}");
    let secondary = s.secondary_addr().unwrap().port();
    upload_program("127.0.0.1", secondary, broken, Duration::from_secs(5)).await.unwrap();
    // The rendered program compiles: the primary answers nothing but its greeting.
    upload_program("127.0.0.1", primary, &render_program(&program_params()).unwrap(), Duration::from_secs(5))
        .await
        .unwrap();
    assert!(s.events().iter().any(|e| matches!(e, SimEvent::ProgramStarted { skind: true, .. })));
}

/// UR's script manual: a client reads what the controller sends (at least 79 bytes) before it
/// closes a connection it sent a script on, or the controller may discard the script. A
/// controller that greets 50 ms after the connect must see its greeting read: the connection is
/// not closed before it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_upload_listens_to_the_controller_before_it_closes() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let l = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let port = l.local_addr().unwrap().port();
    let controller = tokio::spawn(async move {
        let (mut s, _) = l.accept().await.unwrap();
        let accepted = std::time::Instant::now();
        tokio::time::sleep(Duration::from_millis(50)).await;
        let greeting = skind::rtde::secondary::encode_version(0, 5, 11, 0, 0);
        // With one robot-state package the greeting is over the manual's 79 bytes.
        let mut bytes = greeting.clone();
        bytes.extend_from_slice(&[0, 0, 0, 64, 16]);
        bytes.resize(greeting.len() + 64, 0);
        assert!(bytes.len() >= skind::rtde::secondary::MIN_READ_BEFORE_CLOSE);
        s.write_all(&bytes).await.unwrap();
        let greeted = accepted.elapsed();
        let mut script = Vec::new();
        s.read_to_end(&mut script).await.unwrap();
        (greeted, accepted.elapsed(), String::from_utf8(script).unwrap())
    });
    let script = render_program(&program_params()).unwrap();
    upload_program("127.0.0.1", port, &script, Duration::from_secs(5)).await.unwrap();
    let (greeted, closed, got) = controller.await.unwrap();
    assert_eq!(got, script, "the whole script arrived");
    assert!(closed > greeted, "closed {closed:?} after the connect, before the greeting at {greeted:?}");
}
