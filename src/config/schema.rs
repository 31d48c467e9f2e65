//! The TOML schema of one arm's configuration file, as `serde` sees it.
//!
//! Every table rejects unknown keys; value checks that serde cannot express (ranges, uniqueness,
//! unit quaternions) live in [`super::validate`]. Field names follow the first paper where it
//! names them (`f_c_th` is F_c,th of Alg. 1, `alpha_c` is alpha_c, ...).
//!
//! Where a table or a value is one of the core's parameter types as it stands (the skin mode,
//! Alg. 1's thresholds and gains, the transport, the recovery), the schema holds that type and
//! spells it for serde with a remote definition (`*Def`); the other tables are the schema's own
//! and [`super::Config`] builds the core's types from them.

use serde::{Deserialize, Serialize};

use crate::pipeline::Recovery;
use crate::rtde::RtdeParams;
#[cfg(doc)]
use crate::rtde::{E_SERIES_CONTROLLER_HZ, SLOWEST_CONTROLLER_HZ};
use crate::runtime::params::RuntimeParams;
#[cfg(doc)]
use crate::skin::MAX_EVENT_DELTA_PROXIMITY;
use crate::skin::{Gains, InterfaceBox, SkinMode, Thresholds, Transport};

/// The whole file.
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ConfigFile {
    pub robot: RobotSection,
    pub skin: SkinSection,
    #[serde(with = "ThresholdsDef")]
    pub thresholds: Thresholds,
    #[serde(with = "GainsDef")]
    pub gains: Gains,
    #[serde(default)]
    pub rtde: RtdeSection,
    #[serde(default)]
    pub runtime: RuntimeSection,
    #[serde(default)]
    pub control: ControlSection,
}

/// `[robot]`: a built-in model or an explicit DH table.
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RobotSection {
    /// `"ur5"`, `"ur5e"` or `"custom"` (then `joint` must hold 6 entries).
    pub model: String,
    /// Explicit joints for `model = "custom"`, or per-joint overrides are not supported: a custom
    /// robot lists all six.
    #[serde(default, rename = "joint", skip_serializing_if = "Vec::is_empty")]
    pub joints: Vec<JointEntry>,
}

/// One `[[robot.joint]]` row: standard DH parameters, the link's rigid-body data and limits.
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct JointEntry {
    /// DH a [m].
    pub a: f64,
    /// DH d [m].
    pub d: f64,
    /// DH alpha [rad].
    pub alpha: f64,
    /// Constant offset added to q before the DH rotation [rad].
    #[serde(default)]
    pub theta_offset: f64,
    /// Link mass [kg].
    pub mass: f64,
    /// Centre of mass in the link's DH frame [m].
    pub com: [f64; 3],
    /// Inertia about the centre of mass, axes of the DH frame: [ixx, iyy, izz, ixy, ixz, iyz] [kg m^2].
    pub inertia: [f64; 6],
    /// Position limits [rad].
    pub q_min: f64,
    pub q_max: f64,
    /// Velocity limit [rad/s].
    pub qd_max: f64,
    /// Torque limit [N m].
    pub tau_max: f64,
}

/// `[skin] mode`: [`SkinMode`] as the file spells it.
#[derive(Deserialize, Serialize)]
#[serde(remote = "SkinMode", rename_all = "lowercase")]
pub enum SkinModeDef {
    Data,
    Event,
}

/// `[skin]`: interface boxes and the cell calibration table.
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SkinSection {
    /// Mode the daemon commands the boxes into at start (`--mode` overrides it).
    #[serde(default, with = "SkinModeDef")]
    pub mode: SkinMode,
    /// Cell sample rate [Hz]: data mode's rate, and the rate at which an event-mode cell
    /// evaluates its thresholds. Commanded to every box (SET_RATE), so a whole number.
    #[serde(default = "default_sample_rate")]
    pub sample_rate_hz: f64,
    /// Event mode: a cell sends a force channel when it moved by more than this many counts
    /// (1/1024 of full scale) since the value it last sent (SET_THRESHOLD).
    #[serde(default = "default_event_delta_force")]
    pub event_delta_force: u16,
    /// Event mode: the same for the proximity channel [counts of 1/65536], at most
    /// [`MAX_EVENT_DELTA_PROXIMITY`].
    #[serde(default = "default_event_delta_proximity")]
    pub event_delta_proximity: u16,
    /// Cell table file, relative to this file. Exclusive with inline `[[skin.cell]]` rows.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cells_file: Option<String>,
    #[serde(default, rename = "box")]
    pub boxes: Vec<BoxEntry>,
    #[serde(default, rename = "cell", skip_serializing_if = "Vec::is_empty")]
    pub cells: Vec<CellEntry>,
}

fn default_sample_rate() -> f64 {
    250.0
}

/// How often a box sends a heartbeat (a STATUS record) in every mode [ms] (protocol/SPEC.md 3.2).
/// `[runtime] heartbeat_timeout_ms` must cover at least two of them.
pub const BOX_HEARTBEAT_PERIOD_MS: u64 = skin_protocol::HEARTBEAT_PERIOD_MS;

fn default_event_delta_force() -> u16 {
    5
}

fn default_event_delta_proximity() -> u16 {
    96
}

/// `transport` of a `[[skin.box]]`: [`Transport`] as the file spells it.
#[derive(Deserialize, Serialize)]
#[serde(remote = "Transport", rename_all = "lowercase")]
pub enum TransportDef {
    Udp,
    Ethernet,
}

/// One `[[skin.box]]`: an interface box.
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BoxEntry {
    /// Interface-box id as carried in every frame header (SPEC.md).
    pub id: u16,
    #[serde(default, with = "TransportDef")]
    pub transport: Transport,
    /// UDP: local address the ingress binds, `IP:PORT`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub listen: Option<String>,
    /// UDP: the only source IP accepted from this box. Ethernet: the box's MAC `aa:bb:cc:dd:ee:ff`.
    pub source: String,
    /// UDP: the box's command address `IP:PORT` (PC -> box COMMAND frames).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub command: Option<String>,
    /// Ethernet: the network interface to bind (`eth1`, `lo`); UDP: optional SO_BINDTODEVICE.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub interface: Option<String>,
    /// Socket receive buffer [bytes].
    #[serde(default = "default_recv_buffer")]
    pub recv_buffer: usize,
}

fn default_recv_buffer() -> usize {
    4 << 20
}

impl From<&BoxEntry> for InterfaceBox {
    fn from(b: &BoxEntry) -> Self {
        Self {
            id: b.id,
            transport: b.transport,
            listen: b.listen.clone(),
            source: b.source.clone(),
            command: b.command.clone(),
            interface: b.interface.clone(),
            recv_buffer: b.recv_buffer,
        }
    }
}

/// One row of the cell calibration table (`[[cell]]` in a cells file, `[[skin.cell]]` inline).
///
/// Pose representation: `translation` [m] and `rotation` as a unit quaternion `[w, x, y, z]`,
/// together ^iT_k: the cell frame i expressed in the DH frame of link k. The cell's z axis is its
/// outward surface normal.
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CellEntry {
    /// 14-bit cell id (1..=0x3FFE; 0x3FFF means "all cells" on the wire).
    pub id: u16,
    /// Link (= last active joint) k, 1..=6.
    pub link: u8,
    pub translation: [f64; 3],
    pub rotation: [f64; 4],
    /// Interface box this cell reports through; defaults to the first box.
    #[serde(default, rename = "box", skip_serializing_if = "Option::is_none")]
    pub box_id: Option<u16>,
    /// Per-channel baseline [force1, force2, force3, proximity] in normalised units (raw / full scale).
    #[serde(default)]
    pub baseline: [f64; 4],
    /// Per-channel scale applied after the baseline is removed.
    #[serde(default = "unit_scale")]
    pub scale: [f64; 4],
}

fn unit_scale() -> [f64; 4] {
    [1.0; 4]
}

/// A separate cells file: just `[[cell]]` rows.
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CellsFile {
    #[serde(rename = "cell")]
    pub cells: Vec<CellEntry>,
}

/// `[thresholds]`: the noise-cancelling and event thresholds of the first paper ([`Thresholds`]).
#[derive(Deserialize, Serialize)]
#[serde(remote = "Thresholds", deny_unknown_fields)]
pub struct ThresholdsDef {
    /// F_c,th of Alg. 1 (normalised force).
    pub f_c_th: f64,
    /// F_p,th of Alg. 1 (normalised proximity).
    pub f_p_th: f64,
    /// F_z,th of Alg. 1 [N].
    pub f_z_th: f64,
    /// F_z,e,th of Alg. 5: smallest change of F_z,i that updates tau [N].
    pub f_z_e_th: f64,
    /// q_e,th of Alg. 6: smallest joint change that counts as a joint event [rad].
    pub q_e_th: f64,
}

/// `[gains]`: alpha_c and alpha_p of Alg. 1 (normalised units -> N) ([`Gains`]).
#[derive(Deserialize, Serialize)]
#[serde(remote = "Gains", deny_unknown_fields)]
pub struct GainsDef {
    pub alpha_c: f64,
    pub alpha_p: f64,
}

/// `[rtde]`: the UR controller.
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct RtdeSection {
    /// The robot controller's IP address or host name. Required: it has no default (empty here,
    /// which the validation refuses).
    pub host: String,
    pub port: u16,
    /// Where the robot program is uploaded: the primary interface (30001, default), which
    /// answers a script that does not compile with a runtime exception, or the secondary
    /// (30002), which takes scripts the same way but reports nothing.
    pub script_port: u16,
    pub dashboard_port: u16,
    /// Requested output frequency [Hz]; the controller's own maximum caps it.
    pub frequency: f64,
    /// First input register used for commands (24..=47 are free for RTDE clients).
    pub input_register_base: u8,
    /// First output register the robot program reports through.
    pub output_register_base: u8,
    pub connect_timeout_ms: u64,
    /// No data package for this long = stream lost; also the robot program's run watchdog (no
    /// new command for this long while running: the program stops). At least two package periods
    /// of `min(frequency, controller rate)`: 125 Hz ([`SLOWEST_CONTROLLER_HZ`]) for a CB3 `"ur5"`
    /// and for `"custom"`, 500 Hz ([`E_SERIES_CONTROLLER_HZ`]) for an e-Series `"ur5e"`.
    pub stale_after_ms: u64,
    /// The robot program's hold watchdog: while skind's control loop rests the program holds
    /// the arm still and only this watchdog applies, so skind writes a few times a second
    /// (docs/robot-program.md). At least `stale_after_ms` [ms].
    pub hold_watchdog_ms: u64,
    /// speedj acceleration [rad/s^2].
    pub acceleration: f64,
}

impl Default for RtdeSection {
    /// [`RtdeParams`]'s defaults.
    fn default() -> Self {
        let p = RtdeParams::default();
        Self {
            host: p.host,
            port: p.port,
            script_port: p.script_port,
            dashboard_port: p.dashboard_port,
            frequency: p.frequency,
            input_register_base: p.input_register_base,
            output_register_base: p.output_register_base,
            connect_timeout_ms: p.connect_timeout_ms,
            stale_after_ms: p.stale_after_ms,
            hold_watchdog_ms: p.hold_watchdog_ms,
            acceleration: p.acceleration,
        }
    }
}

impl From<&RtdeSection> for RtdeParams {
    fn from(s: &RtdeSection) -> Self {
        Self {
            host: s.host.clone(),
            port: s.port,
            script_port: s.script_port,
            dashboard_port: s.dashboard_port,
            frequency: s.frequency,
            input_register_base: s.input_register_base,
            output_register_base: s.output_register_base,
            connect_timeout_ms: s.connect_timeout_ms,
            stale_after_ms: s.stale_after_ms,
            hold_watchdog_ms: s.hold_watchdog_ms,
            acceleration: s.acceleration,
        }
    }
}

/// `recovery` of `[runtime]`: [`Recovery`] as the file spells it.
#[derive(Deserialize, Serialize)]
#[serde(remote = "Recovery", rename_all = "lowercase")]
pub enum RecoveryDef {
    Auto,
    Manual,
}

/// `[runtime]`: the control thread and supervision.
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct RuntimeSection {
    /// Control period [us] (2000 = 500 Hz).
    pub period_us: u64,
    /// CPU core the control thread is pinned to; one this machine has.
    pub core: Option<usize>,
    /// SCHED_FIFO priority of the control thread (1..=99).
    pub rt_priority: i32,
    /// SCHED_FIFO priority of the RTDE link thread, below `rt_priority`; 0: SCHED_OTHER. The link
    /// thread shares the control thread's `core`.
    pub link_priority: i32,
    /// Capacity of the ingress -> control record queue, per box.
    pub queue_capacity: usize,
    /// Data mode: no frame from one of the boxes for this long is a fault [ms]. At least two
    /// sample periods of `[skin] sample_rate_hz`.
    pub skin_silence_ms: u64,
    /// Event mode: no heartbeat from one of the boxes for this long is a fault [ms]. At least two
    /// heartbeat periods ([`BOX_HEARTBEAT_PERIOD_MS`]).
    pub heartbeat_timeout_ms: u64,
    /// Deceleration of the ramp to zero on a fault [rad/s^2], in (0, 40] (speedj's limit).
    pub fault_deceleration: f64,
    #[serde(with = "RecoveryDef")]
    pub recovery: Recovery,
    /// Event mode: while no cell is active and the arm is at rest, the control loop ticks only
    /// every this many ms (supervision), and skin events wake it at once; 0 never rests [ms].
    /// The robot program then holds the arm still and the RTDE link exchanges only twice per
    /// rest period (at least three times per `[rtde] hold_watchdog_ms`).
    pub rest_period_ms: u64,
    /// Quiet time before resting: no active cell and |qd_cmd|, |qd_v| <= `rest_velocity` for
    /// this long [ms].
    pub rest_after_ms: u64,
    /// Largest joint velocity (commanded and virtual) counted as "at rest" [rad/s].
    pub rest_velocity: f64,
    /// Control socket path, absolute, in a directory that exists (skind creates none); default
    /// `$RUNTIME_DIRECTORY/skind.sock`.
    pub control_socket: Option<String>,
}

impl Default for RuntimeSection {
    /// [`RuntimeParams`]'s defaults.
    fn default() -> Self {
        let p = RuntimeParams::default();
        Self {
            period_us: p.period_us,
            core: p.core,
            rt_priority: p.rt_priority,
            link_priority: p.link_priority,
            queue_capacity: p.queue_capacity,
            skin_silence_ms: p.skin_silence_ms,
            heartbeat_timeout_ms: p.heartbeat_timeout_ms,
            fault_deceleration: p.fault_deceleration,
            recovery: p.recovery,
            rest_period_ms: p.rest_period_ms,
            rest_after_ms: p.rest_after_ms,
            rest_velocity: p.rest_velocity,
            control_socket: p.control_socket,
        }
    }
}

impl From<&RuntimeSection> for RuntimeParams {
    fn from(s: &RuntimeSection) -> Self {
        Self {
            period_us: s.period_us,
            core: s.core,
            rt_priority: s.rt_priority,
            link_priority: s.link_priority,
            queue_capacity: s.queue_capacity,
            skin_silence_ms: s.skin_silence_ms,
            heartbeat_timeout_ms: s.heartbeat_timeout_ms,
            fault_deceleration: s.fault_deceleration,
            recovery: s.recovery,
            rest_period_ms: s.rest_period_ms,
            rest_after_ms: s.rest_after_ms,
            rest_velocity: s.rest_velocity,
            control_socket: s.control_socket.clone(),
        }
    }
}

/// `[control]`: the behaviour of the second paper (Sec. IV) and its controllers, fusion weights
/// (eq. 16), torque resolver (Fig. 4) and output conditioning. Angles in rad, per-joint values as
/// six-element arrays (joint 1 first). Everything has a default; values marked "preset" default to
/// the chosen behaviour's (see docs/behaviours.md).
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ControlSection {
    /// `reactive`, `joint-compliant`, `joint-spline` or `kinesthetic`.
    pub behaviour: String,
    /// q_d of eq. 14 for `joint-compliant`; unset: the joint position at start (q(t_0)).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub q_d: Option<[f64; 6]>,
    /// q_g of eq. 15, the goal of `joint-spline` (required there).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub q_g: Option<[f64; 6]>,
    /// t_f of eq. 15: duration of the spline from q_i = q(t_0) to q_g [s].
    pub t_f: f64,
    pub weights: ControlWeights,
    pub gains: ControlGains,
    pub resolver: ResolverEntry,
    pub limits: ControlLimits,
}

impl Default for ControlSection {
    fn default() -> Self {
        Self {
            behaviour: "reactive".into(),
            q_d: None,
            q_g: None,
            t_f: 5.0,
            weights: ControlWeights::default(),
            gains: ControlGains::default(),
            resolver: ResolverEntry::default(),
            limits: ControlLimits::default(),
        }
    }
}

/// `[control.weights]`: w_s and w_k of eq. 16; unset: the preset's.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, PartialEq, Default)]
#[serde(deny_unknown_fields, default)]
pub struct ControlWeights {
    /// w_s: skin joint control (eq. 8).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub skin: Option<f64>,
    /// Joint control (eq. 9; with the spline reference of eq. 15 in `joint-spline`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub joint: Option<f64>,
    /// G control: gravity compensation G(q).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gravity: Option<f64>,
    /// D control: damping -D qd.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub damping: Option<f64>,
}

/// `[control.gains]`: the G & D and sliding-mode joint controllers (eq. 9-13).
#[derive(Debug, Clone, Copy, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ControlGains {
    /// Diagonal of the damping matrix D [N m s/rad]; unset: the preset's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub damping: Option<[f64; 6]>,
    /// Diagonal of K_d (eq. 9) [N m s/rad].
    pub k_d: [f64; 6],
    /// Diagonal of K_i1 (eq. 11) [1/s].
    pub k_i1: [f64; 6],
    /// Diagonal of K_i2 (eq. 11) [rad/s^2].
    pub k_i2: [f64; 6],
    /// mu of tanh(mu S_delta) (eq. 11) [s/rad].
    pub mu: f64,
    /// epsilon of eq. 12.
    pub epsilon: f64,
    /// delta of eq. 12.
    pub delta: f64,
    /// kappa of S_d = S(t_0) e^(-kappa t) (eq. 13) [1/s].
    pub kappa: f64,
    /// t_b: convergence time of the spline xi(t) of eq. 12 [s].
    pub t_b: f64,
    /// Lower bound on K_p(t) [1/s]. Eq. 12 gives K_p = 0 once xi-dot = 0 (t >= t_b), which leaves no
    /// position feedback (any offset is then an equilibrium); the floor makes S_delta = 0 at rest
    /// imply q = q_d. 0 gives eq. 12 exactly.
    pub kp_min: f64,
    /// The integrals of eq. 11 are held while |w_s tau_skin| exceeds this on any joint [N m]: the
    /// controller yields to a touch instead of integrating against it (anti-windup).
    pub touch_threshold: f64,
}

impl Default for ControlGains {
    fn default() -> Self {
        Self {
            damping: None,
            k_d: [60.0, 60.0, 40.0, 10.0, 10.0, 5.0],
            k_i1: [4.0; 6],
            k_i2: [0.05; 6],
            mu: 2.0,
            epsilon: 0.05,
            delta: 0.05,
            kappa: 5.0,
            t_b: 2.0,
            kp_min: 2.5,
            touch_threshold: 0.05,
        }
    }
}

/// `[control.resolver]`: the virtual robot and the inner velocity loop of Fig. 4.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ResolverEntry {
    /// User-defined extra viscous friction of the virtual robot [N m s/rad]; unset: the preset's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub friction: Option<[f64; 6]>,
    /// Rotor (armature) inertia added to the diagonal of the virtual robot's M [kg m^2].
    pub armature: [f64; 6],
    /// P gain of the inner velocity loop on qd_v - qd_e.
    pub kp_v: f64,
    /// I gain of the inner velocity loop on the integral of qd_v - qd (= q_v - q) [1/s].
    pub ki_v: f64,
    /// Cut-off of the velocity estimator E(qd_v, qd) [Hz].
    pub estimator_hz: f64,
    /// Bound on the integral term per joint [rad].
    pub i_limit: f64,
    /// |q_v - q| above this raises the tracking flag [rad].
    pub tracking_error_max: f64,
}

impl Default for ResolverEntry {
    fn default() -> Self {
        Self {
            friction: None,
            armature: [0.4, 0.4, 0.2, 0.05, 0.05, 0.05],
            kp_v: 0.5,
            ki_v: 20.0,
            estimator_hz: 50.0,
            i_limit: 0.05,
            tracking_error_max: 0.1,
        }
    }
}

/// `[control.limits]`: output conditioning, applied in this order: low-pass filter, rate
/// (acceleration) limit, finite check, per-joint velocity clamp, soft joint-position limits.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ControlLimits {
    /// Cut-off of the first-order low-pass on qd_cmd [Hz].
    pub filter_hz: f64,
    /// Largest change of qd_cmd per second [rad/s^2]; at most `[rtde] acceleration` (the arm
    /// follows no faster, and the soft limits brake at this).
    pub accel_max: [f64; 6],
    /// Velocity clamp [rad/s]; it may not exceed the robot's limit.
    pub qd_max: [f64; 6],
    /// Soft position limits [rad]; unset: the robot's limits narrowed by `position_margin`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub q_min: Option<[f64; 6]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub q_max: Option<[f64; 6]>,
    /// Least distance of a soft limit from the robot's own limit [rad]: the real arm lags its
    /// command, and a joint that reaches the robot's limit protective-stops the arm.
    pub position_margin: f64,
    /// Control periods the measured q (actual_q) trails the arm's commanded motion, 0..=16: the
    /// soft limits count the commands of that many periods as not yet in it.
    pub lag_periods: usize,
}

impl Default for ControlLimits {
    fn default() -> Self {
        Self {
            filter_hz: 25.0,
            accel_max: [4.0; 6],
            qd_max: [1.0; 6],
            q_min: None,
            q_max: None,
            position_margin: 0.05,
            lag_periods: 0,
        }
    }
}

impl ControlLimits {
    /// The soft position limits (q_min, q_max) the arm is held within, given the robot's own
    /// (q_min, q_max) per joint: `q_min` / `q_max` where set, else the robot's narrowed by
    /// `position_margin`.
    pub fn soft_position_limits(&self, robot: [(f64, f64); 6]) -> ([f64; 6], [f64; 6]) {
        (
            self.q_min.unwrap_or(core::array::from_fn(|j| robot[j].0 + self.position_margin)),
            self.q_max.unwrap_or(core::array::from_fn(|j| robot[j].1 - self.position_margin)),
        )
    }
}
