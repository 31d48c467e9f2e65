//! The skin interface-box simulator (`skin-sim`): simulated interface boxes for the cells of a
//! config's cell table, driven by a scenario of physical stimuli, speaking protocol/SPEC.md.
//!
//! - [`sensor`]: the cell's sensor model (curves, resolutions, noise, drift);
//! - [`scenario`]: scenario files (q script, objects, fields, faults, phases);
//! - [`geometry`]: spheres and capsules, penetration and normal-ray distance;
//! - [`sim`]: the sans-IO core [`SkinSim`] (`step(t_ns, q, out)`, `handle_command`);
//! - [`zoh`]: a zero-order-hold decoder of the box stream (tests, plots, demos);
//! - [`transport`] and [`runner`]: UDP and AF_PACKET sockets, real-time pacing, virtual-time figures;
//! - [`rtde_q`]: live joint positions from a UR controller (read-only RTDE observer).
//!
//! See docs/skin-sim.md.

pub mod geometry;
pub mod outbox;
pub mod rng;
pub mod rtde_q;
pub mod runner;
pub mod scenario;
pub mod sensor;
pub mod sim;
pub mod transport;
pub mod zoh;

pub use outbox::Outbox;
pub use scenario::{CellFault, FaultKind, Scenario, ScenarioError};
pub use sensor::SensorModel;
pub use sim::{
    CellSettings, CellTruth, CommandError, EVERY_BOX, LinkFaults, ScenarioClock, SimError, SimOptions, SimStats,
    SkinSim,
};
