//! The control socket: a Unix socket, line-delimited JSON requests and replies
//! (docs/control-socket.md).
//!
//! - [`proto`]: the messages, shared by the daemon and skinctl;
//! - [`server`]: the tokio task, generic over the daemon's [`ControlHandler`]; [`limits`]: how
//!   many connections it serves (some reserved for the operator) and their deadlines;
//! - [`finite`]: the one message for NaN and infinities, which JSON cannot carry;
//! - [`params`]: [`Params`] and [`ParamsSlot`], which hands a whole set of thresholds and gains to
//!   the control thread at a tick boundary without tearing; [`baselines`]: the same for per-cell
//!   baselines ([`BaselineSlot`]);
//! - [`noise`]: [`SharedNoise`], the noise collection between the ingress tasks and the socket;
//! - [`client`]: a small blocking client (skinctl, tests);
//! - [`writeback`]: writes values into the config file, preserving its comments.
//!
//! Daemon wiring, in short:
//! ```ignore
//! let slot = Arc::new(ParamsSlot::new(Params { thresholds: cfg.thresholds(), gains: cfg.gains() }));
//! let mut reader = ParamsReader::new(slot.clone());        // moved into the control thread
//! // each tick, first thing: if let Some(p) = reader.poll() { core.set_params(p) }
//! //                         if baseline_reader.poll() { core.set_baselines(baseline_reader.table()) }
//! let path = socket_path(cfg.runtime(), std::env::var("RUNTIME_DIRECTORY").ok().as_deref())?;
//! tokio::spawn(serve(bind(&path)?, Arc::new(MyHandler { slot, .. })));
//! ```

pub mod baselines;
pub mod client;
pub mod finite;
pub mod limits;
#[cfg(any(test, feature = "test-support"))]
pub mod mock;
pub mod noise;
pub mod params;
pub mod proto;
pub mod server;
pub mod writeback;

pub use baselines::{BaselineReader, BaselineSlot};
pub use client::{Client, ClientError};
pub use limits::{
    ConnectionLimits, Deadline, Expiry, IDLE_TIMEOUT, MAX_CONNECTIONS, REQUEST_TIMEOUT, RESERVED_CONNECTIONS,
    RESERVED_TIMEOUT, Slot,
};
pub use noise::SharedNoise;
pub use params::{PARAM_KEYS, Params, ParamsReader, ParamsSlot};
pub use proto::{
    BoxSetupStatus, BoxStatus, CellBaseline, FaultCount, LastFault, LastRtdeError, MAX_BASELINES_PER_REQUEST,
    MAX_REQUEST_BYTES, Percentiles, RecordingStatus, Reply, Request, RequestCounters, RestStatus, RtdeStatus,
    StatusReport, ThreadCpu,
};
pub use server::{ControlHandler, Dispatcher, bind, serve, serve_with, socket_path};
