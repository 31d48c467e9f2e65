//! The RTDE link against ur-sim while the control loop rests: the program holds (mode Hold), the
//! link exchanges twice per rest period (not 500 times a second), neither of the program's
//! watchdogs fires, and the control loop's ring ends the rest with the new command (mode Run)
//! sent at once.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use skind::config::{Config, load};
use skind::daemon::{LinkFlags, OutputCommand, RobotLink};
use skind::rtde::{CommandMode, RobotState};
use skind::runtime::doorbell::TaskBell;
use skind::runtime::rt::monotonic_ns;
use skind::runtime::slot::{SlotReader, SlotWriter, slot};
use skind_tools::sim::demo::loopback_config;
use skind_tools::sim::ursim::{Flavour, SimConfig, SimEvent, UrSim};

/// A link against `ur` with the example config's rest settings, and the control loop's ends of
/// its hand-overs: (link, state reader, command writer, flags, bell, config).
fn link_for(
    ur: &UrSim,
) -> (RobotLink, SlotReader<RobotState>, SlotWriter<OutputCommand>, Arc<LinkFlags>, Arc<TaskBell>, Config) {
    let config = load(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/tomm-right-arm.toml")).unwrap();
    let config = loopback_config(&config, ur).unwrap();
    let (state_w, state_r) = slot::<RobotState>();
    let (cmd_w, cmd_r) = slot::<OutputCommand>();
    let flags = Arc::new(LinkFlags::default());
    let bell = Arc::new(TaskBell::new().unwrap());
    let link = RobotLink {
        rtde: config.rtde().clone(),
        state: state_w,
        command: cmd_r,
        flags: flags.clone(),
        bell: bell.clone(),
        rest_period: config.rtde().hold_exchange_period(config.runtime().rest_period_ms),
    };
    (link, state_r, cmd_w, flags, bell, config)
}

#[test]
fn a_resting_link_exchanges_at_the_rest_period_and_a_ring_sends_at_once() {
    let _turn = crate::support::shared_machine();
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    rt.block_on(async {
        let ur = UrSim::start(SimConfig::loopback(Flavour::ESeries)).await.unwrap();
        let (link, mut state_r, mut cmd_w, flags, bell, config) = link_for(&ur);
        assert_eq!(link.rest_period, Duration::from_millis(100), "half of the example's 200 ms rest period");
        let (_shutdown_tx, shutdown_rx) = tokio::sync::watch::channel(false);
        let task = tokio::spawn(link.run(shutdown_rx));

        // The control loop's part: a fresh zero command every 2 ms until the program plays.
        let t0 = Instant::now();
        while !flags.playing.load(Ordering::Relaxed) {
            assert!(t0.elapsed() < Duration::from_secs(10), "the robot program never played");
            cmd_w.write(OutputCommand::default(), monotonic_ns());
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
        // Rest for 2 s, refreshing the (zero) command only every 200 ms as a resting loop does.
        flags.resting.store(true, Ordering::Relaxed);
        tokio::time::sleep(Duration::from_millis(100)).await; // the current per-package wait ends
        let (states0, commands0, rest0) = (
            flags.states.load(Ordering::Relaxed),
            flags.commands.load(Ordering::Relaxed),
            flags.rest_exchanges.load(Ordering::Relaxed),
        );
        for _ in 0..10 {
            cmd_w.write(OutputCommand::default(), monotonic_ns());
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
        let states = flags.states.load(Ordering::Relaxed) - states0;
        let commands = flags.commands.load(Ordering::Relaxed) - commands0;
        let rest = flags.rest_exchanges.load(Ordering::Relaxed) - rest0;
        // 2 s at one exchange per 100 ms is 20; per package it would be 1000.
        assert!((10..=30).contains(&commands), "{commands} commands in 2 s of rest");
        assert!((10..=30).contains(&states) && rest >= 10, "{states} states, {rest} rest exchanges");
        let age_ms = state_r.read().map(|s| s.age_ns(monotonic_ns()) as f64 * 1e-6).unwrap();
        assert!(age_ms < 200.0, "the newest state is {age_ms} ms old while resting");
        let mode_register = config.rtde().input_register_base as usize + 1;
        let (mode, playing) = ur.with_controller(|c| (c.inputs.int[mode_register], c.program.is_some()));
        assert_eq!((mode, playing), (CommandMode::Hold.register(), true), "the program holds while the loop rests");
        assert!(
            !ur.events().iter().any(|e| matches!(e, SimEvent::WatchdogStop { .. } | SimEvent::RunWatchdogStop { .. })),
            "a watchdog of the program fired while resting: {:?}",
            ur.events()
        );

        // The rest ends: a new command and a ring, 70 ms after a batch (more than stale_after_ms,
        // less than the exchange period). The link sends on the ring (a prompt send), not only
        // with its next batch.
        let batches = flags.rest_exchanges.load(Ordering::Relaxed);
        while flags.rest_exchanges.load(Ordering::Relaxed) == batches {
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
        tokio::time::sleep(Duration::from_millis(70)).await;
        let qd = [0.01, 0.0, 0.0, 0.0, 0.0, -0.01];
        let prompt0 = flags.prompt_sends.load(Ordering::Relaxed);
        cmd_w.write(OutputCommand { qd, stop: false }, monotonic_ns());
        flags.resting.store(false, Ordering::Relaxed);
        let rung = monotonic_ns();
        bell.ring();
        let deadline = Instant::now() + Duration::from_secs(5);
        loop {
            let hit = ur.with_controller(|c| c.received_log.iter().any(|(t, q)| *t >= rung && *q == qd));
            if hit && flags.prompt_sends.load(Ordering::Relaxed) > prompt0 {
                break;
            }
            assert!(Instant::now() < deadline, "the new command never reached ur-sim on the ring");
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
        assert_eq!(ur.with_controller(|c| c.inputs.int[mode_register]), CommandMode::Run.register());
        // The ring came up to a rest period after the last batch, longer than stale_after_ms:
        // that is not a stall, the link kept its session.
        assert_eq!(flags.stream_losses.load(Ordering::Relaxed), 0, "the link reconnected on the ring");
        task.abort();
        drop(ur);
    });
}

/// The control loop may enter its rest just after the link sent a per-package command (mode Run)
/// and before the link looks at the rest flag again. The link's first resting act must be a Hold
/// command: otherwise the program runs on in mode Run with a counter that no longer moves until
/// the first batch, 100 ms later, and its 50 ms run watchdog ends it (seen once in a 20-minute
/// soak run). Here the rest flag is set right after a send, many times over.
#[test]
fn entering_a_rest_right_after_a_send_holds_the_program_at_once() {
    let _turn = crate::support::shared_machine();
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build().unwrap();
    let ur = rt.block_on(UrSim::start(SimConfig::loopback(Flavour::ESeries))).unwrap();
    let (link, _state_r, mut cmd_w, flags, bell, _config) = link_for(&ur);
    let (_shutdown_tx, shutdown_rx) = tokio::sync::watch::channel(false);
    let task = rt.spawn(link.run(shutdown_rx));
    let t0 = Instant::now();
    while !flags.playing.load(Ordering::Relaxed) {
        assert!(t0.elapsed() < Duration::from_secs(10), "the robot program never played");
        cmd_w.write(OutputCommand::default(), monotonic_ns());
        std::thread::sleep(Duration::from_millis(2));
    }
    let run_watchdog = |ur: &UrSim| ur.events().iter().any(|e| matches!(e, SimEvent::RunWatchdogStop { .. }));
    for round in 0..30 {
        // Awake: per-package Run commands.
        flags.resting.store(false, Ordering::Relaxed);
        bell.ring();
        for _ in 0..10 {
            cmd_w.write(OutputCommand::default(), monotonic_ns());
            std::thread::sleep(Duration::from_millis(2));
        }
        // Rest, the moment the link has sent a command.
        let sent = flags.commands.load(Ordering::Relaxed);
        while flags.commands.load(Ordering::Relaxed) == sent {
            std::hint::spin_loop();
        }
        flags.resting.store(true, Ordering::Relaxed);
        // Longer than the run watchdog (50 ms), shorter than the exchange period (100 ms).
        std::thread::sleep(Duration::from_millis(75));
        assert!(!run_watchdog(&ur), "round {round}: the run watchdog ended the program after a rest began");
    }
    task.abort();
    drop(rt);
}
