//! The RTDE link against ur-sim when the robot program ends while the connection stays up: a
//! program its run watchdog ended (status 4: skind's commands stalled) is uploaded again, and
//! tried again while the upload is refused; one an operator stopped (or an e-stop ended) stays
//! stopped, across a reconnect too, until an operator re-arms the link. An arm powered off when
//! skind starts gets the program once it is powered on. When the stream stalls, the
//! reconnects never start the arm moving from the input registers' old values. And when the
//! controller goes away: the lost stream and the failed connects are counted, with the newest
//! error, for `skinctl status`.

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};

use skind::config::load;
use skind::daemon::{LinkFlags, OutputCommand, RobotLink};
use skind::rtde::RobotState;
use skind::rtde::state::{program_status, runtime_state};
use skind::runtime::doorbell::TaskBell;
use skind::runtime::rt::monotonic_ns;
use skind::runtime::slot::{SlotWriter, slot};
use skind_tools::sim::demo::loopback_config;
use skind_tools::sim::ursim::{Flavour, ProgramPhase, SimConfig, SimEvent, UrSim};

/// The control loop's part: a fresh zero command every 2 ms until `done` (at most 10 s).
async fn feed_until(cmd: &mut SlotWriter<OutputCommand>, what: &str, done: impl Fn() -> bool) {
    let t0 = Instant::now();
    while !done() {
        assert!(t0.elapsed() < Duration::from_secs(10), "{what}");
        cmd.write(OutputCommand::default(), monotonic_ns());
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
}

/// A fresh `qd` every 2 ms for `d`.
async fn feed_for(cmd: &mut SlotWriter<OutputCommand>, qd: [f64; 6], d: Duration) {
    let t0 = Instant::now();
    while t0.elapsed() < d {
        cmd.write(OutputCommand { qd, stop: false }, monotonic_ns());
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
}

/// The link against `ur`, the slot it takes its commands from, and its task.
struct Link {
    flags: Arc<LinkFlags>,
    cmd: SlotWriter<OutputCommand>,
    task: tokio::task::JoinHandle<()>,
    /// Kept while the link runs: dropped, it tells the link to end.
    shutdown: tokio::sync::watch::Sender<bool>,
}

fn start_link(ur: &UrSim) -> Link {
    start_link_via(ur, None)
}

/// [`start_link`], with the program uploaded to `script_port` instead of ur-sim's secondary port.
fn start_link_via(ur: &UrSim, script_port: Option<u16>) -> Link {
    let config = load(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/tomm-right-arm.toml")).unwrap();
    let mut config = loopback_config(&config, ur).unwrap();
    if let Some(port) = script_port {
        config = config
            .with_edits(|f| {
                f.rtde.script_port = port;
            })
            .expect("a valid edit");
    }
    let (state_w, _state_r) = slot::<RobotState>();
    let (cmd, cmd_r) = slot::<OutputCommand>();
    let flags = Arc::new(LinkFlags::default());
    let link = RobotLink {
        rtde: config.rtde().clone(),
        state: state_w,
        command: cmd_r,
        flags: flags.clone(),
        bell: Arc::new(TaskBell::new().unwrap()),
        rest_period: config.rtde().hold_exchange_period(config.runtime().rest_period_ms),
    };
    let (shutdown, shutdown_rx) = tokio::sync::watch::channel(false);
    let task = tokio::spawn(link.run(shutdown_rx));
    Link { flags, cmd, task, shutdown }
}

#[test]
fn a_program_ended_by_its_run_watchdog_is_restarted_an_operators_stop_is_not() {
    let _turn = crate::support::shared_machine();
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    rt.block_on(async {
        let ur = UrSim::start(SimConfig::loopback(Flavour::ESeries)).await.unwrap();
        let Link { flags, cmd: mut cmd_w, task, shutdown: _shutdown } = start_link(&ur);
        let started = |ur: &UrSim| {
            ur.events().iter().filter(|e| matches!(e, SimEvent::ProgramStarted { skind: true, .. })).count()
        };
        feed_until(&mut cmd_w, "the program never played", || flags.playing.load(Ordering::Relaxed)).await;
        assert_eq!(started(&ur), 1);

        // Its run watchdog ends the program (as when skind stalls for stale_after_ms): stopj,
        // status 4, STOPPED. The link uploads it again and it plays.
        // While the control loop still commands motion (its fault ramp), nothing is uploaded: the
        // new program would start the arm moving.
        ur.with_controller(|c| {
            c.phase = ProgramPhase::Stopping { a: 4.0, status: Some(program_status::STOPPED_BY_WATCHDOG) }
        });
        feed_for(&mut cmd_w, [0.05, 0.0, 0.0, 0.0, 0.0, 0.0], Duration::from_millis(500)).await;
        assert!(!flags.playing.load(Ordering::Relaxed));
        assert_eq!(
            (started(&ur), flags.program_restarts.load(Ordering::Relaxed)),
            (1, 0),
            "restarted under a moving command"
        );
        feed_until(&mut cmd_w, "the program was not restarted", || flags.playing.load(Ordering::Relaxed)).await;
        assert_eq!(started(&ur), 2);
        assert_eq!(flags.program_restarts.load(Ordering::Relaxed), 1);
        assert_eq!(flags.stream_losses.load(Ordering::Relaxed), 0, "restarted on the same connection");

        // An operator's stop (dashboard `stop`, status 3): the program stays ended.
        ur.with_controller(|c| c.stop_program(4.0));
        feed_until(&mut cmd_w, "never stopped", || !flags.playing.load(Ordering::Relaxed)).await;
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_millis(2500) {
            cmd_w.write(OutputCommand::default(), monotonic_ns());
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
        assert!(!flags.playing.load(Ordering::Relaxed), "an operator's stop was overridden");
        assert_eq!(started(&ur), 2);
        assert_eq!(flags.program_restarts.load(Ordering::Relaxed), 1);
        task.abort();
        drop(ur);
    });
}

/// The run watchdog ends skind's program while the arm moves, and during the program's long final
/// stopj an operator stops it on the pendant. The program had written its stop status as the
/// stopj began; with 4 ("stopped by the run watchdog") there, the link uploaded it again and
/// overrode the operator. It writes 6 ("stopping") until the stopj has ended, a kill leaves 6, and
/// the link leaves the program ended.
#[test]
fn an_operators_stop_during_the_programs_own_stop_is_not_overridden() {
    let _turn = crate::support::shared_machine();
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    rt.block_on(async {
        let ur = UrSim::start(SimConfig::loopback(Flavour::ESeries)).await.unwrap();
        let Link { flags, cmd: mut cmd_w, task, shutdown: _shutdown } = start_link(&ur);
        feed_until(&mut cmd_w, "the program never played", || flags.playing.load(Ordering::Relaxed)).await;
        feed_for(&mut cmd_w, [0.5, 0.0, 0.0, 0.0, 0.0, 0.0], Duration::from_millis(300)).await;
        // The run watchdog's stop, slow (1 s from 0.5 rad/s at 0.5 rad/s^2).
        ur.with_controller(|c| {
            c.phase = ProgramPhase::Stopping { a: 0.5, status: Some(program_status::STOPPED_BY_WATCHDOG) }
        });
        feed_for(&mut cmd_w, [0.0; 6], Duration::from_millis(150)).await;
        ur.with_controller(|c| c.stop_program(0.5));
        feed_until(&mut cmd_w, "never stopped", || !flags.playing.load(Ordering::Relaxed)).await;
        // Longer than the 2 s between two uploads.
        feed_for(&mut cmd_w, [0.0; 6], Duration::from_millis(2500)).await;
        let (starts, restarts) = (skind_starts(&ur), flags.program_restarts.load(Ordering::Relaxed));
        let status = ur.with_controller(|c| c.outputs.int[25]);
        task.abort();
        assert_eq!(status, program_status::STOPPING_BY_WATCHDOG, "a kill during the stopj leaves its status");
        assert_eq!((starts, restarts), (1, 0), "the operator's stop was overridden");
    });
}

#[test]
fn a_lost_stream_and_failed_connects_are_counted_with_the_newest_error() {
    let _turn = crate::support::shared_machine();
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    rt.block_on(async {
        let ur = UrSim::start(SimConfig::loopback(Flavour::ESeries)).await.unwrap();
        let Link { flags, cmd: mut cmd_w, task, shutdown: _shutdown } = start_link(&ur);
        feed_until(&mut cmd_w, "never connected", || flags.playing.load(Ordering::Relaxed)).await;
        let counts =
            |f: &LinkFlags| (f.stream_losses.load(Ordering::Relaxed), f.connect_failures.load(Ordering::Relaxed));
        assert_eq!(counts(&flags), (0, 0));
        assert_eq!(flags.last_error(), None);

        // The controller goes away: the stream is lost, then every attempt to connect fails.
        drop(ur);
        feed_until(&mut cmd_w, "no failed connect", || flags.connect_failures.load(Ordering::Relaxed) >= 1).await;
        assert!(!flags.connected.load(Ordering::Relaxed));
        assert_eq!(flags.stream_losses.load(Ordering::Relaxed), 1);
        // The newest error is the failed connect's (it came after the loss).
        let (age, message) = flags.last_error().expect("the newest error is kept");
        assert!(age < Duration::from_secs(5), "{age:?}");
        assert!(message.contains("cannot connect") && message.contains("refused"), "{message}");
        task.abort();
    });
}

/// The robot program's starts so far.
fn skind_starts(ur: &UrSim) -> usize {
    ur.events().iter().filter(|e| matches!(e, SimEvent::ProgramStarted { skind: true, .. })).count()
}

/// The controller's RTDE output stalls while connections and scripts are still accepted, with
/// the arm at 0.5 rad/s. The input registers keep their last values (mode run, 0.5 rad/s) across
/// RTDE sessions. The run watchdog stops the arm once; the control loop's command is zero from
/// then on; the link reconnects again and again (each stall ends a session after
/// `stale_after_ms`). The arm must stay still: no reconnect may start a program that replays the
/// registers' old velocity.
#[test]
fn a_stalled_stream_does_not_restart_motion_from_stale_registers() {
    let _turn = crate::support::shared_machine();
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    rt.block_on(async {
        let ur = UrSim::start(SimConfig::loopback(Flavour::ESeries)).await.unwrap();
        let Link { flags, cmd: mut cmd_w, task, shutdown: _shutdown } = start_link(&ur);
        feed_until(&mut cmd_w, "the program never played", || flags.playing.load(Ordering::Relaxed)).await;
        let moving = [0.5, 0.0, 0.0, 0.0, 0.0, 0.0];
        feed_for(&mut cmd_w, moving, Duration::from_millis(400)).await;
        assert!(ur.snapshot().qd[0] > 0.45, "moving: {:?}", ur.snapshot().qd);

        ur.set_stall(true);
        // The control loop goes on commanding until its own stale-state check faults it, then
        // its fault ramp ends at zero.
        feed_for(&mut cmd_w, moving, Duration::from_millis(100)).await;
        // The first stop: 50 ms run watchdog + 0.5/4 s stopj, with room to spare.
        feed_for(&mut cmd_w, [0.0; 6], Duration::from_millis(400)).await;
        let (starts_before, losses_before) = (skind_starts(&ur), flags.stream_losses.load(Ordering::Relaxed));
        let q0 = ur.snapshot().q[0];
        let mut max_qd = 0.0f64;
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_millis(1500) {
            cmd_w.write(OutputCommand::default(), monotonic_ns());
            max_qd = max_qd.max(ur.snapshot().qd[0].abs());
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
        let moved = (ur.snapshot().q[0] - q0).abs();
        let (uploads, losses) =
            (skind_starts(&ur) - starts_before, flags.stream_losses.load(Ordering::Relaxed) - losses_before);
        task.abort();
        assert!(losses >= 2, "the stalled stream was not lost and reconnected: {losses} losses");
        assert_eq!(
            (uploads, moved < 1e-3, max_qd < 1e-3),
            (0, true, true),
            "stalled stream, zero command: the arm moved {moved:.3} rad (peak {max_qd:.2} rad/s) across {uploads} \
             program uploads and {losses} stream losses"
        );
    });
}

/// An operator stops the program (dashboard `stop`); then the RTDE connection drops once (a
/// network blip). The reconnect must not override the operator: the program stays ended, not
/// uploaded again, not playing.
#[test]
fn an_operators_stop_survives_a_reconnect() {
    let _turn = crate::support::shared_machine();
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    rt.block_on(async {
        let ur = UrSim::start(SimConfig::loopback(Flavour::ESeries)).await.unwrap();
        let Link { flags, cmd: mut cmd_w, task, shutdown: _shutdown } = start_link(&ur);
        feed_until(&mut cmd_w, "the program never played", || flags.playing.load(Ordering::Relaxed)).await;
        ur.with_controller(|c| c.stop_program(4.0));
        feed_until(&mut cmd_w, "never stopped", || !flags.playing.load(Ordering::Relaxed)).await;
        feed_for(&mut cmd_w, [0.0; 6], Duration::from_millis(500)).await;
        assert_eq!(skind_starts(&ur), 1);

        ur.disconnect_all();
        feed_until(&mut cmd_w, "never reconnected", || flags.stream_losses.load(Ordering::Relaxed) >= 1).await;
        feed_until(&mut cmd_w, "never reconnected", || flags.connected.load(Ordering::Relaxed)).await;
        // Longer than the 2 s between two uploads.
        feed_for(&mut cmd_w, [0.0; 6], Duration::from_millis(2500)).await;
        let (starts, playing) = (skind_starts(&ur), ur.snapshot().runtime_state == runtime_state::PLAYING);
        let losses = flags.stream_losses.load(Ordering::Relaxed);
        task.abort();
        assert_eq!((starts, playing, losses), (1, false, 1), "an operator's stop was overridden by a reconnect");
    });
}

/// During a network blip skind's program ends and an operator plays a pendant `.urp`. After the
/// reconnect the runtime state says PLAYING, but the program echoes none of this session's
/// counters: the link must not take it for skind's (nor upload over it), and must say so.
#[test]
fn a_pendant_program_played_during_a_blip_is_not_taken_for_skinds() {
    let _turn = crate::support::shared_machine();
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    rt.block_on(async {
        let ur = UrSim::start(SimConfig::loopback(Flavour::ESeries)).await.unwrap();
        let Link { flags, cmd: mut cmd_w, task, shutdown: _shutdown } = start_link(&ur);
        feed_until(&mut cmd_w, "the program never played", || flags.playing.load(Ordering::Relaxed)).await;
        assert!(!flags.foreign_program.load(Ordering::Relaxed));

        ur.disconnect_all();
        ur.with_controller(|c| {
            c.program = None;
            c.phase = ProgramPhase::None;
            c.runtime_state = runtime_state::STOPPED;
            c.play_pendant("/programs/pick.urp").unwrap();
        });
        feed_until(&mut cmd_w, "never reconnected", || flags.stream_losses.load(Ordering::Relaxed) >= 1).await;
        feed_until(&mut cmd_w, "never reconnected", || flags.connected.load(Ordering::Relaxed)).await;
        let t0 = Instant::now();
        let mut playing_seen = false;
        while t0.elapsed() < Duration::from_millis(2500) {
            cmd_w.write(OutputCommand::default(), monotonic_ns());
            playing_seen |= flags.playing.load(Ordering::Relaxed);
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
        let (foreign, starts, phase) =
            (flags.foreign_program.load(Ordering::Relaxed), skind_starts(&ur), ur.with_controller(|c| c.phase.clone()));
        task.abort();
        assert!(!playing_seen, "the pendant program was taken for skind's");
        assert_eq!((foreign, starts, phase), (true, 1, ProgramPhase::Pendant));
    });
}

/// Hands the scripts that arrive on `listener` on to ur-sim's secondary interface at `to`:
/// `count` of them, then it drops the listener (its port refuses connections from then on).
async fn forward_scripts(listener: TcpListener, to: SocketAddr, count: Option<usize>) {
    let mut forwarded = 0;
    while count.is_none_or(|c| forwarded < c) {
        let (mut upload, _) = listener.accept().await.unwrap();
        let mut script = Vec::new();
        upload.read_to_end(&mut script).await.unwrap();
        let mut secondary = TcpStream::connect(to).await.unwrap();
        secondary.write_all(&script).await.unwrap();
        secondary.shutdown().await.unwrap();
        forwarded += 1;
    }
}

/// An emergency stop ends the program (its status register still says 2, not 4: not skind's
/// cause); the operator releases it and powers the arm on; the RTDE connection then drops once (a
/// network blip). Nothing is uploaded on its own (an operator must decide), and ur-sim's `play`
/// cannot restart the ended script (as on a real UR). The operator's re-arm (`skinctl recover`
/// sets [`LinkFlags::rearm`]) uploads it, and it plays.
#[test]
fn an_operators_rearm_uploads_the_program_after_an_estop_and_a_reconnect() {
    let _turn = crate::support::shared_machine();
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    rt.block_on(async {
        let ur = UrSim::start(SimConfig::loopback(Flavour::ESeries)).await.unwrap();
        let Link { flags, cmd: mut cmd_w, task, shutdown: _shutdown } = start_link(&ur);
        feed_until(&mut cmd_w, "the program never played", || flags.playing.load(Ordering::Relaxed)).await;
        ur.emergency_stop();
        feed_until(&mut cmd_w, "never stopped", || !flags.playing.load(Ordering::Relaxed)).await;
        ur.clear_safety();
        ur.power_on();
        let played = ur.with_controller(|c| c.play());
        feed_for(&mut cmd_w, [0.0; 6], Duration::from_millis(300)).await;
        ur.disconnect_all();
        feed_until(&mut cmd_w, "never lost", || flags.stream_losses.load(Ordering::Relaxed) >= 1).await;
        feed_until(&mut cmd_w, "never reconnected", || flags.connected.load(Ordering::Relaxed)).await;
        // Longer than the 2 s between two uploads.
        feed_for(&mut cmd_w, [0.0; 6], Duration::from_millis(2500)).await;
        assert_eq!(
            (played, skind_starts(&ur), flags.playing.load(Ordering::Relaxed)),
            (false, 1, false),
            "(play restarted the script, program starts, playing) before the re-arm: no upload without an operator"
        );

        flags.rearm.store(true, Ordering::Relaxed);
        feed_until(&mut cmd_w, "the re-armed program never played", || flags.playing.load(Ordering::Relaxed)).await;
        let (starts, losses) = (skind_starts(&ur), flags.stream_losses.load(Ordering::Relaxed));
        let taken = !flags.rearm.load(Ordering::Relaxed);
        task.abort();
        assert_eq!((starts, losses, taken), (2, 1, true), "(program starts, stream losses, re-arm taken)");
    });
}

/// skind starts while the arm is still powered off. Nothing is uploaded while the controller
/// would reject it; once the operator powers the arm on and releases the brakes, the program is
/// uploaded and plays, on the same connection.
#[test]
fn an_arm_powered_on_after_skind_started_gets_the_program() {
    let _turn = crate::support::shared_machine();
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    rt.block_on(async {
        let ur = UrSim::start(SimConfig::loopback(Flavour::ESeries)).await.unwrap();
        ur.with_controller(|c| c.robot_mode = skind::rtde::state::robot_mode::POWER_OFF);
        let Link { flags, cmd: mut cmd_w, task, shutdown: _shutdown } = start_link(&ur);
        feed_until(&mut cmd_w, "never connected", || flags.states.load(Ordering::Relaxed) > 10).await;
        feed_for(&mut cmd_w, [0.0; 6], Duration::from_millis(500)).await;
        let rejected = |ur: &UrSim| ur.events().iter().filter(|e| matches!(e, SimEvent::ScriptRejected { .. })).count();
        assert_eq!(
            (rejected(&ur), skind_starts(&ur), flags.playing.load(Ordering::Relaxed)),
            (0, 0, false),
            "(rejected uploads, program starts, playing) while the arm is powered off"
        );

        ur.power_on();
        feed_until(&mut cmd_w, "the program never played after power-on", || flags.playing.load(Ordering::Relaxed))
            .await;
        let (starts, losses) = (skind_starts(&ur), flags.stream_losses.load(Ordering::Relaxed));
        task.abort();
        assert_eq!((rejected(&ur), starts, losses), (0, 1, 0), "(rejected uploads, program starts, stream losses)");
    });
}

/// The run watchdog ends the program (status 4) and the secondary port refuses the restart
/// upload. The failure is counted and the upload tried again every 2 s (the connection stays up);
/// once the port takes scripts again, the next try goes through and the program plays.
#[test]
fn a_refused_restart_upload_is_retried() {
    let _turn = crate::support::shared_machine();
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    rt.block_on(async {
        let ur = UrSim::start(SimConfig::loopback(Flavour::ESeries)).await.unwrap();
        let secondary = ur.secondary_addr().unwrap();
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let port = listener.local_addr().unwrap().port();
        // The first upload goes through; then the port refuses.
        let first = tokio::spawn(forward_scripts(listener, secondary, Some(1)));
        let Link { flags, cmd: mut cmd_w, task, shutdown: _shutdown } = start_link_via(&ur, Some(port));
        feed_until(&mut cmd_w, "the program never played", || flags.playing.load(Ordering::Relaxed)).await;
        first.await.unwrap();
        ur.with_controller(|c| {
            c.phase = ProgramPhase::Stopping { a: 4.0, status: Some(program_status::STOPPED_BY_WATCHDOG) }
        });
        feed_until(&mut cmd_w, "never stopped", || !flags.playing.load(Ordering::Relaxed)).await;
        // Two refused tries, 2 s apart.
        feed_until(&mut cmd_w, "the refused upload was not tried again", || {
            flags.upload_failures.load(Ordering::Relaxed) >= 2
        })
        .await;
        assert_eq!((skind_starts(&ur), flags.playing.load(Ordering::Relaxed)), (1, false));
        let (_, message) = flags.last_error().expect("the failed upload is the newest error");
        assert!(message.contains("cannot connect") && message.contains("refused"), "{message}");

        let listener = TcpListener::bind(("127.0.0.1", port)).await.unwrap();
        tokio::spawn(forward_scripts(listener, secondary, None));
        feed_until(&mut cmd_w, "the program was not restarted", || flags.playing.load(Ordering::Relaxed)).await;
        let counts = (
            skind_starts(&ur),
            flags.upload_failures.load(Ordering::Relaxed),
            flags.program_restarts.load(Ordering::Relaxed),
            flags.stream_losses.load(Ordering::Relaxed),
        );
        task.abort();
        if counts.3 == 0 {
            assert_eq!(counts, (2, 2, 3, 0), "(program starts, failed uploads, restart tries, stream losses)");
        } else {
            // A loaded machine stalled the stream (a new session forgets the restart it owed and
            // uploads as a session's first decision): the program still played again.
            eprintln!("the RTDE stream was lost {} time(s); restart tries not compared", counts.3);
            assert!(counts.0 == 2 && counts.1 >= 2, "(program starts, failed uploads): {counts:?}");
        }
    });
}

/// A controller that does not compile skind's program answers it with a runtime exception on the
/// primary interface: the link counts the failed upload, keeps the controller's words as its
/// newest error (`skinctl status`) and tries again; the next upload plays.
#[test]
fn a_program_the_controller_does_not_compile_is_a_failed_upload_with_its_reason() {
    let _turn = crate::support::shared_machine();
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    rt.block_on(async {
        let ur = UrSim::start(SimConfig::loopback(Flavour::ESeries)).await.unwrap();
        ur.with_controller(|c| {
            c.reject_next_script = Some(skind_tools::sim::ursim::ScriptException {
                line: 31,
                column: 3,
                text: "compile_error_name_not_found:speedj".into(),
            })
        });
        let Link { flags, cmd: mut cmd_w, task, shutdown: _shutdown } = start_link(&ur);
        feed_until(&mut cmd_w, "the failed upload was not counted", || {
            flags.upload_failures.load(Ordering::Relaxed) >= 1
        })
        .await;
        let (_, error) = flags.last_error().expect("the rejection is the newest error");
        assert!(error.contains("rejected the robot program at line 31, column 3"), "{error}");
        assert!(error.contains("compile_error_name_not_found:speedj"), "{error}");
        assert!(!flags.playing.load(Ordering::Relaxed));
        // The next try (2 s later) compiles and plays.
        feed_until(&mut cmd_w, "the program never played", || flags.playing.load(Ordering::Relaxed)).await;
        task.abort();
    });
}

/// skind starts while a pendant program plays, and the controller rejects skind's first script
/// (a runtime exception; the pendant program goes on). The upload did not go through: the retry
/// still replaces the pendant program, instead of taking it for foreign and leaving it.
#[test]
fn a_rejected_first_upload_still_replaces_the_program_that_plays() {
    let _turn = crate::support::shared_machine();
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    rt.block_on(async {
        let ur = UrSim::start(SimConfig::loopback(Flavour::ESeries)).await.unwrap();
        ur.with_controller(|c| {
            c.play_pendant("pick.urp").unwrap();
            c.reject_next_script =
                Some(skind_tools::sim::ursim::ScriptException { line: 1, column: 1, text: "compile_error".into() });
        });
        let Link { flags, cmd: mut cmd_w, task, shutdown: _shutdown } = start_link(&ur);
        feed_until(&mut cmd_w, "the rejection was not counted", || flags.upload_failures.load(Ordering::Relaxed) >= 1)
            .await;
        feed_until(&mut cmd_w, "skind's program never replaced the pendant's", || {
            flags.playing.load(Ordering::Relaxed)
        })
        .await;
        assert!(!flags.foreign_program.load(Ordering::Relaxed));
        task.abort();
    });
}
