//! The RTDE link counts what went wrong with the connection and keeps the newest error, for
//! `skinctl status`: a stream the controller closed, then the attempts to connect again to a
//! controller that is gone.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use skind::config::load;
use skind::rtde::RobotState;
use skind::runtime::daemon::{LinkFlags, OutputCommand, RobotLink};
use skind::runtime::doorbell::TaskBell;
use skind::runtime::rt::monotonic_ns;
use skind::runtime::slot::slot;
use skind::sim::demo::loopback_config;
use skind::sim::ursim::{Flavour, SimConfig, UrSim};

#[test]
fn a_lost_stream_and_failed_connects_are_counted_with_the_newest_error() {
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    rt.block_on(async {
        let ur = UrSim::start(SimConfig::loopback(Flavour::ESeries)).await.unwrap();
        let config = load(concat!(env!("CARGO_MANIFEST_DIR"), "/config/tomm-right-arm.toml")).unwrap();
        let config = loopback_config(&config, &ur).unwrap();
        let (state_w, _state_r) = slot::<RobotState>();
        let (mut cmd_w, cmd_r) = slot::<OutputCommand>();
        let flags = Arc::new(LinkFlags::default());
        let link = RobotLink {
            rtde: config.rtde.clone(),
            state: state_w,
            command: cmd_r,
            flags: flags.clone(),
            bell: Arc::new(TaskBell::new().unwrap()),
            rest_period: config.rtde.hold_exchange_period(config.runtime.rest_period_ms),
        };
        let (_shutdown_tx, shutdown_rx) = tokio::sync::watch::channel(false);
        let task = tokio::spawn(link.run(shutdown_rx));
        // Fresh zero commands every 2 ms (the control loop's part) until `done`, at most 10 s.
        let feed_until =
            async |cmd: &mut skind::runtime::slot::SlotWriter<OutputCommand>, what: &str, done: &dyn Fn() -> bool| {
                let t0 = Instant::now();
                while !done() {
                    assert!(t0.elapsed() < Duration::from_secs(10), "{what}");
                    cmd.write(OutputCommand::default(), monotonic_ns());
                    tokio::time::sleep(Duration::from_millis(2)).await;
                }
            };
        feed_until(&mut cmd_w, "never connected", &|| flags.playing.load(Ordering::Relaxed)).await;
        let counts =
            |f: &LinkFlags| (f.stream_losses.load(Ordering::Relaxed), f.connect_failures.load(Ordering::Relaxed));
        assert_eq!(counts(&flags), (0, 0));
        assert_eq!(flags.last_error(), None);

        // The controller goes away: the stream is lost, then every attempt to connect fails.
        drop(ur);
        feed_until(&mut cmd_w, "the loss was not seen", &|| flags.stream_losses.load(Ordering::Relaxed) == 1).await;
        assert!(!flags.connected.load(Ordering::Relaxed));
        feed_until(&mut cmd_w, "no failed connect", &|| flags.connect_failures.load(Ordering::Relaxed) >= 1).await;
        assert_eq!(flags.stream_losses.load(Ordering::Relaxed), 1);
        // The newest error is the failed connect's (it came after the loss).
        let (age, message) = flags.last_error().expect("the newest error is kept");
        assert!(age < Duration::from_secs(5), "{age:?}");
        assert!(message.contains("cannot connect") && message.contains("refused"), "{message}");
        task.abort();
    });
}
