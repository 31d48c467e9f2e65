//! Robot parameters: standard DH table, rigid-body data and limits of a 6-joint arm.
//!
//! Built-in UR5 (CB3) and UR5e from UR's published DH and mass tables
//! (../shared/reference/ur5.md). UR publishes no inertia tensors; the default is a solid cylinder
//! per link about its own centre of mass (see [`RobotModel::ur5`]).

/// Joints of every robot skind drives.
pub const DOF: usize = 6;

/// speedj's (and stopj's) acceleration limit on a UR controller [rad/s^2]: no acceleration or
/// deceleration the daemon commands may exceed it.
pub const SPEEDJ_MAX_ACCELERATION: f64 = 40.0;

/// One row of a standard DH table: ^{l-1}T_l = Rot_z(theta) Trans_z(d) Trans_x(a) Rot_x(alpha).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DhJoint {
    pub a: f64,
    pub d: f64,
    pub alpha: f64,
    pub theta_offset: f64,
}

/// Rigid-body data of link l, in its DH frame l.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkInertial {
    pub mass: f64,
    pub com: [f64; 3],
    /// [ixx, iyy, izz, ixy, ixz, iyz] about the centre of mass [kg m^2].
    pub inertia: [f64; 6],
}

/// Per-joint limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimits {
    pub q_min: f64,
    pub q_max: f64,
    pub qd_max: f64,
    pub tau_max: f64,
}

/// A 6-joint serial arm.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotModel {
    pub name: String,
    pub dh: [DhJoint; DOF],
    pub links: [LinkInertial; DOF],
    pub limits: [JointLimits; DOF],
    /// Gravity in the base frame [m/s^2].
    pub gravity: [f64; 3],
}

const PI: f64 = core::f64::consts::PI;
const HALF_PI: f64 = core::f64::consts::FRAC_PI_2;

fn dh(a: f64, d: f64, alpha: f64) -> DhJoint {
    DhJoint { a, d, alpha, theta_offset: 0.0 }
}

/// Inertia of a solid cylinder of mass m, radius r, length h about its centre, with its axis
/// along `axis` (0 = x, 1 = y, 2 = z) of the link frame: [ixx, iyy, izz, 0, 0, 0].
pub fn cylinder_inertia(m: f64, r: f64, h: f64, axis: usize) -> [f64; 6] {
    let along = 0.5 * m * r * r;
    let across = m * (3.0 * r * r + h * h) / 12.0;
    let mut i = [across, across, across, 0.0, 0.0, 0.0];
    i[axis] = along;
    i
}

impl RobotModel {
    /// UR5 (CB3). Default inertias: solid cylinders of radius 0.06 m (0.04 m for the wrist links)
    /// along each link's long axis, with the link length from the DH table. This is not UR data
    /// (UR calls the tensors negligible); it is close to the ROS description's approximation and
    /// can be overridden with `model = "custom"`.
    pub fn ur5() -> Self {
        let dh = [
            dh(0.0, 0.089159, HALF_PI),
            dh(-0.425, 0.0, 0.0),
            dh(-0.39225, 0.0, 0.0),
            dh(0.0, 0.10915, HALF_PI),
            dh(0.0, 0.09465, -HALF_PI),
            dh(0.0, 0.0823, 0.0),
        ];
        let masses = [3.7, 8.393, 2.33, 1.219, 1.219, 0.1879];
        Self::ur_family("ur5", dh, masses)
    }

    /// UR5e (e-Series), same inertia convention as [`RobotModel::ur5`].
    pub fn ur5e() -> Self {
        let dh = [
            dh(0.0, 0.1625, HALF_PI),
            dh(-0.425, 0.0, 0.0),
            dh(-0.3922, 0.0, 0.0),
            dh(0.0, 0.1333, HALF_PI),
            dh(0.0, 0.0997, -HALF_PI),
            dh(0.0, 0.0996, 0.0),
        ];
        let masses = [3.761, 8.058, 2.846, 1.37, 1.3, 0.365];
        Self::ur_family("ur5e", dh, masses)
    }

    fn ur_family(name: &str, dh: [DhJoint; DOF], masses: [f64; DOF]) -> Self {
        // UR's published centres of mass (identical for UR5 and UR5e), DH link frames.
        let coms = [
            [0.0, -0.02561, 0.00193],
            [0.2125, 0.0, 0.11336],
            [0.15, 0.0, 0.0265],
            [0.0, -0.0018, 0.01634],
            [0.0, 0.0018, 0.01634],
            [0.0, 0.0, -0.001159],
        ];
        // Cylinder axis in each DH frame: links 2 and 3 extend along x, the others along their
        // own rotation axis direction (y for 1, 4, 5 in the DH frame, z for the flange).
        let shapes =
            [(0.06, 0.15, 1), (0.06, 0.425, 0), (0.05, 0.392, 0), (0.04, 0.12, 1), (0.04, 0.12, 1), (0.04, 0.04, 2)];
        let links = core::array::from_fn(|l| {
            let (r, h, axis) = shapes[l];
            LinkInertial { mass: masses[l], com: coms[l], inertia: cylinder_inertia(masses[l], r, h, axis) }
        });
        let limits = core::array::from_fn(|l| JointLimits {
            q_min: -2.0 * PI,
            q_max: 2.0 * PI,
            qd_max: PI,
            tau_max: if l < 3 { 150.0 } else { 28.0 },
        });
        Self { name: name.into(), dh, links, limits, gravity: [0.0, 0.0, -9.81] }
    }
}
