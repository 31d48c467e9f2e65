//! The skin's parameters: the calibrated cells, the interface boxes, the transport mode and the
//! thresholds and gains of Alg. 1 (first paper). Plain values; `config` reads them from TOML and
//! validates them.

use nalgebra::{Matrix4, Quaternion, UnitQuaternion, Vector3};

/// Skin transport mode of a cell: fixed-rate samples or send-on-delta events.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SkinMode {
    #[default]
    Data,
    Event,
}

/// The largest event-mode force threshold a change can exceed: a force channel reads 0..=1023
/// counts, and a box sends when a channel moved by more than the threshold.
pub const MAX_EVENT_DELTA_FORCE: u16 = 1022;

/// The largest event-mode proximity threshold a change can exceed: a proximity channel reads
/// 0..=65535 counts.
pub const MAX_EVENT_DELTA_PROXIMITY: u16 = 65534;

/// The noise-cancelling and event thresholds of the first paper.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Thresholds {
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

/// alpha_c and alpha_p of Alg. 1 (normalised units -> N).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gains {
    pub alpha_c: f64,
    pub alpha_p: f64,
}

/// How an interface box reaches the PC.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Transport {
    #[default]
    Udp,
    Ethernet,
}

/// One interface box (protocol/SPEC.md): its id and how it is reached.
#[derive(Debug, Clone, PartialEq)]
pub struct InterfaceBox {
    /// Interface-box id as carried in every frame header (SPEC.md).
    pub id: u16,
    pub transport: Transport,
    /// UDP: local address the ingress binds, `IP:PORT`.
    pub listen: Option<String>,
    /// UDP: the only source IP accepted from this box. Ethernet: the box's MAC `aa:bb:cc:dd:ee:ff`.
    pub source: String,
    /// UDP: the box's command address `IP:PORT` (PC -> box COMMAND frames).
    pub command: Option<String>,
    /// Ethernet: the network interface to bind (`eth1`, `lo`); UDP: optional SO_BINDTODEVICE.
    pub interface: Option<String>,
    /// Socket receive buffer [bytes].
    pub recv_buffer: usize,
}

/// One calibrated skin cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cell {
    pub id: u16,
    /// Link k (1..=6) the cell is mounted on.
    pub link: usize,
    pub box_id: u16,
    /// ^iT_k: cell frame in the DH frame of link k (z = outward normal).
    pub pose: Matrix4<f64>,
    pub baseline: [f64; 4],
    pub scale: [f64; 4],
}

impl Cell {
    /// ^it_k.
    pub fn translation(&self) -> Vector3<f64> {
        self.pose.fixed_view::<3, 1>(0, 3).into_owned()
    }
    /// ^iz_k, the outward normal in the link frame.
    pub fn normal(&self) -> Vector3<f64> {
        self.pose.fixed_view::<3, 1>(0, 2).into_owned()
    }
}

/// ^iT_k from a translation and a unit quaternion [w, x, y, z].
pub fn pose_from(translation: [f64; 3], rotation: [f64; 4]) -> Matrix4<f64> {
    let [w, x, y, z] = rotation;
    let q = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
    let mut m = q.to_homogeneous();
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(&Vector3::from(translation));
    m
}

/// The interface boxes and the cell table of one arm.
#[derive(Debug, Clone, PartialEq)]
pub struct SkinParams {
    /// Mode the daemon commands the boxes into at start (`--mode` overrides it).
    pub mode: SkinMode,
    /// Cell sample rate [Hz]: data mode's rate, and the rate at which an event-mode cell
    /// evaluates its thresholds.
    pub sample_rate_hz: f64,
    /// Send-on-delta thresholds commanded to every box [raw counts]: force, proximity.
    pub event_delta_force: u16,
    pub event_delta_proximity: u16,
    pub boxes: Vec<InterfaceBox>,
    /// Cells in table order; index i is the controller's cell index.
    pub cells: Vec<Cell>,
}
