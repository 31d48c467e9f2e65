//! Shared by the end-to-end tests: [`closed_loop`] (a simulated speedj arm and a one-point skin
//! contact, for the behaviour tests), [`daemon`] (ur-sim on loopback, the example arm pointed at
//! it, a daemon on it, hand-driven boxes), and the machine's turns.
//!
//! Every test of this binary runs in one process, side by side, and every test takes a turn of
//! the machine for its length. A test that runs a daemon (in-process or the skind binary) takes
//! it whole ([`whole_machine`]): nothing else of this binary runs meanwhile. The daemons'
//! control threads all run on the config's core at SCHED_FIFO (where permitted), so two of them
//! delay each other into overrun faults, and the figures these tests check (a response compared
//! between modes, a 100 ms stop bound, a push that must reach the daemon within the seconds it
//! plays, the process's link threads) are the daemon's alone. The others share it
//! ([`shared_machine`]): the robot link against ur-sim, the closed-loop behaviour tests and the
//! replays on virtual time. Nothing here changes process-wide state: each test's simulators and
//! daemon have ports of their own (ephemeral ones), the link thread's fault injection is keyed
//! by its robot's port, and log capture is per thread.

#![allow(dead_code)]

pub mod closed_loop;
pub mod daemon;

use std::sync::{PoisonError, RwLock, RwLockReadGuard, RwLockWriteGuard};

static MACHINE: RwLock<()> = RwLock::new(());

/// A turn beside other tests; held for the test's length.
pub struct SharedTurn(RwLockReadGuard<'static, ()>);

/// A turn with no other test of this binary running; held for the test's length.
pub struct WholeTurn(RwLockWriteGuard<'static, ()>);

pub fn shared_machine() -> SharedTurn {
    SharedTurn(MACHINE.read().unwrap_or_else(PoisonError::into_inner))
}

pub fn whole_machine() -> WholeTurn {
    WholeTurn(MACHINE.write().unwrap_or_else(PoisonError::into_inner))
}

/// The `skind` binary of this build (the target directory's profile folder, beside the one this
/// test binary is in). skind-tools cannot name another package's binary, so the daemon's package
/// must have been built first: `cargo build -p skind` (`cargo test --workspace` builds it).
pub fn skind_binary() -> std::path::PathBuf {
    let exe = std::env::current_exe().expect("the test binary's path");
    let profile = exe.parent().and_then(|deps| deps.parent()).expect("target/<profile>/deps/");
    let skind = profile.join("skind");
    assert!(skind.exists(), "{} missing: build the daemon first (cargo build -p skind)", skind.display());
    skind
}
