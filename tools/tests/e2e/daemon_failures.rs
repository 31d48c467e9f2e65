//! The daemon's run ends with a failure that names what ended on its own: a box's ingress task
//! or the RTDE link thread (the faults injected through skind's `test-support` feature).

use std::sync::atomic::Ordering;
use std::time::Duration;

use skind::daemon::link_thread::PANIC_WHEN_CONNECTED_TO_PORT;
use skind::daemon::{Daemon, Ended, Options, serve};
use skind::skin::SkinMode;
use skind_tools::sim::demo::loopback_config;
use skind_tools::sim::ursim::{Flavour, SimConfig, UrSim};

/// An ingress task or the RTDE link thread that ends on its own (a panic) ends the run with
/// a failure that names it, and the link's flags no longer say connected and playing.
#[test]
fn a_dead_link_thread_or_ingress_task_ends_the_run_with_a_failure() {
    let _turn = crate::support::whole_machine();
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    rt.block_on(async {
        let ur = UrSim::start(SimConfig::loopback(Flavour::ESeries)).await.expect("ur-sim");
        let config =
            skind::config::load(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/tomm-right-arm.toml")).expect("config");
        let config = loopback_config(&config, &ur).expect("loopback config");
        let opts = Options { mode: Some(SkinMode::Data), ..Options::default() };
        let serve_until_it_ends = |daemon: Daemon| async {
            tokio::time::timeout(Duration::from_secs(10), serve(daemon, std::future::pending()))
                .await
                .expect("the run did not end within 10 s")
                .expect("run")
        };

        // An ingress task ends (aborted here; a panic ends it the same way).
        let daemon = Daemon::start(&config, &opts).await.expect("daemon");
        let last = daemon.shared.boxes.len() - 1;
        let id = daemon.shared.boxes[last].id;
        daemon.abort_ingress(last);
        let summary = serve_until_it_ends(daemon).await;
        assert_eq!(summary.ended, Some(Ended::Ingress(id)));
        let why = summary.failure().expect("a failure");
        assert!(why.contains(&format!("skin ingress task for box {id} ended")), "{why}");

        // The link thread panics once its link is connected.
        PANIC_WHEN_CONNECTED_TO_PORT.store(u32::from(config.rtde().port), Ordering::Relaxed);
        let daemon = Daemon::start(&config, &opts).await.expect("daemon");
        let flags = daemon.shared.link.clone();
        let summary = serve_until_it_ends(daemon).await;
        assert_eq!(PANIC_WHEN_CONNECTED_TO_PORT.load(Ordering::Relaxed), 0, "the link connected and panicked");
        assert_eq!(summary.ended, Some(Ended::LinkThread));
        assert!(!summary.control_thread_ended);
        let why = summary.failure().expect("a failure");
        assert!(why.contains("RTDE link thread ended"), "{why}");
        assert!(!flags.connected.load(Ordering::Relaxed), "a dead link is not connected");
        assert!(!flags.playing.load(Ordering::Relaxed));
        drop(ur);
    });
}
