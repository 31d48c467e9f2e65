//! RTDE: codec, async client, the robot program.
//!
//! - [`types`]: wire types, values and the controller's variable name -> type table.
//! - [`wire`]: framing ([`PackageBuffer`]) and every package body, both directions, v1 and v2.
//! - [`recipe`]: generic pack/unpack of a recipe.
//! - [`state`]: the daemon's typed view ([`RobotState`], [`VelocityCommand`]) and the register
//!   layout shared with the robot program.
//! - [`client`]: the tokio session, stall detection, reconnect with backoff.
//! - [`program`]: `skind.urscript`, rendering and upload over the primary interface.
//! - [`secondary`]: what the controller's primary / secondary interfaces say about an uploaded
//!   script.
//! - [`ownership`]: whose program plays, told by the echo of skind's command counter.
//! - [`link_policy`]: the robot link's policy (handshake, upload, ownership, restarts, rest,
//!   reconnect waits), a sans-IO state machine fed observations and their time.
//!
//! Everything that parses bytes returns typed errors ([`CodecError`], [`RtdeError`]); nothing
//! panics on untrusted input.

pub mod client;
pub mod error;
pub mod link_policy;
pub mod ownership;
pub mod params;
pub mod program;
pub mod recipe;
pub mod secondary;
pub mod state;
pub mod types;
pub mod wire;

pub use client::{
    Backoff, CommandWriter, RtdeSession, SessionConfig, SessionInfo, StateBuffer, StateReader, connect_with_backoff,
};
pub use error::{CodecError, RtdeError};
pub use link_policy::{
    Action, LinkEvent, LinkPolicy, LinkPolicyConfig, Newest, OutputCommand, RobotLinkState, UploadEnd,
};
pub use ownership::{ProgramOwner, ProgramOwnership};
pub use params::{E_SERIES_CONTROLLER_HZ, RtdeParams, SLOWEST_CONTROLLER_HZ};
pub use program::{ProgramParams, render_program, upload_program};
pub use state::{CommandMode, RegisterLayout, RobotState, VelocityCommand};
pub use wire::{ClientMsg, ControllerVersion, PackageBuffer, ProtocolVersion, ServerMsg};
