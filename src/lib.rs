//! skind: reactive and compliant control of a robot arm covered with tactile skin.
//!
//! Layers, each importing only those below it (docs/runtime.md "Layout"):
//!
//! 1. `model` (kinematics, dynamics) and the `skin-protocol` crate;
//! 2. the sans-IO core: `skin` (cells, Alg. 1), `control` (torque core, behaviours),
//!    `pipeline` (frame acceptance, skin state, supervisor, the tick), `calibration`, `replay`;
//! 3. IO: `rtde` (UR codec, client, the robot link's policy) and `runtime` (sockets, queues,
//!    slots, the real-time thread, systemd);
//! 4. `config`, the only module that knows TOML: it validates a file and builds the parameters
//!    of the layers below;
//! 5. the daemon: `control_socket` (the operator's socket) and `daemon` (the wiring of boxes,
//!    control thread and robot link), used by the `skind` binary.
//!
//! See ../README.md and docs/.

pub mod calibration;
pub mod config;
pub mod control;
pub mod control_socket;
pub mod daemon;
pub mod model;
pub mod pipeline;
pub mod replay;
pub mod rtde;
pub mod runtime;
pub mod skin;
