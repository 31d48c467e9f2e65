//! Shared by the daemon tests over real sockets: ur-sim on loopback, the example arm's config
//! pointed at it, a daemon on that config, and waiting for its status to reach a state.
#![allow(dead_code)]

use std::time::{Duration, Instant};

use skind::config::{Config, SkinMode, load};
use skind::runtime::daemon::{Daemon, Options};
use skind::sim::demo::loopback_config;
use skind::sim::ursim::{Flavour, SimConfig, UrSim};

/// ur-sim (e-Series) on loopback and config/tomm-right-arm.toml, changed by `edit` and then
/// pointed at it (`loopback_config` gives every box and robot port a free one of its own).
pub async fn example_arm_on_ursim(edit: impl FnOnce(&mut Config)) -> (UrSim, Config) {
    let ur = UrSim::start(SimConfig::loopback(Flavour::ESeries)).await.expect("ur-sim");
    let mut config = load(concat!(env!("CARGO_MANIFEST_DIR"), "/config/tomm-right-arm.toml")).expect("config");
    edit(&mut config);
    let config = loopback_config(&config, &ur).expect("loopback config");
    (ur, config)
}

/// The daemon on `config` in `mode` (no control socket).
pub async fn start_daemon(config: &Config, mode: SkinMode) -> Daemon {
    Daemon::start(config, &Options { mode: Some(mode), ..Options::default() }).await.expect("daemon")
}

/// Calls `check` every `every` until it returns `Ok` (at most 10 s, generous for a loaded
/// machine); `Err` says what it saw meanwhile, for the failure message.
pub async fn poll_until<R>(what: &str, every: Duration, mut check: impl FnMut() -> Result<R, String>) -> R {
    let t0 = Instant::now();
    loop {
        match check() {
            Ok(r) => return r,
            Err(seen) => assert!(t0.elapsed() < Duration::from_secs(10), "{what}: not within 10 s: {seen}"),
        }
        tokio::time::sleep(every).await;
    }
}
